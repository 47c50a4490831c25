"""Array kernels of the focal-plane methods engine (:mod:`alignest.simulation.focal_plane`).

Compiled loops (numba) over a leading stack of problems (experiments, or
experiment-frame pairs) with the stars last, one pass per problem and no
temporaries:

* :func:`normal_equations`: the per-star work (collinearity eq 15, monomials,
  distortion eq 10 and its derivatives eq 58, rotation rows eq 59, residual)
  and only the sums over the stars that the normal equations need, for all
  blocks or the rotation's or the distortion's alone; :func:`star_rows` writes
  the rows themselves (the model, the tests);
* :func:`spd_solve`, :func:`spd_inverse`: Cholesky on stacks of small symmetric
  positive definite matrices (NaN where not positive definite);
* :func:`project`: ``T_a^T N T_b`` over the non-zero products of sparse
  constraint maps; :func:`held_update`: the alternating covariance step;
  :func:`rotations`: ``R(theta)`` and the left Jacobian.

They equal the normal equations of the chain model
(:func:`~alignest.instruments.shuster_lopes.sensor_chain`) to rounding (tested
through :meth:`FocalPlaneEngine.normal_equations`), and each is tested against
the formulas or NumPy in ``tests/simulation/test_fp_kernels.py``.

Rotation rows are in the coordinates ``delta`` of a small extra rotation applied
after ``R(theta)``; ``d theta = M^-1 delta`` with the left Jacobian ``M`` (see
``_rotation_and_left_jacobian`` in the engine).

The compiled functions are cached on disk (``cache=True``): the first run on a
machine compiles them (a few seconds), later runs load them.
"""

from __future__ import annotations

import numba
import numpy as np

from ..jit_cache import watch_compiles

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}
watch_compiles()  # "compiling kernels (first run ...)" before the first compile

#: ``star_rows`` layouts: rotation rows ``dz_x`` in rows ``rot..rot+2`` and ``dz_y`` in
#: ``rot+3..rot+5`` (STACKED), or ``dz_x`` in columns ``[:n]`` and ``dz_y`` in ``[n:]``
#: of rows ``rot..rot+2`` (SPLIT, the residual likewise in one row)
STACKED, SPLIT = 0, 1


def _c(a, dtype=float) -> np.ndarray:
    """``a`` as a C-contiguous, writeable array of ``dtype`` (one compiled variant per
    kernel: read-only or strided inputs are copied)."""
    a = np.ascontiguousarray(a, dtype=dtype)
    return a if a.flags.writeable else a.copy()


@numba.njit(**_JIT)
def _geometry(xs, ys, r, coef, ei, ej, p, work):  # pragma: no cover - compiled
    """Problem ``p``'s stars, loop by loop over the stars (vectorisable): the rotated
    points (eq 15), the power tables and the distortion with its derivatives.

    ``work`` (6 + 4 (order + 1), n) receives rows ``0..5`` = ``(F1, F2, dF1/dx_m,
    dF2/dx_m, dF1/dy_m, dF2/dy_m)`` (eqs 10, 58), then ``x_m^i``, ``y_m^i``,
    ``i x_m^(i-1)``, ``i y_m^(i-1)`` (``i = 0..order``), so the monomial ``(i, j)``
    is ``xp[i] * yp[j]``. Returns ``(ok, x_m, y_m)`` with ``ok`` False when a star
    maps behind the focal plane (``u <= 0``) or a rotated point is not finite.
    """
    n = xs.shape[1]
    no = (work.shape[0] - 6) // 4
    xp, yp = work[6:6 + no], work[6 + no:6 + 2 * no]
    xd, yd = work[6 + 2 * no:6 + 3 * no], work[6 + 3 * no:]
    xm, ym = xp[1], yp[1]
    ok = True
    r00, r01, r02 = r[p, 0, 0], r[p, 0, 1], r[p, 0, 2]
    r10, r11, r12 = r[p, 1, 0], r[p, 1, 1], r[p, 1, 2]
    r20, r21, r22 = r[p, 2, 0], r[p, 2, 1], r[p, 2, 2]
    for s in range(n):
        x = xs[p, s]
        y = ys[p, s]
        u = r20 * x + r21 * y + r22
        inv = 1.0 / u
        xm[s] = (r00 * x + r01 * y + r02) * inv
        ym[s] = (r10 * x + r11 * y + r12) * inv
        # in front of the focal plane, and finite (x * 0 is NaN for NaN and inf)
        ok &= (u > 0.0) & (xm[s] * 0.0 == 0.0) & (ym[s] * 0.0 == 0.0)
        xp[0, s] = 1.0
        yp[0, s] = 1.0
        xd[0, s] = 0.0
        yd[0, s] = 0.0
        xd[1, s] = 1.0
        yd[1, s] = 1.0
    for i in range(2, no):
        for s in range(n):
            xd[i, s] = i * xp[i - 1, s]
            yd[i, s] = i * yp[i - 1, s]
            xp[i, s] = xp[i - 1, s] * xm[s]
            yp[i, s] = yp[i - 1, s] * ym[s]
    f = work[:6]
    f[:, :] = 0.0
    for k in range(ei.shape[0]):
        i = ei[k]
        j = ej[k]
        a = coef[p, 0, k]
        b = coef[p, 1, k]
        for s in range(n):
            mm = xp[i, s] * yp[j, s]
            dx = xd[i, s] * yp[j, s]
            dy = xp[i, s] * yd[j, s]
            f[0, s] += a * mm
            f[1, s] += b * mm
            f[2, s] += a * dx
            f[3, s] += b * dx
            f[4, s] += a * dy
            f[5, s] += b * dy
    return ok, xm, ym


@numba.njit(inline="always", **_JIT)
def _rotation_row(xm, ym, fxx, fyx, fxy, fyy):  # pragma: no cover - compiled
    """``dz/d delta`` of one star: eq 59 at the rotated point,
    ``dx_m/d delta = (x y, -1 - x^2, y)``, ``dy_m/d delta = (1 + y^2, -x y, -x)``, times
    ``dz/dx_m = I + dF/dx_m`` (eq 58). Returns the x components, then the y ones."""
    xy = xm * ym
    ex1 = -1.0 - xm * xm
    ey0 = 1.0 + ym * ym
    gx = 1.0 + fxx
    gy = 1.0 + fyy
    return (gx * xy + fxy * ey0, gx * ex1 - fxy * xy, gx * ym - fxy * xm,
            fyx * xy + gy * ey0, fyx * ex1 - gy * xy, fyx * ym - gy * xm)


def _work(ei, ej, n):
    order = int(max(np.max(ei + ej, initial=0), 1))
    return np.empty((6 + 4 * (order + 1), n))


@numba.njit(**_JIT)
def _star_rows(xs, ys, zx, zy, r, coef, ei, ej, rot, mono, res, layout, w,
               work):  # pragma: no cover - compiled
    npb, n = xs.shape
    nt = ei.shape[0]
    no = (work.shape[0] - 6) // 4
    for p in range(npb):
        ok, xm, ym = _geometry(xs, ys, r, coef, ei, ej, p, work)
        if not ok:
            return p + 1
        if mono >= 0:
            for k in range(nt):
                i = ei[k]
                j = ej[k]
                for s in range(n):
                    w[p, mono + k, s] = work[6 + i, s] * work[6 + no + j, s]
        if rot >= 0:
            ry, off = (rot, n) if layout == 1 else (rot + 3, 0)
            for s in range(n):
                d0, d1, d2, e0, e1, e2 = _rotation_row(xm[s], ym[s], work[2, s], work[3, s],
                                                       work[4, s], work[5, s])
                w[p, rot, s] = d0
                w[p, rot + 1, s] = d1
                w[p, rot + 2, s] = d2
                w[p, ry, off + s] = e0
                w[p, ry + 1, off + s] = e1
                w[p, ry + 2, off + s] = e2
        if res >= 0:
            ry, off = (res, n) if layout == 1 else (res + 1, 0)
            for s in range(n):
                w[p, res, s] = zx[p, s] - xm[s] - work[0, s]
                w[p, ry, off + s] = zy[p, s] - ym[s] - work[1, s]
    return 0


@numba.njit(fastmath={"reassoc"}, **_JIT)
def _normal(xs, ys, zx, zy, r, m, coef, ei, ej, want_t, want_d, want_r, scale, info, grad,
            work, rows):  # pragma: no cover - compiled
    npb, n = xs.shape
    nt = ei.shape[0]
    no = (work.shape[0] - 6) // 4
    rot, mono, res = rows[:6], rows[6:6 + nt], rows[6 + nt:]
    g = np.empty((3, 3))
    ga = np.empty((3, nt))
    gb = np.empty((3, nt))
    h = np.empty(3)
    for p in range(npb):
        ok, xm, ym = _geometry(xs, ys, r, coef, ei, ej, p, work)
        if not ok:
            return p + 1
        info[p] = 0.0
        grad[p] = 0.0
        if want_t:
            for s in range(n):
                d0, d1, d2, e0, e1, e2 = _rotation_row(xm[s], ym[s], work[2, s], work[3, s],
                                                       work[4, s], work[5, s])
                rot[0, s], rot[1, s], rot[2, s] = d0, d1, d2
                rot[3, s], rot[4, s], rot[5, s] = e0, e1, e2
        if want_d:
            for k in range(nt):
                i, j = ei[k], ej[k]
                for s in range(n):
                    mono[k, s] = work[6 + i, s] * work[6 + no + j, s]
        if want_r:
            for s in range(n):
                res[0, s] = zx[p, s] - xm[s] - work[0, s]
                res[1, s] = zy[p, s] - ym[s] - work[1, s]
        # the sums over the stars that the normal equations need (no x-y cross terms)
        if want_t:
            for a in range(3):
                for b in range(a, 3):
                    t = 0.0
                    for s in range(n):
                        t += rot[a, s] * rot[b, s] + rot[3 + a, s] * rot[3 + b, s]
                    g[a, b] = t
                    g[b, a] = t
                if want_d:
                    for k in range(nt):
                        ta = 0.0
                        tb = 0.0
                        for s in range(n):
                            ta += rot[a, s] * mono[k, s]
                            tb += rot[3 + a, s] * mono[k, s]
                        ga[a, k] = ta
                        gb[a, k] = tb
                if want_r:
                    t = 0.0
                    for s in range(n):
                        t += rot[a, s] * res[0, s] + rot[3 + a, s] * res[1, s]
                    h[a] = t
            # delta -> theta: M^T G M, M^T G_a, M^T G_b, M^T h (eq 59 times M)
            for i in range(3):
                for j in range(i, 3):
                    t = 0.0
                    for a in range(3):
                        t += m[p, a, i] * (g[a, 0] * m[p, 0, j] + g[a, 1] * m[p, 1, j]
                                           + g[a, 2] * m[p, 2, j])
                    info[p, i, j] = scale * t
                    info[p, j, i] = scale * t
                if want_d:
                    for k in range(nt):
                        ta = scale * (m[p, 0, i] * ga[0, k] + m[p, 1, i] * ga[1, k]
                                      + m[p, 2, i] * ga[2, k])
                        tb = scale * (m[p, 0, i] * gb[0, k] + m[p, 1, i] * gb[1, k]
                                      + m[p, 2, i] * gb[2, k])
                        info[p, i, 3 + k] = ta
                        info[p, 3 + k, i] = ta
                        info[p, i, 3 + nt + k] = tb
                        info[p, 3 + nt + k, i] = tb
                if want_r:
                    grad[p, i] = scale * (m[p, 0, i] * h[0] + m[p, 1, i] * h[1]
                                          + m[p, 2, i] * h[2])
        if want_d:
            for k in range(nt):
                for q in range(k, nt):
                    t = 0.0
                    for s in range(n):
                        t += mono[k, s] * mono[q, s]
                    t *= scale
                    info[p, 3 + k, 3 + q] = t
                    info[p, 3 + q, 3 + k] = t
                    info[p, 3 + nt + k, 3 + nt + q] = t
                    info[p, 3 + nt + q, 3 + nt + k] = t
                if want_r:
                    ta = 0.0
                    tb = 0.0
                    for s in range(n):
                        ta += mono[k, s] * res[0, s]
                        tb += mono[k, s] * res[1, s]
                    grad[p, 3 + k] = scale * ta
                    grad[p, 3 + nt + k] = scale * tb
    return 0


def normal_equations(xs: np.ndarray, ys: np.ndarray, r: np.ndarray, m: np.ndarray,
                     coef: np.ndarray, ei: np.ndarray, ej: np.ndarray, sigma: float, *,
                     theta: bool = True, distortion: bool = True, zx: np.ndarray | None = None,
                     zy: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Whitened normal equations in the full parameters ``(theta, a_ij, b_ij)`` of each
    problem: ``sum_stars J^T J / sigma^2`` and ``sum_stars J^T r / sigma^2``.

    The rows of :func:`star_rows` are made in a local buffer and only the sums the
    normal equations need are formed (``dz_x`` rows with ``dz_x`` rows, ``dz_y``
    with ``dz_y``; the ``a``-``b`` block is zero, eq 60): ``theta`` / ``distortion``
    select the blocks (the others are zero), measurements ``zx``, ``zy`` (P, n) the
    gradient. The rotation rows are mapped to theta by the left Jacobians ``m``
    (P, 3, 3). The sums over the stars may be reassociated (vectorised): the result
    is deterministic for a given machine and build, as BLAS's is.

    Returns
    -------
    info : ndarray, shape (P, 3 + 2 nt, 3 + 2 nt)
    grad : ndarray, shape (P, 3 + 2 nt), or None without measurements
    """
    c = _c
    xs, ys, r, m, coef = c(xs), c(ys), c(r), c(m), c(coef)
    _check(xs, ys, r, coef, ei, ej, zx, zy, m)
    npb, n, nt = xs.shape[0], xs.shape[-1], ei.shape[0]
    want_r = zx is not None
    zx, zy = (_NO_MEASUREMENTS, _NO_MEASUREMENTS) if zx is None else (c(zx), c(zy))
    info = np.empty((npb, 3 + 2 * nt, 3 + 2 * nt))
    grad = np.empty((npb, 3 + 2 * nt))
    bad = _normal(xs, ys, zx, zy, r, m, coef, ei, ej, theta, distortion, want_r,
                  1.0 / (sigma * sigma), info, grad, _work(ei, ej, n), np.empty((8 + nt, n)))
    if bad:
        raise _behind(bad - 1, xs, ys, r)
    return info, (grad if want_r else None)


def _behind(bad: int, xs, ys, r):
    """The error for problem ``bad`` (0-based) that a kernel refused."""
    from ..errors import InputError

    if not (np.all(np.isfinite(r[bad])) and np.all(np.isfinite(xs[bad]))
            and np.all(np.isfinite(ys[bad]))):
        return InputError(f"problem {bad} of the stack has a non-finite rotation or star point")
    return InputError("a star maps behind the focal plane (R31 x + R32 y + R33 <= 0, "
                      "eq 15): the rotation estimate has diverged")


def _check(xs, ys, r, coef, ei, ej, zx=None, zy=None, m=None) -> None:
    """Shapes the compiled loops rely on (they do not check bounds)."""
    npb, nt = xs.shape[0], ei.shape[0]
    ok = (xs.ndim == 2 and ys.shape == xs.shape and r.shape == (npb, 3, 3)
          and coef.shape == (npb, 2, nt) and ej.shape == (nt,) and ei.ndim == 1
          and (m is None or m.shape == (npb, 3, 3))
          and (zx is None or (zx.shape == xs.shape and zy is not None
                              and zy.shape == xs.shape)))
    if not ok:
        raise ValueError(f"kernel arguments of inconsistent shapes: points {xs.shape}, "
                         f"{ys.shape}, rotations {r.shape}, coefficients {coef.shape}, "
                         f"{nt} terms, measurements "
                         f"{None if zx is None else (zx.shape, getattr(zy, 'shape', None))}")


_NO_MEASUREMENTS = np.empty((0, 0))


def star_rows(xs: np.ndarray, ys: np.ndarray, r: np.ndarray, coef: np.ndarray, ei: np.ndarray,
              ej: np.ndarray, w: np.ndarray, *, rot: int = -1, mono: int = -1, res: int = -1,
              zx: np.ndarray | None = None, zy: np.ndarray | None = None,
              layout: int = STACKED) -> np.ndarray:
    """The per-star rows of the whitening-free Jacobian and residual, written into ``w``.

    For points ``xs``, ``ys`` (P, n) and rotations ``r`` (P, 3, 3): the rotated
    points (eq 15), their monomials ``x_m^i y_m^j`` (exponents ``ei``, ``ej``,
    coefficient-name order), the distortion ``F = (F1, F2)`` (eq 10, coefficients
    ``coef`` (P, 2, n_terms): a-row then b-row) and its derivatives, then

    * ``rot >= 0``: ``dz/d delta_k`` (eq 59 at the rotated point times eq 58,
      ``dz/dx_m = I + dF/dx_m``), the x components in rows ``rot..rot+2`` and
      the y components in rows ``rot+3..rot+5`` (``STACKED``), or in columns
      ``n..2n`` of rows ``rot..rot+2`` (``SPLIT``: ``w`` is (P, rows, 2n));
    * ``mono >= 0``: the monomials in rows ``mono..mono+n_terms`` (``dz_x/da_ij``
      and ``dz_y/db_ij``, eq 60);
    * ``res >= 0``: the residual ``z - x_m - F`` (``zx``, ``zy`` (P, n)), x in row
      ``res`` and y in row ``res + 1`` (``SPLIT``: in row ``res``, columns ``n..2n``).

    Raises
    ------
    InputError
        A star maps behind the focal plane (``R31 x + R32 y + R33 <= 0``, eq 15).
    """
    c = _c
    xs, ys, r, coef = c(xs), c(ys), c(r), c(coef)
    _check(xs, ys, r, coef, ei, ej, zx, zy)
    npb, n, nt = xs.shape[0], xs.shape[-1], ei.shape[0]
    split = layout == SPLIT
    top = max([0] + [rot + (3 if split else 6)] * (rot >= 0) + [mono + nt] * (mono >= 0)
              + [res + (1 if split else 2)] * (res >= 0))
    if (res >= 0 and zx is None) or w.ndim != 3 or w.shape[0] != npb or w.shape[1] < top \
            or w.shape[2] != (2 * n if split else n) or not w.flags.c_contiguous \
            or w.dtype != np.float64 or not w.flags.writeable:
        raise ValueError(f"star_rows: output {w.shape} does not hold rows up to {top} of "
                         f"{npb} problems with {n} stars (layout {layout}), or a residual "
                         "without measurements")
    zx, zy = (_NO_MEASUREMENTS, _NO_MEASUREMENTS) if zx is None else (c(zx), c(zy))
    bad = _star_rows(xs, ys, zx, zy, r, coef, ei, ej, rot, mono, res, layout, w,
                     _work(ei, ej, n))
    if bad:
        raise _behind(bad - 1, xs, ys, r)
    return w


@numba.njit(**_JIT)
def _cholesky(a, low):  # pragma: no cover - compiled
    """Lower Cholesky factor of ``a`` (m, m) into ``low``; False if not positive definite."""
    m = a.shape[0]
    for j in range(m):
        s = a[j, j]
        for q in range(j):
            s -= low[j, q] * low[j, q]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        low[j, j] = d
        for i in range(j + 1, m):
            t = a[i, j]
            for q in range(j):
                t -= low[i, q] * low[j, q]
            low[i, j] = t / d
    return True


@numba.njit(**_JIT)
def _spd_solve(a, b, out):  # pragma: no cover - compiled
    npb, m, nc = a.shape[0], a.shape[1], b.shape[2]
    low = np.zeros((m, m))
    for p in range(npb):
        if not _cholesky(a[p], low):
            out[p] = np.nan
            continue
        for c in range(nc):
            for i in range(m):  # L y = b
                t = b[p, i, c]
                for q in range(i):
                    t -= low[i, q] * out[p, q, c]
                out[p, i, c] = t / low[i, i]
            for i in range(m - 1, -1, -1):  # L^T x = y
                t = out[p, i, c]
                for q in range(i + 1, m):
                    t -= low[q, i] * out[p, q, c]
                out[p, i, c] = t / low[i, i]


@numba.njit(**_JIT)
def _inverse_one(a, low, linv, out):  # pragma: no cover - compiled
    """``out = a^-1`` for one SPD matrix by Cholesky; False if not positive definite."""
    m = a.shape[0]
    if not _cholesky(a, low):
        return False
    for j in range(m):  # L^-1, column by column (lower triangular)
        linv[j, j] = 1.0 / low[j, j]
        for i in range(j + 1, m):
            t = 0.0
            for q in range(j, i):
                t -= low[i, q] * linv[q, j]
            linv[i, j] = t / low[i, i]
    for i in range(m):  # A^-1 = L^-T L^-1
        for j in range(i + 1):
            t = 0.0
            for q in range(i, m):
                t += linv[q, i] * linv[q, j]
            out[i, j] = t
            out[j, i] = t
    return True


@numba.njit(**_JIT)
def _spd_inverse(a, out):  # pragma: no cover - compiled
    m = a.shape[1]
    low = np.zeros((m, m))
    linv = np.zeros((m, m))
    for p in range(a.shape[0]):
        if not _inverse_one(a[p], low, linv, out[p]):
            out[p] = np.nan


def spd_solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a^-1 b`` for a stack of symmetric positive definite ``a`` (..., m, m) and
    ``b`` (..., m, k), by Cholesky; NaN where ``a`` is not positive definite."""
    lead, m = a.shape[:-2], a.shape[-1]
    af = _c(a).reshape((-1, m, m))
    bf = _c(np.broadcast_to(b, lead + b.shape[-2:]),
                              dtype=float).reshape((-1, m, b.shape[-1]))
    out = np.empty_like(bf)
    _spd_solve(af, bf, out)
    return out.reshape(lead + b.shape[-2:])


def spd_inverse(a: np.ndarray) -> np.ndarray:
    """Inverses of a stack of symmetric positive definite matrices (..., m, m), by
    Cholesky; NaN where a matrix is not positive definite."""
    m = a.shape[-1]
    af = _c(a).reshape((-1, m, m))
    out = np.empty_like(af)
    _spd_inverse(af, out)
    return out.reshape(a.shape)


# -- projections and the covariance propagation ------------------------------------------
@numba.njit(**_JIT)
def _project_sparse(x, ptr, idx, wt, dst, dst_t, out):  # pragma: no cover - compiled
    for p in range(x.shape[0]):
        for q in range(ptr.shape[0] - 1):
            t = 0.0
            for e in range(ptr[q], ptr[q + 1]):
                t += wt[e] * x[p, idx[e]]
            out[p, dst[q]] = t
            out[p, dst_t[q]] = t


_PROJECTIONS: dict = {}


def _projection_entries(ta: np.ndarray, tb: np.ndarray, symmetric: bool):
    """For each output element ``(i, j)`` of ``ta^T x tb``: the flat indices ``a n + b``
    of ``x`` and the weights ``ta[a, i] tb[b, j]`` of its terms (CSR-like), and the
    flat output positions; with ``symmetric`` (``ta is tb`` and ``x`` symmetric) only
    ``i <= j``, written to ``(i, j)`` and ``(j, i)``."""
    key = (ta.shape, tb.shape, ta.tobytes(), tb.tobytes(), symmetric)
    if key not in _PROJECTIONS:
        n, na, nb = ta.shape[0], ta.shape[1], tb.shape[1]
        cols_a = [np.flatnonzero(ta[:, i]) for i in range(na)]
        cols_b = [np.flatnonzero(tb[:, j]) for j in range(nb)]
        ptr, idx, wt, dst, dst_t = [0], [np.zeros(0, np.int64)], [np.zeros(0)], [], []
        for i in range(na):
            for j in range(i if symmetric else 0, nb):
                ra, rb = cols_a[i], cols_b[j]
                idx.append((ra[:, None] * n + rb[None, :]).ravel())
                wt.append((ta[ra, i][:, None] * tb[rb, j][None, :]).ravel())
                ptr.append(ptr[-1] + ra.size * rb.size)
                dst.append(i * nb + j)
                dst_t.append(j * nb + i if symmetric else i * nb + j)
        if len(_PROJECTIONS) > 64:
            _PROJECTIONS.clear()
        _PROJECTIONS[key] = (np.array(ptr, dtype=np.int64),
                             np.concatenate(idx).astype(np.int64),
                             np.concatenate(wt).astype(float),
                             np.array(dst, dtype=np.int64), np.array(dst_t, dtype=np.int64))
    return _PROJECTIONS[key]


def project(x: np.ndarray, ta: np.ndarray, tb: np.ndarray | None = None) -> np.ndarray:
    """``ta^T x tb`` for a stack ``x`` (..., n, n) and constant matrices ``ta`` (n, a),
    ``tb`` (n, b); ``tb`` defaults to ``ta``, and ``x`` is then taken as symmetric
    (information matrices): half of the result is summed and mirrored.

    A compiled loop runs over the maps' non-zero products when there are fewer of
    them than the two dense products' multiplications (every constraint map the
    engine builds, the ``orthogonal`` set's a few dense columns included); denser
    maps go through two BLAS products.
    """
    symmetric = tb is None
    tb = ta if tb is None else tb
    lead, n = x.shape[:-2], x.shape[-1]
    na, nb = ta.shape[1], tb.shape[1]
    xc = _c(x).reshape((-1, n, n))
    if np.count_nonzero(ta) * np.count_nonzero(tb) <= n * nb * (n + na):
        out = np.empty((xc.shape[0], na * nb))
        _project_sparse(xc.reshape((-1, n * n)), *_projection_entries(ta, tb, symmetric), out)
        return out.reshape(lead + (na, nb))
    y = (xc.reshape(-1, n) @ tb).reshape((-1, n, nb))
    y = np.ascontiguousarray(np.swapaxes(y, -1, -2)).reshape(-1, n) @ ta
    return np.swapaxes(y.reshape((-1, nb, na)), -1, -2).reshape(lead + (na, nb))


@numba.njit(**_JIT)
def _held_update(cov, nu_inv, nur, rest, upd, new):  # pragma: no cover - compiled
    nr, nu = rest.shape[0], upd.shape[0]
    g = np.empty((nu, nr))
    pur = np.empty((nu, nr))
    for p in range(cov.shape[0]):
        new[p] = 0.0
        for i in range(nu):  # G = -N_uu^-1 N_ur
            for j in range(nr):
                t = 0.0
                for q in range(nu):
                    t -= nu_inv[p, i, q] * nur[p, q, j]
                g[i, j] = t
        for i in range(nr):
            for j in range(nr):
                new[p, rest[i], rest[j]] = cov[p, rest[i], rest[j]]
        for i in range(nu):  # P_ur = G P_rr
            for j in range(nr):
                t = 0.0
                for q in range(nr):
                    t += g[i, q] * cov[p, rest[q], rest[j]]
                pur[i, j] = t
                new[p, upd[i], rest[j]] = t
                new[p, rest[j], upd[i]] = t
        for i in range(nu):  # P_uu = G P_rr G^T + N_uu^-1
            for j in range(i + 1):
                t = nu_inv[p, i, j]
                for q in range(nr):
                    t += pur[i, q] * g[j, q]
                new[p, upd[i], upd[j]] = t
                new[p, upd[j], upd[i]] = t


def held_update(cov: np.ndarray, nu_inv: np.ndarray, nur: np.ndarray, rest: np.ndarray,
                upd: np.ndarray) -> np.ndarray:
    """Covariance after an update of the unknowns ``upd`` holding the rest ``rest``.

    ``G = -N_uu^-1 N_ur``; ``P_rr`` is kept, ``P_ur = G P_rr``, ``P_uu = G P_rr G^T +
    N_uu^-1`` (eqs 62-65 for alternating estimation). ``cov`` (P, s, s), ``nu_inv``
    (P, u, u), ``nur`` (P, u, r); the indices are into the state.
    """
    c = _c
    new = np.empty(cov.shape)
    _held_update(c(cov), c(nu_inv), c(nur), c(rest, dtype=np.int64), c(upd, dtype=np.int64),
                 new)
    return new


# -- rotations -----------------------------------------------------------------------------
@numba.njit(**_JIT)
def _rotations(theta, ser, r, m):  # pragma: no cover - compiled
    nser = ser.shape[0]
    k = np.empty((3, 3))
    kk = np.empty((3, 3))
    for p in range(theta.shape[0]):
        t1, t2, t3 = theta[p, 0], theta[p, 1], theta[p, 2]
        s = t1 * t1 + t2 * t2 + t3 * t3
        if s < 0.25:  # Taylor series in s, as many terms as rounding needs
            n = 1
            q = s
            fac = 6.0  # (2n + 1)!
            while n < nser and q / fac > 1e-18:
                n += 1
                q *= s
                fac *= (2 * n) * (2 * n + 1)
            fa, fb, fc = ser[n - 1, 0], ser[n - 1, 1], ser[n - 1, 2]
            for i in range(n - 2, -1, -1):
                fa = fa * s + ser[i, 0]
                fb = fb * s + ser[i, 1]
                fc = fc * s + ser[i, 2]
        else:
            t = np.sqrt(s)
            st, ct = np.sin(t), np.cos(t)
            fa = st / t
            fb = (1.0 - ct) / s
            fc = (t - st) / (s * t)
        # K = [[theta]] (eq 12)
        k[0, 0], k[0, 1], k[0, 2] = 0.0, t3, -t2
        k[1, 0], k[1, 1], k[1, 2] = -t3, 0.0, t1
        k[2, 0], k[2, 1], k[2, 2] = t2, -t1, 0.0
        for i in range(3):
            for j in range(3):
                kk[i, j] = k[i, 0] * k[0, j] + k[i, 1] * k[1, j] + k[i, 2] * k[2, j]
        for i in range(3):
            for j in range(3):
                e = 1.0 if i == j else 0.0
                r[p, i, j] = e + fa * k[i, j] + fb * kk[i, j]
                m[p, i, j] = e + fb * k[i, j] + fc * kk[i, j]


def rotations(theta: np.ndarray, series: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``R = I + A K + B K^2`` (eq 11) and ``M = I + B K + C K^2`` for rotation vectors
    ``theta`` (..., 3), ``K = [[theta]]`` (eq 12); ``A``, ``B``, ``C`` from their
    Taylor coefficients ``series`` (n, 3) in ``s = |theta|^2`` below ``|theta| = 0.5``
    (each vector with as many terms as rounding needs), else from ``sin``, ``cos``."""
    lead = theta.shape[:-1]
    th = _c(theta).reshape((-1, 3))
    r, m = np.empty((th.shape[0], 3, 3)), np.empty((th.shape[0], 3, 3))
    _rotations(th, _c(series), r, m)
    return r.reshape(lead + (3, 3)), m.reshape(lead + (3, 3))


_WARM = False


def warm_up() -> None:
    """Load (or, on a machine's first run, compile) every kernel once in this process.

    The engine calls it when it is built, so a process pool forked afterwards
    (``alignest run --workers N``) inherits the compiled code instead of loading it
    in every worker."""
    global _WARM
    if _WARM:
        return
    xs = np.zeros((1, 2))
    ei, ej = np.array([0, 1, 0], dtype=np.int64), np.array([0, 0, 1], dtype=np.int64)
    r, m = rotations(np.zeros((1, 3)), np.ones((1, 3)))
    coef = np.zeros((1, 2, 3))
    star_rows(xs, xs, r, coef, ei, ej, np.empty((1, 11, 2)), rot=0, mono=6, res=9, zx=xs, zy=xs)
    star_rows(xs, xs, r, coef, ei, ej, np.empty((1, 9, 2)), rot=0, mono=6)
    eye = np.eye(3)[None]
    spd_solve(eye, np.ones((1, 3, 1)))
    spd_inverse(eye)
    project(eye, np.eye(3)[:, :2])
    project(eye, np.eye(3)[:, :2], np.eye(3)[:, 2:])
    held_update(eye, eye[:, :1, :1], np.ones((1, 1, 2)), np.array([1, 2]), np.array([0]))
    normal_equations(xs, xs, r, m, coef, ei, ej, 1.0, zx=xs, zy=xs)
    normal_equations(xs, xs, r, m, coef, ei, ej, 1.0)
    _WARM = True
