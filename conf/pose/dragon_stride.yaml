# The dragon strides: the front-left leg lifted forward, the hind-right leg pushed back, the head raised.
bones:
  arm_fl: {axis: [1.0, 0.0, 0.0], angle_deg: -30.0}
  thigh_hr: {axis: [1.0, 0.0, 0.0], angle_deg: 25.0}
  head: {axis: [1.0, 0.0, 0.0], angle_deg: -20.0}
translation: [0.0, 0.0, 0.0]
