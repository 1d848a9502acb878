# a two-bone chain along x for the ellipsoid (tests)
joints: {left: [-0.9, 0.0, 0.0], mid: [0.0, 0.0, 0.0], right: [0.9, 0.0, 0.0]}
bones:
  - {name: a, from: left, to: mid}
  - {name: b, from: mid, to: right}
