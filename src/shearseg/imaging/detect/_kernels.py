"""Compiled inner loops of the detector, each beside a readable reference implementation.

Every compiled function ``foo`` has a readable twin ``foo_py`` written with plain numpy/Python;
the tests check that both give identical results (``tests/test_detect.py``). Units: pixels;
arrays are indexed
``[row, col]`` = ``[y_px, x_px]``.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "local_maxima",
    "local_maxima_py",
    "greedy_nms",
    "greedy_nms_py",
    "neighbours_within",
    "neighbours_within_py",
    "patch_ncc",
    "patch_ncc_py",
    "refine_ring_py",
    "refine_table",
    "refine_table_steps",
    "refine_table_steps_py",
    "ring_weight_table",
    "compact_weight_table",
    "snap_to_grid",
    "bead_patches",
    "bead_patches_py",
]


# --- local maxima --------------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def local_maxima(
    resp: NDArray[np.float32], threshold: float, border: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Rows and columns of the 8-neighbour local maxima of ``resp`` above ``threshold``.

    Plateaus are resolved by a strict comparison with the neighbours above and to the left, and a
    non-strict one with those below and to the right, so a flat top yields exactly one maximum.
    Pixels closer than ``border`` to the edge are ignored (``border >= 1``). Row-major order.
    """
    rows, cols = resp.shape
    # contiguous rows, so that the passes below vectorise (the detector's responses are; a
    # strided one is copied here, element by element: ~0.15 ms for 640 x 200 px)
    r = np.ascontiguousarray(resp)
    b = max(border, 1)
    n = 0
    cap = 1024
    out_r = np.empty(cap, np.int64)
    out_c = np.empty(cap, np.int64)
    w = max(cols - 2 * b, 0)
    w8 = (w + 7) // 8
    row_ok = np.zeros(8 * w8, np.uint8)  # (the padding past w stays 0)
    words = row_ok.view(np.uint64)
    # the threshold rounded down to resp's dtype: v > it exactly where v > threshold (no value
    # of the dtype lies between them), and the comparisons stay in that dtype
    t = np.empty(2, r.dtype)
    t[0] = threshold
    t[1] = -np.inf
    thr = t[0]
    if thr > threshold:
        thr = np.nextafter(thr, t[1])
    # the maximum of each pixel's three-pixel run along its row, for three rows in turn: a
    # pixel is a maximum where it beats max(run above, left pixel) strictly and max(run
    # below, right pixel) or equals it; the runs of a row serve the rows above and below it
    # (4 comparisons a pixel instead of 9: 0.33 -> 0.25 ms a 640 x 200 px response)
    m3 = np.empty((3, cols), r.dtype)
    for i in range(b - 1, min(b + 1, rows)):
        src = r[i]
        dst = m3[i % 3]
        for j in range(1, cols - 1):
            dst[j] = max(max(src[j - 1], src[j]), src[j + 1])
    for i in range(b, rows - b):
        src = r[i + 1]
        dst = m3[(i + 1) % 3]
        for j in range(1, cols - 1):
            dst[j] = max(max(src[j - 1], src[j]), src[j + 1])
        up = m3[(i - 1) % 3]
        down = m3[(i + 1) % 3]
        mid = r[i]
        # branch-free (so it vectorises); few pixels pass, found by the 8-byte words of
        # flags that hold one
        for u in range(w):
            j = u + b
            v = mid[j]
            row_ok[u] = (np.uint8(v > thr) & np.uint8(v > max(up[j], mid[j - 1]))
                         & np.uint8(v >= max(down[j], mid[j + 1])))
        for g in range(w8):
            if words[g] == 0:
                continue
            for u in range(8 * g, 8 * g + 8):
                if row_ok[u] == 0:
                    continue
                if n == cap:
                    cap *= 2
                    new_r = np.empty(cap, np.int64)
                    new_c = np.empty(cap, np.int64)
                    new_r[:n] = out_r[:n]
                    new_c[:n] = out_c[:n]
                    out_r, out_c = new_r, new_c
                out_r[n] = i
                out_c[n] = u + b
                n += 1
    return out_r[:n].copy(), out_c[:n].copy()


def local_maxima_py(
    resp: NDArray[np.float32], threshold: float, border: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Readable reference of :func:`local_maxima` (numpy comparisons of shifted arrays)."""
    rows, cols = resp.shape
    b = max(border, 1)
    c = resp[b:rows - b, b:cols - b]
    ok = c > np.float64(threshold)  # (a Python float would compare in c's dtype, NEP 50)

    def nb(di: int, dj: int) -> NDArray[np.float32]:
        return resp[b + di:rows - b + di, b + dj:cols - b + dj]

    for di, dj in [(-1, -1), (-1, 0), (-1, 1), (0, -1)]:
        ok &= c > nb(di, dj)
    for di, dj in [(0, 1), (1, -1), (1, 0), (1, 1)]:
        ok &= c >= nb(di, dj)
    r, cc = np.nonzero(ok)
    return (r + b).astype(np.int64), (cc + b).astype(np.int64)


# --- greedy non-maximum suppression -------------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def greedy_nms(
    y: NDArray[np.float64], x: NDArray[np.float64], value: NDArray[np.float64], min_dist: float
) -> NDArray[np.bool_]:
    """Keep points in order of decreasing ``value``, dropping any closer than ``min_dist``.

    Returns a boolean mask over the input points. Ties are broken by input order. A uniform grid
    of cell size ``min_dist`` makes it linear in the number of points.
    """
    n = y.shape[0]
    keep = np.zeros(n, np.bool_)
    if n == 0:
        return keep
    order = np.argsort(-value, kind="mergesort")
    cell = max(min_dist, 1e-9)
    y0 = y.min()
    x0 = x.min()
    ny = int((y.max() - y0) / cell) + 1
    nx = int((x.max() - x0) / cell) + 1
    # linked lists of accepted points per cell
    head = -np.ones(ny * nx, np.int64)
    nxt = -np.ones(n, np.int64)
    d2 = min_dist * min_dist
    for k in range(n):
        p = order[k]
        cy = int((y[p] - y0) / cell)
        cx = int((x[p] - x0) / cell)
        ok = True
        for gy in range(max(cy - 1, 0), min(cy + 2, ny)):
            for gx in range(max(cx - 1, 0), min(cx + 2, nx)):
                q = head[gy * nx + gx]
                while q >= 0:
                    dy = y[q] - y[p]
                    dx = x[q] - x[p]
                    if dy * dy + dx * dx < d2:
                        ok = False
                        break
                    q = nxt[q]
                if not ok:
                    break
            if not ok:
                break
        if ok:
            keep[p] = True
            g = cy * nx + cx
            nxt[p] = head[g]
            head[g] = p
    return keep


def greedy_nms_py(
    y: NDArray[np.float64], x: NDArray[np.float64], value: NDArray[np.float64], min_dist: float
) -> NDArray[np.bool_]:
    """Readable O(n^2) reference of :func:`greedy_nms`."""
    keep = np.zeros(len(y), bool)
    accepted: list[int] = []
    for p in np.argsort(-np.asarray(value), kind="mergesort"):
        if all((y[q] - y[p]) ** 2 + (x[q] - x[p]) ** 2 >= min_dist**2 for q in accepted):
            keep[p] = True
            accepted.append(int(p))
    return keep


# --- the nearest neighbours within a distance ---------------------------------------------------


@numba.njit(cache=True, nogil=True)
def neighbours_within(
    qx: NDArray[np.float64], qy: NDArray[np.float64], px: NDArray[np.float64],
    py: NDArray[np.float64], k: int, r_px: float,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The ``k`` points ``(px, py)`` nearest to each query ``(qx, qy)`` closer than ``r_px``.

    As ``scipy.spatial.cKDTree(points).query(queries, k, distance_upper_bound=r_px)`` (with
    ``k >= 2``): ``dist`` (nq, k) in increasing order, ``idx`` (nq, k) the points' indices;
    ``inf`` and ``px.size`` where fewer than ``k`` points are that close. Ties are taken in
    the points' order. A uniform grid of cells of ``r_px`` (a query looks at its cell and
    the 8 around it) makes it linear in the number of points for a bounded density; it
    builds no tree (a frame's few hundred detections: 0.02 ms against cKDTree's 0.08).
    """
    nq = qx.shape[0]
    n = px.shape[0]
    dist = np.full((nq, k), np.inf)
    idx = np.full((nq, k), n, np.int64)
    if n == 0 or nq == 0 or k < 1 or not r_px > 0.0:
        return dist, idx
    x0 = px.min()
    y0 = py.min()
    span_x = px.max() - x0
    span_y = py.max() - y0
    cell = r_px if r_px < np.inf else max(span_x, span_y, 1.0)
    cells = (span_x / cell + 1.0) * (span_y / cell + 1.0)
    if cells > 4.0 * n + 16.0:  # few points for their spread: fewer, larger cells
        cell *= np.sqrt(cells / (4.0 * n + 16.0))
    ncx = int(span_x / cell) + 1
    ncy = int(span_y / cell) + 1
    # the points by cell (a counting sort, each cell's points in their order)
    start = np.zeros(ncx * ncy + 1, np.int64)
    cell_of = np.empty(n, np.int64)
    for i in range(n):
        c = int((py[i] - y0) / cell) * ncx + int((px[i] - x0) / cell)
        cell_of[i] = c
        start[c + 1] += 1
    for c in range(ncx * ncy):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        order[fill[cell_of[i]]] = i
        fill[cell_of[i]] += 1
    r2 = r_px * r_px
    reach = int(np.ceil(r_px / cell)) if r_px < np.inf else max(ncx, ncy)  # (1 or more)
    for q in range(nq):
        gx = int(np.floor((qx[q] - x0) / cell))
        gy = int(np.floor((qy[q] - y0) / cell))
        d_row = dist[q]
        i_row = idx[q]
        m = 0
        for cy in range(max(gy - reach, 0), min(gy + reach + 1, ncy)):
            for cx in range(max(gx - reach, 0), min(gx + reach + 1, ncx)):
                c = cy * ncx + cx
                for s in range(start[c], start[c + 1]):
                    i = order[s]
                    dx = px[i] - qx[q]
                    dy = py[i] - qy[q]
                    d2 = dx * dx + dy * dy
                    if not d2 < r2:
                        continue
                    d = np.sqrt(d2)
                    # insertion into the sorted row (ties after equal distances of lower
                    # index: the points' order)
                    j = min(m, k - 1)
                    if m == k and not (d < d_row[j] or (d == d_row[j] and i < i_row[j])):
                        continue
                    while j > 0 and (d_row[j - 1] > d or (d_row[j - 1] == d
                                                          and i_row[j - 1] > i)):
                        d_row[j] = d_row[j - 1]
                        i_row[j] = i_row[j - 1]
                        j -= 1
                    d_row[j] = d
                    i_row[j] = i
                    if m < k:
                        m += 1
    return dist, idx


def neighbours_within_py(
    qx: NDArray[np.float64], qy: NDArray[np.float64], px: NDArray[np.float64],
    py: NDArray[np.float64], k: int, r_px: float,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Readable reference of :func:`neighbours_within`: all distances, sorted (stable)."""
    n = len(px)
    dist = np.full((len(qx), k), np.inf)
    idx = np.full((len(qx), k), n, np.int64)
    for q in range(len(qx)):
        d2 = (np.asarray(px) - qx[q]) ** 2 + (np.asarray(py) - qy[q]) ** 2
        near = np.flatnonzero(d2 < r_px * r_px)
        near = near[np.argsort(d2[near], kind="stable")][:k]
        dist[q, :near.size] = np.sqrt(d2[near])
        idx[q, :near.size] = near
    return dist, idx


# --- normalised cross-correlation at candidate positions ---------------------------------------


# fastmath "reassoc" only (sums may be reordered, so the tap loops vectorise; no NaN/inf
# assumptions: values are finite grey levels); results agree with the references to ~1e-13
@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def patch_ncc(
    img: NDArray[np.float32],
    rows: NDArray[np.int64],
    cols: NDArray[np.int64],
    dy: NDArray[np.int64],
    dx: NDArray[np.int64],
    kval: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Pearson correlation between the kernel and the image patch at each candidate.

    The kernel is given sparsely: offsets ``(dy, dx)`` from the centre and values ``kval``. Kernel
    pixels falling outside the image are left out, so beads cut by the frame edge are scored on
    their visible part. Returns values in [-1, 1] (0 where the patch is flat).
    """
    h, w = img.shape
    m = dy.shape[0]
    out = np.zeros(rows.shape[0], np.float64)
    if m == 0:
        return out
    # interior candidates (the whole kernel inside the frame, nearly all of them): one pass over
    # flat offsets with the kernel's sums precomputed; sums of squares minus squared sums are
    # safe here (values in [0, 1], <= a few thousand terms: relative error ~1e-13)
    dy_lo, dy_hi, dx_lo, dx_hi = dy.min(), dy.max(), dx.min(), dx.max()
    flat = img.ravel()  # a view for C-contiguous frames (a C-order copy otherwise)
    # the taps as runs of consecutive pixels of one row (a disc's taps in row-major order: one
    # run per row), so the inner loop reads contiguous memory and vectorises; for short runs (a
    # ring: 3-6 pixels a run) one gather over flat offsets is faster
    run_t = np.empty(m + 1, np.int64)
    run_off = np.empty(m, np.int64)
    run_dy = np.empty(m, np.int64)
    run_dx = np.empty(m, np.int64)
    n_runs = 0
    for t in range(m):
        if t == 0 or dy[t] != dy[t - 1] or dx[t] != dx[t - 1] + 1:
            run_t[n_runs] = t
            run_off[n_runs] = dy[t] * w + dx[t]
            run_dy[n_runs] = dy[t]
            run_dx[n_runs] = dx[t]
            n_runs += 1
    run_t[n_runs] = m
    by_runs = m >= 16 * n_runs
    off = dy * w + dx
    sk_all = 0.0
    skk_all = 0.0
    for t in range(m):
        sk_all += kval[t]
        skk_all += kval[t] * kval[t]
    vk_all = skk_all - sk_all * sk_all / m
    for c in range(rows.shape[0]):
        r0 = rows[c]
        c0 = cols[c]
        if r0 + dy_lo >= 0 and r0 + dy_hi < h and c0 + dx_lo >= 0 and c0 + dx_hi < w:
            base = r0 * w + c0
            si = 0.0
            sii = 0.0
            sik = 0.0
            if by_runs:
                for q in range(n_runs):
                    t0 = run_t[q]
                    ln = run_t[q + 1] - t0
                    p0 = base + run_off[q]
                    # slices: indices from 0 up, so no negative-index wrap-around blocks the
                    # vectors
                    seg = flat[p0:p0 + ln]
                    kseg = kval[t0:t0 + ln]
                    for u in range(ln):
                        v = np.float64(seg[u])  # not float(): keeps float32 in numba
                        si += v
                        sii += v * v
                        sik += v * kseg[u]
            else:
                for t in range(m):
                    v = np.float64(flat[base + off[t]])
                    si += v
                    sii += v * v
                    sik += v * kval[t]
            vi = sii - si * si / m
            cov = sik - si * sk_all / m
            if vi > 1e-12 * sii and vk_all > 0.0:
                out[c] = cov / np.sqrt(vi * vk_all)
            continue
        if by_runs:
            # cut by the frame edge: the runs clipped to the frame, one pass (as inside)
            n = 0
            si = 0.0
            sii = 0.0
            sik = 0.0
            sk = 0.0
            skk = 0.0
            for q in range(n_runs):
                r = r0 + run_dy[q]
                if r < 0 or r >= h:
                    continue
                t0 = run_t[q]
                c1 = c0 + run_dx[q]
                u_lo = max(0, -c1)
                u_hi = min(run_t[q + 1] - t0, w - c1)
                if u_hi <= u_lo:
                    continue
                seg = flat[r * w + c1 + u_lo:r * w + c1 + u_hi]
                kseg = kval[t0 + u_lo:t0 + u_hi]
                n += u_hi - u_lo
                for u in range(u_hi - u_lo):
                    v = np.float64(seg[u])
                    kv = kseg[u]
                    si += v
                    sii += v * v
                    sik += v * kv
                    sk += kv
                    skk += kv * kv
            if n < 2:
                continue
            vi = sii - si * si / n
            vk = skk - sk * sk / n
            cov = sik - si * sk / n
            if vi > 1e-12 * sii and vk > 1e-12 * skk:
                out[c] = cov / np.sqrt(vi * vk)
            continue
        # cut by the frame edge: two passes (means, then centred sums) on the visible pixels
        n = 0
        si = 0.0
        sk = 0.0
        for t in range(m):
            r = r0 + dy[t]
            q = c0 + dx[t]
            if r < 0 or r >= h or q < 0 or q >= w:
                continue
            n += 1
            si += float(img[r, q])
            sk += kval[t]
        if n < 2:
            continue
        mi = si / n
        mk = sk / n
        cov = 0.0
        vi = 0.0
        vk = 0.0
        for t in range(m):
            r = r0 + dy[t]
            q = c0 + dx[t]
            if r < 0 or r >= h or q < 0 or q >= w:
                continue
            a = float(img[r, q]) - mi
            b = kval[t] - mk
            cov += a * b
            vi += a * a
            vk += b * b
        if vi > 0.0 and vk > 0.0:
            out[c] = cov / np.sqrt(vi * vk)
    return out


def patch_ncc_py(
    img: NDArray[np.float32],
    rows: NDArray[np.int64],
    cols: NDArray[np.int64],
    dy: NDArray[np.int64],
    dx: NDArray[np.int64],
    kval: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Readable reference of :func:`patch_ncc` (``np.corrcoef`` on the visible pixels)."""
    h, w = img.shape
    out = np.zeros(len(rows))
    for c, (r0, c0) in enumerate(zip(rows, cols, strict=True)):
        r = r0 + dy
        q = c0 + dx
        inside = (r >= 0) & (r < h) & (q >= 0) & (q < w)
        v = img[r[inside], q[inside]].astype(float)
        k = kval[inside]
        if v.size < 2 or np.ptp(v) == 0 or np.ptp(k) == 0:
            continue
        out[c] = np.corrcoef(v, k)[0, 1]
    return out


# --- sub-pixel refinement on the continuous ring kernel -----------------------------------------
#
# The ring kernel, continuous in the offset d = p - c of a pixel p from a trial centre c, is
#     f(rho) = a(u) r / rho,   a(u) = -u exp(-u^2 / 2),   u = (rho - r) / sigma,   rho = |d|
# (the factor r / rho makes its integral over the plane exactly zero). The response
#     R(c) = sum_p (I_p - m) f(|p - c|),   m = mean of I_p over the band |rho - r| <= 4 sigma,
# is maximised by Newton steps with its exact gradient and Hessian:
#     dR/dc   = -sum v f'(rho) d / rho
#     d2R/dc2 =  sum v [f'' d d^T / rho^2 + f' (Id / rho - d d^T / rho^3)],   v = I_p - m.
# Each pass accumulates sum I w and sum w for every weight w, so that m comes from the same pass.


@numba.njit(cache=True, nogil=True)
def _newton_step(
    gy: float, gx: float, hyy: float, hxx: float, hxy: float, max_step: float
) -> tuple[float, float]:
    det = hyy * hxx - hxy * hxy
    if hyy < 0.0 and det > 0.0:
        sy = -(hxx * gy - hxy * gx) / det
        sx = -(hyy * gx - hxy * gy) / det
    else:
        g = np.hypot(gy, gx)
        if g == 0.0:
            return 0.0, 0.0
        sy = 0.25 * gy / g
        sx = 0.25 * gx / g
    ln = np.hypot(sy, sx)
    if ln > max_step:
        sy *= max_step / ln
        sx *= max_step / ln
    return sy, sx


def refine_ring_py(
    img: NDArray[np.float32],
    cy: NDArray[np.float64],
    cx: NDArray[np.float64],
    r: float,
    sigma: float,
    n_iter: int,
    max_step: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Exact Newton steps on the continuous ring, ``n_iter`` per centre (numpy, one bead at a
    time); the readable reference of :func:`refine_table`. Returns ``(y, x)``, px.

    Each step is shortened to ``max_step`` px and taken along the gradient when the Hessian is
    not negative definite; pixels outside the image are left out.
    """
    h, w = img.shape
    band = 4.0 * sigma
    oy, ox = np.array(cy, float), np.array(cx, float)
    rows, cols = np.mgrid[0:h, 0:w]
    for k in range(len(cy)):
        y, x = float(cy[k]), float(cx[k])
        for _ in range(n_iter):
            dy, dx = rows - y, cols - x
            rho = np.hypot(dy, dx)
            sel = (np.abs(rho - r) <= band) & (rho > 0)
            if not sel.any():
                break
            dy, dx, rho = dy[sel], dx[sel], rho[sel]
            v = img[sel].astype(float)
            v = v - v.mean()
            u = (rho - r) / sigma
            e = np.exp(-0.5 * u**2)
            a0, a1, a2 = -u * e, (u**2 - 1) * e, (3 * u - u**3) * e
            q = r / rho
            f1 = a1 / sigma * q - a0 * q / rho
            f2 = a2 / sigma**2 * q - 2 * a1 / sigma * q / rho + 2 * a0 * q / rho**2
            g = -np.array([(v * f1 * dy / rho).sum(), (v * f1 * dx / rho).sum()])
            A = f2 / rho**2 - f1 / rho**3
            B = f1 / rho
            H = np.array([[(v * (A * dy * dy + B)).sum(), (v * A * dx * dy).sum()],
                          [(v * A * dx * dy).sum(), (v * (A * dx * dx + B)).sum()]])
            if H[0, 0] < 0 and np.linalg.det(H) > 0:
                step = -np.linalg.solve(H, g)
            else:
                gn = np.hypot(*g)
                if gn == 0:
                    break
                step = 0.25 * g / gn
            ln = np.hypot(*step)
            if ln > max_step:
                step *= max_step / ln
            y, x = y + step[0], x + step[1]
        oy[k], ox[k] = y, x
    return oy, ox


# --- the same Newton step from tabulated weights ------------------------------------------------
#
# One Newton step needs, at the trial centre c, the weights w_k(p - c) of every band pixel for the
# gradient (2), the Hessian (3) and the band mean (1). They depend only on the integer offset of
# the pixel from the rounded centre and on the sub-pixel part of c, so they are tabulated once per
# detector on a grid of sub-pixel shifts (``ring_weight_table``); the step is then taken from the
# grid point nearest to c (within half a grid step) with no transcendental function per pixel.


def ring_weight_table(
    r: float, sigma: float, grid_step: float, margin: float = 0.75
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Offsets ``(dy, dx)`` and weights ``W[iy, ix, k, t]`` of the Newton step on a shift grid.

    Shifts are ``-0.5 + grid_step * i`` px along y (``iy``) and x (``ix``); ``k`` indexes the
    weights ``(band mask, gy, gx, hyy, hxx, hxy)`` and ``t`` the offsets. Pixels outside the band
    ``|rho - r| <= 4 sigma`` have zero weights.
    """
    band = 4.0 * sigma
    hh = int(np.ceil(r + band + margin))
    oy, ox = np.mgrid[-hh:hh + 1, -hh:hh + 1]
    keep = np.abs(np.hypot(oy, ox) - r) <= band + margin
    offy, offx = oy[keep].astype(np.int64), ox[keep].astype(np.int64)
    shifts = -0.5 + grid_step * np.arange(int(round(1.0 / grid_step)) + 1)
    n = len(shifts)
    W = np.zeros((n, n, 6, offy.size))
    for a, sy in enumerate(shifts):
        for b, sx in enumerate(shifts):
            dy, dx = offy - sy, offx - sx
            rho = np.hypot(dy, dx)
            sel = (np.abs(rho - r) <= band) & (rho > 0)
            dy, dx, rho = dy[sel], dx[sel], rho[sel]
            u = (rho - r) / sigma
            e = np.exp(-0.5 * u**2)
            a0, a1, a2 = -u * e, (u**2 - 1) * e, (3 * u - u**3) * e
            q = r / rho
            f1 = a1 / sigma * q - a0 * q / rho
            f2 = a2 / sigma**2 * q - 2 * a1 / sigma * q / rho + 2 * a0 * q / rho**2
            A = (f2 - f1 / rho) / rho**2
            B = f1 / rho
            W[a, b, 0, sel] = 1.0
            W[a, b, 1, sel] = -B * dy
            W[a, b, 2, sel] = -B * dx
            W[a, b, 3, sel] = A * dy * dy + B
            W[a, b, 4, sel] = A * dx * dx + B
            W[a, b, 5, sel] = A * dx * dy
    return offy, offx, W


#: ``(dy, dx, flat, w, n, wsum, reach)``: see :func:`compact_weight_table`.
WeightTable = tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.float64],
                    NDArray[np.int64], NDArray[np.float64], int]


def compact_weight_table(
    offy: NDArray[np.int64], offx: NDArray[np.int64], W: NDArray[np.float64], width: int
) -> WeightTable:
    """The table of :func:`ring_weight_table` for :func:`refine_table`, frames ``width`` px
    wide.

    Per grid shift ``(iy, ix)``, only the band pixels (mask 1, about 2/3 of the offsets): their
    offsets ``dy[iy, ix, t]``, ``dx[...]`` and flat offsets ``dy * width + dx``, their weights
    ``w[iy, ix, k, t]`` (``k``: gy, gx, hyy, hxx, hxy), their number ``n[iy, ix]`` and the sums of
    their weights ``wsum[iy, ix, k]`` (the band mean term of a bead inside the frame), and the
    reach ``max |dy|, |dx|``. Returns ``(dy, dx, flat, w, n, wsum, reach)``; entries past ``n``
    are zero.
    """
    ng = W.shape[0]
    mask = W[:, :, 0] != 0.0
    m = int(mask.sum(axis=-1).max())
    tdy = np.zeros((ng, ng, m), np.int64)
    tdx = np.zeros((ng, ng, m), np.int64)
    tw = np.zeros((ng, ng, 5, m))
    tn = np.zeros((ng, ng), np.int64)
    for a in range(ng):
        for b in range(ng):
            sel = np.flatnonzero(mask[a, b])
            tn[a, b] = sel.size
            tdy[a, b, :sel.size] = offy[sel]
            tdx[a, b, :sel.size] = offx[sel]
            tw[a, b, :, :sel.size] = W[a, b, 1:6][:, sel]
    reach = int(max(np.abs(offy).max(), np.abs(offx).max()))
    return tdy, tdx, tdy * width + tdx, tw, tn, tw.sum(axis=-1), reach


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"}, inline="always")
def _band_sums(
    flat: NDArray[np.float32], base: int, offs: NDArray[np.int64], W1: NDArray[np.float64],
    W2: NDArray[np.float64], W3: NDArray[np.float64], W4: NDArray[np.float64],
    W5: NDArray[np.float64], m: int,
) -> tuple[float, float, float, float, float, float]:
    """Sums of the band pixels and of their products with the five weights (a bead inside the
    frame). A function of its own: fresh accumulators let the tap loop vectorise."""
    si = 0.0
    s1 = s2 = s3 = s4 = s5 = 0.0
    for t in range(m):
        v = np.float64(flat[base + offs[t]])
        si += v
        s1 += v * W1[t]
        s2 += v * W2[t]
        s3 += v * W3[t]
        s4 += v * W4[t]
        s5 += v * W5[t]
    return si, s1, s2, s3, s4, s5


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"}, inline="always")
def _table_step(
    img: NDArray[np.float32],
    flat: NDArray[np.float32],
    y: float,
    x: float,
    tdy: NDArray[np.int64],
    tdx: NDArray[np.int64],
    tflat: NDArray[np.int64],
    tw: NDArray[np.float64],
    tn: NDArray[np.int64],
    wsum: NDArray[np.float64],
    reach: int,
    grid_step: float,
    max_step: float,
) -> tuple[float, float]:
    """One Newton step of one centre ``(y, x)`` (see :func:`refine_table`)."""
    h, w = img.shape
    ng = tw.shape[0]
    y0 = int(np.floor(y + 0.5))
    x0 = int(np.floor(x + 0.5))
    a = min(max(int(np.floor((y - y0 + 0.5) / grid_step + 0.5)), 0), ng - 1)
    b = min(max(int(np.floor((x - x0 + 0.5) / grid_step + 0.5)), 0), ng - 1)
    ys = y0 - 0.5 + grid_step * a
    xs = x0 - 0.5 + grid_step * b
    m = tn[a, b]
    W1 = tw[a, b, 0]
    W2 = tw[a, b, 1]
    W3 = tw[a, b, 2]
    W4 = tw[a, b, 3]
    W5 = tw[a, b, 4]
    if y0 - reach >= 0 and y0 + reach < h and x0 - reach >= 0 and x0 + reach < w:
        # inside the frame (nearly every bead): flat offsets, the weight sums tabulated
        si, s1, s2, s3, s4, s5 = _band_sums(flat, y0 * w + x0, tflat[a, b], W1, W2, W3, W4,
                                            W5, m)
        c = float(m)
        w1s, w2s, w3s, w4s, w5s = (wsum[a, b, 0], wsum[a, b, 1], wsum[a, b, 2],
                                   wsum[a, b, 3], wsum[a, b, 4])
    else:
        # cut by the frame edge: the visible band pixels only
        c = 0.0
        si = s1 = s2 = s3 = s4 = s5 = 0.0
        w1s = w2s = w3s = w4s = w5s = 0.0
        for t in range(m):
            i = y0 + tdy[a, b, t]
            j = x0 + tdx[a, b, t]
            if i < 0 or i >= h or j < 0 or j >= w:
                continue
            v = np.float64(img[i, j])
            c += 1.0
            si += v
            s1 += v * W1[t]
            s2 += v * W2[t]
            s3 += v * W3[t]
            s4 += v * W4[t]
            s5 += v * W5[t]
            w1s += W1[t]
            w2s += W2[t]
            w3s += W3[t]
            w4s += W4[t]
            w5s += W5[t]
    if c == 0.0:
        return y, x
    mean = si / c
    sy, sx = _newton_step(s1 - mean * w1s, s2 - mean * w2s, s3 - mean * w3s,
                          s4 - mean * w4s, s5 - mean * w5s, max_step)
    return ys + sy, xs + sx


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def refine_table(
    img: NDArray[np.float32],
    cy: NDArray[np.float64],
    cx: NDArray[np.float64],
    tdy: NDArray[np.int64],
    tdx: NDArray[np.int64],
    tflat: NDArray[np.int64],
    tw: NDArray[np.float64],
    tn: NDArray[np.int64],
    wsum: NDArray[np.float64],
    reach: int,
    grid_step: float,
    max_step: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One Newton step of :func:`refine_ring_py` from the nearest tabulated shift.

    Equal to ``refine_ring_py(img, ys, xs, r, sigma, 1, max_step)`` started at the snapped
    positions ``ys, xs`` (see :func:`snap_to_grid`). The table is that of
    :func:`compact_weight_table` for the width of ``img``.
    """
    n = cy.shape[0]
    oy = cy.copy()
    ox = cx.copy()
    flat = img.ravel()
    for k in range(n):
        oy[k], ox[k] = _table_step(img, flat, cy[k], cx[k], tdy, tdx, tflat, tw, tn, wsum,
                                   reach, grid_step, max_step)
    return oy, ox


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def refine_table_steps(
    img: NDArray[np.float32],
    cy: NDArray[np.float64],
    cx: NDArray[np.float64],
    tdy: NDArray[np.int64],
    tdx: NDArray[np.int64],
    tflat: NDArray[np.int64],
    tw: NDArray[np.float64],
    tn: NDArray[np.int64],
    wsum: NDArray[np.float64],
    reach: int,
    grid_step: float,
    max_step: float,
    n_steps: int,
    tol: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Newton steps of :func:`refine_table` on each centre until one is shorter than ``tol``
    px, at most ``n_steps``; the readable reference is :func:`refine_table_steps_py`.

    One call for all the steps of all the centres, instead of one call and a selection of the
    unconverged centres per step. The same arithmetic as :func:`refine_table`, so the same
    centres.
    """
    n = cy.shape[0]
    oy = cy.copy()
    ox = cx.copy()
    flat = img.ravel()
    for k in range(n):
        y = cy[k]
        x = cx[k]
        for _ in range(n_steps):
            ny, nx = _table_step(img, flat, y, x, tdy, tdx, tflat, tw, tn, wsum, reach,
                                 grid_step, max_step)
            step = np.hypot(ny - y, nx - x)
            y = ny
            x = nx
            if not step > tol:
                break
        oy[k] = y
        ox[k] = x
    return oy, ox


def refine_table_steps_py(
    img: NDArray[np.float32],
    cy: NDArray[np.float64],
    cx: NDArray[np.float64],
    tdy: NDArray[np.int64],
    tdx: NDArray[np.int64],
    tflat: NDArray[np.int64],
    tw: NDArray[np.float64],
    tn: NDArray[np.int64],
    wsum: NDArray[np.float64],
    reach: int,
    grid_step: float,
    max_step: float,
    n_steps: int,
    tol: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Readable reference of :func:`refine_table_steps`: :func:`refine_table` once per step
    on the centres whose last step was longer than ``tol`` px."""
    table = (tdy, tdx, tflat, tw, tn, wsum, reach)
    y, x = np.array(cy, float), np.array(cx, float)
    todo = np.arange(y.size)
    for _ in range(n_steps):
        if not todo.size:
            break
        ny, nx = refine_table(img, y[todo], x[todo], *table, grid_step, max_step)
        step = np.hypot(ny - y[todo], nx - x[todo])
        y[todo], x[todo] = ny, nx
        todo = todo[step > tol]
    return y, x


def snap_to_grid(
    c: NDArray[np.float64], grid_step: float
) -> NDArray[np.float64]:
    """Positions rounded to the shift grid used by :func:`refine_table`."""
    c0 = np.floor(c + 0.5)
    a = np.clip(np.floor((c - c0 + 0.5) / grid_step + 0.5), 0, round(1.0 / grid_step))
    return c0 - 0.5 + grid_step * a


# --- patches of the beads for the templates -------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def bead_patches(
    img: NDArray[np.float32],
    y: NDArray[np.float64],
    x: NDArray[np.float64],
    r_self: float,
    h: int,
    nb_idx: NDArray[np.int64],
    ny: NDArray[np.float64],
    nx: NDArray[np.float64],
    nr: NDArray[np.float64],
) -> NDArray[np.float32]:
    """Patches ``(n, 2h+1, 2h+1)`` of ``img`` sampled bilinearly on grids centred on ``(y, x)``.

    A sample is NaN outside the frame, and where it is nearer to the outline of a neighbour than
    to the bead's own (``|p - c_j| - r_j < |p - c| - r_self`` and ``|p - c_j| - r_j < 1.5``):
    neighbours ``nb_idx[k]`` (indices into ``ny, nx, nr``, -1 for none) of bead ``k``; a
    neighbour closer than ``0.3 r_self`` is the bead itself and is left out.
    """
    rows, cols = img.shape
    n = y.shape[0]
    m = 2 * h + 1
    out = np.empty((n, m, m), np.float32)
    nbs = np.empty(nb_idx.shape[1], np.int64)
    for k in range(n):
        q = 0
        for t in range(nb_idx.shape[1]):
            j = nb_idx[k, t]
            if j >= 0 and np.hypot(ny[j] - y[k], nx[j] - x[k]) >= 0.3 * r_self:
                nbs[q] = j
                q += 1
        for a in range(m):
            py = y[k] + (a - h)
            for b in range(m):
                px = x[k] + (b - h)
                if py < 0.0 or py > rows - 1 or px < 0.0 or px > cols - 1:
                    out[k, a, b] = np.nan
                    continue
                d_self = np.sqrt((py - y[k]) ** 2 + (px - x[k]) ** 2) - r_self
                masked = False
                for t in range(q):
                    j = nbs[t]
                    e2 = (py - ny[j]) ** 2 + (px - nx[j]) ** 2
                    lim = min(d_self, 1.5) + nr[j]
                    if lim > 0.0 and e2 < lim * lim:
                        masked = True
                        break
                if masked:
                    out[k, a, b] = np.nan
                    continue
                i0 = min(int(np.floor(py)), rows - 2) if rows > 1 else 0
                j0 = min(int(np.floor(px)), cols - 2) if cols > 1 else 0
                fy = py - i0
                fx = px - j0
                i1 = min(i0 + 1, rows - 1)
                j1 = min(j0 + 1, cols - 1)
                out[k, a, b] = ((1 - fy) * (1 - fx) * img[i0, j0] + (1 - fy) * fx * img[i0, j1]
                                + fy * (1 - fx) * img[i1, j0] + fy * fx * img[i1, j1])
    return out


def bead_patches_py(
    img: NDArray[np.float32],
    y: NDArray[np.float64],
    x: NDArray[np.float64],
    r_self: float,
    h: int,
    nb_idx: NDArray[np.int64],
    ny: NDArray[np.float64],
    nx: NDArray[np.float64],
    nr: NDArray[np.float64],
) -> NDArray[np.float32]:
    """Readable reference of :func:`bead_patches` (``scipy.ndimage.map_coordinates``)."""
    from scipy import ndimage

    rows, cols = img.shape
    off = np.arange(-h, h + 1, dtype=float)
    out = np.empty((len(y), 2 * h + 1, 2 * h + 1), np.float32)
    for k in range(len(y)):
        py, px = np.meshgrid(y[k] + off, x[k] + off, indexing="ij")
        v = ndimage.map_coordinates(img.astype(np.float64), [py, px], order=1, mode="nearest")
        v[(py < 0) | (py > rows - 1) | (px < 0) | (px > cols - 1)] = np.nan
        d_self = np.hypot(py - y[k], px - x[k]) - r_self
        for j in nb_idx[k]:
            if j < 0 or np.hypot(ny[j] - y[k], nx[j] - x[k]) < 0.3 * r_self:
                continue
            d_j = np.hypot(py - ny[j], px - nx[j]) - nr[j]
            v[(d_j < d_self) & (d_j < 1.5)] = np.nan
        out[k] = v
    return out

