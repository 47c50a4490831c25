"""The weighted least-squares measurement problem every estimator solves.

Shuster & Lopes (1994, "The measurement model") write each measurement as

    z_{k,l} = h(x_{k,l}; lambda_k) + v_{k,l}                       (eqs 51, 53)

for star ``l`` of frame ``k``, with parameters that are **global** (alignment,
distortion) or **frame-specific** (attitude). A :class:`MeasurementProblem`
holds the rows of all frames in flat arrays (``frame[i]`` says which frame row
``i`` belongs to), the model (any :class:`~alignest.transforms.base.Transform`,
evaluated on all rows at once), the :class:`~alignest.params.Layout`, the
measurement noise, and the frame priors. It gives the estimators:

* whitened residuals ``r = L^-1 (z - h)`` with ``L L^T`` the measurement
  covariance (``L = sigma I`` for isotropic noise);
* whitened Jacobians of ``h`` with respect to the free global parameters ``g`` and
  the free frame parameters ``f_k`` (``J_full @ T_global``, ``J_full @ T_frame``);
* optionally the second-order term ``sum_o r_o d2h_o/dp dq`` for the Newton method
  (Eichstädt 2016, eq 39).

Conventions: the Gauss-Newton normal equations are ``(J^T J) delta = J^T r``;
chi-square is ``sum r^2`` plus the prior terms; the scalar measurement count is
``n_rows * n_out``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validation import as_finite_array
from ..errors import InputError
from ..params import Layout
from ..transforms.base import Evaluation, Transform

__all__ = ["MeasurementProblem", "Linearization", "FullLinearization"]

#: rows per model call when predicting many rows (values only)
_VALUE_CHUNK_ROWS = 8192


def _take_rows(a: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``a[rows]``; a view when ``rows`` is a run of consecutive indices."""
    n = len(rows)
    if n and rows[-1] - rows[0] == n - 1 and rows[0] >= 0 and (
            n < 3 or (rows[1] - rows[0] == 1 and np.all(np.diff(rows) == 1))):
        return a[int(rows[0]):int(rows[-1]) + 1]
    return a[rows]


@dataclass(frozen=True)
class Linearization:
    """Whitened residuals and Jacobians of a set of rows.

    Attributes
    ----------
    rows : ndarray of int, shape (n,)
        Row indices into the problem.
    r : ndarray, shape (n, n_out)
        Whitened residuals ``L^-1 (z - h)``.
    jg : ndarray, shape (n, n_out, n_free_global)
        Whitened ``dh/dg``.
    jf : ndarray, shape (n, n_out, n_free_frame)
        Whitened ``dh/df_k`` for the row's own frame ``k``.
    sgg, sgf, sff : ndarray or None
        With ``second=True``: ``sum_o r_o d2h_o/...`` per row, shapes
        (n, n_g, n_g), (n, n_g, n_f), (n, n_f, n_f) (whitened).
    packed : ndarray or None
        ``[jf | jg | r]`` in one array, shape (n, n_out, n_f + n_g + 1), when the
        problem built them together (``jf``, ``jg`` and ``r`` are then views into it):
        lets an estimator form all normal-equation products from one buffer. It may
        be a view of a component-major buffer (``np.moveaxis(packed, 0, -1)``
        C-contiguous) when the model's Jacobian comes in that layout.
    """

    rows: np.ndarray
    r: np.ndarray
    jg: np.ndarray
    jf: np.ndarray
    sgg: np.ndarray | None = None
    sgf: np.ndarray | None = None
    sff: np.ndarray | None = None
    packed: np.ndarray | None = None


@dataclass(frozen=True)
class FullLinearization:
    """Whitened residuals and the Jacobian with respect to the full parameter vector.

    The Jacobians of :class:`Linearization` are ``jac @ T_global`` and
    ``jac @ T_frame`` (:class:`~alignest.params.Layout`); an estimator that sums
    products over many rows can form them in the full parameter space and apply the
    (affine) layout map once, to the sums.

    Attributes
    ----------
    rows : ndarray of int, shape (n,)
    r : ndarray, shape (n, n_out)
        Whitened residuals ``L^-1 (z - h)``.
    jac : ndarray, shape (n, n_out, n_full)
        Whitened ``dh/d(full parameters)`` of each row (for its own frame); may be a
        view of a component-major buffer, like ``Linearization.packed``.
    """

    rows: np.ndarray
    r: np.ndarray
    jac: np.ndarray


@dataclass(frozen=True)
class MeasurementProblem:
    """Rows of measurements, a model, a layout and the noise.

    Parameters
    ----------
    model : Transform
        Maps an input row (``n_in``) and the full parameter vector (``layout``
        order, which must equal ``model.param_names``) to a predicted measurement
        (``n_out``). Per-row configuration (e.g. a subframe index) lives in the
        model and broadcasts over rows.
    layout : Layout
        Parameters; its names must equal ``model.param_names``.
    inputs : array_like, shape (n_rows, n_in)
        Model inputs (catalog unit vectors, a priori focal-plane points...).
    measurements : array_like, shape (n_rows, n_out)
        Measured points.
    frame : array_like of int, shape (n_rows,), optional
        Frame index ``0 .. n_frames - 1`` of each row (default all 0).
    n_frames : int, optional
        Number of frames (default ``max(frame) + 1``).
    sigma : float or array_like, shape (n_rows,) or (n_rows, n_out), optional
        1-sigma measurement noise, isotropic per row or per axis (default 1).
    covariance : array_like, shape (n_rows, n_out, n_out), optional
        Full per-row covariance (instead of ``sigma``).
    frame_prior_mean : array_like, shape (n_frames, n_free_frame), optional
        A priori frame-parameter values (eq 41: the attitude estimate ``A*_k``
        corresponds to zero correction).
    frame_prior_cov : array_like, shape (n_free_frame, n_free_frame) or
        (n_frames, n_free_frame, n_free_frame), optional
        Their covariance (eq 41, ``P_xi,k``).
    row_labels : sequence of str, optional
        Names of the rows (e.g. star identifiers) used in messages.
    """

    model: Transform
    layout: Layout
    inputs: np.ndarray
    measurements: np.ndarray
    frame: np.ndarray | None = None
    n_frames: int | None = None
    sigma: np.ndarray | float | None = None
    covariance: np.ndarray | None = None
    frame_prior_mean: np.ndarray | None = None
    frame_prior_cov: np.ndarray | None = None
    row_labels: tuple[str, ...] | None = None
    _whiten: np.ndarray = field(init=False, repr=False)
    _whiten_scalar: float | None = field(init=False, repr=False, default=None)
    _frame_starts: np.ndarray = field(init=False, repr=False)
    _frame_order: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        model, layout = self.model, self.layout
        if tuple(layout.names) != tuple(model.param_names):
            raise InputError(
                f"layout parameters {list(layout.names)} do not match the model's "
                f"{list(model.param_names)}"
            )
        x = as_finite_array(self.inputs, "inputs", last_dim=model.n_in)
        z = as_finite_array(self.measurements, "measurements", last_dim=model.n_out)
        if x.ndim != 2 or z.ndim != 2 or len(x) != len(z):
            raise InputError(
                f"inputs {x.shape} and measurements {z.shape} must be 2-D with one row each"
            )
        n = len(x)
        fr = np.zeros(n, dtype=int) if self.frame is None else np.asarray(self.frame)
        if fr.shape != (n,) or not np.issubdtype(fr.dtype, np.integer):
            raise InputError(f"frame must be an integer array of shape ({n},), got {fr!r}")
        if n and fr.min() < 0:
            raise InputError("frame indices must be >= 0")
        k = int(self.n_frames) if self.n_frames is not None else (int(fr.max()) + 1 if n else 1)
        if n and fr.max() >= k:
            raise InputError(f"frame index {int(fr.max())} >= n_frames = {k}")
        if layout.n_frames is not None and layout.n_frames != k and np.ndim(layout.offset) == 2:
            raise InputError(
                f"layout has per-frame values for {layout.n_frames} frames, problem has {k}"
            )
        object.__setattr__(self, "inputs", x)
        object.__setattr__(self, "measurements", z)
        object.__setattr__(self, "frame", fr.astype(int))
        object.__setattr__(self, "n_frames", k)
        m = model.n_out
        if self.covariance is not None:
            cov = as_finite_array(self.covariance, "covariance")
            if cov.shape != (n, m, m):
                raise InputError(f"covariance must have shape ({n}, {m}, {m}), got {cov.shape}")
            try:
                chol = np.linalg.cholesky(cov)
            except np.linalg.LinAlgError:
                raise InputError("a measurement covariance is not positive definite") from None
            whiten = np.linalg.inv(chol)
        else:
            sig = np.asarray(1.0 if self.sigma is None else
                             as_finite_array(self.sigma, "sigma"), dtype=float)
            if sig.ndim == 0:
                sig = np.full((n, m), float(sig))
            elif sig.shape == (n,):
                sig = np.repeat(sig[:, None], m, axis=1)
            elif sig.shape != (n, m):
                raise InputError(f"sigma must be a scalar or have shape ({n},) or ({n}, {m}), "
                                 f"got {sig.shape}")
            if np.any(sig <= 0):
                i = int(np.argwhere(sig <= 0)[0][0])
                raise InputError(f"sigma must be > 0; row {self._label(i)} has {sig[i].tolist()}")
            whiten = 1.0 / sig  # diagonal whitening, shape (n, m)
            if whiten.size and np.all(whiten == whiten.flat[0]):
                object.__setattr__(self, "_whiten_scalar", float(whiten.flat[0]))
        object.__setattr__(self, "_whiten", whiten)
        nf = layout.n_free_frame
        if self.frame_prior_mean is not None:
            pm = as_finite_array(self.frame_prior_mean, "frame_prior_mean")
            if pm.shape != (k, nf):
                raise InputError(f"frame_prior_mean must have shape ({k}, {nf}), got {pm.shape}")
            object.__setattr__(self, "frame_prior_mean", pm)
        if self.frame_prior_cov is not None:
            pc = as_finite_array(self.frame_prior_cov, "frame_prior_cov")
            if pc.shape == (nf, nf):
                pc = np.broadcast_to(pc, (k, nf, nf))
            if pc.shape != (k, nf, nf):
                raise InputError(f"frame_prior_cov must have shape ({nf}, {nf}) or "
                                 f"({k}, {nf}, {nf}), got {pc.shape}")
            object.__setattr__(self, "frame_prior_cov", pc)
            if self.frame_prior_mean is None:
                object.__setattr__(self, "frame_prior_mean", layout.initial_frame(k))
        order = np.argsort(self.frame, kind="stable")
        starts = np.searchsorted(self.frame[order], np.arange(k + 1))
        object.__setattr__(self, "_frame_order", order)
        object.__setattr__(self, "_frame_starts", starts)

    # ------------------------------------------------------------------------------
    def _label(self, i: int) -> str:
        if self.row_labels is not None:
            return f"{i} ({self.row_labels[i]})"
        return str(i)

    @property
    def n_rows(self) -> int:
        return len(self.inputs)

    @property
    def n_measurements(self) -> int:
        """Scalar measurement count ``n_rows * n_out``."""
        return self.n_rows * self.model.n_out

    @property
    def n_free(self) -> int:
        """Free global plus all frames' free frame parameters."""
        return self.layout.n_free_global + self.n_frames * self.layout.n_free_frame

    def frame_rows(self, k: int) -> np.ndarray:
        """Row indices of frame ``k`` (in their original order)."""
        s = self._frame_starts
        return np.sort(self._frame_order[s[k]:s[k + 1]])

    def frame_counts(self) -> np.ndarray:
        """Rows per frame, shape (n_frames,)."""
        return np.diff(self._frame_starts)

    def full_params(self, g=None, f=None, rows=None) -> np.ndarray:
        """Full parameter vector of each row, shape (n_rows_selected, n_full)."""
        rows = None if rows is None else np.asarray(rows)
        lay = self.layout
        g = lay.initial_global() if g is None else np.asarray(g, dtype=float)
        if lay.n_free_frame == 0 and np.ndim(lay.offset) == 1:
            full = lay.full(g)
            return np.broadcast_to(full, (self.n_rows if rows is None else len(rows),
                                          lay.n_full))
        if f is None:
            f = lay.initial_frame(self.n_frames)
        full = lay.full(g, f)  # (n_frames, n_full)
        return full[self.frame if rows is None else self.frame[rows]]

    def _apply_whiten(self, a: np.ndarray, rows: np.ndarray | None, *,
                      inplace: bool = False) -> np.ndarray:
        """L^-1 applied along the output axis (axis 1) of ``a`` (n, n_out, ...); ``rows``
        None: all rows."""
        if self._whiten_scalar is not None:  # one sigma for every row and axis
            if inplace:
                a *= self._whiten_scalar
                return a
            return a * self._whiten_scalar
        w = self._whiten if rows is None else self._whiten[rows]
        if w.ndim == 2:  # diagonal
            w = w.reshape(w.shape + (1,) * (a.ndim - 2))
            if inplace:
                a *= w
                return a
            return a * w
        return np.einsum("nij,nj...->ni...", w, a)

    def predict(self, g=None, f=None, rows=None) -> np.ndarray:
        """Model prediction ``h`` for the rows, shape (n, n_out)."""
        rows = None if rows is None else np.asarray(rows)
        return self._evaluate_rows(g, f, rows, jacobians=False).y

    def _full_for_frames(self, g, f, frames: np.ndarray) -> np.ndarray:
        """Full parameter vectors of the given frames, shape (len(frames), n_full)."""
        lay = self.layout
        g = lay.initial_global() if g is None else np.asarray(g, dtype=float)
        out = g @ lay.T_global.T
        if lay.n_free_frame:
            f = lay.initial_frame(self.n_frames) if f is None else np.asarray(f, dtype=float)
            out = out + f[frames] @ lay.T_frame.T
        else:
            out = np.broadcast_to(out, (len(frames), lay.n_full))
        off = lay.offset
        return out + (off[frames] if np.ndim(off) == 2 else off)

    def _row_blocks(self, rows: np.ndarray):
        """``(frames, size)`` if ``rows`` are consecutive equal-size runs of one frame
        each (the usual frame-sorted layout), else None."""
        n = len(rows)
        if n == 0:
            return None
        fr = self.frame[rows]
        cuts = np.flatnonzero(fr[1:] != fr[:-1]) + 1
        size = int(cuts[0]) if len(cuts) else n
        if n % size or len(cuts) != n // size - 1 or np.any(cuts % size):
            return None
        return fr[::size], size

    def _evaluate_rows(self, g, f, rows: np.ndarray | None, *, jacobians: bool,
                       second: bool = False, input_jacobian: bool = True):
        """Evaluate the model on ``rows`` (None: all rows; flat row axis in the returned
        Evaluation).

        Models declaring ``rows_reshapable`` are evaluated on rows grouped by frame,
        shape ``(frames, stars, n_in)`` with parameters ``(frames, 1, n_full)``, so
        that parameter-only work is done once per frame; the outputs are the same.
        """
        model = self.model if rows is None else self._model_for(rows)
        kw = {"jacobians": jacobians, "second": second}
        fast = getattr(type(model), "_evaluate_parameter_jacobian", None)
        if not input_jacobian and fast is not None and \
                fast is not Transform._evaluate_parameter_jacobian:
            kw["input_jacobian"] = False  # the model has a faster path without dy_dx
        blocks = None
        if getattr(model, "rows_reshapable", False):
            rows = np.arange(self.n_rows) if rows is None else rows
            blocks = self._row_blocks(rows)
        if blocks is None:
            p = self.full_params(g, f, rows)
            return model.evaluate(self.inputs if rows is None else self.inputs[rows], p, **kw)
        frames, size = blocks
        p = self._full_for_frames(g, f, frames)[:, None, :]
        x = _take_rows(self.inputs, rows).reshape(len(frames), size, model.n_in)
        n, lead = len(rows), (len(frames), size)
        if not jacobians and n > 2 * _VALUE_CHUNK_ROWS:
            # many rows, values only: a few thousand rows at a time stay in the cache
            step = max(1, _VALUE_CHUNK_ROWS // size)
            y = np.empty(lead + (model.n_out,))
            valid = None
            for a in range(0, len(frames), step):
                ev = model.evaluate(x[a:a + step], p[a:a + step], jacobians=False)
                y[a:a + step] = ev.y
                if ev.valid is not None:
                    if valid is None:
                        valid = np.ones(lead, dtype=bool)
                    valid[a:a + step] = ev.valid
            return Evaluation(y=y.reshape(n, model.n_out),
                              valid=None if valid is None else valid.reshape(n))
        ev = model.evaluate(x, p, **kw)
        no, ni, npar = model.n_out, model.n_in, model.n_params

        def flat(a, tail):
            if a is None:
                return None
            return np.broadcast_to(a, lead + tail).reshape((n,) + tail)

        return Evaluation(
            y=flat(ev.y, (no,)), dy_dx=flat(ev.dy_dx, (no, ni)),
            dy_dp=flat(ev.dy_dp, (no, npar)), d2y_dx2=flat(ev.d2y_dx2, (no, ni, ni)),
            d2y_dxdp=flat(ev.d2y_dxdp, (no, ni, npar)), d2y_dp2=flat(ev.d2y_dp2, (no, npar, npar)),
            valid=flat(ev.valid, ()))

    def _model_for(self, rows: np.ndarray) -> Transform:
        """The model restricted to ``rows`` (models with per-row configuration
        implement ``select_rows``)."""
        if len(rows) == self.n_rows and np.array_equal(rows, np.arange(self.n_rows)):
            return self.model
        sel = getattr(self.model, "select_rows", None)
        return sel(rows) if sel is not None else self.model

    def residuals(self, g=None, f=None, rows=None, *, whitened: bool = True) -> np.ndarray:
        """``z - h`` (whitened by default), shape (n, n_out)."""
        rows = None if rows is None else np.asarray(rows)
        z = self.measurements if rows is None else self.measurements[rows]
        res = z - self._evaluate_rows(g, f, rows, jacobians=False).y
        return self._apply_whiten(res, rows, inplace=True) if whitened else res

    def linearize(self, g=None, f=None, rows=None, *, second: bool = False) -> Linearization:
        """Whitened residuals and Jacobians for ``rows`` (default all)."""
        rows = None if rows is None else np.asarray(rows)
        ev = self._evaluate_rows(g, f, rows, jacobians=True, second=second,
                                 input_jacobian=False)
        lay = self.layout
        nf, ng = lay.n_free_frame, lay.n_free_global
        # [jf | jg | r] built in one buffer and whitened in place; component-major
        # (row axis last in memory) when the model's Jacobian is laid out that way
        n, no, q = self.n_rows if rows is None else len(rows), self.model.n_out, nf + ng + 1
        if ev.dy_dp.ndim == 3 and ev.dy_dp.strides[0] == ev.dy_dp.itemsize and n > 1:
            packed = np.moveaxis(np.empty((no, q, n)), -1, 0)
        else:
            packed = np.empty((n, no, q))
        ws = self._whiten_scalar
        lay.split_jacobian(ev.dy_dp, out=(packed[..., nf:nf + ng], packed[..., :nf]),
                           scale=1.0 if ws is None else ws)
        np.subtract(self.measurements if rows is None else self.measurements[rows], ev.y,
                    out=packed[..., -1])
        if ws is None:
            packed = self._apply_whiten(packed, rows, inplace=True)
        else:  # one sigma: the Jacobian columns are whitened by the split already
            packed[..., -1] *= ws
        r, jg, jf = packed[..., -1], packed[..., nf:nf + ng], packed[..., :nf]
        if rows is None:
            rows = np.arange(n)
        if not second:
            return Linearization(rows, r, jg, jf, packed=packed)
        hw = self._apply_whiten(ev.d2y_dp2, rows)  # (n, n_out, n_full, n_full)
        s_full = np.einsum("no,nopq->npq", r, hw)
        tg, tf = self.layout.T_global, self.layout.T_frame
        sgg = tg.T @ s_full @ tg
        sgf = tg.T @ s_full @ tf
        sff = tf.T @ s_full @ tf
        return Linearization(rows, r, jg, jf, sgg, sgf, sff, packed=packed)

    def linearize_full(self, g=None, f=None, rows=None) -> FullLinearization:
        """Whitened residuals and Jacobians with respect to the full parameters of ``rows``.

        See :class:`FullLinearization`; ``linearize`` gives the same Jacobians mapped
        to the free parameters.
        """
        lf, scale = self._linearize_full_scaled(g, f, rows)
        if scale == 1.0:
            return lf
        return FullLinearization(lf.rows, lf.r * scale, lf.jac * scale)  # keeps the layout

    def _linearize_full_scaled(self, g, f, rows) -> tuple[FullLinearization, float]:
        """``(lin, s)``: ``lin`` whitened except for one factor ``s`` common to every row
        and output (isotropic noise: ``s = 1/sigma`` is left to the caller, who can apply
        it to sums); ``s = 1`` otherwise."""
        rows = np.arange(self.n_rows) if rows is None else np.asarray(rows)
        ev = self._evaluate_rows(g, f, rows, jacobians=True, input_jacobian=False)
        r = _take_rows(self.measurements, rows) - ev.y
        jac = ev.dy_dp
        if self._whiten_scalar is not None:
            return FullLinearization(rows, r, jac), self._whiten_scalar
        r = self._apply_whiten(r, rows, inplace=True)
        jac = self._apply_whiten(jac, rows)
        return FullLinearization(rows, r, jac), 1.0

    def prior_chi2(self, g, f=None) -> float:
        """Prior contribution to chi-square (global Param priors and frame priors)."""
        lay = self.layout
        idx, mean, sig = lay.priors()
        out = float(np.sum(((np.asarray(g)[idx] - mean) / sig) ** 2)) if len(idx) else 0.0
        if f is not None and self.frame_prior_mean is not None and self.frame_prior_cov is not None:
            d = np.asarray(f) - self.frame_prior_mean
            out += float(np.einsum("ki,kij,kj->", d, np.linalg.inv(self.frame_prior_cov), d))
        return out

    def chi2(self, g=None, f=None) -> float:
        """Whitened sum of squares plus the prior terms."""
        r = self.residuals(g, f)
        return float(np.sum(r * r)) + self.prior_chi2(
            self.layout.initial_global() if g is None else g, f)
