# The rest pose: every bone keeps its rest transform (any rig).
bones: {}
translation: [0.0, 0.0, 0.0]
