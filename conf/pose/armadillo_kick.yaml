# Armadillo "gymnastics" (Figs. 1-2): the right leg kicks forward, the left arm swings down, the tail lifts.
bones:
  thigh_r: {axis: [1.0, 0.0, 0.0], angle_deg: -50.0}
  shin_r: {axis: [1.0, 0.0, 0.0], angle_deg: 35.0}
  upper_arm_l: {axis: [0.0, 0.0, 1.0], angle_deg: 40.0}
  tail: {axis: [1.0, 0.0, 0.0], angle_deg: -25.0}
  spine: {axis: [0.0, 1.0, 0.0], angle_deg: -15.0}
translation: [0.0, 0.0, 0.0]
