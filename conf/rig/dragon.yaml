# The hand-built dragon stick figure (skelbench/rigs/dragon.yaml) with Pinocchio heat weights.
mesh: dragon_10002v          # the registry mesh whose coordinates the figure uses (shape=dragon_10002v)
figure:
  kind: builtin
  name: dragon
weights:
  kind: heat
  heat: 1.0
  visibility: true
