"""Vectorised reductions over contiguous groups ("segments") of a flat array.

The candidate lists of the pole selection and of eq. (10) are flat arrays grouped by vertex;
these reductions replace a Python loop over vertices.
"""
from __future__ import annotations

import numpy as np


def group_argmax(values: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index (into ``values``) of the first maximum of each group, and the group maxima.

    Group g is ``values[starts[g]:starts[g+1]]`` (the last runs to the end); groups must be
    non-empty and ``starts`` increasing from 0.
    """
    gmax = np.maximum.reduceat(values, starts)
    sizes = np.diff(np.r_[starts, len(values)])
    first = np.flatnonzero(values == np.repeat(gmax, sizes))
    grp = np.searchsorted(starts, first, side="right") - 1
    keep = np.r_[True, grp[1:] != grp[:-1]]
    j = np.empty(len(starts), np.int64)
    j[grp[keep]] = first[keep]
    return j, gmax


def group_argmin(values: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Like :func:`group_argmax` for the minimum."""
    j, gmax = group_argmax(-values, starts)
    return j, -gmax
