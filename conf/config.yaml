# skelbench's root config.  `skelbench` runs the main job; `skelbench shape=NAME skeleton=NAME ...`
# overrides it; `skelbench --cfg job` prints the composed config.
defaults:
  - shape: ellipsoid_fig13
  - skeleton: default
  - _self_

# What a run does. `skeleton`: extract the skeletal mesh of the shape and report ε and timings.
task: skeleton
# Folder of the on-disk skeleton cache; null: $SKELBENCH_CACHE_DIR, else ~/.cache/skelbench.
cache_dir: null

hydra:
  job:
    chdir: false            # relative paths (shape.path=...) are resolved from where you ran skelbench
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}   # microseconds: two runs never share a folder
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
    subdir: ${hydra.job.num}
