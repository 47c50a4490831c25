"""Derivative checks for transforms and chains (public, like Ceres's gradient checker).

:func:`check_jacobian` compares a transform's analytic Jacobians (and, optionally,
second derivatives) with central differences refined by Richardson
extrapolation, block by block, and reports the largest relative error of each
block. :func:`assert_jacobian` raises ``AssertionError`` when any block exceeds
the tolerance.

The relative error of a block ``A`` against its numerical estimate ``N`` is
``max|A - N| / max(max|N|, floor)``: errors are measured against the size of
the block, so that structurally zero entries do not divide by zero. For the
second-derivative blocks the floor is at least ``1e-5`` times the size of the
first-derivative block they are differenced from: the differences of analytic
Jacobians carry a rounding error of about ``eps |J| / h`` (``~1e-12 |J|``), so a
second-derivative block that is essentially zero (a rotation near the identity at
the centre of the field) is checked to ``rtol * 1e-5 |J|`` absolute, ``1e-11 |J|`` at
the default tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["JacobianCheck", "check_jacobian", "assert_jacobian", "numerical_jacobian"]


def _steps(v: np.ndarray, step) -> np.ndarray:
    if step is not None:
        return np.broadcast_to(np.asarray(step, dtype=float), v.shape[-1:]).copy()
    scale = np.max(np.abs(v.reshape(-1, v.shape[-1])), axis=0) if v.size else np.zeros(0)
    return 1e-4 * np.maximum(scale, 1.0)


def numerical_jacobian(fun, v: np.ndarray, step=None) -> np.ndarray:
    """Central-difference Jacobian of ``fun`` at ``v`` along the last axis of ``v``.

    Richardson-extrapolated (steps h and h/2), error O(h^4).

    Parameters
    ----------
    fun : callable
        ``fun(v) -> ndarray`` of shape ``(..., *out_shape)``, broadcasting over the
        leading axes of ``v``.
    v : ndarray, shape (..., n)
    step : float or array_like of shape (n,), optional
        Base step per component (default ``1e-4 * max(1, |v_i|)``).

    Returns
    -------
    ndarray, shape ``(..., *out_shape, n)``
    """
    v = np.asarray(v, dtype=float)
    h = _steps(v, step)
    cols = []
    for i in range(v.shape[-1]):
        def diff(hh, i=i):
            e = np.zeros(v.shape[-1])
            e[i] = hh
            return (np.asarray(fun(v + e)) - np.asarray(fun(v - e))) / (2.0 * hh)

        d1, d2 = diff(h[i]), diff(h[i] / 2.0)
        cols.append((4.0 * d2 - d1) / 3.0)
    if not cols:
        out = np.asarray(fun(v))
        return np.zeros(out.shape + (0,))
    return np.stack(cols, axis=-1)


@dataclass(frozen=True)
class JacobianCheck:
    """Result of :func:`check_jacobian`.

    Attributes
    ----------
    errors : dict of str to float
        Largest relative error per block (``dy_dx``, ``dy_dp``, and with
        ``second=True`` ``d2y_dx2``, ``d2y_dxdp``, ``d2y_dp2``).
    worst : float
        Largest of ``errors``.
    rtol : float
        Tolerance the check was run with.
    """

    errors: dict
    worst: float
    rtol: float

    @property
    def ok(self) -> bool:
        return self.worst <= self.rtol


def _rel(a: np.ndarray, n: np.ndarray, floor: float) -> float:
    if a.size == 0:
        return 0.0
    if a.shape != n.shape:
        raise AssertionError(f"analytic block shape {a.shape} != numerical {n.shape}")
    scale = max(float(np.max(np.abs(n))), floor)
    return float(np.max(np.abs(a - n)) / scale)


def check_jacobian(
    transform,
    x,
    p=None,
    *,
    second: bool = False,
    step_x=None,
    step_p=None,
    rtol: float = 1e-6,
    floor: float = 1e-12,
) -> JacobianCheck:
    """Compare analytic derivatives of ``transform`` with central differences.

    Parameters
    ----------
    transform : Transform
        Any transform or chain.
    x : array_like, shape (..., n_in)
        Input points.
    p : array_like, shape (..., n_params), optional
        Parameter values (default zero).
    second : bool
        Also check the second derivatives (differences of the analytic first
        derivatives).
    step_x, step_p : float or array_like, optional
        Base difference steps (default ``1e-4 * max(1, |value|)`` per component).
    rtol : float
        Tolerance on the relative error of each block.
    floor : float
        Smallest block scale used in the relative error.
    """
    x = np.asarray(x, dtype=float)
    p = np.zeros(transform.n_params) if p is None else np.asarray(p, dtype=float)
    ev = transform.evaluate(x, p, second=second)
    lead = ev.y.shape[:-1]
    xb = np.broadcast_to(x, lead + x.shape[-1:]).copy()
    pb = np.broadcast_to(p, lead + p.shape[-1:]).copy()
    num_dx = numerical_jacobian(lambda xx: transform.evaluate(xx, pb, jacobians=False).y, xb,
                                step_x)
    num_dp = numerical_jacobian(lambda pp: transform.evaluate(xb, pp, jacobians=False).y, pb,
                                step_p)
    errors = {
        "dy_dx": _rel(np.broadcast_to(ev.dy_dx, num_dx.shape), num_dx, floor),
        "dy_dp": _rel(np.broadcast_to(ev.dy_dp, num_dp.shape), num_dp, floor),
    }
    if second:
        n_dxx = numerical_jacobian(lambda xx: transform.evaluate(xx, pb).dy_dx, xb, step_x)
        n_dxp = numerical_jacobian(lambda pp: transform.evaluate(xb, pp).dy_dx, pb, step_p)
        n_dpp = numerical_jacobian(lambda pp: transform.evaluate(xb, pp).dy_dp, pb, step_p)
        jx = float(np.max(np.abs(ev.dy_dx))) if np.size(ev.dy_dx) else 0.0
        jp = float(np.max(np.abs(ev.dy_dp))) if np.size(ev.dy_dp) else 0.0
        errors["d2y_dx2"] = _rel(np.broadcast_to(ev.d2y_dx2, n_dxx.shape), n_dxx,
                                 max(floor, 1e-5 * jx))
        errors["d2y_dxdp"] = _rel(np.broadcast_to(ev.d2y_dxdp, n_dxp.shape), n_dxp,
                                  max(floor, 1e-5 * min(jx, jp) if jp else 1e-5 * jx))
        errors["d2y_dp2"] = _rel(np.broadcast_to(ev.d2y_dp2, n_dpp.shape), n_dpp,
                                 max(floor, 1e-5 * jp))
    worst = max(errors.values())
    return JacobianCheck(errors=errors, worst=worst, rtol=rtol)


def assert_jacobian(transform, x, p=None, **kwargs) -> JacobianCheck:
    """:func:`check_jacobian` that raises ``AssertionError`` naming the failing blocks."""
    res = check_jacobian(transform, x, p, **kwargs)
    if not res.ok:
        bad = {k: v for k, v in res.errors.items() if v > res.rtol}
        raise AssertionError(
            f"{transform!r}: analytic derivatives differ from central differences: "
            f"{bad} (rtol {res.rtol:g})"
        )
    return res
