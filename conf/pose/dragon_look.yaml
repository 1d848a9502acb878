# The dragon looks aside: neck and head turned about the vertical, the tail swung the other way.
bones:
  neck: {axis: [0.0, 1.0, 0.0], angle_deg: 30.0}
  head: {axis: [0.0, 1.0, 0.0], angle_deg: 20.0}
  tail: {axis: [0.0, 1.0, 0.0], angle_deg: -25.0}
translation: [0.0, 0.0, 0.0]
