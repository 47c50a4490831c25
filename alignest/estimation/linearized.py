"""The tangent (linearised) problem of a measurement problem at a point.

``linearized_problem(problem, g, f)`` replaces the model ``h`` by its first-order
expansion at the full parameters ``q0`` of every row,

    h_lin(q) = h(q0) + J(q0) (q - q0),

with ``J`` the model's parameter Jacobian at ``q0`` (per row; for its own frame).
Layout, measurements, noise and priors are kept, so the tangent problem is an
exactly linear least-squares problem with the same normal equations as one
Gauss-Newton step of the original at ``(g, f)``: the estimators must agree on it
to rounding (a Schur batch solution in one step, a Kalman filter in one pass).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import InputError
from ..transforms.base import Evaluation, Transform
from .problem import MeasurementProblem

__all__ = ["TangentModel", "linearized_problem"]


class TangentModel(Transform):
    """``h(q0) + J(q0) (q - q0)`` per row: the first-order expansion of a model.

    Parameters
    ----------
    y0 : ndarray, shape (n_rows, n_out)
        Model values at the expansion point.
    jac : ndarray, shape (n_rows, n_out, n_p)
        Parameter Jacobian at the expansion point.
    q0 : ndarray, shape (n_rows, n_p)
        Full parameters of every row at the expansion point.
    param_names : sequence of str
    n_in : int
        Input width (the inputs are ignored: the expansion is per row).
    """

    supports_second = True
    rows_reshapable = False
    default_name = "tangent"

    def __init__(self, y0, jac, q0, param_names, n_in: int):
        self.y0 = np.array(y0, dtype=float)
        self.jac = np.array(jac, dtype=float)
        self.q0 = np.array(q0, dtype=float)
        n, no, npar = self.jac.shape
        if self.y0.shape != (n, no) or self.q0.shape != (n, npar):
            raise InputError(f"TangentModel: y0 {self.y0.shape}, jac {self.jac.shape} and q0 "
                             f"{self.q0.shape} do not describe the same rows")
        self.n_out, self.n_in = no, int(n_in)
        self.param_names = tuple(param_names)

    def select_rows(self, rows) -> TangentModel:
        rows = np.asarray(rows)
        return TangentModel(self.y0[rows], self.jac[rows], self.q0[rows], self.param_names,
                            self.n_in)

    def _evaluate(self, x, p, jacobians, second, on_invalid) -> Evaluation:
        n = self.y0.shape[0]
        if x.shape[:-1] != (n,):
            raise InputError(f"TangentModel has {n} rows; inputs have shape {x.shape}")
        d = np.broadcast_to(p, self.q0.shape) - self.q0
        y = self.y0 + np.einsum("nop,np->no", self.jac, d)
        if not jacobians:
            return Evaluation(y=y)
        npar = len(self.param_names)
        return Evaluation(
            y=y, dy_dx=np.zeros((n, self.n_out, self.n_in)), dy_dp=self.jac.copy(),
            d2y_dx2=np.zeros((n, self.n_out, self.n_in, self.n_in)) if second else None,
            d2y_dxdp=np.zeros((n, self.n_out, self.n_in, npar)) if second else None,
            d2y_dp2=np.zeros((n, self.n_out, npar, npar)) if second else None)


def linearized_problem(problem: MeasurementProblem, g=None, f=None) -> MeasurementProblem:
    """The problem with its model replaced by the tangent model at ``(g, f)``.

    Parameters
    ----------
    problem : MeasurementProblem
    g : array_like, shape (n_free_global,), optional
        Free global values of the expansion point (default: the layout's initial).
    f : array_like, shape (n_frames, n_free_frame), optional
        Free frame values (default: the layout's initial).

    Returns
    -------
    MeasurementProblem
        Same layout, inputs, measurements, frames, noise, priors and labels.
    """
    rows = np.arange(problem.n_rows)
    q0 = np.array(problem.full_params(g, f, rows), dtype=float)
    ev = problem.model.evaluate(problem.inputs, q0, jacobians=True, input_jacobian=False)
    model = TangentModel(ev.y, ev.dy_dp, q0, problem.model.param_names, problem.model.n_in)
    return dataclasses.replace(problem, model=model)
