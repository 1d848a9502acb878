# Deform the mesh itself.
enabled: false
