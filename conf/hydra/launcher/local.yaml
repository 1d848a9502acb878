# Parallel jobs on this machine (hydra-joblib-launcher): skelbench -m hydra/launcher=local ...
# One BLAS/OpenMP thread per job so that parallel jobs do not oversubscribe the cores.
defaults:
  - joblib
n_jobs: 2
backend: loky
