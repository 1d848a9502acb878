"""Thread control: how many threads skelbench's parallel parts use — the numba kernels, the
kd-tree queries (scipy ``workers``) and the BLAS/OpenMP pools (threadpoolctl) — and a record of
them for each row and benchmark.

A single run uses every core.  Jobs that run side by side (the joblib launcher,
``hydra/launcher=local``) each get ``cores // n_jobs`` threads (at least one), so parallel jobs
never oversubscribe the machine; ``threads=N`` on the command line sets it by hand.
"""
from __future__ import annotations

import os

_state = {"n": None, "limiter": None}


def cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def set_threads(n: int | None) -> None:
    """Use ``n`` threads everywhere (None: every core)."""
    import numba
    from threadpoolctl import threadpool_limits

    k = cores() if n is None else max(1, min(int(n), cores()))
    numba.set_num_threads(min(k, numba.config.NUMBA_NUM_THREADS))
    _state["limiter"] = threadpool_limits(limits=k)  # applies now and stays (kept referenced)
    _state["n"] = None if n is None else k


def workers() -> int:
    """The ``workers`` argument for scipy's kd-tree queries (-1: every core)."""
    return -1 if _state["n"] is None else _state["n"]


def per_job(n_jobs: int) -> int:
    """Threads for each of ``n_jobs`` jobs running side by side (joblib's -1: one job per core)."""
    c = cores()
    jobs = c if n_jobs is None or n_jobs < 0 else max(1, int(n_jobs))
    return max(1, c // jobs)


def report() -> dict:
    """The thread counts in force: numba, kd-tree workers, and every BLAS/OpenMP pool loaded."""
    import numba
    from threadpoolctl import threadpool_info

    out = {"cores": cores(), "numba": numba.get_num_threads(), "kdtree_workers": workers()}
    for pool in threadpool_info():
        key = f"{pool.get('user_api')}:{pool.get('internal_api')}"
        out[key] = pool.get("num_threads")
    return out
