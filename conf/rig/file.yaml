# A stick figure from a file: skelbench rig=file rig.figure.path=PATH (.tgf or .yaml).
figure:
  kind: file
  path: ???
weights:
  kind: heat
  heat: 1.0
  visibility: true
