# Homer waves: his left arm (+x) raised and bent, the head turned toward it.
bones:
  upper_arm_l: {axis: [0.0, 0.0, 1.0], angle_deg: 60.0}
  forearm_l: {axis: [0.0, 0.0, 1.0], angle_deg: 35.0}
  upper_arm_r: {axis: [0.0, 0.0, 1.0], angle_deg: 20.0}
  head: {axis: [0.0, 1.0, 0.0], angle_deg: 25.0}
translation: [0.0, 0.0, 0.0]
