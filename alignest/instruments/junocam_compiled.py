"""The JunoCam camera model evaluated by compiled kernels (Eichstädt 2016, section 3).

:class:`CompiledJunoCamModel` is :class:`~alignest.instruments.junocam.JunoCamModel`
-- the chain T1-T9 of :func:`~alignest.instruments.junocam.junocam_chain` with
per-row subframes -- evaluated in one compiled pass over the rows
(:mod:`alignest.instruments._junocam_kernels`): the swath pixels, both Jacobians
and, for the Newton method, the three blocks of second derivatives (eqs 39 and
49), for the Brown-Conrady and the Taylor form alike. It has the interface the
estimators consume (a :class:`~alignest.transforms.base.Transform` with
``select_rows`` for sub-problems), so a
:class:`~alignest.estimation.problem.MeasurementProblem` takes it as it takes the
chain; :mod:`alignest.calibration.junocam_fit` also reads its per-row
configuration (:meth:`CompiledJunoCamModel.kernel_rows`) to run the whole
Levenberg-Marquardt fit compiled.

The transform chain stays the reference: the tests compare values, first and
second derivatives and valid masks with it to 1e-12 (relative to each block's
largest entry, parameters scaled to O(1) columns) on every row of the Appendix A
list and at random parameters. Rows behind the camera (``c_z >= 0``) raise the
chain's :class:`~alignest.errors.BehindSensorError` (the chain is evaluated to
name them), or with ``on_invalid="mask"`` are NaN in every block with ``valid``
False, as in the chain.

Cost (Appendix A, 76 rows; ``benchmarks/bench_junocam.py``): the chain's values
and both Jacobians take 0.7-1.4 ms, this model 20-40 us, of which the arithmetic
is a few microseconds (about 34 ns a row for the values) and the rest the argument
checks and the broadcasting here.
"""

from __future__ import annotations

import math

import numpy as np

from ..transforms._perpoint import lead_shape
from ..transforms.base import Evaluation
from .junocam import JunoCamConfig, JunoCamModel

__all__ = ["CompiledJunoCamModel", "compiled_evaluation"]

def _shared_vector(p: np.ndarray) -> np.ndarray | None:
    """``p`` as one vector (1, n_p) when every leading index holds the same one (a
    single vector, or a broadcast view with zero strides), else None."""
    if p.ndim == 1:
        return p[None]
    if p.size == p.shape[-1]:
        return p.reshape(1, -1)
    if all(st == 0 or n == 1 for st, n in zip(p.strides[:-1], p.shape[:-1], strict=True)):
        return p[(0,) * (p.ndim - 1)][None]
    return None


def _per_point(a: np.ndarray, lead: tuple, n: int) -> np.ndarray:
    """A per-point array of the model broadcast to ``lead`` and flattened (n,)."""
    if a.shape == (n,):
        return a
    if a.ndim == 0:
        return np.full(n, a[()], dtype=a.dtype)
    return np.ascontiguousarray(np.broadcast_to(a, lead)).reshape(n)


def compiled_evaluation(x, p, subframe_f, offset, b1, bidx, powers, *, jacobians: bool,
                        input_jacobian: bool, second: bool, lead_name):
    """Broadcast the arguments to one lead shape, run the kernels, shape the outputs.

    Parameters
    ----------
    x : ndarray, shape (..., 3)
        Finite directions (checked by the caller).
    p : ndarray, shape (..., n_p)
        Finite parameters (checked by the caller).
    subframe_f, offset, bidx : ndarray, shape (...)
        Per-point subframe (float64), swath-y offset (px, float64) and ``B1`` index
        (int64), checked when the model was built.
    b1 : ndarray, shape (n_b, 3, 3)
        C-contiguous float64.
    powers : ndarray of int64
    jacobians, input_jacobian, second : bool
        As :func:`~alignest.instruments._junocam_kernels.evaluate_rows`.
    lead_name : callable
        ``lead_name()`` is named in the error when the shapes do not broadcast.

    Returns
    -------
    (dict, lead) : the kernel outputs reshaped to ``lead + tail``, and the lead shape.
    """
    npar = p.shape[-1]
    sshape = subframe_f.shape
    if x.ndim == 2 and len(sshape) <= 1 and sshape in ((), x.shape[:1]) and (
            p.ndim == 1 or (p.ndim == 2 and p.shape[0] in (1, x.shape[0]))):
        lead = x.shape[:1]  # the usual case: rows, one subframe each
    else:
        lead = lead_shape(lead_name(), x.shape[:-1], p.shape[:-1], sshape)
    n = math.prod(lead)
    xf = x if x.shape == (n, 3) else np.broadcast_to(x, lead + (3,)).reshape(n, 3)
    shared = _shared_vector(p)
    pf = shared if shared is not None else np.broadcast_to(p, lead + (npar,)).reshape(n, npar)
    xf = xf if xf.flags.c_contiguous and xf.dtype == np.float64 else np.ascontiguousarray(
        xf, dtype=float)
    pf = pf if pf.flags.c_contiguous and pf.dtype == np.float64 else np.ascontiguousarray(
        pf, dtype=float)
    from . import _junocam_kernels as _k  # numba: imported when first evaluated

    out = _k.evaluate_rows(xf, pf, _per_point(subframe_f, lead, n), _per_point(offset, lead, n),
                           b1, _per_point(bidx, lead, n), powers, jacobians=jacobians,
                           input_jacobian=input_jacobian, second=second, checked=True)
    if lead != (n,):
        for key, arr in list(out.items()):
            if isinstance(arr, np.ndarray):
                out[key] = arr.reshape(lead + arr.shape[1:])
    return out, lead


def _evaluation(out: dict) -> Evaluation:
    valid = out["valid"] if out["bad"] else None
    return Evaluation(y=out["y"], dy_dx=out.get("dy_dx"), dy_dp=out.get("dy_dp"),
                      d2y_dx2=out.get("d2y_dx2"), d2y_dxdp=out.get("d2y_dxdp"),
                      d2y_dp2=out.get("d2y_dp2"), valid=valid)


class CompiledJunoCamModel(JunoCamModel):
    """:class:`~alignest.instruments.junocam.JunoCamModel` evaluated by compiled kernels.

    Parameters
    ----------
    config : JunoCamConfig, optional
    subframe : array_like of int
        Subframe ``s`` of each row (broadcasting against the leading axes of the
        input directions, as in :func:`~alignest.instruments.junocam.junocam_chain`).
    B1 : array_like, shape (3, 3), optional
        Initial linear map J2000 -> camera(subframe 0), eq 50 (default identity).

    Notes
    -----
    Same inputs, outputs, parameters and per-row configuration as
    :class:`~alignest.instruments.junocam.JunoCamModel`; every evaluation (values,
    the parameter Jacobian alone, both Jacobians, the second derivatives) is one
    pass of :mod:`alignest.instruments._junocam_kernels` over the rows. Parameters
    may be one vector for all rows or one per row.
    """

    default_name = "junocam"

    def __init__(self, config: JunoCamConfig | None = None, subframe=0, B1=None):
        super().__init__(config, subframe, B1)
        self._powers = np.array(self.config.radial().powers, dtype=np.int64)
        self._b1 = np.ascontiguousarray(self.B1[None])
        self._bidx = np.zeros(self.subframe.shape, dtype=np.int64)

    def select_rows(self, rows) -> CompiledJunoCamModel:
        """The model for the rows ``rows`` (indices into ``subframe``)."""
        rows = np.asarray(rows)
        if self.subframe.ndim == 0:
            return self
        return CompiledJunoCamModel(self.config, self.subframe[rows], self.B1)

    def with_subframe(self, subframe) -> CompiledJunoCamModel:
        """The same camera and ``B1`` with other subframes."""
        return CompiledJunoCamModel(self.config, subframe, self.B1)

    def kernel_rows(self, n_rows: int):
        """Per-row configuration of ``n_rows`` rows for the kernels:
        ``(subframe (n,), offset (n,) px, B1 (1, 3, 3), B1 index (n,), powers)``, all
        C-contiguous."""
        lead = (n_rows,)
        return (_per_point(self._subframe_f, lead, n_rows),
                _per_point(self._y_offset, lead, n_rows), self._b1,
                _per_point(self._bidx, lead, n_rows), self._powers)

    def _run(self, x, p, jacobians, input_jacobian, second, on_invalid) -> Evaluation:
        out, _ = compiled_evaluation(x, p, self._subframe_f, self._y_offset, self._b1,
                                     self._bidx, self._powers, jacobians=jacobians,
                                     input_jacobian=input_jacobian, second=second,
                                     lead_name=self.__repr__)
        if out["bad"] and on_invalid == "raise":
            # the chain names the first row behind the camera (BehindSensorError)
            return self.chain._evaluate(x, p, jacobians or second, second, on_invalid)
        return _evaluation(out)

    def _evaluate_parameter_jacobian(self, x, p, on_invalid) -> Evaluation:
        return self._run(x, p, True, False, False, on_invalid)

    def _evaluate(self, x, p, jacobians, second, on_invalid) -> Evaluation:
        return self._run(x, p, jacobians, True, second, on_invalid)

    def __repr__(self) -> str:
        return (f"CompiledJunoCamModel(params={list(self.param_names)}, "
                f"rows={self.subframe.size}, config={self.config})")
