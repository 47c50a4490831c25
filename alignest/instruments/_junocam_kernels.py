"""Compiled kernels of the JunoCam camera model T1-T9 (private; Eichstädt 2016, section 3).

One pass over the rows evaluates the whole chain of
:func:`~alignest.instruments.junocam.junocam_chain` -- ``B1`` (eq 50), ``B2``,
``B3``, ``B4`` (eqs 53, 60, 66), ``B5(s p4)`` (eq 72), the pinhole ``U6``
(eq 78), the radial distortion ``U7`` (eq 87), the TDI shift (eq 98) and the
swath mapping -- with its exact derivatives, written per row with no
temporaries (numba):

* :func:`evaluate_rows`: the swath pixel of every row, its Jacobians with
  respect to the parameters and to the input direction, and all three blocks of
  second derivatives (the Newton method's, eqs 39 and 49);
* :func:`levenberg_marquardt`: the Levenberg-Marquardt loop of
  :func:`alignest.estimation.batch.solve_batch` compiled whole (its constants
  passed in from :mod:`alignest.estimation._iterate`), every linearisation
  writing the whitened Jacobian columns and residuals of the rows into one work
  array of ``(n_p + 1, 2 n)`` allocated once per fit and summing them into
  ``J^T J`` and ``J^T r`` (used by :mod:`alignest.calibration.junocam_fit`);
* :func:`normal_stack`: the normal equations of a stack of problems (Monte
  Carlo experiments), one parameter vector and geometry each;
* :func:`gauss_newton_fit`: the Monte Carlo engine's Gauss-Newton update of a
  chunk of experiments (several swaths, shared intrinsics, an optional prior),
  compiled whole.

Notation, per row (direction ``v``, subframe ``s``, swath-y offset ``o``):
``R0 = B4(p3) B3(p2) B2(p1) B1``, ``c = B5(s p4) R0 v``, ``w = -1 / c_z``
(``c_z < 0``, the pinhole's domain), ``(X, Y) = w (c_x, c_y)``,
``d = p5 (X, Y)`` (the offset from the optical centre), ``r = |d|``,
``f = 1 + sum_i k_i r^i``, ``g = f'(r) / r = sum_i i k_i r^(i-2)``,
``h = g'(r) / r = sum_i i (i - 2) k_i r^(i-4)`` (terms with a negative power
of ``r`` are zero at ``r = 0``, the rule of
:class:`~alignest.transforms.radial.RadialDistortion`):

    y = (p6 + f d_x,  p7 + f d_y + o),      o = L s - readout + (1 - w_TDI) / 2

First derivatives: with ``A = f I + g d d^T`` (``dU7/dd``, eqs 93-94),

    dy/dq   = p5 A (dX/dq, dY/dq)            q = p1 .. p4 and the input v
    dX/dq   = w (dc_x/dq + X dc_z/dq)        (and Y with c_y)
    dc/dp_k = B5 (dR0/dp_k) v  (k = 1..3),    dc/dp4 = s G c,   dc/dv = B5 R0
    dy/dp5  = A (X, Y),   dy/dp6 = (1, 0),   dy/dp7 = (0, 1),   dy/dk_i = d r^i

with ``G u = (0, -u_z, u_y)`` (``dB4/da = G B4``, eq 74). Second derivatives
compose the same stages: ``d2c`` (``B5 d2R0 v``, ``s G dc``, ``s^2 G^2 c``),
``d2X = w (d2c_x + X d2c_z) + w (dX (x) dc_z + dc_z (x) dX)``, ``d = p5 (X, Y)``
(``d2d = p5 d2(X, Y) + d(X, Y) (x) e_p5 + e_p5 (x) d(X, Y)``), and for ``U7``
with ``q = sum_a d_a dd_a`` and ``S = sum_a dd_a (x) dd_a``:

    d2y_o = g (dd_o (x) q + q (x) dd_o + d_o S) + h d_o q (x) q + sum_a A_oa d2d_a
            + sum_i (m_oi (x) e_ki + e_ki (x) m_oi),   m_oi = r^i dd_o + i r^(i-2) d_o q

(eqs 96-97 for the ``k_i`` cross terms). The transform chain is the reference:
the tests compare every block with it to 1e-12 on the Appendix A rows and at
random parameters.

Rows with ``c_z >= 0`` (behind the camera) are flagged invalid and filled with
NaN; the caller raises or masks (the chain's messages). Parameters may be one
vector for all rows or one per row; the rotation and its derivatives are formed
once per run of rows with equal ``p1, p2, p3`` and ``B1``.

The wrappers check shapes and dtypes before calling the loops, which do no
bounds checking, and refuse non-finite inputs naming the argument. The
compiled functions are cached on disk (``cache=True``): the first run on a
machine compiles them, each group when first used, later runs load them. A
cold compile measured by ``benchmarks/bench_compile.py`` on the shared 2-core
development machine (CPU seconds, each group in a fresh interpreter): the model
(:func:`evaluate_rows`) 12-13 s, the fit (:func:`levenberg_marquardt`) 12-16 s,
the Monte Carlo update (:func:`normal_stack`, :func:`gauss_newton_fit`)
15-17 s; the wall time is that times the machine's load per core when above 1
(:mod:`alignest.jit_cache` says so before it starts). :func:`warm_up` loads a
group of them (the Monte Carlo engine loads its own before a process pool
forks).
"""

from __future__ import annotations

import numba
import numpy as np

from ..estimation import _iterate
from ..jit_cache import watch_compiles

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}
watch_compiles()  # "compiling kernels (first run ...)" before the first compile

#: :func:`levenberg_marquardt` outcome codes (``info[0]``), in the order of the tests of
#: :func:`alignest.estimation._iterate.iterate`
LM_STEP, LM_PREDICTED, LM_MAX_ITERATIONS, LM_NO_DECREASE, LM_STALLED, LM_COST = range(6)
#: ... the undamped or damped normal matrix was not positive definite (``info[10]``:
#: the leading minor, 1-based)
LM_NOT_PD = 6
#: ... the model is undefined or not finite at the start (the caller reports it)
LM_BAD_START = 7
#: entries of the ``info`` array
_INFO_SIZE = 13
#: accepted costs the fit's history holds before it grows (doubling; at least 1)
_HISTORY_START = 64
#: iteration limits above this are the same as no limit (int64 in the compiled loop)
_MAX_ITERATIONS_CAP = 2**62
TINY = np.finfo(float).tiny


# ------------------------------------------------------------------------ rotations
@numba.njit(**_JIT)
def _elementary(axis, a, deriv, out):  # pragma: no cover - compiled
    """Printed B2 (axis 2, "z"), B3 (1, "y"), B4 (0, "x") or its ``deriv``-th derivative
    (``B = K + cos C + sin S``: eqs 53-71) into ``out`` (3, 3)."""
    c = np.cos(a)
    s = np.sin(a)
    if deriv == 0:
        cc, ss, kk = c, s, 1.0
    elif deriv == 1:
        cc, ss, kk = -s, c, 0.0
    else:
        cc, ss, kk = -c, -s, 0.0
    for i in range(3):
        for j in range(3):
            out[i, j] = 0.0
    if axis == 2:
        out[0, 0] = cc
        out[0, 1] = -ss
        out[1, 0] = ss
        out[1, 1] = cc
        out[2, 2] = kk
    elif axis == 1:
        out[0, 0] = cc
        out[0, 2] = -ss
        out[2, 0] = ss
        out[2, 2] = cc
        out[1, 1] = kk
    else:
        out[1, 1] = cc
        out[1, 2] = -ss
        out[2, 1] = ss
        out[2, 2] = cc
        out[0, 0] = kk


@numba.njit(**_JIT)
def _product(b4, b3, b2, b1, t, out):  # pragma: no cover - compiled
    """``out = b4 b3 b2 b1`` (3x3 each; ``t`` (2, 3, 3) scratch)."""
    for i in range(3):
        for j in range(3):
            t[0, i, j] = b2[i, 0] * b1[0, j] + b2[i, 1] * b1[1, j] + b2[i, 2] * b1[2, j]
    for i in range(3):
        for j in range(3):
            t[1, i, j] = b3[i, 0] * t[0, 0, j] + b3[i, 1] * t[0, 1, j] + b3[i, 2] * t[0, 2, j]
    for i in range(3):
        for j in range(3):
            out[i, j] = b4[i, 0] * t[1, 0, j] + b4[i, 1] * t[1, 1, j] + b4[i, 2] * t[1, 2, j]


@numba.njit(**_JIT)
def _reference(p1, p2, p3, b1, order, rot, drot, d2rot, work):  # pragma: no cover - compiled
    """``R0 = B4(p3) B3(p2) B2(p1) B1`` into ``rot``; with ``order >= 1`` its derivatives
    ``drot[k] = dR0/dp_(k+1)``; with ``order >= 2`` ``d2rot[k, l]`` (eqs 55-71).

    ``work`` (11, 3, 3): B2, B2', B2'', B3, B3', B3'', B4, B4', B4'', then scratch.
    """
    for d in range(order + 1):
        _elementary(2, p1, d, work[d])
        _elementary(1, p2, d, work[3 + d])
        _elementary(0, p3, d, work[6 + d])
    t = work[9:]
    _product(work[6], work[3], work[0], b1, t, rot)
    if order >= 1:
        _product(work[6], work[3], work[1], b1, t, drot[0])
        _product(work[6], work[4], work[0], b1, t, drot[1])
        _product(work[7], work[3], work[0], b1, t, drot[2])
    if order >= 2:
        for k in range(3):
            for m in range(k, 3):
                o2 = (k == 0) + (m == 0)
                o3 = (k == 1) + (m == 1)
                o4 = (k == 2) + (m == 2)
                _product(work[6 + o4], work[3 + o3], work[o2], b1, t, d2rot[k, m])
                if m != k:
                    for i in range(3):
                        for j in range(3):
                            d2rot[m, k, i, j] = d2rot[k, m, i, j]


@numba.njit(**_JIT)
def _apply(m, v0, v1, v2):  # pragma: no cover - compiled
    return (m[0, 0] * v0 + m[0, 1] * v1 + m[0, 2] * v2,
            m[1, 0] * v0 + m[1, 1] * v1 + m[1, 2] * v2,
            m[2, 0] * v0 + m[2, 1] * v1 + m[2, 2] * v2)


# ------------------------------------------------------------------------ distortion
@numba.njit(**_JIT)
def _rpow(r, rho, e):  # pragma: no cover - compiled
    """``r^e`` for an integer ``e`` (``rho = r^2``), with the rule of
    :class:`~alignest.transforms.radial.RadialDistortion` at ``r = 0``: 1 for ``e = 0``,
    else 0."""
    if e == 0:
        return 1.0
    if rho == 0.0:
        return 0.0
    m = e if e > 0 else -e
    out = 1.0
    for _ in range(m // 2):
        out *= rho
    if m % 2:
        out *= r
    return out if e > 0 else 1.0 / out


@numba.njit(**_JIT)
def _radial(rho, k, powers, odd, want_h):  # pragma: no cover - compiled
    """``(r, f, g, h)`` at ``rho = r^2`` for coefficients ``k`` of ``powers`` (eq 87;
    ``h`` only with ``want_h``, else 0; ``r`` only for odd powers, else 0). The
    Brown-Conrady powers (2) and (2, 4) are polynomials in ``rho``, evaluated with the
    operations the general loop performs (the same values)."""
    nk = powers.shape[0]
    if not odd and nk <= 2 and (nk < 1 or powers[0] == 2) and (nk < 2 or powers[1] == 4):
        f = 1.0
        g = 0.0
        h = 0.0
        if nk >= 1:
            f += k[0] * rho
            g += k[0] * 2
        if nk >= 2:
            f += k[1] * (rho * rho)
            g += k[1] * 4 * rho
            if want_h:
                h += k[1] * 4 * 2
        return 0.0, f, g, h
    r = np.sqrt(rho) if odd else 0.0
    f = 1.0
    g = 0.0
    h = 0.0
    for j in range(nk):
        e = powers[j]
        kj = k[j]
        f += kj * _rpow(r, rho, e)
        g += kj * e * _rpow(r, rho, e - 2)
        if want_h:
            h += kj * e * (e - 2) * _rpow(r, rho, e - 4)
    return r, f, g, h


# ------------------------------------------------------------------------ rows
@numba.njit(**_JIT)
def _first(x, p, s, off, b1, bidx, powers, want_jp, want_jx, y, jp, jx,
           valid):  # pragma: no cover - compiled
    """Values and first derivatives of every row (module docstring: ``dy/dq = p5 A (dX/dq,
    dY/dq)``, ...) into ``y`` (n, 2), ``jp`` (n, 2, n_p), ``jx`` (n, 2, 3); returns the
    number of invalid rows (``c_z >= 0``, NaN in every output)."""
    n = x.shape[0]
    per_row = p.shape[0] > 1
    nk = powers.shape[0]
    npar = p.shape[1]
    odd = False
    for j in range(nk):
        odd |= powers[j] % 2 == 1
    rot = np.empty((3, 3))
    drot = np.empty((3, 3, 3))
    d2rot = np.empty((3, 3, 3, 3))
    work = np.empty((11, 3, 3))
    order = 1 if want_jp else 0
    l1 = l2 = l3 = np.nan
    lb = -1
    bad = 0
    # one parameter vector: cos, sin (s p4) once per subframe
    nt = 0 if per_row else _table_size(s.reshape(1, -1))
    nt = nt if nt <= n else 0  # a table longer than the rows would not pay
    ct = np.empty(nt)
    st = np.empty(nt)
    for q in range(nt):
        ct[q] = np.cos(q * p[0, 3])
        st[q] = np.sin(q * p[0, 3])
    for i in range(n):
        pr = i if per_row else 0
        b = bidx[i]
        q1, q2, q3 = p[pr, 0], p[pr, 1], p[pr, 2]
        if not (q1 == l1 and q2 == l2 and q3 == l3 and b == lb):
            _reference(q1, q2, q3, b1[b], order, rot, drot, d2rot, work)
            l1, l2, l3, lb = q1, q2, q3, b
        si = s[i]
        qi = int(si)
        if si >= 0.0 and si == qi and qi < nt:
            ca = ct[qi]
            sa = st[qi]
        else:
            ca = np.cos(si * p[pr, 3])
            sa = np.sin(si * p[pr, 3])
        v0, v1, v2 = x[i, 0], x[i, 1], x[i, 2]
        p5 = p[pr, 4]
        u0 = rot[0, 0] * v0 + rot[0, 1] * v1 + rot[0, 2] * v2
        u1 = rot[1, 0] * v0 + rot[1, 1] * v1 + rot[1, 2] * v2
        u2 = rot[2, 0] * v0 + rot[2, 1] * v1 + rot[2, 2] * v2
        cx = u0
        cy = ca * u1 - sa * u2
        cz = sa * u1 + ca * u2
        if not cz < 0.0:
            valid[i] = False
            bad += 1
            y[i, 0] = np.nan
            y[i, 1] = np.nan
            if want_jp:
                for o in range(2):
                    for a in range(npar):
                        jp[i, o, a] = np.nan
            if want_jx:
                for o in range(2):
                    for a in range(3):
                        jx[i, o, a] = np.nan
            continue
        valid[i] = True
        w = -1.0 / cz
        X = cx * w
        Y = cy * w
        d0 = p5 * X
        d1 = p5 * Y
        rho = d0 * d0 + d1 * d1
        r, f, g, _ = _radial(rho, p[pr, 7:], powers, odd, False)
        y[i, 0] = p[pr, 5] + d0 * f
        y[i, 1] = p[pr, 6] + d1 * f + off[i]
        if not (want_jp or want_jx):
            continue
        a00 = f + g * d0 * d0
        a01 = g * d0 * d1
        a11 = f + g * d1 * d1
        if want_jp:
            for k in range(3):
                e0 = drot[k, 0, 0] * v0 + drot[k, 0, 1] * v1 + drot[k, 0, 2] * v2
                e1 = drot[k, 1, 0] * v0 + drot[k, 1, 1] * v1 + drot[k, 1, 2] * v2
                e2 = drot[k, 2, 0] * v0 + drot[k, 2, 1] * v1 + drot[k, 2, 2] * v2
                dcy = ca * e1 - sa * e2
                dcz = sa * e1 + ca * e2
                dx = p5 * (w * (e0 + X * dcz))
                dy = p5 * (w * (dcy + Y * dcz))
                jp[i, 0, k] = a00 * dx + a01 * dy
                jp[i, 1, k] = a01 * dx + a11 * dy
            # dc/dp4 = s (0, -c_z, c_y)
            dx = p5 * (w * (X * (si * cy)))
            dy = p5 * (w * (-(si * cz) + Y * (si * cy)))
            jp[i, 0, 3] = a00 * dx + a01 * dy
            jp[i, 1, 3] = a01 * dx + a11 * dy
            jp[i, 0, 4] = a00 * X + a01 * Y
            jp[i, 1, 4] = a01 * X + a11 * Y
            jp[i, 0, 5] = 1.0
            jp[i, 1, 5] = 0.0
            jp[i, 0, 6] = 0.0
            jp[i, 1, 6] = 1.0
            for j in range(nk):
                ri = _rpow(r, rho, powers[j])
                jp[i, 0, 7 + j] = d0 * ri
                jp[i, 1, 7 + j] = d1 * ri
        if want_jx:
            for j in range(3):
                mx = rot[0, j]
                my = ca * rot[1, j] - sa * rot[2, j]
                mz = sa * rot[1, j] + ca * rot[2, j]
                dx = p5 * (w * (mx + X * mz))
                dy = p5 * (w * (my + Y * mz))
                jx[i, 0, j] = a00 * dx + a01 * dy
                jx[i, 1, j] = a01 * dx + a11 * dy
    return bad


@numba.njit(**_JIT)
def _second(x, p, s, off, b1, bidx, powers, y, jx, jp, hxx, hxp, hpp,
            valid):  # pragma: no cover - compiled
    """Values, first and second derivatives of every row with respect to
    ``z = (v, p)`` (module docstring); returns the number of invalid rows."""
    n = x.shape[0]
    npar = p.shape[1]
    nz = 3 + npar
    nk = powers.shape[0]
    per_row = p.shape[0] > 1
    odd = False
    for j in range(nk):
        odd |= powers[j] % 2 == 1
    rot = np.empty((3, 3))
    drot = np.empty((3, 3, 3))
    d2rot = np.empty((3, 3, 3, 3))
    work = np.empty((11, 3, 3))
    dc = np.empty((3, nz))
    hc = np.empty((3, nz, nz))
    dd = np.empty((2, nz))
    hd = np.empty((2, nz, nz))
    dout = np.empty((2, nz))
    hout = np.empty((2, nz, nz))
    q = np.empty(nz)
    mvec = np.empty((2, nk, nz))
    l1 = l2 = l3 = np.nan
    lb = -1
    bad = 0
    P1, P4, P5, P6, P7, PK = 3, 6, 7, 8, 9, 10  # positions in z
    for i in range(n):
        pr = i if per_row else 0
        b = bidx[i]
        q1, q2, q3 = p[pr, 0], p[pr, 1], p[pr, 2]
        if not (q1 == l1 and q2 == l2 and q3 == l3 and b == lb):
            _reference(q1, q2, q3, b1[b], 2, rot, drot, d2rot, work)
            l1, l2, l3, lb = q1, q2, q3, b
        v0, v1, v2 = x[i, 0], x[i, 1], x[i, 2]
        si = s[i]
        p4 = p[pr, 3]
        p5 = p[pr, 4]
        u0, u1, u2 = _apply(rot, v0, v1, v2)
        a = si * p4
        ca = np.cos(a)
        sa = np.sin(a)
        cx = u0
        cy = ca * u1 - sa * u2
        cz = sa * u1 + ca * u2
        if not cz < 0.0:
            valid[i] = False
            bad += 1
            y[i, :] = np.nan
            jx[i] = np.nan
            jp[i] = np.nan
            hxx[i] = np.nan
            hxp[i] = np.nan
            hpp[i] = np.nan
            continue
        valid[i] = True
        # -- camera vector c(v, p1..p4): first and second derivatives -----------------
        dc[:, :] = 0.0
        hc[:, :, :] = 0.0
        for j in range(3):  # dc/dv = B5 R0
            dc[0, j] = rot[0, j]
            dc[1, j] = ca * rot[1, j] - sa * rot[2, j]
            dc[2, j] = sa * rot[1, j] + ca * rot[2, j]
        for k in range(3):
            e0, e1, e2 = _apply(drot[k], v0, v1, v2)
            dc[0, P1 + k] = e0
            dc[1, P1 + k] = ca * e1 - sa * e2
            dc[2, P1 + k] = sa * e1 + ca * e2
            for j in range(3):  # d2c/dv_j dp_k = B5 dR0_k e_j
                m0 = drot[k, 0, j]
                m1 = ca * drot[k, 1, j] - sa * drot[k, 2, j]
                m2 = sa * drot[k, 1, j] + ca * drot[k, 2, j]
                hc[0, j, P1 + k] = m0
                hc[1, j, P1 + k] = m1
                hc[2, j, P1 + k] = m2
                hc[0, P1 + k, j] = m0
                hc[1, P1 + k, j] = m1
                hc[2, P1 + k, j] = m2
            for m in range(k, 3):  # d2c/dp_k dp_m = B5 d2R0 v
                e0, e1, e2 = _apply(d2rot[k, m], v0, v1, v2)
                t1 = ca * e1 - sa * e2
                t2 = sa * e1 + ca * e2
                hc[0, P1 + k, P1 + m] = e0
                hc[1, P1 + k, P1 + m] = t1
                hc[2, P1 + k, P1 + m] = t2
                hc[0, P1 + m, P1 + k] = e0
                hc[1, P1 + m, P1 + k] = t1
                hc[2, P1 + m, P1 + k] = t2
        # p4: dc = s G c, d2c/dz dp4 = s G dc/dz (z = v, p1..p3), d2c/dp4^2 = s^2 G^2 c
        dc[0, P4] = 0.0
        dc[1, P4] = -si * cz
        dc[2, P4] = si * cy
        for j in range(6):
            jj = j if j < 3 else P1 + j - 3
            g1 = -si * dc[2, jj]
            g2 = si * dc[1, jj]
            hc[1, jj, P4] = g1
            hc[2, jj, P4] = g2
            hc[1, P4, jj] = g1
            hc[2, P4, jj] = g2
        hc[1, P4, P4] = -si * si * cy
        hc[2, P4, P4] = -si * si * cz
        # -- (X, Y) = w (c_x, c_y), then d = p5 (X, Y) ---------------------------------
        w = -1.0 / cz
        X = cx * w
        Y = cy * w
        E = (X, Y)
        for o in range(2):
            eo = E[o]
            for a_ in range(nz):
                dd[o, a_] = w * (dc[o, a_] + eo * dc[2, a_])  # dX, dY for now
            for a_ in range(nz):
                for b_ in range(nz):
                    hd[o, a_, b_] = (w * (hc[o, a_, b_] + eo * hc[2, a_, b_])
                                     + w * (dd[o, a_] * dc[2, b_] + dc[2, a_] * dd[o, b_]))
        for o in range(2):
            for a_ in range(nz):
                for b_ in range(nz):
                    hd[o, a_, b_] *= p5
            for a_ in range(nz):
                hd[o, a_, P5] += dd[o, a_]
                hd[o, P5, a_] += dd[o, a_]
            for a_ in range(nz):
                dd[o, a_] *= p5
            dd[o, P5] += E[o]
        d0 = p5 * X
        d1 = p5 * Y
        rho = d0 * d0 + d1 * d1
        r, f, g, h = _radial(rho, p[pr, 7:], powers, odd, True)
        y[i, 0] = p[pr, 5] + d0 * f
        y[i, 1] = p[pr, 6] + d1 * f + off[i]
        # -- U7: A = f I + g d d^T; second-order terms (module docstring) --------------
        a00 = f + g * d0 * d0
        a01 = g * d0 * d1
        a11 = f + g * d1 * d1
        for a_ in range(nz):
            q[a_] = d0 * dd[0, a_] + d1 * dd[1, a_]
            dout[0, a_] = a00 * dd[0, a_] + a01 * dd[1, a_]
            dout[1, a_] = a01 * dd[0, a_] + a11 * dd[1, a_]
        dout[0, P6] += 1.0
        dout[1, P7] += 1.0
        dvec = (d0, d1)
        for j in range(nk):
            e = powers[j]
            ri = _rpow(r, rho, e)
            ri2 = e * _rpow(r, rho, e - 2)
            dout[0, PK + j] += d0 * ri
            dout[1, PK + j] += d1 * ri
            for o in range(2):
                for a_ in range(nz):
                    mvec[o, j, a_] = ri * dd[o, a_] + ri2 * dvec[o] * q[a_]
        for a_ in range(nz):
            for b_ in range(nz):
                s2 = dd[0, a_] * dd[0, b_] + dd[1, a_] * dd[1, b_]
                qq = q[a_] * q[b_]
                h0 = a00 * hd[0, a_, b_] + a01 * hd[1, a_, b_]
                h1 = a01 * hd[0, a_, b_] + a11 * hd[1, a_, b_]
                hout[0, a_, b_] = (g * (dd[0, a_] * q[b_] + q[a_] * dd[0, b_] + d0 * s2)
                                   + h * d0 * qq + h0)
                hout[1, a_, b_] = (g * (dd[1, a_] * q[b_] + q[a_] * dd[1, b_] + d1 * s2)
                                   + h * d1 * qq + h1)
        for j in range(nk):
            for o in range(2):
                for a_ in range(nz):
                    hout[o, a_, PK + j] += mvec[o, j, a_]
                    hout[o, PK + j, a_] += mvec[o, j, a_]
        for o in range(2):
            for a_ in range(3):
                jx[i, o, a_] = dout[o, a_]
                for b_ in range(3):
                    hxx[i, o, a_, b_] = hout[o, a_, b_]
                for b_ in range(npar):
                    hxp[i, o, a_, b_] = hout[o, a_, 3 + b_]
            for a_ in range(npar):
                jp[i, o, a_] = dout[o, 3 + a_]
                for b_ in range(npar):
                    hpp[i, o, a_, b_] = hout[o, 3 + a_, 3 + b_]
    return bad


# ------------------------------------------------------------------------ normal equations
@numba.njit(**_JIT)
def _free_state(x, z, wt, s, off, b1, powers, tmap, offset, g, pf, nfull, gfull, nmat, bvec, r,
                rows, ct, st, rot, drot, d2rot, work):  # pragma: no cover - compiled
    """Normal equations of the free parameters ``g`` (``full = T g + offset``):
    ``N = T^T (J^T J) T``, ``b = T^T J^T r`` (:func:`_swath_normal` over all rows, the
    whitened residuals into ``r`` (n, 2)). Returns ``(status, cost)``: status 1 where a
    row is behind the camera, 2 where a value is not finite."""
    nf_, ng = tmap.shape
    n = x.shape[1]
    for a in range(nf_):
        t = offset[a]
        for j in range(ng):
            t += tmap[a, j] * g[j]
        pf[a] = t
    if not _swath_normal(x, s, off, b1, wt, z, 0, 0, 0, n, pf, powers, True, rows, ct, st, rot,
                         drot, d2rot, work, nfull, gfull):
        return 1, 0.0
    total = 0.0
    for i in range(n):
        r0 = rows[nf_, i]
        r1 = rows[nf_, n + i]
        r[i, 0] = r0
        r[i, 1] = r1
        total += r0 * r0 + r1 * r1
    chk = total
    for a in range(nf_):
        chk += gfull[a]
        for c in range(nf_):
            chk += nfull[a, c]
    if not np.isfinite(chk):
        return 2, 0.0
    for j in range(ng):
        t = 0.0
        for a in range(nf_):
            t += tmap[a, j] * gfull[a]
        bvec[j] = t
    for j in range(ng):
        for m in range(j, ng):
            t = 0.0
            for a in range(nf_):
                if tmap[a, j] != 0.0:
                    u = 0.0
                    for c in range(nf_):
                        u += nfull[a, c] * tmap[c, m]
                    t += tmap[a, j] * u
            nmat[j, m] = t
            nmat[m, j] = t
    return 0, 0.5 * total


@numba.njit(**_JIT)
def _cholesky_solve(a, mu, diag, b, low, out):  # pragma: no cover - compiled
    """Solve ``(a + mu diag(diag)) out = b`` by Cholesky; returns 0, or the 1-based index of
    the leading minor that is not positive definite."""
    n = a.shape[0]
    for j in range(n):
        t = a[j, j] + mu * diag[j]
        for k in range(j):
            t -= low[j, k] * low[j, k]
        if not t > 0.0:
            return j + 1
        ljj = np.sqrt(t)
        low[j, j] = ljj
        for i in range(j + 1, n):
            u = a[i, j]
            for k in range(j):
                u -= low[i, k] * low[j, k]
            low[i, j] = u / ljj
    for i in range(n):
        t = b[i]
        for k in range(i):
            t -= low[i, k] * out[k]
        out[i] = t / low[i, i]
    for i in range(n - 1, -1, -1):
        t = out[i]
        for k in range(i + 1, n):
            t -= low[k, i] * out[k]
        out[i] = t / low[i, i]
    return 0


@numba.njit(**_JIT)
def _scaled_min_ratio(a, s):  # pragma: no cover - compiled
    """Smallest over largest eigenvalue of the column-scaled ``a`` (``D^-1/2 a D^-1/2``,
    ``D = diag(a)``), by cyclic Jacobi rotations (accurate to a few eps for the unit
    diagonal; ``s`` (n, n) scratch); -1 if a diagonal entry is not positive."""
    n = a.shape[0]
    for i in range(n):
        if not a[i, i] > 0.0:
            return -1.0
    for i in range(n):
        for j in range(n):
            s[i, j] = a[i, j] / (np.sqrt(a[i, i]) * np.sqrt(a[j, j]))
    for _ in range(50):
        off = 0.0
        tot = 0.0
        for i in range(n):
            tot += s[i, i] * s[i, i]
            for j in range(i + 1, n):
                off += s[i, j] * s[i, j]
        if off <= 1e-36 * tot:
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = s[p, q]
                if apq == 0.0:
                    continue
                theta = (s[q, q] - s[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                c = 1.0 / np.sqrt(t * t + 1.0)
                sn = t * c
                for k in range(n):
                    skp = s[k, p]
                    skq = s[k, q]
                    s[k, p] = c * skp - sn * skq
                    s[k, q] = sn * skp + c * skq
                for k in range(n):
                    spk = s[p, k]
                    sqk = s[q, k]
                    s[p, k] = c * spk - sn * sqk
                    s[q, k] = sn * spk + c * sqk
    lo = np.inf
    hi = -np.inf
    for i in range(n):
        lo = min(lo, s[i, i])
        hi = max(hi, s[i, i])
    return lo / max(hi, TINY)


@numba.njit(**_JIT)
def _lm(x, z, wt, s, off, b1, powers, tmap, offset, g0, max_iter, step_tol, cost_tol,
        lmc, history_start, g_out, n_out, n_init, r_out, g_trial,
        info):  # pragma: no cover - compiled
    """Levenberg-Marquardt of alignest.estimation._iterate.iterate (Marquardt scaling,
    Nielsen's damping rule, its three convergence tests in its order) on the normal
    equations of :func:`_free_state`. See :func:`levenberg_marquardt`; the rows are one
    problem's: ``x`` (1, n, 3), ``z``, ``wt`` (1, n, 2), ``s``, ``off`` (1, n), ``b1``
    (3, 3); ``lmc`` the constants of :func:`alignest.estimation._iterate.lm_constants`
    (arguments, not globals: numba freezes globals into its disk cache, which is not
    invalidated when another module changes). Returns the accepted costs: an array of
    ``min(max_iter, history_start) + 1`` entries, doubled whenever it is full (its size
    follows the steps accepted, never ``max_iter``); the first ``info[9]`` are used."""
    lm_mu0, lm_mu_max, lm_gain, lm_shrink = lmc[0], lmc[1], lmc[2], lmc[3]
    lm_nu0, lm_nu_factor, rounding = lmc[4], lmc[5], lmc[6]
    history = np.empty(min(max_iter, history_start) + 1)
    nf_, ng = tmap.shape
    npar = nf_
    n = x.shape[1]
    pf = np.empty(npar)
    nfull = np.empty((npar, npar))
    gfull = np.empty(npar)
    rows = np.empty((npar + 1, 2 * n))
    nt = _table_size(s)
    ct = np.empty(nt)
    st = np.empty(nt)
    rot = np.empty((3, 3))
    drot = np.empty((3, 3, 3))
    d2rot = np.empty((3, 3, 3, 3))
    work = np.empty((11, 3, 3))
    nmat = np.empty((ng, ng))
    bvec = np.empty(ng)
    nmat_t = np.empty((ng, ng))
    bvec_t = np.empty(ng)
    r_t = np.empty((n, 2))
    diag = np.empty(ng)
    low = np.empty((ng, ng))
    step0 = np.empty(ng)
    delta = np.empty(ng)
    g = g0.copy()
    gt = np.empty(ng)
    for k in range(_INFO_SIZE):
        info[k] = np.nan
    status, cost = _free_state(x, z, wt, s, off, b1, powers, tmap, offset, g, pf, nfull, gfull,
                               nmat, bvec, r_out, rows, ct, st, rot, drot, d2rot, work)
    if status:
        info[0] = LM_BAD_START
        return history
    for j in range(ng):
        diag[j] = nmat[j, j]
        for m in range(ng):
            n_init[j, m] = nmat[j, m]
    info[12] = _scaled_min_ratio(n_init, low)
    evaluations = 1
    n_hist = 1
    history[0] = cost
    mu = lm_mu0
    nu = lm_nu0
    iterations = 0
    last_rel = np.nan
    step_sigma = np.nan
    trial_bad = 0.0
    code = -1
    while True:
        bad = _cholesky_solve(nmat, 0.0, diag, bvec, low, step0)
        if bad:
            info[10] = bad
            code = LM_NOT_PD
            break
        step_sigma = 0.0
        for j in range(ng):
            t = abs(step0[j]) * np.sqrt(diag[j])
            if t > step_sigma or t != t:
                step_sigma = t
        if step_sigma <= step_tol:
            code = LM_STEP
            break
        pred0 = 0.0
        for j in range(ng):
            pred0 += step0[j] * bvec[j]
        pred0 *= 0.5
        info[4] = pred0
        if pred0 <= max(cost_tol, rounding) * cost:
            code = LM_PREDICTED
            break
        if iterations >= max_iter:
            code = LM_MAX_ITERATIONS
            break
        bad = _cholesky_solve(nmat, mu, diag, bvec, low, delta)
        if bad:
            info[10] = bad
            code = LM_NOT_PD
            break
        db = 0.0
        dd_ = 0.0
        for j in range(ng):
            db += delta[j] * bvec[j]
            dd_ += delta[j] * (diag[j] * delta[j])
        pred = 0.5 * (db + mu * dd_)
        info[5] = pred
        if not pred > 0.0:
            code = LM_NO_DECREASE
            break
        iterations += 1
        for j in range(ng):
            gt[j] = g[j] + delta[j]
        status, cost_t = _free_state(x, z, wt, s, off, b1, powers, tmap, offset, gt, pf, nfull,
                                     gfull, nmat_t, bvec_t, r_t, rows, ct, st, rot, drot, d2rot,
                                     work)
        evaluations += 1
        if status:
            actual = -np.inf
            trial_bad = 1.0
            for j in range(ng):
                g_trial[j] = gt[j]
        else:
            actual = cost - cost_t
            trial_bad = 0.0
        rho = actual / pred
        accepted = rho > lm_gain
        if accepted:
            t = 2.0 * rho - 1.0
            mu *= max(lm_shrink, 1.0 - t * t * t)
            nu = lm_nu0
        else:
            mu *= nu
            nu *= lm_nu_factor
        if not accepted and mu > lm_mu_max:
            code = LM_STALLED
            break
        if not accepted:
            continue
        last_rel = (cost - cost_t) / max(cost, TINY)
        cost = cost_t
        for j in range(ng):
            g[j] = gt[j]
            bvec[j] = bvec_t[j]
            for m in range(ng):
                nmat[j, m] = nmat_t[j, m]
            diag[j] = nmat[j, j]
        for i in range(n):
            r_out[i, 0] = r_t[i, 0]
            r_out[i, 1] = r_t[i, 1]
        if n_hist == history.shape[0]:
            grown = np.empty(2 * n_hist)
            grown[:n_hist] = history
            history = grown
        history[n_hist] = cost
        n_hist += 1
        if last_rel <= cost_tol:
            code = LM_COST
            break
    for j in range(ng):
        g_out[j] = g[j]
        for m in range(ng):
            n_out[j, m] = nmat[j, m]
    info[0] = code
    info[1] = iterations
    info[2] = evaluations
    info[3] = step_sigma
    info[6] = last_rel
    info[7] = mu
    info[8] = cost
    info[9] = n_hist
    info[11] = trial_bad
    return history


@numba.njit(fastmath={"reassoc"}, **_JIT)
def _gram(work, m, npar, want_r, info, grad):  # pragma: no cover - compiled
    """``info = W W^T`` and ``grad = W r`` over the first ``m`` columns of ``work``
    (n_p + 1, >= m): the whitened Jacobian columns, then the whitened residual. The sums
    may be reassociated (vectorised): deterministic for a machine and build."""
    for a in range(npar):
        for c in range(a, npar):
            t = 0.0
            for i in range(m):
                t += work[a, i] * work[c, i]
            info[a, c] = t
            info[c, a] = t
        if want_r:
            t = 0.0
            for i in range(m):
                t += work[a, i] * work[npar, i]
            grad[a] = t


@numba.njit(**_JIT)
def _swath_normal(v, s, off, b1, wt, z, ev, ez, lo, hi, pe, powers, want_r, rows, ct, st, rot,
                  drot, d2rot, work, info, grad):  # pragma: no cover - compiled
    """Whitened ``J^T J`` (``info``, (n_p, n_p)) and ``J^T r`` (``grad``) of the rows
    ``lo .. hi - 1`` of problem geometry ``ev`` (``v[ev]``, ``s[ev]``, ``off[ev]``,
    whitening ``wt[ev]`` (rows, 2) per axis; measurements ``z[ez]``) at the parameters
    ``pe`` (n_p,) with the map
    ``b1`` (3, 3): :func:`_first`'s formulas, ``cos, sin (s p4)`` once per subframe
    (tables ``ct``, ``st``), the whitened Jacobian columns and residual written to
    ``rows`` (n_p + 1, >= 2 (hi - lo)) and summed by :func:`_gram`. Returns False if a
    row is behind the camera."""
    n = hi - lo
    npar = pe.shape[0]
    nk = powers.shape[0]
    odd = False
    for j in range(nk):
        odd |= powers[j] % 2 == 1
    p4 = pe[3]
    p5 = pe[4]
    p6 = pe[5]
    p7 = pe[6]
    _reference(pe[0], pe[1], pe[2], b1, 1, rot, drot, d2rot, work)
    nt = ct.shape[0] if ct.shape[0] <= n else 0  # a table longer than the rows would not pay
    for q in range(nt):
        a = q * p4
        ct[q] = np.cos(a)
        st[q] = np.sin(a)
    r00, r01, r02 = rot[0, 0], rot[0, 1], rot[0, 2]
    r10, r11, r12 = rot[1, 0], rot[1, 1], rot[1, 2]
    r20, r21, r22 = rot[2, 0], rot[2, 1], rot[2, 2]
    q00, q01, q02 = drot[0, 0, 0], drot[0, 0, 1], drot[0, 0, 2]
    q10, q11, q12 = drot[0, 1, 0], drot[0, 1, 1], drot[0, 1, 2]
    q20, q21, q22 = drot[0, 2, 0], drot[0, 2, 1], drot[0, 2, 2]
    t00, t01, t02 = drot[1, 0, 0], drot[1, 0, 1], drot[1, 0, 2]
    t10, t11, t12 = drot[1, 1, 0], drot[1, 1, 1], drot[1, 1, 2]
    t20, t21, t22 = drot[1, 2, 0], drot[1, 2, 1], drot[1, 2, 2]
    h00, h01, h02 = drot[2, 0, 0], drot[2, 0, 1], drot[2, 0, 2]
    h10, h11, h12 = drot[2, 1, 0], drot[2, 1, 1], drot[2, 1, 2]
    h20, h21, h22 = drot[2, 2, 0], drot[2, 2, 1], drot[2, 2, 2]
    # Brown-Conrady K1 (and K2): f, g and r^i as polynomials in rho (the values _rpow
    # gives, operation for operation)
    brown = not odd and nk <= 2 and (nk < 1 or powers[0] == 2) and (nk < 2 or powers[1] == 4)
    k1 = pe[7] if nk >= 1 else 0.0
    k2 = pe[8] if nk >= 2 else 0.0
    ok = True
    for ii in range(n):
        i = lo + ii
        v0, v1, v2 = v[ev, i, 0], v[ev, i, 1], v[ev, i, 2]
        si = s[ev, i]
        qi = int(si)
        if si >= 0.0 and si == qi and qi < nt:
            ca = ct[qi]
            sa = st[qi]
        else:
            ca = np.cos(si * p4)
            sa = np.sin(si * p4)
        u0 = r00 * v0 + r01 * v1 + r02 * v2
        u1 = r10 * v0 + r11 * v1 + r12 * v2
        u2 = r20 * v0 + r21 * v1 + r22 * v2
        cx = u0
        cy = ca * u1 - sa * u2
        cz = sa * u1 + ca * u2
        ok &= cz < 0.0
        wv = -1.0 / cz
        X = cx * wv
        Y = cy * wv
        d0 = p5 * X
        d1 = p5 * Y
        rho = d0 * d0 + d1 * d1
        w0 = wt[ev, i, 0]
        w1 = wt[ev, i, 1]
        if brown:
            f = 1.0
            g = 0.0
            if nk >= 1:
                f += k1 * rho
                g += k1 * 2
            if nk >= 2:
                rho2 = rho * rho
                f += k2 * rho2
                g += k2 * 4 * rho
                rows[8, ii] = d0 * (w0 * rho2)
                rows[8, n + ii] = d1 * (w1 * rho2)
            if nk >= 1:
                rows[7, ii] = d0 * (w0 * rho)
                rows[7, n + ii] = d1 * (w1 * rho)
        else:
            r = np.sqrt(rho) if odd else 0.0
            f = 1.0
            g = 0.0
            for j in range(nk):
                ej = powers[j]
                f += pe[7 + j] * _rpow(r, rho, ej)
                g += pe[7 + j] * ej * _rpow(r, rho, ej - 2)
            for j in range(nk):
                ri = _rpow(r, rho, powers[j])
                rows[7 + j, ii] = d0 * (w0 * ri)
                rows[7 + j, n + ii] = d1 * (w1 * ri)
        fa = f + g * d0 * d0
        fb = g * d0 * d1
        fc = f + g * d1 * d1
        a00 = w0 * fa  # whitened A = f I + g d d^T, x row then y row
        a01 = w0 * fb
        b00 = w1 * fb
        b01 = w1 * fc
        # p1, p2, p3: dc/dp_k = B5 (dR0/dp_k) v
        e0 = q00 * v0 + q01 * v1 + q02 * v2
        e1 = q10 * v0 + q11 * v1 + q12 * v2
        e2 = q20 * v0 + q21 * v1 + q22 * v2
        dcy = ca * e1 - sa * e2
        dcz = sa * e1 + ca * e2
        dx = p5 * (wv * (e0 + X * dcz))
        dy = p5 * (wv * (dcy + Y * dcz))
        rows[0, ii] = a00 * dx + a01 * dy
        rows[0, n + ii] = b00 * dx + b01 * dy
        e0 = t00 * v0 + t01 * v1 + t02 * v2
        e1 = t10 * v0 + t11 * v1 + t12 * v2
        e2 = t20 * v0 + t21 * v1 + t22 * v2
        dcy = ca * e1 - sa * e2
        dcz = sa * e1 + ca * e2
        dx = p5 * (wv * (e0 + X * dcz))
        dy = p5 * (wv * (dcy + Y * dcz))
        rows[1, ii] = a00 * dx + a01 * dy
        rows[1, n + ii] = b00 * dx + b01 * dy
        e0 = h00 * v0 + h01 * v1 + h02 * v2
        e1 = h10 * v0 + h11 * v1 + h12 * v2
        e2 = h20 * v0 + h21 * v1 + h22 * v2
        dcy = ca * e1 - sa * e2
        dcz = sa * e1 + ca * e2
        dx = p5 * (wv * (e0 + X * dcz))
        dy = p5 * (wv * (dcy + Y * dcz))
        rows[2, ii] = a00 * dx + a01 * dy
        rows[2, n + ii] = b00 * dx + b01 * dy
        # p4: dc/dp4 = s (0, -c_z, c_y)
        dx = p5 * (wv * (X * (si * cy)))
        dy = p5 * (wv * (-(si * cz) + Y * (si * cy)))
        rows[3, ii] = a00 * dx + a01 * dy
        rows[3, n + ii] = b00 * dx + b01 * dy
        rows[4, ii] = a00 * X + a01 * Y
        rows[4, n + ii] = b00 * X + b01 * Y
        rows[5, ii] = w0
        rows[5, n + ii] = 0.0
        rows[6, ii] = 0.0
        rows[6, n + ii] = w1
        if want_r:
            rows[npar, ii] = w0 * (z[ez, i, 0] - (p6 + d0 * f))
            rows[npar, n + ii] = w1 * (z[ez, i, 1] - (p7 + d1 * f + off[ev, i]))
    if ok:
        _gram(rows, 2 * n, npar, want_r, info, grad)
    return ok


@numba.njit(**_JIT)
def _table_size(s):  # pragma: no cover - compiled
    """Entries of the ``cos, sin (s p4)`` tables: ``max(s) + 1`` for integer subframes."""
    smax = 0.0
    for e in range(s.shape[0]):
        for i in range(s.shape[1]):
            smax = max(smax, s[e, i])
    return int(smax) + 1 if smax < 1e6 else 0


@numba.njit(**_JIT)
def _stack(v, s, off, b1, wt, z, p, powers, want_r, info, grad):  # pragma: no cover - compiled
    """Normal equations of a stack of problems (see :func:`normal_stack`); returns 0, or
    1 + the first problem with a row behind the camera."""
    npb = p.shape[0]
    n = v.shape[1]
    npar = p.shape[1]
    rot = np.empty((3, 3))
    drot = np.empty((3, 3, 3))
    d2rot = np.empty((3, 3, 3, 3))
    work = np.empty((11, 3, 3))
    rows = np.empty((npar + 1, 2 * n))
    nt = _table_size(s)
    ct = np.empty(nt)
    st = np.empty(nt)
    for e in range(npb):
        ev = e if v.shape[0] > 1 else 0
        eb = e if b1.shape[0] > 1 else 0
        ez = e if want_r else 0
        if not _swath_normal(v, s, off, b1[eb], wt, z, ev, ez, 0, n, p[e], powers, want_r, rows,
                             ct, st, rot, drot, d2rot, work, info[e], grad[e]):
            return e + 1
    return 0


#: :func:`gauss_newton_fit` outcome codes
GN_OK, GN_BEHIND, GN_NO_INFORMATION, GN_SINGULAR = range(4)


@numba.njit(**_JIT)
def _invert(a, out, work):  # pragma: no cover - compiled
    """``out = a^-1`` by Gauss-Jordan elimination with partial pivoting (``work`` (n, n));
    False if a pivot is exactly zero (``numpy.linalg.inv``'s singular case)."""
    n = a.shape[0]
    for i in range(n):
        for j in range(n):
            work[i, j] = a[i, j]
            out[i, j] = 1.0 if i == j else 0.0
    for c in range(n):
        piv = c
        best = abs(work[c, c])
        for i in range(c + 1, n):
            if abs(work[i, c]) > best:
                best = abs(work[i, c])
                piv = i
        if best == 0.0:
            return False
        if piv != c:
            for j in range(n):
                t = work[c, j]
                work[c, j] = work[piv, j]
                work[piv, j] = t
                t = out[c, j]
                out[c, j] = out[piv, j]
                out[piv, j] = t
        inv = 1.0 / work[c, c]
        for j in range(n):
            work[c, j] *= inv
            out[c, j] *= inv
        for i in range(n):
            if i != c:
                fac = work[i, c]
                if fac != 0.0:
                    for j in range(n):
                        work[i, j] -= fac * work[c, j]
                        out[i, j] -= fac * out[c, j]
    return True


@numba.njit(**_JIT)
def _gn(v, s, off, b1, wt, z, starts, fit, truth, fix_idx, fix_val, free_g, free_f, powers,
        lam, g0, has_prior, max_iter, tol, g, f, nmat, status):  # pragma: no cover - compiled
    """The Gauss-Newton update of alignest.simulation.junocam.JunoCamEngine._solve,
    compiled (see :func:`gauss_newton_fit`)."""
    E = z.shape[0]
    ng = free_g.shape[0]
    nf = free_f.shape[0]
    nfit = fit.shape[0]
    n = ng + nf * nfit
    npar = truth.shape[1]
    ncol = ng + nf
    nmax = 0
    for k in range(starts.shape[0] - 1):
        nmax = max(nmax, starts[k + 1] - starts[k])
    rot = np.empty((3, 3))
    drot = np.empty((3, 3, 3))
    d2rot = np.empty((3, 3, 3, 3))
    work = np.empty((11, 3, 3))
    rows = np.empty((npar + 1, 2 * nmax))
    nt = _table_size(s)
    ct = np.empty(nt)
    st = np.empty(nt)
    nk_ = np.empty((npar, npar))
    bk = np.empty(npar)
    pe = np.empty(npar)
    cols = np.empty(ncol, dtype=np.int64)
    for j in range(ng):
        cols[j] = free_g[j]
    for j in range(nf):
        cols[ng + j] = free_f[j]
    b = np.empty((E, n))
    d = np.empty((E, n))
    inv = np.empty((E, n, n))
    ns = np.empty((n, n))
    scratch = np.empty((n, n))
    step = np.empty(n)
    active = np.ones(E, dtype=np.bool_)
    prev = np.full(E, np.inf)
    size = np.empty(E)
    its = 0
    status[0] = GN_OK
    for it in range(1, max_iter + 2):
        for e in range(E):
            ev = e if v.shape[0] > 1 else 0
            for i in range(n):
                b[e, i] = 0.0
                for m in range(n):
                    nmat[e, i, m] = 0.0
            for j in range(nfit):
                k = fit[j]
                for a in range(npar):
                    pe[a] = truth[k, a]
                for a in range(fix_idx.shape[0]):
                    pe[fix_idx[a]] = fix_val[a]
                for a in range(ng):
                    pe[free_g[a]] = g[e, a]
                for a in range(nf):
                    pe[free_f[a]] = f[e, k, a]
                if not _swath_normal(v, s, off, b1[ev, k], wt, z, ev, e, starts[k],
                                     starts[k + 1], pe, powers, True, rows, ct, st, rot, drot,
                                     d2rot, work, nk_, bk):
                    status[0] = GN_BEHIND
                    return
                for a in range(ncol):
                    ia = a if a < ng else ng + j * nf + (a - ng)
                    b[e, ia] += bk[cols[a]]
                    for c in range(ncol):
                        ic = c if c < ng else ng + j * nf + (c - ng)
                        nmat[e, ia, ic] += nk_[cols[a], cols[c]]
            if has_prior and ng:
                for a in range(ng):
                    t = 0.0
                    for c in range(ng):
                        nmat[e, a, c] += lam[e, a, c]
                        t += lam[e, a, c] * (g0[e, c] - g[e, c])
                    b[e, a] += t
        if it > max_iter:
            break
        for e in range(E):
            for i in range(n):
                d[e, i] = np.sqrt(nmat[e, i, i])
                if not d[e, i] > 0.0:
                    status[0] = GN_NO_INFORMATION
                    return
        for e in range(E):
            for i in range(n):
                for m in range(n):
                    ns[i, m] = nmat[e, i, m] / (d[e, i] * d[e, m])
            if not _invert(ns, inv[e], scratch):
                status[0] = GN_SINGULAR
                return
        n_active = 0
        for e in range(E):
            big = 0.0
            for i in range(n):
                t = 0.0
                for m in range(n):
                    t += inv[e, i, m] * (b[e, m] / d[e, m])
                step[i] = t / d[e, i]
                sig = np.sqrt(abs(inv[e, i, i])) / d[e, i]
                q = abs(step[i]) / sig
                if q > big or q != q:
                    big = q if big == big else big
            size[e] = big
            if active[e]:
                n_active += 1
            else:
                for i in range(n):
                    step[i] = 0.0
            for a in range(ng):
                g[e, a] += step[a]
            for j in range(nfit):
                k = fit[j]
                for a in range(nf):
                    f[e, k, a] += step[ng + j * nf + a]
        its += n_active
        any_active = False
        for e in range(E):
            done = (size[e] < tol) or ((size[e] < 1e-6) and (size[e] > 0.5 * prev[e]))
            if active[e]:
                prev[e] = size[e]
            active[e] = active[e] and not done
            any_active |= active[e]
        if not any_active:
            break
    nc = 0
    for e in range(E):
        nc += active[e]
    status[1] = its
    status[2] = nc


# ------------------------------------------------------------------------ wrappers
def _c(a, dtype=float) -> np.ndarray:
    """``a`` as a C-contiguous, writeable array of ``dtype`` (one compiled variant per kernel)."""
    a = np.ascontiguousarray(a, dtype=dtype)
    return a if a.flags.writeable else a.copy()


def _finite(a: np.ndarray, name: str) -> np.ndarray:
    if not np.all(np.isfinite(a)):
        from ..errors import InputError

        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
        raise InputError(f"{name} contains non-finite values; first at index {bad}: "
                         f"{a[bad]!r}")
    return a


def _rows_args(x, p, s, off, b1, bidx, powers):
    """The row arrays of the kernels converted (C-contiguous, float64 / int64) and checked:
    finite, consistent shapes."""
    x, p, s, off, b1 = (_finite(_c(a), name) for a, name in
                        ((x, "directions"), (p, "parameters"), (s, "subframe"),
                         (off, "swath offset"), (b1, "B1")))
    bidx, powers = _c(bidx, np.int64), _c(powers, np.int64)
    n = x.shape[0] if x.ndim == 2 else -1
    if n > 0 and not (bidx.shape == (n,) and bidx.min() >= 0 and bidx.max() < b1.shape[0]):
        raise ValueError(f"B1 index {bidx.shape} must pick one of {b1.shape[0]} maps per row")
    if powers.size and powers.min() < 1:
        raise ValueError(f"distortion powers must be >= 1, got {powers.tolist()}")
    _check_rows(x, p, s, off, b1, bidx, powers)
    return x, p, s, off, b1, bidx, powers


def _check_rows(x, p, s, off, b1, bidx, powers) -> None:
    """Shapes and dtypes the compiled loops rely on (they do not check bounds)."""
    n = x.shape[0] if x.ndim == 2 else -1
    npar = 7 + powers.shape[0] if powers.ndim == 1 else -1
    ok = (x.ndim == 2 and x.shape[1] == 3 and p.ndim == 2 and p.shape[1] == npar
          and p.shape[0] in (1, n) and s.shape == (n,) and off.shape == (n,)
          and b1.ndim == 3 and b1.shape[1:] == (3, 3) and bidx.shape == (n,)
          and x.dtype == p.dtype == s.dtype == off.dtype == b1.dtype == np.float64
          and bidx.dtype == powers.dtype == np.int64
          and x.flags.c_contiguous and p.flags.c_contiguous and s.flags.c_contiguous
          and off.flags.c_contiguous and b1.flags.c_contiguous and bidx.flags.c_contiguous
          and powers.flags.c_contiguous)
    if not ok:
        raise ValueError(f"JunoCam kernel arguments of inconsistent shapes or layouts: "
                         f"directions {x.shape}, parameters {p.shape}, subframes {s.shape}, "
                         f"offsets {off.shape}, B1 {b1.shape}, B1 index {bidx.shape}, powers "
                         f"{powers.shape}")


def evaluate_rows(x, p, s, off, b1, bidx, powers, *, jacobians: bool = True,
                  input_jacobian: bool = True, second: bool = False,
                  checked: bool = False) -> dict:
    """The JunoCam chain on every row, with its derivatives (module docstring).

    Parameters
    ----------
    x : ndarray, shape (n, 3)
        J2000 directions.
    p : ndarray, shape (1 or n, 7 + n_k)
        ``p1 .. p7`` and the distortion coefficients, one vector or one per row.
    s : ndarray, shape (n,)
        Subframe of every row (a float holding an integer).
    off : ndarray, shape (n,)
        Swath-y offset of every row, px (``L s - readout + (1 - w) / 2``).
    b1 : ndarray, shape (n_b, 3, 3)
        Initial maps ``B1`` (eq 50); ``bidx`` (n,) int picks each row's.
    powers : ndarray of int, shape (n_k,)
        The powers ``i >= 1`` of the distortion coefficients (``(2, 4)`` for K1, K2).
    jacobians, input_jacobian, second : bool
        ``dy_dp`` (and with ``input_jacobian`` ``dy_dx``); ``second``: everything,
        the three second-derivative blocks included.
    checked : bool
        The caller guarantees finite values, C-contiguous float64 (int64 for
        ``bidx``, ``powers``) arrays and ``bidx`` in range (a model whose per-row
        arrays were checked when it was built); only the shapes are checked.

    Returns
    -------
    dict
        ``y`` (n, 2), ``valid`` (n,) bool, and as asked ``dy_dp`` (n, 2, n_p),
        ``dy_dx`` (n, 2, 3), ``d2y_dx2`` (n, 2, 3, 3), ``d2y_dxdp`` (n, 2, 3, n_p),
        ``d2y_dp2`` (n, 2, n_p, n_p); ``bad``: the number of invalid rows (``c_z >= 0``,
        filled with NaN).
    """
    if checked:
        _check_rows(x, p, s, off, b1, bidx, powers)
    else:
        x, p, s, off, b1, bidx, powers = _rows_args(x, p, s, off, b1, bidx, powers)
    n, npar = x.shape[0], p.shape[1]
    y = np.empty((n, 2))
    valid = np.empty(n, dtype=np.bool_)
    out = {"y": y, "valid": valid}
    if second:
        jx, jp = np.empty((n, 2, 3)), np.empty((n, 2, npar))
        hxx, hxp, hpp = (np.empty((n, 2, 3, 3)), np.empty((n, 2, 3, npar)),
                         np.empty((n, 2, npar, npar)))
        bad = _second(x, p, s, off, b1, bidx, powers, y, jx, jp, hxx, hxp, hpp, valid)
        out.update(dy_dx=jx, dy_dp=jp, d2y_dx2=hxx, d2y_dxdp=hxp, d2y_dp2=hpp)
    else:
        want_jx = jacobians and input_jacobian
        jp = np.empty((n, 2, npar)) if jacobians else _EMPTY3
        jx = np.empty((n, 2, 3)) if want_jx else _EMPTY3
        bad = _first(x, p, s, off, b1, bidx, powers, jacobians, want_jx, y, jp, jx, valid)
        if jacobians:
            out["dy_dp"] = jp
        if want_jx:
            out["dy_dx"] = jx
    out["bad"] = int(bad)
    return out


_EMPTY3 = np.empty((0, 2, 0))



def _iteration_limit(max_iterations) -> int:
    """``max_iterations`` as the compiled loops' int64: an integer >= 0 (a bool, a float
    or a negative number is refused naming the argument); limits beyond int64 are the
    same as no limit and are capped."""
    if isinstance(max_iterations, bool | np.bool_) or not isinstance(max_iterations,
                                                                      int | np.integer) \
            or max_iterations < 0:
        raise ValueError(f"max_iterations must be an integer >= 0, got {max_iterations!r}")
    return int(min(int(max_iterations), _MAX_ITERATIONS_CAP))


def levenberg_marquardt(x, z, wt, s, off, b1, powers, tmap, offset, g0, *,
                        max_iterations: int, step_tolerance: float, cost_tolerance: float,
                        checked: bool = False):
    """Levenberg-Marquardt on the free parameters ``g`` (``full = tmap g + offset``).

    The loop of :func:`alignest.estimation._iterate.iterate` for
    ``method="levenberg-marquardt"`` (Marquardt scaling ``diag(N)``, Nielsen's
    damping update; the step, predicted decrease and cost-change tests in that
    order), compiled whole, with the constants of
    :func:`~alignest.estimation._iterate.lm_constants` (initial damping, its bound,
    gain-ratio threshold, Nielsen's factors, rounding floor) read at each call.

    Parameters
    ----------
    x, s, off, powers
        The rows, as in :func:`evaluate_rows`.
    b1 : ndarray, shape (3, 3)
        The map ``B1`` of every row (one swath).
    z, wt : ndarray, shape (n, 2)
        Measurements (px) and whitening ``1 / sigma`` (px^-1).
    tmap : ndarray, shape (n_p, n_free)
    offset : ndarray, shape (n_p,)
        The layout's affine map from the free to the full parameters.
    g0 : ndarray, shape (n_free,)
        Start.
    max_iterations : int
        As :func:`alignest.estimation.batch.solve_batch`: an integer >= 0
        (``ValueError`` naming it otherwise); nothing is sized by it (the cost
        history grows with the accepted steps) and limits beyond int64 are capped.
    step_tolerance, cost_tolerance : float
        As :func:`alignest.estimation.batch.solve_batch`.
    checked : bool
        The caller guarantees finite C-contiguous float64 / int64 arrays (a
        MeasurementProblem's arrays and a model's configuration); only the shapes are
        checked.

    Returns
    -------
    dict
        ``g`` (n_free,) the estimate, ``N`` (n_free, n_free) its information matrix,
        ``N0`` the information matrix at the start, ``r`` (n, 2) the whitened
        residuals there, ``history`` the accepted costs, ``g_trial`` the last
        rejected trial point, and the scalars ``code`` (the ``LM_*`` outcome),
        ``iterations``, ``evaluations``, ``step_sigma``, ``pred0``, ``pred``,
        ``last_rel``, ``mu``, ``cost``, ``minor`` (with ``LM_NOT_PD``),
        ``trial_bad`` (the last trial was undefined) and ``scaled_ratio``: the smallest
        over the largest eigenvalue of the column-scaled ``N0`` (-1 if a diagonal
        entry is not positive; Jacobi rotations, accurate to a few eps).
    """
    npar = 7 + np.shape(powers)[0]
    n = np.shape(x)[0]
    if checked:
        for a in (x, s, off, b1, z, wt, tmap, offset, g0):
            if a.dtype != np.float64 or not a.flags.c_contiguous:
                raise ValueError("levenberg_marquardt: checked arrays must be C-contiguous "
                                 "float64")
        if powers.dtype != np.int64 or x.shape != (n, 3) or s.shape != (n,) \
                or off.shape != (n,) or b1.shape != (3, 3):
            raise ValueError(f"levenberg_marquardt: directions {x.shape}, subframes {s.shape}, "
                             f"offsets {off.shape}, B1 {b1.shape} do not fit")
    else:
        x, _, s, off, b1, _, powers = _rows_args(x, np.zeros((1, npar)), s, off,
                                                 np.reshape(b1, (1, 3, 3)),
                                                 np.zeros(n, dtype=np.int64), powers)
        b1 = b1[0]
        z, wt = _finite(_c(z), "measurements"), _finite(_c(wt), "whitening")
        tmap, offset, g0 = (_finite(_c(a), name) for a, name in
                            ((tmap, "layout map"), (offset, "layout offset"), (g0, "start")))
    ng = g0.shape[0] if g0.ndim == 1 else -1
    if z.shape != (n, 2) or wt.shape != (n, 2) or tmap.shape != (npar, ng) \
            or offset.shape != (npar,) or ng < 1:
        raise ValueError(f"levenberg_marquardt: measurements {z.shape}, whitening "
                         f"{wt.shape}, layout map {tmap.shape}, offset {offset.shape} and "
                         f"start {g0.shape} do not fit {n} rows of {npar} parameters")
    max_iterations = _iteration_limit(max_iterations)
    g_out, n_out, n_init, r = np.empty(ng), np.empty((ng, ng)), np.empty((ng, ng)), \
        np.empty((n, 2))
    g_trial = np.full(ng, np.nan)
    info = np.empty(_INFO_SIZE)
    history = _lm(x[None], z[None], wt[None], s[None], off[None], b1, powers, tmap, offset, g0,
                  max_iterations, float(step_tolerance), float(cost_tolerance),
                  np.array(_iterate.lm_constants()), _HISTORY_START, g_out, n_out, n_init, r,
                  g_trial, info)
    nh = 0 if not np.isfinite(info[9]) else int(info[9])
    keys = ("code", "iterations", "evaluations", "step_sigma", "pred0", "pred", "last_rel",
            "mu", "cost", None, "minor", "trial_bad", "scaled_ratio")
    out = {k: float(v) for k, v in zip(keys, info, strict=True) if k is not None}
    for k in ("code", "iterations", "evaluations"):
        out[k] = int(out[k]) if np.isfinite(out[k]) else -1
    out.update(g=g_out, N=n_out, N0=n_init, r=r, history=history[:nh].tolist(),
               g_trial=g_trial)
    return out


def normal_stack(v, s, off, b1, w, p, powers, z=None):
    """Whitened normal equations of a stack of problems, in the full parameters.

    Problem ``e`` has the rows ``v[e]`` with subframes ``s[e]``, offsets ``off[e]``,
    map ``b1[e]``, whitening ``w[e]`` (``1 / sigma`` per row, both axes; 0 drops a
    padding row) and measurements ``z[e]``; a leading axis of length 1 is shared by
    every problem.

    Parameters
    ----------
    v : ndarray, shape (E|1, n, 3)
    s, off, w : ndarray, shape (E|1, n)
    b1 : ndarray, shape (E|1, 3, 3)
    p : ndarray, shape (E, n_p)
        Parameters of every problem.
    powers : ndarray of int, shape (n_k,)
    z : ndarray, shape (E, n, 2), optional
        Measurements; without them only ``J^T J`` is formed.

    Returns
    -------
    info : ndarray, shape (E, n_p, n_p)
    grad : ndarray, shape (E, n_p) or None

    Raises
    ------
    InputError
        A row of a problem maps behind the camera (``c_z >= 0``).
    """
    v, s, off, b1, w, p = (_finite(_c(a), name) for a, name in
                           ((v, "directions"), (s, "subframe"), (off, "swath offset"),
                            (b1, "B1"), (w, "whitening"), (p, "parameters")))
    powers = _c(powers, np.int64)
    want_r = z is not None
    zz = _finite(_c(z), "measurements") if want_r else np.empty((1, 1, 2))
    E = p.shape[0] if p.ndim == 2 else -1
    n = v.shape[1] if v.ndim == 3 else -1

    def lead_ok(a, tail):
        return a.shape[1:] == tail and a.shape[0] in (1, E)

    ok = (E >= 1 and p.shape[1] == 7 + powers.shape[0] and v.ndim == 3
          and lead_ok(v, (n, 3)) and lead_ok(s, (n,)) and lead_ok(off, (n,))
          and lead_ok(w, (n,)) and b1.ndim == 3 and lead_ok(b1, (3, 3))
          and (not want_r or zz.shape == (E, n, 2))
          and (powers.size == 0 or powers.min() >= 1))
    if not ok:
        raise ValueError(f"normal_stack: directions {v.shape}, subframes {s.shape}, offsets "
                         f"{off.shape}, B1 {b1.shape}, whitening {w.shape}, parameters "
                         f"{p.shape}, measurements {None if z is None else zz.shape} and "
                         f"powers {powers.tolist()} do not fit")
    npar = p.shape[1]
    info, grad = np.empty((E, npar, npar)), np.empty((E, npar))
    wt = np.ascontiguousarray(np.repeat(w[..., None], 2, axis=-1))
    bad = _stack(v, s, off, b1, wt, zz, p, powers, want_r, info, grad)
    if bad:
        from ..errors import BehindSensorError

        raise BehindSensorError(f"problem {bad - 1} of the stack: a star maps behind the "
                                "camera (c_z >= 0, eq 78)")
    return info, (grad if want_r else None)


def gauss_newton_fit(v, s, off, b1, w, z, starts, fit, truth, fixed, free_g, free_f, powers,
                     g, f, *, prior=None, max_iterations: int, tolerance: float):
    """The Gauss-Newton update of the JunoCam Monte Carlo engine, compiled
    (:meth:`alignest.simulation.junocam.JunoCamEngine._solve` with the same steps, tests
    and outputs): for every experiment, the intrinsics ``g`` and the frame parameters
    of the swaths ``fit`` from the normal equations of their rows (:func:`_swath_normal`),
    iterated until the largest step is below ``tolerance`` sigma (or at the rounding
    floor) for every experiment, or ``max_iterations``.

    Parameters
    ----------
    v : ndarray, shape (E|1, n_rows, 3)
        Every swath's rows, concatenated (swath ``k``: rows ``starts[k] .. starts[k+1]``).
    s, off, w : ndarray, shape (E|1, n_rows)
        Subframes, swath-y offsets (px), whitening (1/px; 0 for padding).
    b1 : ndarray, shape (E|1, K, 3, 3)
        Every swath's ``B1``.
    z : ndarray, shape (E, n_rows, 2)
        Measurements, px.
    starts : ndarray of int, shape (K + 1,)
    fit : ndarray of int
        The swaths of this fit, in block order.
    truth : ndarray, shape (K, n_p)
        Every swath's parameters before the fixed and free values are put in.
    fixed : sequence of (index, value)
        Parameters held fixed.
    free_g, free_f : ndarray of int
        Free intrinsics and free per-swath parameters (indices into ``p1 .. K2``).
    powers : ndarray of int
    g : ndarray, shape (E, ng)
    f : ndarray, shape (E, K, nf)
        Start values, updated in place.
    prior : (ndarray (E, ng, ng), ndarray (E, ng)), optional
        ``(Lambda, g0)``: adds ``(g - g0)^T Lambda (g - g0)``.
    max_iterations : int
    tolerance : float

    Returns
    -------
    its : int
        Iterations summed over experiments.
    not_converged : int
    N : ndarray, shape (E, n, n)
        The information matrix of the last linearisation (prior included).
    code : int
        ``GN_OK``, or ``GN_BEHIND`` / ``GN_NO_INFORMATION`` / ``GN_SINGULAR`` (the
        caller raises).
    """
    c = _c
    v, s, off, b1, w, z, truth = (_finite(c(a), name) for a, name in
                                  ((v, "directions"), (s, "subframe"), (off, "swath offset"),
                                   (b1, "B1"), (w, "whitening"), (z, "measurements"),
                                   (truth, "parameters")))
    starts, fit, free_g, free_f, powers = (c(a, np.int64) for a in
                                           (starts, fit, free_g, free_f, powers))
    fix_idx = np.array([i for i, _ in fixed], dtype=np.int64)
    fix_val = _finite(np.array([x for _, x in fixed], dtype=float), "fixed values")
    if g.dtype != np.float64 or f.dtype != np.float64 or not g.flags.c_contiguous \
            or not f.flags.c_contiguous:
        raise ValueError("gauss_newton_fit: g and f must be C-contiguous float64 (updated in "
                         "place)")
    _finite(g, "start values g")
    _finite(f, "start values f")
    E, K = z.shape[0], starts.shape[0] - 1
    nrow = v.shape[1] if v.ndim == 3 else -1
    npar = truth.shape[1] if truth.ndim == 2 else -1
    ng, nf = free_g.shape[0], free_f.shape[0]
    eg = v.shape[0] if v.ndim == 3 else -1
    if prior is None:
        lam, g0, has_prior = np.zeros((E, ng, ng)), np.zeros((E, ng)), False
    else:
        lam, g0 = _finite(c(prior[0]), "prior information"), _finite(c(prior[1]), "prior mean")
        has_prior = True
    ok = (v.ndim == 3 and v.shape[2] == 3 and eg in (1, E) and s.shape == (eg, nrow)
          and off.shape == (eg, nrow) and w.shape == (eg, nrow) and b1.shape == (eg, K, 3, 3)
          and z.shape == (E, nrow, 2) and truth.shape == (K, 7 + powers.shape[0])
          and starts[0] == 0 and starts[-1] == nrow and np.all(np.diff(starts) >= 0)
          and fit.ndim == 1 and np.all((fit >= 0) & (fit < K))
          and np.all((free_g >= 0) & (free_g < npar)) and np.all((free_f >= 0) & (free_f < npar))
          and np.all((fix_idx >= 0) & (fix_idx < npar))
          and g.shape == (E, ng) and f.shape == (E, K, nf) and lam.shape == (E, ng, ng)
          and g0.shape == (E, ng) and (powers.size == 0 or powers.min() >= 1))
    if not ok:
        raise ValueError(f"gauss_newton_fit: inconsistent shapes: directions {v.shape}, "
                         f"subframes {s.shape}, offsets {off.shape}, whitening {w.shape}, B1 "
                         f"{b1.shape}, measurements {z.shape}, swath starts {starts.tolist()}, "
                         f"fit {fit.tolist()}, parameters {truth.shape}, g {g.shape}, f "
                         f"{f.shape}")
    n = ng + nf * fit.shape[0]
    nmat = np.empty((E, n, n))
    status = np.zeros(3, dtype=np.int64)
    wt = np.ascontiguousarray(np.repeat(w[..., None], 2, axis=-1))
    _gn(v, s, off, b1, wt, z, starts, fit, truth, fix_idx, fix_val, free_g, free_f, powers, lam,
        g0, has_prior, _iteration_limit(max_iterations), float(tolerance), g, f, nmat, status)
    return int(status[1]), int(status[2]), nmat, int(status[0])


#: the kernel groups :func:`warm_up` loads
GROUPS = ("model", "fit", "monte-carlo")
_WARM: set[str] = set()


def warm_up(*groups: str) -> None:
    """Load (or, on a machine's first run, compile) the kernels of ``groups`` in this
    process: ``"model"`` (:func:`evaluate_rows`, all variants), ``"fit"``
    (:func:`levenberg_marquardt`), ``"monte-carlo"`` (:func:`normal_stack`,
    :func:`gauss_newton_fit`); all of them by default.

    The Monte Carlo engine loads its group when it is built, so that a process pool
    forked afterwards inherits the compiled code instead of loading it in every
    worker. Elsewhere each kernel is loaded when first called."""
    groups = groups or GROUPS
    unknown = set(groups) - set(GROUPS)
    if unknown:
        raise ValueError(f"unknown kernel group(s) {sorted(unknown)}; groups: {list(GROUPS)}")
    x = np.array([[0.0, 0.0, -1.0]])
    b1 = np.eye(3)[None]
    zero = np.zeros(1)
    idx = np.zeros(1, dtype=np.int64)
    powers = np.array([2, 4], dtype=np.int64)
    p = np.array([[0.0, 0.0, 0.0, 0.0, 1000.0, 800.0, 600.0, 0.0, 0.0]])
    if "model" in groups and "model" not in _WARM:
        for kw in ({"jacobians": False}, {"input_jacobian": False}, {}, {"second": True}):
            evaluate_rows(x, p, zero, zero, b1, idx, powers, **kw)
        _WARM.add("model")
    if "fit" in groups and "fit" not in _WARM:
        tmap = np.eye(9)[:, :8]
        levenberg_marquardt(x, np.zeros((1, 2)), np.ones((1, 2)), zero, zero, b1[0], powers,
                            tmap, p[0] - tmap @ p[0, :8], p[0, :8], max_iterations=0,
                            step_tolerance=1e-6, cost_tolerance=1e-10)
        _WARM.add("fit")
    if "monte-carlo" in groups and "monte-carlo" not in _WARM:
        normal_stack(x[None], zero[None], zero[None], b1, np.ones((1, 1)), p, powers,
                     z=np.zeros((1, 1, 2)))
        normal_stack(x[None], zero[None], zero[None], b1, np.ones((1, 1)), p, powers)
        g, f = np.array([[1000.0]]), np.zeros((1, 1, 0))
        gauss_newton_fit(x[None], zero[None], zero[None], b1[None], np.ones((1, 1)),
                         np.zeros((1, 1, 2)), np.array([0, 1]), np.array([0]), p, [(7, 0.0)],
                         np.array([4]), np.zeros(0, dtype=np.int64), powers, g, f,
                         prior=(np.ones((1, 1, 1)), g.copy()), max_iterations=0,
                         tolerance=1e-6)
        _WARM.add("monte-carlo")
