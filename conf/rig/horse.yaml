# The hand-built horse stick figure (skelbench/rigs/horse.yaml) with Pinocchio heat weights.
mesh: horse_9926v          # the registry mesh whose coordinates the figure uses (shape=horse_9926v)
figure:
  kind: builtin
  name: horse
weights:
  kind: heat
  heat: 1.0
  visibility: true
