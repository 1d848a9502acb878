# The elephant steps: right thigh (bone 15) forward, left thigh (bone 20) back.
bones:
  bone15: {axis: [1.0, 0.0, 0.0], angle_deg: -30.0}
  bone20: {axis: [1.0, 0.0, 0.0], angle_deg: 20.0}
translation: [0.0, 0.0, 0.0]
