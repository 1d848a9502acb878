"""Fused per-triangle kernels of the variational reconstruction (numba).

The per-pose work of eqs. (3)–(5) — the deformed skeletal frames, ``M_T = Bd B0⁻¹``, the
fragments and the right-hand side ``ỹ`` — is a dozen small-array numpy passes in
:mod:`skelbench.reconstruction` (the reference implementation, kept and tested against these).
Fused into two compiled passes over the triangles they cost a fraction of one 3-RHS solve,
which is what brings the per-pose time within 3× of the bare solve (benchmarks/variational.py).
Compiled on first use and cached on disk (``cache=True``).
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, fastmath=False, parallel=True)
def triangle_maps_kernel(Sd, F, B0_inv, rest_ok, min_edge, min_sine, M, ok):
    """Fill ``M`` (m, 3, 3) with ``Bd B0⁻¹`` and ``ok`` (m,) with frame validity (rest and deformed).
    Faces are independent: a parallel loop (numba threads, :mod:`skelbench.threads`)."""
    m = F.shape[0]
    for t in prange(m):
        i, j, k = F[t, 0], F[t, 1], F[t, 2]
        ax, ay, az = Sd[i, 0], Sd[i, 1], Sd[i, 2]
        e1x, e1y, e1z = Sd[j, 0] - ax, Sd[j, 1] - ay, Sd[j, 2] - az
        e2x, e2y, e2z = Sd[k, 0] - ax, Sd[k, 1] - ay, Sd[k, 2] - az
        e3x, e3y, e3z = e2x - e1x, e2y - e1y, e2z - e1z
        l1 = np.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
        l2 = np.sqrt(e2x * e2x + e2y * e2y + e2z * e2z)
        l3 = np.sqrt(e3x * e3x + e3y * e3y + e3z * e3z)
        good = rest_ok[t] and l1 > min_edge and l2 > min_edge and l3 > min_edge
        v0 = v1 = v2 = 0.0
        if good:
            e1x, e1y, e1z = e1x / l1, e1y / l1, e1z / l1
            e2x, e2y, e2z = e2x / l2, e2y / l2, e2z / l2
            v0 = e1y * e2z - e1z * e2y
            v1 = e1z * e2x - e1x * e2z
            v2 = e1x * e2y - e1y * e2x
            good = v0 * v0 + v1 * v1 + v2 * v2 > min_sine * min_sine
        ok[t] = good
        if not good:
            for a in range(3):
                for b in range(3):
                    M[t, a, b] = 1.0 if a == b else 0.0
            continue
        # Bd = [v | t1 | t2] (columns); M = Bd @ B0_inv
        for b in range(3):
            p0, p1, p2 = B0_inv[t, 0, b], B0_inv[t, 1, b], B0_inv[t, 2, b]
            M[t, 0, b] = v0 * p0 + e1x * p1 + e2x * p2
            M[t, 1, b] = v1 * p0 + e1y * p1 + e2y * p2
            M[t, 2, b] = v2 * p0 + e1z * p1 + e2z * p2


@njit(cache=True, fastmath=False, parallel=True)
def stitch_rhs_kernel(Sd, F, M, D, RF, cot, inv_n, vf_ptr, vf_inc, C, Y):
    """``ỹ`` of eq. (5) into ``Y`` (n, 3) from the fragments of eq. (3), in two parallel passes:
    each face's three corner contributions into ``C`` (m, 3, 3), then each vertex sums its own
    (``vf_ptr`` (n+1,), ``vf_inc``: the incident ``3 t + c`` in increasing order — no write races,
    and the same sum order for any thread count)."""
    m = F.shape[0]
    for t in prange(m):
        XF = np.empty((3, 3))
        for c in range(3):
            s = F[t, c]
            d0, d1, d2 = D[t, c, 0], D[t, c, 1], D[t, c, 2]
            n0 = M[t, 0, 0] * d0 + M[t, 0, 1] * d1 + M[t, 0, 2] * d2
            n1 = M[t, 1, 0] * d0 + M[t, 1, 1] * d1 + M[t, 1, 2] * d2
            n2 = M[t, 2, 0] * d0 + M[t, 2, 1] * d1 + M[t, 2, 2] * d2
            nn = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
            if nn > 0.0:
                n0, n1, n2 = n0 / nn, n1 / nn, n2 / nn
            else:
                n0, n1, n2 = d0, d1, d2
            r = RF[t, c, 0]
            XF[c, 0] = Sd[s, 0] + r * n0
            XF[c, 1] = Sd[s, 1] + r * n1
            XF[c, 2] = Sd[s, 2] + r * n2
        for c in range(3):
            i = F[t, c]
            cj = (c + 1) % 3
            ck = (c + 2) % 3
            w1 = cot[t, ck]
            w2 = cot[t, cj]
            wi = w1 + w2 + inv_n[i]
            for a in range(3):
                C[t, c, a] = wi * XF[c, a] - w1 * XF[cj, a] - w2 * XF[ck, a]
    n = Y.shape[0]
    for i in prange(n):
        y0 = y1 = y2 = 0.0
        for k in range(vf_ptr[i], vf_ptr[i + 1]):
            q = vf_inc[k]
            t, c = q // 3, q % 3
            y0 += C[t, c, 0]
            y1 += C[t, c, 1]
            y2 += C[t, c, 2]
        Y[i, 0], Y[i, 1], Y[i, 2] = y0, y1, y2


# ---------------------------------------------------------------------------- inner poles (SPEC §1.1)
@njit(cache=True)
def circumcenters_kernel(P, tets, centers, quality, radius):
    """Per tetrahedron: circumcentre (T, 3), shape quality |det|/l³ (T,), circumradius (T,).

    Flat tetrahedra (det = 0) get quality 0 and a NaN centre (as :func:`skelbench.skeleton.circumcenters`).
    """
    for t in range(tets.shape[0]):
        a = tets[t, 0]
        ux, uy, uz = P[tets[t, 1], 0] - P[a, 0], P[tets[t, 1], 1] - P[a, 1], P[tets[t, 1], 2] - P[a, 2]
        vx, vy, vz = P[tets[t, 2], 0] - P[a, 0], P[tets[t, 2], 1] - P[a, 1], P[tets[t, 2], 2] - P[a, 2]
        wx, wy, wz = P[tets[t, 3], 0] - P[a, 0], P[tets[t, 3], 1] - P[a, 1], P[tets[t, 3], 2] - P[a, 2]
        vxw0, vxw1, vxw2 = vy * wz - vz * wy, vz * wx - vx * wz, vx * wy - vy * wx
        wxu0, wxu1, wxu2 = wy * uz - wz * uy, wz * ux - wx * uz, wx * uy - wy * ux
        uxv0, uxv1, uxv2 = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        det = ux * vxw0 + uy * vxw1 + uz * vxw2
        uu, vv, ww = ux * ux + uy * uy + uz * uz, vx * vx + vy * vy + vz * vz, wx * wx + wy * wy + wz * wz
        lmax2 = max(uu, max(vv, ww))
        quality[t] = abs(det) / (lmax2 * np.sqrt(lmax2)) if lmax2 > 0 else 0.0
        if det == 0.0:
            centers[t, 0] = centers[t, 1] = centers[t, 2] = np.nan
            radius[t] = np.nan
            continue
        s = 0.5 / det
        ox = (uu * vxw0 + vv * wxu0 + ww * uxv0) * s
        oy = (uu * vxw1 + vv * wxu1 + ww * uxv1) * s
        oz = (uu * vxw2 + vv * wxu2 + ww * uxv2) * s
        centers[t, 0], centers[t, 1], centers[t, 2] = P[a, 0] + ox, P[a, 1] + oy, P[a, 2] + oz
        radius[t] = np.sqrt(ox * ox + oy * oy + oz * oz)


@njit(cache=True)
def best_pole_kernel(X, N, tets, centers, radius, tet_ok, deepest, best_key, best_tet):
    """Per vertex, the incident tetrahedron of largest key whose centre is in the inner half-space.

    key = circumradius (farthest pole) or −(c − x)·n (``deepest``); only tets with ``tet_ok``;
    ties keep the lowest tet index (as the numpy reference).  ``best_key`` starts at −inf,
    ``best_tet`` at −1.
    """
    for t in range(tets.shape[0]):
        if not tet_ok[t]:
            continue
        for k in range(4):
            i = tets[t, k]
            depth = ((centers[t, 0] - X[i, 0]) * N[i, 0] + (centers[t, 1] - X[i, 1]) * N[i, 1]
                     + (centers[t, 2] - X[i, 2]) * N[i, 2])
            if depth < 0.0:
                key = -depth if deepest else radius[t]
                if key > best_key[i]:
                    best_key[i] = key
                    best_tet[i] = t


# ---------------------------------------------------------------------------- union of balls (eq. 6)
@njit(cache=True)
def _build_ball_tree(C, R, leaf):
    """A binary tree over balls: median splits along the widest axis of the centres.

    Returns (order, node_lo, node_hi, node_cmin, node_cmax, node_rmax, node_left, node_right) with
    leaves holding ``order[lo:hi]``; ``cmin/cmax`` bound the centres, ``rmax`` the radii.
    """
    n = C.shape[0]
    order = np.arange(n)
    cap = 2 * (n // leaf + 1) * 2
    lo_ = np.empty(cap, np.int64)
    hi_ = np.empty(cap, np.int64)
    cmin = np.empty((cap, 3))
    cmax = np.empty((cap, 3))
    rmax = np.empty(cap)
    left = np.full(cap, -1, np.int64)
    right = np.full(cap, -1, np.int64)
    stack = np.empty(cap, np.int64)
    lo_[0], hi_[0] = 0, n
    count, top = 1, 0
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        a, b = lo_[node], hi_[node]
        idx = order[a:b]
        for k in range(3):
            cmin[node, k] = C[idx, k].min()
            cmax[node, k] = C[idx, k].max()
        rmax[node] = R[idx].max()
        if b - a <= leaf:
            continue
        ext = cmax[node] - cmin[node]
        ax = 0 if ext[0] >= ext[1] and ext[0] >= ext[2] else (1 if ext[1] >= ext[2] else 2)
        sub = np.argsort(C[idx, ax])
        order[a:b] = idx[sub]
        m = (a + b) // 2
        l, r = count, count + 1
        count += 2
        lo_[l], hi_[l], lo_[r], hi_[r] = a, m, m, b
        left[node], right[node] = l, r
        stack[top] = l
        stack[top + 1] = r
        top += 2
    return order, lo_[:count], hi_[:count], cmin[:count], cmax[:count], rmax[:count], left[:count], right[:count]


@njit(cache=True, inline="always")
def _box_dist(z0, z1, z2, mn, mx):
    d0 = max(mn[0] - z0, 0.0, z0 - mx[0])
    d1 = max(mn[1] - z1, 0.0, z1 - mx[1])
    d2 = max(mn[2] - z2, 0.0, z2 - mx[2])
    return np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@njit(cache=True, parallel=True)
def union_f_kernel(Z, C, R, order, lo_, hi_, cmin, cmax, rmax, left, right, init, init_arg, f, arg):
    """Exact ``min_j |z − c_j| − R_j`` by depth-first branch and bound: a node is skipped when
    ``dist(z, box of its centres) − max radius ≥`` the best value so far (no ball in it can do better)."""
    for q in prange(Z.shape[0]):
        z0, z1, z2 = Z[q, 0], Z[q, 1], Z[q, 2]
        best = init[q]
        barg = init_arg[q]
        stack = np.empty(128, np.int64)
        stack[0] = 0
        top = 1
        while top > 0:
            top -= 1
            node = stack[top]
            if _box_dist(z0, z1, z2, cmin[node], cmax[node]) - rmax[node] >= best:
                continue
            if left[node] < 0:
                for t in range(lo_[node], hi_[node]):
                    j = order[t]
                    dx, dy, dz = z0 - C[j, 0], z1 - C[j, 1], z2 - C[j, 2]
                    v = np.sqrt(dx * dx + dy * dy + dz * dz) - R[j]
                    if v < best:
                        best = v
                        barg = j
                continue
            l, r = left[node], right[node]
            # visit the nearer child first (pushed last)
            dl = _box_dist(z0, z1, z2, cmin[l], cmax[l]) - rmax[l]
            dr = _box_dist(z0, z1, z2, cmin[r], cmax[r]) - rmax[r]
            if dl < dr:
                stack[top] = r
                stack[top + 1] = l
            else:
                stack[top] = l
                stack[top + 1] = r
            top += 2
        f[q] = best
        arg[q] = barg


# ---------------------------------------------------------------------------- eq. (10)'s candidates
@njit(cache=True, parallel=True)
def radius_argmin_kernel(X, Sd, Rq, Rb, order, lo_, hi_, cmin, cmax, left, right, out):
    """``p(i)`` of eq. (10): argmin over j with ``|x_j − x_i| ≤ Rq_i`` of ``|x_i − s_j| − Rb_j``,
    by a traversal of a tree over X (nodes farther than ``Rq_i`` are skipped); no candidate list
    is materialised.  Ties go to the smaller j; j = i is always a candidate."""
    for q in prange(X.shape[0]):
        x0, x1, x2 = X[q, 0], X[q, 1], X[q, 2]
        r = Rq[q]
        r2 = r * r
        dx, dy, dz = x0 - Sd[q, 0], x1 - Sd[q, 1], x2 - Sd[q, 2]
        best = np.sqrt(dx * dx + dy * dy + dz * dz) - Rb[q]
        barg = -1  # -1 stands for q itself (numba forbids aliasing the parallel index)
        stack = np.empty(128, np.int64)
        stack[0] = 0
        top = 1
        while top > 0:
            top -= 1
            node = stack[top]
            if _box_dist(x0, x1, x2, cmin[node], cmax[node]) > r:
                continue
            if left[node] < 0:
                for t in range(lo_[node], hi_[node]):
                    j = order[t]
                    ex, ey, ez = X[j, 0] - x0, X[j, 1] - x1, X[j, 2] - x2
                    if ex * ex + ey * ey + ez * ez > r2:
                        continue
                    dx, dy, dz = x0 - Sd[j, 0], x1 - Sd[j, 1], x2 - Sd[j, 2]
                    v = np.sqrt(dx * dx + dy * dy + dz * dz) - Rb[j]
                    if v < best or (v == best and j < (q if barg < 0 else barg)):
                        best = v
                        barg = j
                continue
            stack[top] = left[node]
            stack[top + 1] = right[node]
            top += 2
        out[q] = q if barg < 0 else barg


# ---------------------------------------------------------------------------- linear blend skinning
@njit(cache=True, fastmath=False, parallel=True)
def lbs_kernel(P, W, R, t, out):
    """``out_i = Σ_b W_ib (R_b p_i + t_b)`` in one pass over the weights (zero weights skipped)."""
    B = W.shape[1]
    for i in prange(P.shape[0]):
        p0, p1, p2 = P[i, 0], P[i, 1], P[i, 2]
        y0 = y1 = y2 = 0.0
        for b in range(B):
            w = W[i, b]
            if w == 0.0:
                continue
            y0 += w * (R[b, 0, 0] * p0 + R[b, 0, 1] * p1 + R[b, 0, 2] * p2 + t[b, 0])
            y1 += w * (R[b, 1, 0] * p0 + R[b, 1, 1] * p1 + R[b, 1, 2] * p2 + t[b, 1])
            y2 += w * (R[b, 2, 0] * p0 + R[b, 2, 1] * p1 + R[b, 2, 2] * p2 + t[b, 2])
        out[i, 0], out[i, 1], out[i, 2] = y0, y1, y2
