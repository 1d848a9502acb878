# Armadillo "gymnastics" (Figs. 1-2): both arms raised, the head turned, a slight forward bend.
bones:
  upper_arm_r: {axis: [0.0, 0.0, 1.0], angle_deg: 55.0}
  upper_arm_l: {axis: [0.0, 0.0, 1.0], angle_deg: -55.0}
  forearm_r: {axis: [0.0, 0.0, 1.0], angle_deg: -20.0}
  forearm_l: {axis: [0.0, 0.0, 1.0], angle_deg: 20.0}
  head: {axis: [0.0, 1.0, 0.0], angle_deg: 30.0}
  spine: {axis: [1.0, 0.0, 0.0], angle_deg: 10.0}
translation: [0.0, 0.0, 0.0]
