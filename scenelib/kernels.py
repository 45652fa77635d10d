"""Compiled inner loops of model fitting and scene composition (Numba).

Fitting builds and scores millions of rays per image, and composition's greedy
search re-evaluates the cost change of hundreds of candidates after every
move. The numpy formulation of these loops needs several full-length
temporaries per element (index tables, gathers, masks, a transposed copy),
which cost as much as Open3D's cast of a ray. The loops here compute the same
quantities in one pass; the ray set-up with the same floating point
operations in the same order (bit-identical rays, so the fits do not depend on
which path computed them), the sums sequentially (numpy sums pairwise: the
results agree to rounding).

Compiled on first use and cached next to this file (``cache=True``): a fresh
checkout compiles once per Python version, later processes load the cache.
No ``fastmath``: IEEE semantics, no contraction to fused multiply-adds.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _put_ray(ray, rows, cols, pose, i, j, r, c, origin, Ainv, fx, fy, cx, cy):
    """Write entry i: the ray of grid pixel (r, c) under pose j (see :func:`pixel_rays`)."""
    y = (np.float64(r) - cy) / fy
    x = (np.float64(c) - cx) / fx
    for a in range(3):
        ray[i, a] = np.float32(origin[j, a])
        ray[i, 3 + a] = np.float32(y * Ainv[j, a, 1] + (x * Ainv[j, a, 0] + Ainv[j, a, 2]))
    rows[i] = r
    cols[i] = c
    pose[i] = j


@njit(cache=True, nogil=True)
def pixel_rays(cnt, r_loc, c_loc, win, full, Ainv, origin, fx, fy, cx, cy, ray, rows, cols, pose):
    """Object-frame rays of the kept pixels of consecutive windows.

    Parameters
    ----------
    cnt : (n_win,) int64, kept pixels per window
    r_loc, c_loc : (n,) int64, window-local row / column of each kept pixel (window order, row-major);
        ignored (may be empty) when ``full``
    win : (n_win, 4) int64, (r0, r1, c0, c1) of each window on the camera grid
    full : bool, every pixel of every window is kept (row-major)
    Ainv : (n_win, 3, 3) float64, inverse of each pose's linear part
    origin : (n_win, 3) float64, each pose's camera centre in the object frame
    fx, fy, cx, cy : float, intrinsics of the grid
    ray : (n, 6) float32, out: ``float32(origin)``, then ``float32(y · A⁻¹e₁ + (x · A⁻¹e₀ + A⁻¹e₂))``
        with ``x = (col − cx) / fx``, ``y = (row − cy) / fy`` in float64
    rows, cols, pose : (n,) int64, out: camera-grid row / column and window of each pixel
    """
    i = 0
    for j in range(cnt.shape[0]):
        w = win[j, 3] - win[j, 2]
        for q in range(cnt[j]):
            if full:
                r = win[j, 0] + q // w
                c = win[j, 2] + q % w
            else:
                r = win[j, 0] + r_loc[i]
                c = win[j, 2] + c_loc[i]
            _put_ray(ray, rows, cols, pose, i, j, r, c, origin, Ainv, fx, fy, cx, cy)
            i += 1


@njit(cache=True, nogil=True)
def _median_of(x, n):
    """Median of the first ``n`` entries of ``x`` (as ``np.median``); inf for n = 0."""
    if n == 0:
        return np.inf
    s = np.sort(x[:n])
    return (s[(n - 1) // 2] + s[n // 2]) / 2


@njit(cache=True, nogil=True, inline="always")
def _nearest(D, n_rows, n_cols, dist, arg):
    """Per row of ``D[:n_rows, :n_cols]`` (squared distances): the square root of its minimum and the
    first column attaining it."""
    for a in range(n_rows):
        best, bj = np.inf, 0
        for b in range(n_cols):
            if D[a, b] < best:
                best, bj = D[a, b], b
        dist[a], arg[a] = np.sqrt(best), bj


@njit(cache=True, nogil=True, inline="always")
def _trim(d, n, max_dist, buf):
    """The matches of ``d[:n]`` nearer than ``max_dist`` and the trimming threshold
    max(2.5 · their median, 2 cm)."""
    k = 0
    for a in range(n):
        if d[a] < max_dist:
            buf[k] = d[a]
            k += 1
    return k, max(2.5 * _median_of(buf, k), 0.02)


@njit(cache=True, nogil=True, inline="always")
def _add_kept(acc, P, h, R, t, d, nn, n, max_dist, thr, from_model):
    """Add to ``acc`` the residuals region − (model + t) of the kept matches of one direction
    (``from_model``: entry a is model point a matched to region point nn[a]; else entry b is region
    point b matched to model point nn[b]); return their number."""
    cnt = 0
    for e in range(n):
        if d[e] < max_dist and d[e] <= thr:
            a, b = (e, nn[e]) if from_model else (nn[e], e)
            for x in range(3):
                acc[x] += R[b, x] - (P[h, a, x] + t[x])
            cnt += 1
    return cnt


@njit(cache=True, nogil=True)
def icp_translations(P, n_pts, R, iterations, max_dist, tol, fix, up, out):
    """Translation ICP of H hypotheses, each against the region points R (brute-force neighbours).

    Parameters
    ----------
    P : (H, N, 3) float64, model points of each hypothesis (the first ``n_pts[h]`` rows are used)
    n_pts : (H,) int64
    R : (M, 3) float64, region points
    iterations, max_dist, tol : ``FitConfig.icp_iterations`` / ``icp_max_dist`` / ``icp_tol``
    fix : (H,) bool, hypotheses that move only perpendicular to ``up`` (resting on a support)
    up : (3,) float64, unit room-up direction in the camera frame
    out : (H, 3) float64, out: the translations

    Notes
    -----
    Per iteration and hypothesis: the nearest region point of every model point
    and the nearest model point of every region point (squared distances
    summed over x, y, z in float64; the first index on ties); matches at
    ``max_dist`` or farther are ignored; each direction keeps the matches
    within max(2.5 · median distance, 2 cm) (adaptive trimming); the step is
    the mean of the kept residuals of both directions. A hypothesis stops
    when fewer than 3 matches remain (no step) or the step is shorter than
    ``tol``; fewer than 3 model points: no translation.
    """
    H, M = P.shape[0], R.shape[0]
    Nmax = P.shape[1]
    d1 = np.empty(Nmax)
    j1 = np.empty(Nmax, np.int64)
    d2 = np.empty(M)
    i2 = np.empty(M, np.int64)
    D = np.empty((Nmax, M))
    buf = np.empty(max(Nmax, M))
    t = np.zeros(3)
    acc = np.zeros(3)
    for h in range(H):
        n = n_pts[h]
        t[:] = 0.0
        if n >= 3:
            for _ in range(iterations):
                for a in range(n):
                    q0, q1, q2 = P[h, a, 0] + t[0], P[h, a, 1] + t[1], P[h, a, 2] + t[2]
                    for b in range(M):
                        e0, e1, e2 = q0 - R[b, 0], q1 - R[b, 1], q2 - R[b, 2]
                        D[a, b] = e0 * e0 + e1 * e1 + e2 * e2
                _nearest(D, n, M, d1, j1)                   # model -> region
                _nearest(D.T, M, n, d2, i2)                 # region -> model
                n1, thr1 = _trim(d1, n, max_dist, buf)
                n2, thr2 = _trim(d2, M, max_dist, buf)
                if n1 + n2 < 3:
                    break
                acc[:] = 0.0
                cnt = _add_kept(acc, P, h, R, t, d1, j1, n, max_dist, thr1, True)
                cnt += _add_kept(acc, P, h, R, t, d2, i2, M, max_dist, thr2, False)
                c = max(cnt, 1)
                s0, s1, s2 = acc[0] / c, acc[1] / c, acc[2] / c
                if fix[h]:
                    u = s0 * up[0] + s1 * up[1] + s2 * up[2]
                    s0, s1, s2 = s0 - u * up[0], s1 - u * up[1], s2 - u * up[2]
                t[0], t[1], t[2] = t[0] + s0, t[1] + s1, t[2] + s2
                if np.sqrt(s0 * s0 + s1 * s1 + s2 * s2) < tol:
                    break
        out[h, 0], out[h, 1], out[h, 2] = t[0], t[1], t[2]


@njit(cache=True, nogil=True)
def add_deltas(adds, poff, pix, pkey, pdt, pot, roff, rpix, Z, DT, OT, C, out):
    """Composition: the change of the depth, object and region terms of adding each unselected model.

    Parameters
    ----------
    adds : (n,) int64, model indices
    poff : (N + 1,) int64, model m's rendered pixels are entries ``poff[m]:poff[m + 1]`` of
        ``pix`` (flat image index), ``pkey`` (z-test key), ``pdt`` / ``pot`` (its own depth / object term)
    roff, rpix : the same for the pixels of each object's region (empty for layouts)
    Z, DT, OT : (P,) the composite's z-test keys and per-pixel depth / object terms
    C : (P,) int64, regions of selected objects covering each pixel
    out : (n, 4) float64, out: the three deltas per model (column 3, the overlap term, is left at 0)

    Notes
    -----
    The model's rendering wins the pixels where its key is in front of the
    composite's; there the terms become its own. Each region pixel already
    covered by a selected object adds one to the region term.
    """
    for k in range(adds.shape[0]):
        m = adds[k]
        d0 = 0.0
        d1 = 0.0
        for i in range(poff[m], poff[m + 1]):
            p = pix[i]
            if pkey[i] < Z[p]:
                d0 += pdt[i] - DT[p]
                d1 += pot[i] - OT[p]
        n2 = 0
        for i in range(roff[m], roff[m + 1]):
            if C[rpix[i]] >= 1:
                n2 += 1
        out[k, 0] = d0
        out[k, 1] = d1
        out[k, 2] = n2
        out[k, 3] = 0.0


@njit(cache=True, nogil=True)
def kept_pixel_rays(win, A, B, f, thr, kind, Ainv, origin, fx, fy, cx, cy, ray, rows, cols, pose, idx):
    """:func:`pixel_rays` of the pixels a fitting rule keeps in each window, the rule evaluated here.

    Parameters
    ----------
    win : (n_win, 4) int64, (r0, r1, c0, c1) of each window on the grid of the maps ``A`` / ``B``
    A : (H, W) bool, pixels always kept (the region)
    B : (H, W) float, observed depth, metres (0 = missing)
    f : float, factor of ``B`` in rule 1
    thr : (n_win,) float64, per window (pose) threshold
    kind : 0 keeps ``A | (B > thr)`` (FittingCost pixels), 1 keeps ``A | (B <= 0) | (B · f ≥ thr)``
        (ICP model-point pixels); ``B`` taken as float64
    ray, rows, cols, pose : out, as :func:`pixel_rays`, sized for every pixel of every window
    idx : (n,) int64, out: each kept pixel's flat index into the concatenated windows

    Returns
    -------
    n : int, the kept pixels (the first n entries of the outputs; window order, row-major)
    """
    i = 0
    base = 0
    for j in range(win.shape[0]):
        r0, r1, c0, c1 = win[j, 0], win[j, 1], win[j, 2], win[j, 3]
        t = thr[j]
        for r in range(r0, r1):
            for c in range(c0, c1):
                b = np.float64(B[r, c])
                if kind == 0:
                    keep = A[r, c] or b > t
                else:
                    keep = A[r, c] or b <= 0 or b * f >= t
                if not keep:
                    continue
                _put_ray(ray, rows, cols, pose, i, j, r, c, origin, Ainv, fx, fy, cx, cy)
                idx[i] = base + (r - r0) * (c1 - c0) + (c - c0)
                i += 1
        base += (r1 - r0) * (c1 - c0)
    return i
