# Homer steps forward: left thigh forward (+z), knee bent, right thigh back, a slight lean.
bones:
  thigh_l: {axis: [1.0, 0.0, 0.0], angle_deg: -35.0}
  shin_l: {axis: [1.0, 0.0, 0.0], angle_deg: 40.0}
  thigh_r: {axis: [1.0, 0.0, 0.0], angle_deg: 20.0}
  spine: {axis: [1.0, 0.0, 0.0], angle_deg: 10.0}
translation: [0.0, 0.0, 0.0]
