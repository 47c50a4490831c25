"""Compiled (numba) kernels of the Gaussian star fit (:mod:`alignest.images.psf`).

:func:`star_model` evaluates the pixel-integrated Gaussian of one star and its
analytic Jacobian (the formulas of :mod:`alignest.images.psf`);
:func:`fit_batch` runs Levenberg-Marquardt on every star of a batch, one after
the other, with no temporaries beyond a few small work arrays. The tests check
``star_model`` against the NumPy :func:`~alignest.images.psf.gaussian_model`
and against central differences.

The compiled functions are cached on disk (``cache=True``): the first run on a
machine compiles them (a few seconds; :mod:`alignest.jit_cache` says so on
stderr first), later runs load them.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..jit_cache import watch_compiles

watch_compiles()  # "compiling kernels (first run ...)" before the first compile

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
_INV_SQRT_2 = 1.0 / math.sqrt(2.0)
NP = 6


@numba.njit(inline="always", **_JIT)
def _edges(c, ln_s, n, e, de_dc, de_dls):  # pragma: no cover - compiled
    """1-D pixel-integrated Gaussian over pixels 0..n-1 (centre c, width exp(ln_s))."""
    s = math.exp(ln_s)
    a0 = (-0.5 - c) / s
    cdf0 = 0.5 * math.erfc(-a0 * _INV_SQRT_2)
    pdf0 = _INV_SQRT_2PI * math.exp(-0.5 * a0 * a0)
    for j in range(n):
        a1 = (j + 0.5 - c) / s
        cdf1 = 0.5 * math.erfc(-a1 * _INV_SQRT_2)
        pdf1 = _INV_SQRT_2PI * math.exp(-0.5 * a1 * a1)
        e[j] = cdf1 - cdf0
        de_dc[j] = -(pdf1 - pdf0) / s
        de_dls[j] = -(a1 * pdf1 - a0 * pdf0)
        a0, cdf0, pdf0 = a1, cdf1, pdf1


@numba.njit(**_JIT)
def star_model(p, h, w, m, jac, work, want_jac):  # pragma: no cover - compiled
    """Model ``m (h, w)`` of one star with parameters ``p (6,)``, and with ``want_jac``
    its Jacobian ``jac (h, w, 6)``; ``work`` is a ``(6, max(h, w))`` scratch array."""
    ex, dex, dsx = work[0], work[1], work[2]
    ey, dey, dsy = work[3], work[4], work[5]
    _edges(p[0], p[4], w, ex, dex, dsx)
    _edges(p[1], p[5], h, ey, dey, dsy)
    f = p[2]
    b = p[3]
    for i in range(h):
        for j in range(w):
            core = ey[i] * ex[j]
            m[i, j] = b + f * core
            if want_jac:
                jac[i, j, 0] = f * ey[i] * dex[j]
                jac[i, j, 1] = f * dey[i] * ex[j]
                jac[i, j, 2] = core
                jac[i, j, 3] = 1.0
                jac[i, j, 4] = f * ey[i] * dsx[j]
                jac[i, j, 5] = f * dsy[i] * ex[j]


@numba.njit(inline="always", **_JIT)
def _cholesky(a, low):  # pragma: no cover - compiled
    """Lower Cholesky factor of the SPD matrix ``a`` into ``low``; False if not SPD."""
    n = a.shape[0]
    for i in range(n):
        for j in range(i + 1):
            s = a[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                low[i, i] = math.sqrt(s)
            else:
                low[i, j] = s / low[j, j]
    return True


@numba.njit(inline="always", **_JIT)
def _cho_solve(low, b, x):  # pragma: no cover - compiled
    n = b.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= low[i, k] * x[k]
        x[i] = s / low[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= low[k, i] * x[k]
        x[i] = s / low[i, i]


@numba.njit(inline="always", **_JIT)
def _normal(stamp, wt, m, jac, h, w, a, g):  # pragma: no cover - compiled
    """``a = J^T W J``, ``g = J^T W r``; returns the chi-square of the pixels."""
    for q in range(NP):
        g[q] = 0.0
        for r in range(NP):
            a[q, r] = 0.0
    chi2 = 0.0
    for i in range(h):
        for j in range(w):
            ww = wt[i, j]
            if ww == 0.0:
                continue
            res = stamp[i, j] - m[i, j]
            chi2 += ww * res * res
            for q in range(NP):
                jq = ww * jac[i, j, q]
                g[q] += jq * res
                for r in range(q + 1):
                    a[q, r] += jq * jac[i, j, r]
    for q in range(NP):
        for r in range(q):
            a[r, q] = a[q, r]
    return chi2


@numba.njit(inline="always", **_JIT)
def _chi2(stamp, wt, m, h, w):  # pragma: no cover - compiled
    c = 0.0
    for i in range(h):
        for j in range(w):
            ww = wt[i, j]
            if ww != 0.0:
                res = stamp[i, j] - m[i, j]
                c += ww * res * res
    return c


@numba.njit(**_JIT)
def fit_batch(stamps, weights, params, prior_mean, prior_w, lo, hi, max_iter, tol,
              max_step_px, max_step_ln_s, cov, chi2_out, converged,
              iterations, model):  # pragma: no cover - compiled
    """Levenberg-Marquardt for every star; ``params`` is updated in place.

    Outputs: ``cov (n, 6, 6)`` the inverse of the (prior-augmented) normal matrix
    (NaN when singular), ``chi2_out (n,)``, ``converged (n,)``, ``iterations (n,)``,
    ``model (n, h, w)``.
    """
    n, h, w = stamps.shape
    m = np.empty((h, w))
    mt = np.empty((h, w))
    jac = np.empty((h, w, NP))
    work = np.empty((6, max(h, w)))
    a = np.empty((NP, NP))
    ad = np.empty((NP, NP))
    low = np.empty((NP, NP))
    g = np.empty(NP)
    gg = np.empty(NP)
    step = np.empty(NP)
    trial = np.empty(NP)
    e = np.zeros(NP)
    col = np.empty(NP)
    for k in range(n):
        p = params[k]
        for q in (4, 5):
            p[q] = min(max(p[q], lo), hi)
        st = stamps[k]
        wt = weights[k]
        star_model(p, h, w, m, jac, work, True)
        pc = prior_w * ((p[4] - prior_mean[k, 0]) ** 2 + (p[5] - prior_mean[k, 1]) ** 2)
        chi2 = _normal(st, wt, m, jac, h, w, a, g) + pc
        lam = 1e-3
        conv = False
        it = 0
        while it < max_iter:
            it += 1
            # the damped, prior-augmented system; ``a`` and ``g`` stay the data's
            for q in range(NP):
                gg[q] = g[q]
                for r in range(NP):
                    ad[q, r] = a[q, r]
            ad[4, 4] += prior_w
            ad[5, 5] += prior_w
            gg[4] -= prior_w * (p[4] - prior_mean[k, 0])
            gg[5] -= prior_w * (p[5] - prior_mean[k, 1])
            for q in range(NP):
                ad[q, q] *= 1.0 + lam
            if not _cholesky(ad, low):
                lam *= 10.0
                if lam > 1e8:
                    break
                continue
            _cho_solve(low, gg, step)
            for q in range(2):
                step[q] = min(max(step[q], -max_step_px), max_step_px)
            for q in (4, 5):
                step[q] = min(max(step[q], -max_step_ln_s), max_step_ln_s)
            for q in range(NP):
                trial[q] = p[q] + step[q]
            for q in (4, 5):
                trial[q] = min(max(trial[q], lo), hi)
                step[q] = trial[q] - p[q]
            small = (abs(step[0]) < tol and abs(step[1]) < tol and abs(step[4]) < tol
                     and abs(step[5]) < tol and lam <= 1.0)
            star_model(trial, h, w, mt, jac, work, False)
            pt = prior_w * ((trial[4] - prior_mean[k, 0]) ** 2
                            + (trial[5] - prior_mean[k, 1]) ** 2)
            chi2t = _chi2(st, wt, mt, h, w) + pt
            if chi2t <= chi2:  # NaN compares False: rejected
                for q in range(NP):
                    p[q] = trial[q]
                lam = max(lam / 10.0, 1e-7)
                pc = pt
                star_model(p, h, w, m, jac, work, True)
                chi2 = _normal(st, wt, m, jac, h, w, a, g) + pc
            else:
                lam *= 10.0
            if small:
                conv = True
                break
            if lam > 1e8:
                break
        iterations[k] = it
        converged[k] = conv
        chi2_out[k] = chi2
        for i in range(h):
            for j in range(w):
                model[k, i, j] = m[i, j]
        # covariance: inverse of the prior-augmented normal matrix at the solution
        a[4, 4] += prior_w
        a[5, 5] += prior_w
        if _cholesky(a, low):
            for q in range(NP):
                for r in range(NP):
                    e[r] = 0.0
                e[q] = 1.0
                _cho_solve(low, e, col)
                for r in range(NP):
                    cov[k, r, q] = col[r]
        else:
            for q in range(NP):
                for r in range(NP):
                    cov[k, q, r] = np.nan


def c_array(a, dtype=float) -> np.ndarray:
    """``a`` as a C-contiguous, writeable array (one compiled variant per kernel)."""
    a = np.ascontiguousarray(a, dtype=dtype)
    return a if a.flags.writeable else a.copy()
