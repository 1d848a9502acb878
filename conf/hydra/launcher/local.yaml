# Parallel jobs on this machine (hydra-joblib-launcher): skelbench -m hydra/launcher=local ...
# Each job then uses cores // n_jobs threads (numba, kd-tree, BLAS/OpenMP; skelbench/threads.py): no oversubscription.
defaults:
  - joblib
n_jobs: 2
backend: loky
