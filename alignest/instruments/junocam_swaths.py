"""Several JunoCam swaths as one measurement model (Eichstädt 2016, section 4.2.1).

One red-filter swath barely separates the optical centre ``p7`` from the
rotation about the spin axis (Eichstädt 4.1.6; "Adding swaths of other filters
would reduce the bias", 4.2.1 item 1). :class:`MultiSwathModel` evaluates the
chain of :func:`~alignest.instruments.junocam.junocam_chain` for rows that come
from several swaths -- other images, or the other filters' readout regions of
one image -- each with its own per-row configuration:

* ``swath[i]``: which swath row ``i`` belongs to (the frame of a
  :class:`~alignest.estimation.problem.MeasurementProblem`);
* ``subframe[i]``: its subframe ``s`` within that swath;
* per swath: a :class:`~alignest.instruments.junocam.JunoCamConfig` (readout
  start line, framelet lines, subframes, TDI steps) and its initial map ``B1``
  (J2000 -> camera of that swath's subframe 0, eq 50).

The parameter vector is the single-swath one, ``p1 .. p7, K1[, K2]``. In a
multi-swath problem the attitude ``p1, p2, p3`` (a rotation correction on top of
each swath's own ``B1``) and the spin ``p4`` are **frame** parameters (one value
per swath) and the intrinsics ``p5, p6, p7, K1, K2`` are **global**
(:func:`multiswath_layout`). The model itself does not care: it evaluates
whatever full parameter vector each row is given.

Evaluation
----------
Every evaluation -- values, the parameter Jacobian, both Jacobians, the second
derivatives -- is one pass of the compiled kernels over all rows whatever their
swath (:mod:`alignest.instruments._junocam_kernels`: per row its subframe,
swath-y offset and its swath's ``B1``), for the Brown-Conrady and the Taylor
form. Rows behind the camera raise through each swath's general
:func:`~alignest.instruments.junocam.junocam_chain` (the reference, which names
the swath and the row) or, with ``on_invalid="mask"``, are NaN with ``valid``
False.

:func:`swath_pixels` is the closed form of the Brown-Conrady chain in NumPy (the
formulas of :class:`~alignest.instruments.junocam.JunoCamModel`), broadcasting
over leading axes with per-point parameters, subframes, readout offsets and
``B1``; the Monte Carlo engine's NumPy reference path
(:mod:`alignest.simulation.junocam`) uses it. With ``R0 = B4 B3 B2 B1``,
``c = B5(s p4) R0 v``, ``X = -c_x / c_z``, ``Y = -c_y / c_z``,
``rho = p5^2 (X^2 + Y^2)``, ``f = 1 + K1 rho + K2 rho^2``:

    y = (p6 + p5 f X,  p7 + p5 f Y + o),    o = L_frame s - L_readout + (1 - w)/2

and the parameter Jacobian as documented there.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .._validation import as_finite_array
from ..errors import InputError
from ..params import Layout
from ..transforms._perpoint import as_subframe_index
from ..transforms.base import Evaluation, Transform
from ..transforms.detector import TDIShift
from ..transforms.elementary import elementary_matrix
from .junocam import JunoCamConfig, JunoCamModel

__all__ = ["MultiSwathModel", "swath_pixels", "swath_offset", "multiswath_layout", "fold_radius2",
           "FRAME_PARAMS", "GLOBAL_PARAMS", "qualified_name"]

#: parameters that are one per swath in a multi-swath problem
FRAME_PARAMS = ("p1", "p2", "p3", "p4")
#: parameters shared by every swath (the camera's intrinsics)
GLOBAL_PARAMS = ("p5", "p6", "p7", "K1", "K2")


def qualified_name(name: str, swath: int) -> str:
    """The reported name of swath ``swath``'s (0-based) frame parameter: ``p3_s1``."""
    return f"{name}_s{swath + 1}"


def swath_offset(config: JunoCamConfig, subframe) -> np.ndarray:
    """``framelet_lines * s - readout_start_line + (1 - w) / 2`` (px): swath y minus U7's y."""
    s = np.asarray(subframe, dtype=float)
    return (config.framelet_lines * s - float(config.readout_start_line)
            + TDIShift(config.tdi_steps).shift)


def swath_pixels(x, p, subframe, offset, B1, *, jacobian: bool = True, radius: bool = False):
    """Closed-form Brown-Conrady JunoCam chain, broadcasting over leading axes.

    Parameters
    ----------
    x : ndarray, shape (..., 3)
        J2000 unit vectors.
    p : ndarray, shape (..., 8 or 9)
        ``p1 .. p7, K1[, K2]`` per point (broadcasting).
    subframe : ndarray of int, shape (...)
        Subframe ``s`` per point.
    offset : ndarray, shape (...)
        Swath-y offset per point (:func:`swath_offset`), px.
    B1 : ndarray, shape (..., 3, 3)
        Initial map per point (broadcasting; usually one per swath).
    jacobian : bool
        Also return ``dy/dp``.
    radius : bool
        Also return ``rho = p5^2 (X^2 + Y^2)``, the squared undistorted distance
        from the optical centre (px^2).

    Returns
    -------
    y : ndarray, shape (..., 2)
        Swath pixels, px.
    jac : ndarray, shape (..., 2, n_p) or None
    z : ndarray, shape (...)
        ``c_z`` of every point (the pinhole needs ``c_z < 0``; the caller checks).
    rho : ndarray, shape (...)
        Only with ``radius=True``.
    """
    p = np.asarray(p, dtype=float)
    n_p = p.shape[-1]
    p1, p2, p3, p4, p5, p6, p7, K1 = (p[..., i] for i in range(8))
    K2 = p[..., 8] if n_p > 8 else 0.0
    b2 = elementary_matrix("z", p1)
    b3 = elementary_matrix("y", p2)
    b4 = elementary_matrix("x", p3)
    b1 = np.asarray(B1, dtype=float)
    b21 = b2 @ b1
    b321 = b3 @ b21
    xc = np.asarray(x, dtype=float)[..., None]
    u0 = (b4 @ b321 @ xc)[..., 0]
    s = np.asarray(subframe)
    a = s * p4
    ca, sa = np.cos(a), np.sin(a)

    def spin(u):
        return u[..., 0], ca * u[..., 1] - sa * u[..., 2], sa * u[..., 1] + ca * u[..., 2]

    cx, cy, cz = spin(u0)
    w = -1.0 / cz
    X = cx * w
    Y = cy * w
    rho = p5 * p5 * (X * X + Y * Y)
    f = 1.0 + rho * (K1 + K2 * rho)
    lead = np.broadcast_shapes(X.shape, np.shape(p6), np.shape(offset))
    y = np.empty(lead + (2,))
    y[..., 0] = p6 + p5 * f * X
    y[..., 1] = p7 + p5 * f * Y + offset
    if not jacobian:
        return (y, None, cz, rho) if radius else (y, None, cz)
    du = [(b4 @ b3 @ elementary_matrix("z", p1, 1) @ b1 @ xc)[..., 0],
          (b4 @ elementary_matrix("y", p2, 1) @ b21 @ xc)[..., 0],
          (elementary_matrix("x", p3, 1) @ b321 @ xc)[..., 0]]
    fp = K1 + 2.0 * K2 * rho
    g = 2.0 * p5 * p5 * fp
    a11 = p5 * (f + g * X * X)
    a12 = p5 * g * X * Y
    a22 = p5 * (f + g * Y * Y)
    jac = np.zeros(lead + (2, n_p))
    for k in range(3):
        dx, dy, dz = spin(du[k])
        dX = w * (dx + X * dz)
        dY = w * (dy + Y * dz)
        jac[..., 0, k] = a11 * dX + a12 * dY
        jac[..., 1, k] = a12 * dX + a22 * dY
    dX = w * X * s * cy  # dc/dp4 = s (0, -c_z, c_y)
    dY = w * s * (Y * cy - cz)
    jac[..., 0, 3] = a11 * dX + a12 * dY
    jac[..., 1, 3] = a12 * dX + a22 * dY
    h = f + 2.0 * rho * fp
    jac[..., 0, 4] = X * h
    jac[..., 1, 4] = Y * h
    jac[..., 0, 5] = 1.0
    jac[..., 1, 6] = 1.0
    jac[..., 0, 7] = p5 * rho * X
    jac[..., 1, 7] = p5 * rho * Y
    if n_p > 8:
        jac[..., 0, 8] = p5 * rho * rho * X
        jac[..., 1, 8] = p5 * rho * rho * Y
    return (y, jac, cz, rho) if radius else (y, jac, cz)


def fold_radius2(K1, K2=0.0) -> float:
    """Squared undistorted radius (px^2) where the Brown distortion folds over.

    ``r f(r) = r (1 + K1 r^2 + K2 r^4)`` increases with ``r`` while
    ``1 + 3 K1 r^2 + 5 K2 r^4 > 0``; beyond the first root (``inf`` if none) the
    distortion maps farther stars *inwards* (with ``K1 < 0`` and ``K2 = 0``, stars
    70-90 deg off the axis land on the CCD mirrored), which the camera does not
    do: the model is valid inside.
    """
    K1, K2 = float(K1), float(K2)
    if K2 == 0.0:
        return -1.0 / (3.0 * K1) if K1 < 0 else np.inf
    disc = 9.0 * K1 * K1 - 20.0 * K2
    if disc < 0:
        return np.inf
    roots = [(-3.0 * K1 + sgn * np.sqrt(disc)) / (10.0 * K2) for sgn in (-1.0, 1.0)]
    pos = [t for t in roots if t > 0]
    return min(pos) if pos else np.inf


def _index(values, name: str, n: int | None = None) -> np.ndarray:
    arr = np.asarray(values)
    if arr.ndim != 1 or (arr.size and not np.issubdtype(arr.dtype, np.integer)):
        raise InputError(f"{name} must be a 1-D integer array, got {values!r}")
    if n is not None and arr.shape != (n,):
        raise InputError(f"{name} must have shape ({n},), got {arr.shape}")
    return arr.astype(np.int64)


class MultiSwathModel(Transform):
    """The JunoCam chain for rows of several swaths (per-row swath, subframe, ``B1``).

    Parameters
    ----------
    configs : sequence of JunoCamConfig
        One per swath; readout region, framelet lines, subframes and TDI steps may
        differ; the distortion form (and so the parameter names) and the width
        must not.
    swath : array_like of int, shape (n_rows,)
        Swath index (0-based) of every row.
    subframe : array_like of int, shape (n_rows,)
        Subframe of every row within its swath.
    B1 : array_like, shape (n_swaths, 3, 3)
        Initial map J2000 -> camera(subframe 0) of every swath (eq 50).

    Notes
    -----
    Input: J2000 unit vector (3,) per row; output: swath pixel (2,) px;
    parameters ``p1 .. p7, K1[, K2]``, per row (shape ``(n_rows, n_p)``) or one
    vector for all. Inputs must have exactly ``n_rows`` rows (the configuration is
    per row); :meth:`select_rows` restricts the model to a subset.
    """

    n_in = 3
    n_out = 2
    supports_second = True
    default_name = "junocam_swaths"
    rows_reshapable = False

    def __init__(self, configs: Sequence[JunoCamConfig], swath, subframe, B1):
        configs = tuple(configs)
        if not configs or not all(isinstance(c, JunoCamConfig) for c in configs):
            raise InputError("MultiSwathModel needs one JunoCamConfig per swath")
        names = configs[0].param_names
        for k, c in enumerate(configs):
            if c.param_names != names:
                raise InputError(f"swath {k + 1}: parameters {list(c.param_names)} differ from "
                                 f"swath 1's {list(names)}: every swath needs the same "
                                 "distortion form (and K2 or not)")
            if c.width_px != configs[0].width_px:
                raise InputError(f"swath {k + 1}: width {c.width_px} px differs from swath 1's "
                                 f"{configs[0].width_px} px (one camera)")
        self.configs = configs
        self.param_names = names
        sw = _index(swath, "swath")
        if sw.size and (sw.min() < 0 or sw.max() >= len(configs)):
            raise InputError(f"swath indices must be in 0 .. {len(configs) - 1}")
        sf = _index(subframe, "subframe", sw.shape[0])
        for k, c in enumerate(configs):
            as_subframe_index(sf[sw == k], f"subframe of swath {k + 1}", n_subframes=c.subframes)
        b1 = as_finite_array(B1, "B1")
        if b1.shape != (len(configs), 3, 3):
            raise InputError(f"B1 must have shape ({len(configs)}, 3, 3), got {b1.shape}")
        for arr in (sw, sf, b1):
            arr.setflags(write=False)
        self.swath, self.subframe, self.B1 = sw, sf, b1
        off = np.empty(sw.shape[0])
        for k, c in enumerate(configs):
            sel = sw == k
            off[sel] = swath_offset(c, sf[sel])
        off.setflags(write=False)
        self._offset = off
        self._kernel = None  # the kernels' per-row arrays, built when first evaluated

    @property
    def n_swaths(self) -> int:
        return len(self.configs)

    @property
    def n_rows(self) -> int:
        return int(self.swath.shape[0])

    def select_rows(self, rows) -> MultiSwathModel:
        """The model for the rows ``rows`` (indices into this model's rows)."""
        rows = np.asarray(rows)
        return MultiSwathModel(self.configs, self.swath[rows], self.subframe[rows], self.B1)

    def swath_model(self, k: int) -> JunoCamModel:
        """The single-swath model of swath ``k``'s rows (in their order)."""
        sel = self.swath == k
        return JunoCamModel(self.configs[k], self.subframe[sel], self.B1[k])

    def _check_rows(self, x: np.ndarray, p: np.ndarray) -> None:
        if x.ndim != 2 or x.shape[0] != self.n_rows:
            raise InputError(f"MultiSwathModel has per-row configuration for {self.n_rows} rows; "
                             f"inputs must have shape ({self.n_rows}, 3), got {x.shape}")
        if p.ndim > 2 or (p.ndim == 2 and p.shape[0] not in (1, self.n_rows)):
            raise InputError(f"parameters must have shape ({self.n_params},) or "
                             f"({self.n_rows}, {self.n_params}), got {p.shape}")

    def _compiled(self, x, p, jacobians, input_jacobian, second, on_invalid) -> Evaluation:
        """Every row in one pass of the compiled kernels (values, Jacobians, second
        derivatives); rows behind the camera raise through :meth:`_general` (which names
        the swath and row) or are masked."""
        from . import _junocam_kernels as _k

        if self._kernel is None:
            sf = np.ascontiguousarray(self.subframe, dtype=float)
            self._kernel = (sf, np.ascontiguousarray(self._offset), np.ascontiguousarray(self.B1),
                            np.ascontiguousarray(self.swath),
                            np.array(self.configs[0].radial().powers, dtype=np.int64))
        sf, off, b1, sw, powers = self._kernel
        pp = p[None] if p.ndim == 1 else p
        pp = pp if pp.flags.c_contiguous and pp.dtype == np.float64 else \
            np.ascontiguousarray(pp, dtype=float)
        xx = x if x.flags.c_contiguous and x.dtype == np.float64 else \
            np.ascontiguousarray(x, dtype=float)
        out = _k.evaluate_rows(xx, pp, sf, off, b1, sw, powers, jacobians=jacobians,
                               input_jacobian=input_jacobian, second=second, checked=True)
        if out["bad"] and on_invalid == "raise":
            return self._general(x, p, jacobians or second, second, on_invalid)
        return Evaluation(y=out["y"], dy_dx=out.get("dy_dx"), dy_dp=out.get("dy_dp"),
                          d2y_dx2=out.get("d2y_dx2"), d2y_dxdp=out.get("d2y_dxdp"),
                          d2y_dp2=out.get("d2y_dp2"), valid=out["valid"] if out["bad"] else None)

    def _evaluate_parameter_jacobian(self, x, p, on_invalid) -> Evaluation | None:
        self._check_rows(x, p)
        return self._compiled(x, p, True, False, False, on_invalid)

    def _evaluate(self, x, p, jacobians, second, on_invalid) -> Evaluation:
        self._check_rows(x, p)
        return self._compiled(x, p, jacobians, True, second, on_invalid)

    def _general(self, x, p, jacobians, second, on_invalid) -> Evaluation:
        """Each swath's general chain on its rows, scattered back into row order."""
        n, npar = self.n_rows, self.n_params
        parts = {}
        for k in range(self.n_swaths):
            rows = np.flatnonzero(self.swath == k)
            if not rows.size:
                continue
            pk = p if p.ndim == 1 or p.shape[0] == 1 else p[rows]
            try:
                ev = self.swath_model(k).evaluate(x[rows], pk, jacobians=jacobians,
                                                  second=second, on_invalid=on_invalid)
            except InputError as exc:
                raise type(exc)(f"swath {k + 1}: {exc}") from None
            parts[k] = (rows, ev)
        shapes = {"y": (2,), "dy_dx": (2, 3), "dy_dp": (2, npar), "d2y_dx2": (2, 3, 3),
                  "d2y_dxdp": (2, 3, npar), "d2y_dp2": (2, npar, npar)}
        out = {}
        for key, tail in shapes.items():
            if any(getattr(ev, key) is None for _, ev in parts.values()):
                out[key] = None
                continue
            arr = np.zeros((n,) + tail)
            for rows, ev in parts.values():
                arr[rows] = np.broadcast_to(getattr(ev, key), (len(rows),) + tail)
            out[key] = arr
        valid = None
        if any(ev.valid is not None for _, ev in parts.values()):
            valid = np.ones(n, dtype=bool)
            for rows, ev in parts.values():
                if ev.valid is not None:
                    valid[rows] = ev.valid
        return Evaluation(valid=valid, **out)

    def __repr__(self) -> str:
        return (f"MultiSwathModel(params={list(self.param_names)}, rows={self.n_rows}, "
                f"swaths={self.n_swaths})")


def multiswath_layout(values, n_swaths: int, *, frame_values=None, fixed=None,
                      names: Sequence[str] | None = None) -> Layout:
    """The layout of a multi-swath problem: ``p1 .. p4`` per swath, the rest global.

    Parameters
    ----------
    values : mapping of str to float
        Start (or fixed) values of every parameter (``p1, p2, p3`` default 0).
    n_swaths : int
    frame_values : mapping of str to array_like of shape (n_swaths,), optional
        Per-swath start values of frame parameters (e.g. each swath's spin ``p4``).
    fixed : mapping of str to float, optional
        Parameters held fixed at the given value (a frame parameter: for every
        swath).
    names : sequence of str, optional
        Parameter names (default ``p1 .. p7, K1, K2``).

    Returns
    -------
    Layout
        Frame scope for ``p1 .. p4``, global for the others.
    """
    names = tuple(names) if names is not None else FRAME_PARAMS + GLOBAL_PARAMS[:3] + ("K1", "K2")
    vals = {"p1": 0.0, "p2": 0.0, "p3": 0.0}
    vals.update({k: float(v) for k, v in dict(values).items()})
    missing = [n for n in names if n not in vals]
    if missing:
        raise InputError(f"no start value for {', '.join(missing)}")
    layout = Layout.from_names(names, frame=[n for n in names if n in FRAME_PARAMS],
                               values={n: vals[n] for n in names})
    for name, arr in dict(frame_values or {}).items():
        if name not in FRAME_PARAMS:
            raise InputError(f"{name} is not a per-swath parameter ({', '.join(FRAME_PARAMS)})")
        a = as_finite_array(arr, f"start values of {name}")
        if a.shape != (n_swaths,):
            raise InputError(f"start values of {name} must have shape ({n_swaths},), "
                             f"got {a.shape}")
        layout = layout.with_values({name: a})
    for name, v in dict(fixed or {}).items():
        layout = layout.fix(name, float(v))
    return layout
