# The elephant raises both arms (bones 7 and 11 of libigl's elephant.tgf) and lifts its trunk (bone 5).
bones:
  bone7: {axis: [0.0, 0.0, 1.0], angle_deg: 50.0}
  bone11: {axis: [0.0, 0.0, 1.0], angle_deg: -50.0}
  bone5: {axis: [1.0, 0.0, 0.0], angle_deg: -25.0}
translation: [0.0, 0.0, 0.0]
