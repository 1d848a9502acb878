# The horse lowers its neck to graze.
bones:
  neck: {axis: [1.0, 0.0, 0.0], angle_deg: 40.0}
  head: {axis: [1.0, 0.0, 0.0], angle_deg: 20.0}
translation: [0.0, 0.0, 0.0]
