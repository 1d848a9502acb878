"""Self-intersection removal: the evolution towards the union of the medial balls (paper §4,
eqs. 6–10; docs/methods.md §1.6).

Scheme (9) with the block operator of eq. (4) and F = 0 on the skeletal rows reduces to

    x ← x + τ (I + L)⁻¹ F(x),      F_i = −(|x_i − s_p| − R_p) (x_i − s_p) / |x_i − s_p|,

reusing the factor of eq. (5); S^d stays fixed as the anchor.  ``F_i`` is the exact −f∇f of the
chosen ball ``p(i)``: eq. (10) as printed has lost its minus sign (it is the gradient) and is not
normalised (docs/methods.md §1.6 [inf]); with ``τ = 1`` an isolated vertex lands on its sphere.

``p(i)`` (``candidates``):
* ``"paper"`` (default) — eq. (10): the signed argmin of ``|x_i − s_j| − R_j`` over the ``j`` with
  ``|x_j − x_i| ≤ R_i``, by branch and bound over a tree of the current ``x`` (its partition built
  once per run and refitted every iteration; exact: the same p as the full radius search);
* ``"exact"`` — the argmin over all balls (the exact f of eq. 6; kd-trees on S^d, built once);
* ``"local"`` — **not the paper's**: eq. (10) with the search radius bounded to
  ``min(R_i, c · ℓ_i)`` (ℓ_i the mean edge length at vertex i, c = ``local_c``, 3 by default):
  a vertex's candidates are then its few nearest rings, a count that does not grow with the
  resolution, where the paper's ``|x_j − x_i| ≤ R_i`` holds ∝ (R_i / ℓ)² ∝ n of them on a fixed
  shape (:func:`local_radius`; its effect on ε: experiments/scaling).

Stopping [inf; the paper gives none, it reports 10–50 iterations]: after ``max_iter``
iterations, or when ``max |f| < tol_max_f × bbox diagonal``, or when ε stalls (relative decrease
below ``stall`` in one iteration).  ε (exact) and the self-intersection count are recorded per
iteration; recording is timed apart from the iteration itself.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
from numba import njit, prange
from scipy.spatial import cKDTree
from tqdm.auto import tqdm

from skelbench import threads
from skelbench.errors import SkelbenchError
from skelbench.geometry.laplacian import Factor
from skelbench.geometry.mesh import bbox_diagonal
from skelbench.geometry.intersections import self_intersections
from skelbench.segments import group_argmin
from skelbench.geometry.trees import build_tree
from skelbench.skeleton.balls import union_f

log = logging.getLogger(__name__)

#: the choices of p(i): eq. (10) as printed; the exact nearest ball; eq. (10) within a few rings
CANDIDATES = ("paper", "exact", "local")


def paper_argmin(X: np.ndarray, Sd: np.ndarray, R: np.ndarray, *, kernel: str = "numba",
                 tree: "Eq10Tree | None" = None, radius: np.ndarray | None = None) -> np.ndarray:
    """``p(i)`` of eq. (10): argmin_j (|x_i − s_j| − R_j) over j with |x_j − x_i| ≤ R_i, (n,) int64.

    Ties go to the smaller j; j = i is always a candidate (its distance is 0).

    Parameters
    ----------
    X : (n, 3) current vertices; Sd : (n, 3) ball centres; R : (n,) ball radii R_j.
    kernel : ``"numba"`` (default) — branch and bound over a tree of the vertices
        (:func:`eq10_group_kernel` below: a node is skipped when it is farther than R_i from x_i,
        *or* when no ball of its vertices can beat the best value found, ``dist(x_i, box of their
        centres) − their largest radius`` above it; the vertices of one leaf traverse the tree
        together, each node tested once for the group and again per vertex at the leaves; exact,
        no candidate list, parallel over leaves); ``"radius"`` — one traversal per vertex without
        the second bound (every candidate within R_i is evaluated: the kernel of the first
        release, kept as the reference of the bound); ``"numpy"`` — scipy's kd-tree lists
        flattened and reduced per vertex in one pass (gigabytes at 346K triangles, where the balls
        hold thousands of vertices).  The three give the same indices (tested).
    tree : an :class:`Eq10Tree` to reuse (its partition of the vertices, refitted to X; any
        partition gives the same result, only the speed differs); default: built from X.
    radius : (n,) query radii replacing R_i in ``|x_j − x_i| ≤ R_i`` (the bounded candidates of
        :func:`local_radius`; not the paper's rule); default R.
    """
    Xc = np.ascontiguousarray(X, dtype=np.float64)
    Sc = np.ascontiguousarray(Sd, dtype=np.float64)
    Rb = np.ascontiguousarray(R, dtype=np.float64)
    Rq = Rb if radius is None else np.ascontiguousarray(radius, dtype=np.float64)
    if kernel in ("numba", "radius"):
        tree = Eq10Tree.build(Xc) if tree is None else tree
        XP, SP, RbP, RqP, box = tree.refit(Xc, Sc, Rb, Rq)
        out = np.empty(len(Xc), np.int64)
        if kernel == "numba":
            eq10_group_kernel(XP, SP, RbP, RqP, tree.order, tree.lo, tree.hi, tree.left, tree.right, box, tree.leaves, out)
        else:
            eq10_kernel(XP, SP, RbP, RqP, tree.order, tree.lo, tree.hi, tree.left, tree.right, box, False, out)
        return out
    if kernel != "numpy":
        raise SkelbenchError(f"unknown evolution kernel {kernel!r}; use 'numba', 'radius' or 'numpy'")
    tree = cKDTree(Xc)
    lists = tree.query_ball_point(Xc, Rq, return_sorted=False, workers=threads.workers())
    counts = np.fromiter((len(c) for c in lists), dtype=np.int64, count=len(Xc))
    j = np.concatenate(lists).astype(np.int64)
    i = np.repeat(np.arange(len(Xc)), counts)
    D = Xc[i]
    D -= Sc[j]
    g = np.sqrt(D[:, 0] * D[:, 0] + D[:, 1] * D[:, 1] + D[:, 2] * D[:, 2]) - Rb[j]  # the kernels' sum order
    o = np.lexsort((j, i))  # each vertex's candidates by index: the first minimum is the smallest j
    i, j, g = i[o], j[o], g[o]
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    k, _ = group_argmin(g, starts)
    return j[k]


@dataclass(frozen=True, eq=False)
class Eq10Tree:
    """A partition of the vertices for eq. (10)'s search, reused across iterations and poses.

    The result of :func:`paper_argmin` does not depend on it (the bounds are recomputed from the
    current positions by :meth:`refit`); a partition built from the rest mesh or the first
    iterate of a pose keeps neighbouring vertices together as the mesh deforms, so it stays fast.
    Attributes as :class:`skelbench.skeleton.balls.BallTree` (order, lo, hi, left, right, depth),
    and leaves: the leaf nodes, in order.
    """

    order: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    left: np.ndarray
    right: np.ndarray
    depth: int
    leaves: np.ndarray

    @classmethod
    def build(cls, X: np.ndarray, leaf: int = 16) -> "Eq10Tree":
        """The tree of the points X (n, 3) (:func:`skelbench.geometry.trees.build_tree`)."""
        order, lo, hi, left, right, depth = build_tree(np.ascontiguousarray(X, dtype=np.float64), int(leaf))
        return cls(order, lo, hi, left, right, int(depth), np.flatnonzero((lo >= 0) & (left < 0)))

    def refit(self, X, Sd, Rb, Rq):
        """``(XP, SP, RbP, RqP, box)``: the arrays in tree order and the node bounds (N, 13) =
        box of the x_j (6), box of the s_j (6), largest R_j."""
        o = self.order
        if len(o) != len(X):
            raise SkelbenchError(f"the eq. (10) tree holds {len(o)} vertices, X has {len(X)}")
        XP, SP = np.empty((len(o), 3)), np.empty((len(o), 3))
        RbP, RqP = np.empty(len(o)), np.empty(len(o))
        eq10_gather_kernel(o, X, Sd, Rb, Rq, XP, SP, RbP, RqP)
        box = np.empty((len(self.lo), 13))
        eq10_refit_kernel(XP, SP, RbP, self.lo, self.hi, self.left, self.depth, box)
        return XP, SP, RbP, RqP, box


def local_radius(X: np.ndarray, F: np.ndarray, R: np.ndarray, c: float) -> np.ndarray:
    """Bounded query radii ``min(R_i, c · ℓ_i)`` (n,), ℓ_i the mean length of the edges at vertex i
    of the mesh (X, F) — **not the paper's rule** (eq. 10 searches all of ``|x_j − x_i| ≤ R_i``).

    With it the candidates of a vertex are the vertices within a few rings (about π c² of them
    on a regular mesh), a number that does not grow with the resolution, so an iteration costs
    O(n log n) instead of the paper's O(n · (R/ℓ)²).
    """
    if not (c > 0):
        raise SkelbenchError(f"the candidate bound c must be > 0, got {c}")
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    ln = np.linalg.norm(X[E[:, 0]] - X[E[:, 1]], axis=1)
    n = len(X)
    s = np.bincount(E[:, 0], weights=ln, minlength=n) + np.bincount(E[:, 1], weights=ln, minlength=n)
    k = np.bincount(E[:, 0], minlength=n) + np.bincount(E[:, 1], minlength=n)
    ell = s / np.maximum(k, 1)
    return np.minimum(np.asarray(R, dtype=np.float64), c * ell)


def exact_argmin(X: np.ndarray, Sd: np.ndarray, R: np.ndarray) -> np.ndarray:
    """argmin_j (|x_i − s_j| − R_j) over all balls, (n,) int64."""
    return union_f(X, Sd, R, return_index=True)[1]


def antigradient(X: np.ndarray, Sd: np.ndarray, R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``F_i = −(|x_i − s_p| − R_p)(x_i − s_p)/|x_i − s_p|`` (exact −f∇f of ball p), (n, 3)."""
    d = X - Sd[p]
    L = np.linalg.norm(d, axis=1)
    u = np.divide(d, L[:, None], out=np.zeros_like(d), where=L[:, None] > 0)
    return -(L - R[p])[:, None] * u


def evolve(
    X0: np.ndarray,
    Sd: np.ndarray,
    R: np.ndarray,
    F: np.ndarray,
    factor: Factor,
    *,
    tau: float = 1.0,
    max_iter: int = 50,
    tol_max_f: float = 1e-4,
    stall: float = 1e-3,
    candidates: str = "paper",
    local_c: float = 3.0,
    record: bool = True,
    progress: bool | None = None,
) -> tuple[np.ndarray, list[dict]]:
    """Run evolution (9) from ``X0`` (n, 3) towards the union of the balls (Sd (n, 3), R (n,)).

    Parameters
    ----------
    F : (m, 3) faces (for the self-intersection count); factor : the factor of ``I + L``.
    tau : step (τ = 1 with the normalised F; docs/methods.md §1.6).
    max_iter, tol_max_f, stall : the stopping rule (see the module docstring).
    candidates : ``"paper"`` (eq. 10, the default), ``"exact"`` or ``"local"`` (eq. 10 with the
        search radius bounded to ``min(R_i, local_c · ℓ_i)``, :func:`local_radius`; not the paper's).
    local_c : the bound of ``"local"``, in mean edge lengths at the vertex (of X0).
    record : record exact ε and self-intersections every iteration (else only what stopping needs).

    Returns
    -------
    X : (n, 3) the evolved vertices.
    history : one dict per state, starting with iteration 0 (the input): ``iteration``, ``eps``,
        ``eps_max``, ``self_intersections`` (when recorded), ``t_iter_s`` (the step alone).
    """
    if candidates not in CANDIDATES:
        raise SkelbenchError(f"unknown evolution candidates {candidates!r}; use one of {', '.join(CANDIDATES)}")
    if not (tau > 0) or max_iter < 0:
        raise SkelbenchError(f"evolution needs tau > 0 and max_iter >= 0, got {tau}, {max_iter}")
    X = np.array(X0, dtype=np.float64)
    Sd = np.asarray(Sd, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    diag = bbox_diagonal(X)
    if candidates == "exact":
        pick = exact_argmin
    else:  # one partition of the vertices for every iteration (refitted each time; exact for any)
        tree = Eq10Tree.build(X)
        radius = local_radius(X, np.asarray(F, dtype=np.int64), R, local_c) if candidates == "local" else None

        def pick(X, Sd, R):
            return paper_argmin(X, Sd, R, tree=tree, radius=radius)

    def measure(it, t_iter):
        f = union_f(X, Sd, R)
        row = {"iteration": it, "eps": float(np.abs(f).sum()), "eps_max": float(np.abs(f).max()), "t_iter_s": t_iter}
        if record:
            row["self_intersections"] = self_intersections(X, F)
        return row

    history = [measure(0, 0.0)]
    # progress None: a bar on an interactive terminal only (tqdm's disable=None)
    bar = tqdm(range(1, max_iter + 1), desc="evolution", disable=None if progress is None else not progress, leave=False)
    for it in bar:
        t0 = time.perf_counter()
        p = pick(X, Sd, R)
        X = X + tau * factor.solve(antigradient(X, Sd, R, p))
        t_iter = time.perf_counter() - t0
        if not np.isfinite(X).all():
            raise SkelbenchError(f"evolution produced NaN/Inf at iteration {it}; lower tau (now {tau})")
        row = measure(it, t_iter)
        history.append(row)
        bar.set_postfix(eps=f"{row['eps']:.3g}")
        prev = history[-2]["eps"]
        if row["eps_max"] < tol_max_f * diag:
            break
        if prev > 0 and (prev - row["eps"]) / prev < stall:
            break
    bar.close()
    return X, history

# ---------------------------------------------------------------------------- compiled kernels (numba)
@njit(cache=True, parallel=True)
def eq10_gather_kernel(o, X, Sd, Rb, Rq, XP, SP, RbP, RqP):
    """The arrays in tree order (``XP = X[o]`` and so on), in one parallel pass."""
    for k in prange(o.shape[0]):
        i = o[k]
        for d in range(3):
            XP[k, d] = X[i, d]
            SP[k, d] = Sd[i, d]
        RbP[k] = Rb[i]
        RqP[k] = Rq[i]


@njit(cache=True)
def eq10_refit_kernel(XP, SP, RbP, lo, hi, left, depth, box):
    """Per node (bottom-up): the box of its x_j (0:6), of its s_j (6:12), its largest R_j (12)."""
    for level in range(depth, -1, -1):
        first = 2 ** level - 1
        for k in range(2 ** level):
            node = first + k
            if lo[node] < 0:
                continue
            if left[node] < 0:
                for d in range(3):
                    box[node, d] = box[node, 6 + d] = np.inf
                    box[node, 3 + d] = box[node, 9 + d] = -np.inf
                box[node, 12] = -np.inf
                for t in range(lo[node], hi[node]):
                    for d in range(3):
                        box[node, d] = min(box[node, d], XP[t, d])
                        box[node, 3 + d] = max(box[node, 3 + d], XP[t, d])
                        box[node, 6 + d] = min(box[node, 6 + d], SP[t, d])
                        box[node, 9 + d] = max(box[node, 9 + d], SP[t, d])
                    box[node, 12] = max(box[node, 12], RbP[t])
            else:
                l = left[node]
                for d in range(13):
                    if d % 6 < 3 and d < 12:
                        box[node, d] = min(box[l, d], box[l + 1, d])
                    else:
                        box[node, d] = max(box[l, d], box[l + 1, d])


@njit(cache=True, parallel=True)
def eq10_kernel(XP, SP, RbP, RqP, order, lo, hi, left, right, box, bound, out):
    """``p(i)`` of eq. (10) for every vertex: argmin over j with ``|x_j − x_i| ≤ Rq_i`` of
    ``|x_i − s_j| − Rb_j`` (arrays in tree order, queries in tree order).  A node is skipped when
    its box of x_j is farther than Rq_i, or (``bound``) when ``dist(x_i, box of its s_j) − max
    Rb_j`` exceeds the best value so far — no candidate in it can win (a margin of 1e-12 covers
    the rounding of both sides; the values themselves are computed as in the first release, so
    the same ties are met).  Ties go to the smaller j; j = i is always a candidate."""
    n = XP.shape[0]
    for ch in prange((n + 255) // 256):
        stack = np.empty(128, np.int64)
        for q in range(ch * 256, min(n, (ch + 1) * 256)):
            i = order[q]
            x0, x1, x2 = XP[q, 0], XP[q, 1], XP[q, 2]
            r = RqP[q]
            r2 = r * r
            rlim = r2 * (1.0 + 1e-12)
            dx, dy, dz = x0 - SP[q, 0], x1 - SP[q, 1], x2 - SP[q, 2]
            best = np.sqrt(dx * dx + dy * dy + dz * dz) - RbP[q]
            barg = i
            stack[0] = 0
            top = 1
            while top > 0:
                top -= 1
                node = stack[top]
                d0 = max(box[node, 0] - x0, 0.0, x0 - box[node, 3])
                d1 = max(box[node, 1] - x1, 0.0, x1 - box[node, 4])
                d2 = max(box[node, 2] - x2, 0.0, x2 - box[node, 5])
                if d0 * d0 + d1 * d1 + d2 * d2 > rlim:
                    continue
                if bound:
                    lim = box[node, 12] + best + 1e-12 * (box[node, 12] + abs(best))
                    if lim < 0.0:
                        continue
                    e0 = max(box[node, 6] - x0, 0.0, x0 - box[node, 9])
                    e1 = max(box[node, 7] - x1, 0.0, x1 - box[node, 10])
                    e2 = max(box[node, 8] - x2, 0.0, x2 - box[node, 11])
                    if e0 * e0 + e1 * e1 + e2 * e2 > lim * lim:
                        continue
                if left[node] >= 0:
                    stack[top] = right[node]
                    stack[top + 1] = left[node]
                    top += 2
                    continue
                for t in range(lo[node], hi[node]):
                    ex, ey, ez = XP[t, 0] - x0, XP[t, 1] - x1, XP[t, 2] - x2
                    if ex * ex + ey * ey + ez * ez > r2:
                        continue
                    dx, dy, dz = x0 - SP[t, 0], x1 - SP[t, 1], x2 - SP[t, 2]
                    v = np.sqrt(dx * dx + dy * dy + dz * dz) - RbP[t]
                    j = order[t]
                    if v < best or (v == best and j < barg):
                        best = v
                        barg = j
            out[i] = barg


@njit(cache=True, inline="always")
def _box_gap2(box, node, o, g):
    """Squared distance between the box of node (``box[node, o:o+6]``: min 3, max 3) and the box g (6,)."""
    d0 = max(box[node, o] - g[3], 0.0, g[0] - box[node, o + 3])
    d1 = max(box[node, o + 1] - g[4], 0.0, g[1] - box[node, o + 4])
    d2 = max(box[node, o + 2] - g[5], 0.0, g[2] - box[node, o + 5])
    return d0 * d0 + d1 * d1 + d2 * d2


@njit(cache=True, parallel=True, error_model="numpy")
def eq10_group_kernel(XP, SP, RbP, RqP, order, lo, hi, left, right, box, leaves, out):
    """:func:`eq10_kernel` (with the bound) for the vertices of one leaf at a time: the group
    traverses the tree once, skipping a node when it is farther than the group's largest radius
    from the group's box, or when ``dist(group box, box of the node's s_j) − max Rb_j`` exceeds the
    group's largest best value (then every vertex of the group would skip it); at a leaf each
    vertex applies its own two tests, then each candidate the bound of a single ball (no square
    root: only candidates that can tie or win pass it, under 1% of those within the radius at
    346K) and evaluates those exactly as :func:`eq10_kernel` (the same values, the same ties: the
    result is identical).  ``error_model="numpy"``: no division here, so numba's checks go."""
    for li in prange(leaves.shape[0]):
        L = leaves[li]
        a, b = lo[L], hi[L]
        m = b - a
        best = np.empty(m)
        barg = np.empty(m, np.int64)
        g = np.empty(6)
        for d in range(3):
            g[d] = np.inf
            g[3 + d] = -np.inf
        gr = 0.0
        for u in range(m):
            q = a + u
            dx, dy, dz = XP[q, 0] - SP[q, 0], XP[q, 1] - SP[q, 1], XP[q, 2] - SP[q, 2]
            best[u] = np.sqrt(dx * dx + dy * dy + dz * dz) - RbP[q]
            barg[u] = order[q]
            gr = max(gr, RqP[q])
            for d in range(3):
                g[d] = min(g[d], XP[q, d])
                g[3 + d] = max(g[3 + d], XP[q, d])
        grlim = gr * gr * (1.0 + 1e-12)
        stack = np.empty(128, np.int64)
        stack[0] = 0
        top = 1
        while top > 0:
            top -= 1
            node = stack[top]
            if _box_gap2(box, node, 0, g) > grlim:
                continue
            bmax = -np.inf
            for u in range(m):
                bmax = max(bmax, best[u])
            lim = box[node, 12] + bmax + 1e-12 * (box[node, 12] + abs(bmax))
            if lim < 0.0 or _box_gap2(box, node, 6, g) > lim * lim:
                continue
            if left[node] >= 0:
                stack[top] = right[node]
                stack[top + 1] = left[node]
                top += 2
                continue
            for u in range(m):
                q = a + u
                x0, x1, x2 = XP[q, 0], XP[q, 1], XP[q, 2]
                r = RqP[q]
                r2 = r * r
                d0 = max(box[node, 0] - x0, 0.0, x0 - box[node, 3])
                d1 = max(box[node, 1] - x1, 0.0, x1 - box[node, 4])
                d2 = max(box[node, 2] - x2, 0.0, x2 - box[node, 5])
                if d0 * d0 + d1 * d1 + d2 * d2 > r2 * (1.0 + 1e-12):
                    continue
                bu = best[u]
                lq = box[node, 12] + bu + 1e-12 * (box[node, 12] + abs(bu))
                if lq < 0.0:
                    continue
                e0 = max(box[node, 6] - x0, 0.0, x0 - box[node, 9])
                e1 = max(box[node, 7] - x1, 0.0, x1 - box[node, 10])
                e2 = max(box[node, 8] - x2, 0.0, x2 - box[node, 11])
                if e0 * e0 + e1 * e1 + e2 * e2 > lq * lq:
                    continue
                ba = barg[u]
                # the node's bound for one point first: ball t cannot win when |x − s_t| − Rb_t
                # exceeds bu (its square against (bu + Rb_t)², with the margin of the node test);
                # almost every candidate within the radius fails it, and it needs no square root.
                # wb is the bu of the leaf's start: bu only decreases, so the test stays safe
                wb = bu + 1e-12 * abs(bu)
                for t in range(lo[node], hi[node]):
                    dx, dy, dz = x0 - SP[t, 0], x1 - SP[t, 1], x2 - SP[t, 2]
                    ds2 = dx * dx + dy * dy + dz * dz
                    w = RbP[t] * (1.0 + 1e-12) + wb
                    if (w < 0.0) | (ds2 > w * w):
                        continue
                    ex, ey, ez = XP[t, 0] - x0, XP[t, 1] - x1, XP[t, 2] - x2
                    if ex * ex + ey * ey + ez * ez > r2:
                        continue
                    v = np.sqrt(ds2) - RbP[t]
                    j = order[t]
                    if v < bu or (v == bu and j < ba):
                        bu = v
                        ba = j
                best[u] = bu
                barg[u] = ba
        for u in range(m):
            out[order[a + u]] = barg[u]
