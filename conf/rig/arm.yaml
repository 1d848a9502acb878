# libigl's arm stick figure (registry entry arm_tgf) with heat-diffusion weights.
mesh: arm          # the registry mesh this figure belongs to
figure:
  kind: registry
  name: arm_tgf
weights:
  kind: heat
  heat: 1.0
  visibility: true
