# The paper's dense Armadillo stand-in: one Loop step of the registry Armadillo, 345,928 triangles.
_target_: skelbench.shapes.armadillo_346k
