"""JunoCam star-swath camera model as a Chain of transforms (Eichstädt 2016, section 3).

The model maps a catalog direction ``v`` (unit vector, J2000) of a star recorded
in subframe ``s`` to its blip position in the assembled swath image:

    v --B1--> --B2(p1)--> --B3(p2)--> --B4(p3)--> --B5(s p4)-->   camera vector
      --U6(p5, p6, p7)-->  --U7(p6, p7, K1, K2)-->  --TDI(w)-->  --swath(s)-->  pixel

i.e. camera vector ``c = B5(s p4) R0 v`` with ``R0 = B4 B3 B2 B1``, CCD position
``U7(U6(c))`` plus the TDI shift, then the swath mapping.

=========  =========================================  ==============================
stage      transform                                  paper
=========  =========================================  ==============================
``B1``     :class:`LinearMap` (configuration)         eqs 50-52
``B2``     ``ElementaryRotation("z", "p1")``          eqs 53-59
``B3``     ``ElementaryRotation("y", "p2")``          eqs 60-65 (printed sign layout)
``B4``     ``ElementaryRotation("x", "p3")``          eqs 66-71
``B5``     :class:`SubframeRotation` (``s p4``)       eqs 72-77 (eq 77 corrected)
``U6``     :class:`Pinhole`                           eqs 78-86 (eq 86 corrected)
``U7``     :class:`RadialDistortion`                  eqs 87-97, section 3.8
``TDI``    :class:`TDIShift`                          eqs 98-100
``swath``  :class:`SwathMapping`                      Appendix A header
=========  =========================================  ==============================

Public parameter names (Brown-Conrady, ``k2=True``): ``p1, p2, p3`` (rad),
``p4`` (rad per subframe), ``p5`` (px), ``p6, p7`` (px; shared by U6 and U7),
``K1`` (px^-2), ``K2`` (px^-4).

Swath geometry
--------------
Coordinates follow Eichstädt's Appendix A: pixel positions in px, origin at the
lower-left corner, x to the right, y upward; CCD lines and subframes are counted
bottom-up, subframe 0 first ("in the geometrical order of the swath from bottom
to top", section 4.1.1). JunoCam's CCD is 1648 px wide; the red filter's readout
region starts at CCD line 306 and each framelet is 128 lines high. The swath
assembles the framelets of subframes ``s = 0 .. 39`` on top of each other (a
1648 x 5120 px image for 40 subframes):

* swath x = CCD x;
* swath y = 128 s + (CCD y after the TDI shift - 306).

So CCD line 306 of subframe ``s`` is swath line ``128 s`` and subframe ``s`` fills
swath lines ``128 s`` to ``128 s + 127``; conversely a swath position belongs to
subframe ``floor(swath_y / 128)`` (:func:`subframe_of`). Between subframes the
spacecraft spins by ``p4`` (about -0.0778 rad) about the camera x axis, which
is why B5 rotates by ``s p4``. With ``w`` TDI steps a star's blip centroid lies
``(w - 1) / 2`` lines (39.5 for 80 steps) below the position that U6 and U7
predict (eq 98). Readout start, framelet height, number of subframes and TDI
steps are configuration (:class:`JunoCamConfig`): other filters use other
readout regions.

Per-point configuration
-----------------------
The subframe index ``s`` is given to :func:`junocam_chain` as an integer array
that broadcasts against the leading axes of the input directions: for ``v`` of
shape ``(n_stars, 3)`` give ``subframe`` of shape ``(n_stars,)``. The chain is
cheap to build, so a new star list means a new chain.

Inverse map
-----------
:func:`swath_to_direction` maps swath pixels back to unit J2000 directions:
inverse swath mapping and TDI shift, Newton iteration on the radius for U7
(stopping when ``|r f(r) - rho| <= tol``, default ``tol = 1e-10`` px, which is
exactly the pixel residual ``|U7(u) - w|`` of the distortion stage), the inverse
pinhole and the transposed rotations and ``B1^-1``. Non-convergence raises
:class:`~alignest.errors.ConvergenceError` (or gives NaN rows with
``on_invalid="mask"``); the raw point is never returned.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np

from .._validation import as_finite_array
from ..errors import ConvergenceError, InputError
from ..transforms._perpoint import as_subframe_index, lead_shape
from ..transforms.base import Chain, Evaluation, Transform
from ..transforms.detector import SwathMapping, TDIShift
from ..transforms.elementary import ElementaryRotation, SubframeRotation, elementary_matrix
from ..transforms.linear import LinearMap
from ..transforms.pinhole import Pinhole
from ..transforms.radial import RadialDistortion

__all__ = [
    "JunoCamConfig",
    "junocam_chain",
    "JunoCamModel",
    "reference_rotation",
    "seam_neighbours",
    "parameter_vector",
    "subframe_of",
    "SwathInversion",
    "invert_swath",
    "swath_to_direction",
    "DEFAULT_INVERSE_TOL_PX",
]

#: default tolerance of the iterative undistortion in :func:`swath_to_direction`, px
DEFAULT_INVERSE_TOL_PX = 1e-10

OnInvalid = Literal["raise", "mask"]


#: upper bounds of the camera sizes, generous for JunoCam (1648 x 1200 px CCD,
#: 128-line framelets, tens of framelets per filter): every settings reader refuses
#: more (naming its file and key) before anything is sized by them
SIZE_LIMITS = {"framelet_lines": 2048, "subframes": 2000, "tdi_steps": 2048,
               "width_px": 8192}
#: bound of |readout_start_line|, px
READOUT_LINE_LIMIT = 1.0e5


def _positive_int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise InputError(f"JunoCamConfig.{name} must be an integer >= 1, got {value!r}")
    if value > SIZE_LIMITS[name]:
        raise InputError(f"JunoCamConfig.{name} must be <= {SIZE_LIMITS[name]}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class JunoCamConfig:
    """Configuration (not estimated) of the JunoCam swath model.

    Attributes
    ----------
    readout_start_line : float
        First CCD line of the filter's readout region, px (306 for red).
    framelet_lines : int
        Lines per framelet (128).
    subframes : int
        Number of subframes in the swath (40); subframe indices are ``0 .. subframes-1``.
    tdi_steps : int
        TDI steps ``w`` (80).
    width_px : int
        CCD and swath width, px (1648).
    distortion : {"brown", "taylor"}
        Radial distortion form of U7.
    k2 : bool
        Brown-Conrady: include ``K2`` (r^4) besides ``K1`` (r^2).
    taylor_powers : tuple of int
        Taylor form: the powers ``i >= 1`` with coefficients ``p8_i``.
    """

    readout_start_line: float = 306.0
    framelet_lines: int = 128
    subframes: int = 40
    tdi_steps: int = 80
    width_px: int = 1648
    distortion: Literal["brown", "taylor"] = "brown"
    k2: bool = True
    taylor_powers: tuple[int, ...] = (2, 4)

    def __post_init__(self):
        if not np.isfinite(float(self.readout_start_line)):
            raise InputError(
                f"JunoCamConfig.readout_start_line must be finite, got {self.readout_start_line!r}"
            )
        if abs(float(self.readout_start_line)) > READOUT_LINE_LIMIT:
            raise InputError(f"JunoCamConfig.readout_start_line must be within "
                             f"+-{READOUT_LINE_LIMIT:g}, got {self.readout_start_line!r}")
        for name in ("framelet_lines", "subframes", "tdi_steps", "width_px"):
            _positive_int(getattr(self, name), name)
        if self.distortion not in ("brown", "taylor"):
            raise InputError(
                f"JunoCamConfig.distortion must be 'brown' or 'taylor', got {self.distortion!r}"
            )
        object.__setattr__(self, "taylor_powers", tuple(self.taylor_powers))
        self.radial()  # validates the powers

    @property
    def swath_height_px(self) -> int:
        """Height of the assembled swath, ``subframes * framelet_lines`` px."""
        return self.subframes * self.framelet_lines

    def radial(self) -> RadialDistortion:
        """The U7 transform this configuration asks for."""
        if self.distortion == "brown":
            return RadialDistortion.brown(k2=self.k2)
        return RadialDistortion.taylor(self.taylor_powers)

    @property
    def param_names(self) -> tuple[str, ...]:
        """Public parameter names of :func:`junocam_chain` for this configuration."""
        return ("p1", "p2", "p3", "p4", "p5", "p6", "p7") + self.radial().coefficient_names


#: d(p6, p7) of the swath pixel
_EYE2 = np.eye(2)


def _b1(B1) -> np.ndarray:
    if B1 is None:
        return np.eye(3)
    m = as_finite_array(B1, "B1")
    if m.shape != (3, 3):
        raise InputError(f"B1 must be a 3x3 matrix, got shape {m.shape}")
    return m


def junocam_chain(config: JunoCamConfig | None = None, subframe=0, B1=None) -> Chain:
    """The JunoCam model B1 -> B2 -> B3 -> B4 -> B5 -> U6 -> U7 -> TDI -> swath.

    Parameters
    ----------
    config : JunoCamConfig, optional
        Default ``JunoCamConfig()`` (red readout region, Brown K1 and K2).
    subframe : array_like of int
        Subframe index ``s`` of each point, broadcasting against the leading axes
        of the input directions (shape ``(n_stars,)`` for ``(n_stars, 3)``).
    B1 : array_like, shape (3, 3), optional
        Initial J2000 -> camera(subframe 0) transformation (eq 50), default
        identity. Need not be orthonormal.

    Returns
    -------
    Chain
        Input: J2000 direction (3,). Output: swath pixel (2,), px. Public parameters
        ``config.param_names``, e.g. ``p1, p2, p3, p4, p5, p6, p7, K1, K2``.
    """
    config = JunoCamConfig() if config is None else config
    stages = [
        ("B1", LinearMap(_b1(B1))),
        ("B2", ElementaryRotation("z", "p1")),
        ("B3", ElementaryRotation("y", "p2")),
        ("B4", ElementaryRotation("x", "p3")),
        ("B5", SubframeRotation(subframe, "p4", n_subframes=config.subframes)),
        ("U6", Pinhole()),
        ("U7", config.radial()),
        ("TDI", TDIShift(config.tdi_steps)),
        ("swath", SwathMapping(config.readout_start_line, config.framelet_lines, subframe,
                               n_subframes=config.subframes)),
    ]
    return Chain(stages)


class JunoCamModel(Transform):
    """The JunoCam chain with its per-row subframes, as one measurement model.

    A :class:`~alignest.estimation.problem.MeasurementProblem` evaluates its model
    on all rows at once; the subframe index is per-row configuration, so a
    sub-problem (outlier rejection, a subset of stars) needs the model restricted
    to its rows: :meth:`select_rows`.

    Parameters
    ----------
    config : JunoCamConfig
    subframe : array_like of int, shape (n_rows,)
        Subframe ``s`` of each row.
    B1 : array_like, shape (3, 3), optional
        Initial linear map J2000 -> camera(subframe 0), eq 50 (default identity).

    Notes
    -----
    Input: J2000 unit vector (3,); output: swath pixel (2,), px; parameters
    ``config.param_names`` (``p1 .. p7, K1, K2`` by default). Evaluation is
    :func:`junocam_chain` with the same arguments, except for two closed-form
    paths used when every row shares one parameter vector (the case of a
    calibration) with the Brown-Conrady distortion: values only, and values with
    the parameter Jacobian (``dy_dx`` not needed, as in
    ``MeasurementProblem.linearize``). With ``R0 = B4 B3 B2 B1``, the camera
    vector ``c = B5(s p4) R0 v`` (eqs 51-73), ``X = -c_x / c_z``,
    ``Y = -c_y / c_z`` (eq 78), ``rho = p5^2 (X^2 + Y^2)`` and
    ``f = 1 + K1 rho + K2 rho^2`` (eq 87, Brown form):

        y = (p6 + p5 f X,  p7 + p5 f Y + 128 s - 306 + (1 - w)/2)

        dy/dp5 = (f + 2 rho f') (X, Y),   dy/dK1 = p5 rho (X, Y),
        dy/dK2 = p5 rho^2 (X, Y),         dy/dp6 = (1, 0), dy/dp7 = (0, 1),
        dy/dq  = A (dX/dq, dY/dq)  for q = p1 .. p4,
        A = p5 (f I + 2 p5^2 f' (X, Y)(X, Y)^T),   f' = K1 + 2 K2 rho,
        dX/dq = -(dc_x/dq + X dc_z/dq) / c_z   (and Y with c_y),

    with ``dc/dp_k = B5 (dR0/dp_k) v`` for ``k = 1, 2, 3`` and
    ``dc/dp4 = s (0, -c_z, c_y)``. They give the chain's values to rounding (tested);
    rows behind the camera, per-row parameters, the Taylor form and second
    derivatives take the general chain.
    """

    n_in = 3
    n_out = 2
    supports_second = True
    default_name = "junocam"
    rows_reshapable = False  # the subframes are per row

    def __init__(self, config: JunoCamConfig | None = None, subframe=0, B1=None):
        self.config = JunoCamConfig() if config is None else config
        self.subframe = np.array(as_subframe_index(subframe, n_subframes=self.config.subframes))
        self.subframe.setflags(write=False)
        self.B1 = np.array(_b1(B1), dtype=float)
        self.B1.setflags(write=False)
        self.param_names = self.config.param_names
        self._closed_form = self.config.distortion == "brown"
        c = self.config
        self._y_offset = (c.framelet_lines * self.subframe.astype(float) - c.readout_start_line
                          + TDIShift(c.tdi_steps).shift)
        self._subframe_f = self.subframe.astype(float)

    @cached_property
    def chain(self) -> Chain:
        """:func:`junocam_chain` of this model (built when first needed: the closed
        forms of a calibration do not use it)."""
        return junocam_chain(self.config, self.subframe, self.B1)

    def select_rows(self, rows) -> JunoCamModel:
        """The model for the rows ``rows`` (indices into ``subframe``)."""
        rows = np.asarray(rows)
        if self.subframe.ndim == 0:
            return self
        return JunoCamModel(self.config, self.subframe[rows], self.B1)

    def with_subframe(self, subframe) -> JunoCamModel:
        """The same camera and ``B1`` with other subframes."""
        return JunoCamModel(self.config, subframe, self.B1)

    # -- closed-form first-order paths --------------------------------------------------
    def _shared_params(self, x: np.ndarray, p: np.ndarray) -> np.ndarray | None:
        """The one parameter vector of all rows, or None if the closed form does not apply."""
        if not self._closed_form or x.ndim != 2 or self.subframe.ndim > 1:
            return None
        if self.subframe.ndim == 1 and self.subframe.shape[0] != x.shape[0]:
            return None
        if p.ndim == 1:
            return p
        if p.ndim == 2 and p.shape[0] in (1, x.shape[0]):
            if p.shape[0] == 1 or p.strides[0] == 0 or np.all(p == p[0]):
                return p[0]
        return None

    def _closed(self, x: np.ndarray, p: np.ndarray, jacobian: bool) -> Evaluation | None:
        q = self._shared_params(x, p)
        if q is None:
            return None
        p1, p2, p3, p4, p5, p6, p7 = q[:7].tolist()
        K1 = float(q[7])
        K2 = float(q[8]) if len(q) > 8 else 0.0
        # B2, B3, B4 (eqs 53, 60, 66) and their derivatives, entry by entry
        (c1, c2, c3), (s1, s2, s3) = np.cos(q[:3]).tolist(), np.sin(q[:3]).tolist()
        mats = np.array([
            [[c1, -s1, 0.0], [s1, c1, 0.0], [0.0, 0.0, 1.0]],
            [[c2, 0.0, -s2], [0.0, 1.0, 0.0], [s2, 0.0, c2]],
            [[1.0, 0.0, 0.0], [0.0, c3, -s3], [0.0, s3, c3]],
            [[-s1, -c1, 0.0], [c1, -s1, 0.0], [0.0, 0.0, 0.0]],
            [[-s2, 0.0, -c2], [0.0, 0.0, 0.0], [c2, 0.0, -s2]],
            [[0.0, 0.0, 0.0], [0.0, -s3, -c3], [0.0, c3, -s3]]])
        b2, b3, b4 = mats[0], mats[1], mats[2]
        u = ((b4 @ (b3 @ b2)) @ self.B1) @ x.T  # R0 v, (3, n)
        a = self._subframe_f * p4
        ca, sa = np.cos(a), np.sin(a)
        cx = u[0]
        cy = ca * u[1] - sa * u[2]
        cz = sa * u[1] + ca * u[2]
        if not cz.max(initial=-1.0) < 0.0:
            return None  # the general path raises or masks, naming the rows
        n = x.shape[0]
        w = -1.0 / cz
        X = cx * w
        Y = cy * w
        rho = (X * X + Y * Y) * (p5 * p5)
        f = rho * K1 if K2 == 0.0 else rho * (K1 + K2 * rho)
        f += 1.0
        pf = f * p5
        y = np.empty((n, 2))
        np.multiply(pf, X, out=y[:, 0])
        y[:, 0] += p6
        yy = np.multiply(pf, Y, out=y[:, 1])
        yy += p7
        yy += self._y_offset
        if not jacobian:
            return Evaluation(y=y)
        # dR0/dp_k v for k = 1, 2, 3, and through B5(s p4): dc/dp_k, (3, 3, n)
        left = mats[[2, 2, 5]]
        mid = mats[[1, 4, 1]]
        right = mats[[3, 0, 0]]
        du = (((left @ mid) @ right) @ self.B1).reshape(9, 3) @ x.T
        du = du.reshape(3, 3, n)
        dcx = du[:, 0]
        dcy = ca * du[:, 1] - sa * du[:, 2]
        dcz = sa * du[:, 1] + ca * du[:, 2]
        # d(X, Y)/d(p1 .. p4): D[k, 0] = dX/dp_k, D[k, 1] = dY/dp_k
        D = np.empty((4, 2, n))
        np.multiply(X, dcz, out=D[:3, 0])
        D[:3, 0] += dcx
        D[:3, 0] *= w
        np.multiply(Y, dcz, out=D[:3, 1])
        D[:3, 1] += dcy
        D[:3, 1] *= w
        ws = w * self._subframe_f  # dc/dp4 = s (0, -c_z, c_y)
        np.multiply(ws * X, cy, out=D[3, 0])
        t = Y * cy
        t -= cz
        np.multiply(ws, t, out=D[3, 1])
        # pixel = p5 f (X, Y) + ...: d/dq = p5 f D + p5 g (X, Y) ((X, Y) . D),
        # g = 2 p5^2 f', f' = K1 + 2 K2 rho
        fp = K1 if K2 == 0.0 else K1 + (2.0 * K2) * rho
        pg = fp * (2.0 * p5 * p5 * p5)
        proj = D[:, 0] * X
        proj += D[:, 1] * Y
        J = D * pf
        J[:, 0] += proj * (X * pg)
        J[:, 1] += proj * (Y * pg)
        jac = np.empty((n, 2, self.n_params))
        jac[:, :, :4] = J.transpose(2, 1, 0)
        h = rho * (2.0 * fp)
        h += f
        np.multiply(X, h, out=jac[:, 0, 4])
        np.multiply(Y, h, out=jac[:, 1, 4])
        jac[:, :, 5:7] = _EYE2
        p5rho = rho * p5
        np.multiply(X, p5rho, out=jac[:, 0, 7])
        np.multiply(Y, p5rho, out=jac[:, 1, 7])
        if self.n_params > 8:
            p5rho *= rho
            np.multiply(X, p5rho, out=jac[:, 0, 8])
            np.multiply(Y, p5rho, out=jac[:, 1, 8])
        return Evaluation(y=y, dy_dx=None, dy_dp=jac)

    def _evaluate_parameter_jacobian(self, x, p, on_invalid) -> Evaluation | None:
        return self._closed(x, p, jacobian=True)

    def _evaluate(self, x, p, jacobians, second, on_invalid) -> Evaluation:
        if not jacobians and not second:
            ev = self._closed(x, p, jacobian=False)
            if ev is not None:
                return ev
        return self.chain._evaluate(x, p, jacobians, second, on_invalid)

    def __repr__(self) -> str:
        return (f"JunoCamModel(params={list(self.param_names)}, rows={self.subframe.size}, "
                f"config={self.config})")


def seam_neighbours(swath_y, framelet_lines: int = 128, n_subframes: int | None = None,
                    margin_px: float = 4.0) -> np.ndarray:
    """The neighbouring subframe a blip near a framelet seam may belong to.

    A blip at swath ``y`` belongs to subframe ``s = floor(y / framelet_lines)``
    (:func:`subframe_of`), but measurement noise can carry it across the seam
    between two framelets. For a blip within ``margin_px`` of the seam below its
    framelet (``y - s L < margin``) the candidate is ``s - 1``; within
    ``margin_px`` of the seam above (``(s + 1) L - y <= margin``) it is ``s + 1``.

    Parameters
    ----------
    swath_y : array_like
        Measured swath y, px.
    framelet_lines : int
        Framelet height ``L``, px.
    n_subframes : int, optional
        Candidates outside ``0 .. n_subframes - 1`` are dropped.
    margin_px : float
        Distance from the seam, px (>= 0; 0 gives no candidates).

    Returns
    -------
    ndarray of int64
        The alternative subframe of each blip, -1 where there is none.
    """
    m = float(margin_px)
    if not np.isfinite(m) or m < 0:
        raise InputError(f"margin_px must be a finite number >= 0, got {margin_px!r}")
    y = as_finite_array(swath_y, "swath_y")
    s = subframe_of(y, framelet_lines, n_subframes)
    below = y - s * framelet_lines
    above = (s + 1) * framelet_lines - y
    alt = np.full(s.shape, -1, dtype=np.int64)
    if m == 0:
        return alt
    alt = np.where(below < m, s - 1, alt)
    alt = np.where((above <= m) & (above < below), s + 1, alt)
    alt = np.where(alt < 0, -1, alt)
    if n_subframes is not None:
        alt = np.where(alt >= n_subframes, -1, alt)
    return alt


def parameter_vector(values: Mapping[str, float] | Sequence[float] | np.ndarray,
                     config: JunoCamConfig | None = None) -> np.ndarray:
    """Parameter vector in chain order from a ``{name: value}`` mapping or an array.

    Parameters
    ----------
    values : mapping of str to float, or array_like of shape (..., n_params)
        A mapping must give exactly ``config.param_names``.
    config : JunoCamConfig, optional

    Returns
    -------
    ndarray, shape (..., n_params)
    """
    config = JunoCamConfig() if config is None else config
    names = config.param_names
    if isinstance(values, Mapping):
        missing = [n for n in names if n not in values]
        unknown = [n for n in values if n not in names]
        if missing or unknown:
            raise InputError(
                f"JunoCam parameters: missing {missing}, unknown {unknown} "
                f"(expected {list(names)})"
            )
        return as_finite_array([values[n] for n in names], "parameters")
    return as_finite_array(values, "parameters", last_dim=len(names))


def reference_rotation(p, B1=None) -> np.ndarray:
    """``R0 = B4(p3) B3(p2) B2(p1) B1``, J2000 -> camera frame of subframe 0.

    Parameters
    ----------
    p : array_like, shape (..., >= 3)
        Parameter vector; only ``p1, p2, p3`` (the first three entries, rad) are used.
    B1 : array_like, shape (3, 3), optional

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    p = as_finite_array(p, "p")
    if p.ndim == 0 or p.shape[-1] < 3:
        raise InputError(f"p must hold at least p1, p2, p3 in its last axis, got shape {p.shape}")
    b2 = elementary_matrix("z", p[..., 0])
    b3 = elementary_matrix("y", p[..., 1])
    b4 = elementary_matrix("x", p[..., 2])
    return b4 @ b3 @ b2 @ _b1(B1)


def subframe_of(swath_y, framelet_lines: int = 128, n_subframes: int | None = None
                ) -> np.ndarray:
    """Subframe of a swath line: ``floor(swath_y / framelet_lines)``.

    Parameters
    ----------
    swath_y : array_like
        Swath y coordinate, px (bottom-up).
    framelet_lines : int
        Lines per framelet (128).
    n_subframes : int, optional
        If given, the result must be below it.

    Returns
    -------
    ndarray of int64

    Raises
    ------
    InputError
        For non-finite ``swath_y``, ``swath_y < 0``, or a subframe ``>= n_subframes``.
    """
    y = as_finite_array(swath_y, "swath_y")
    if isinstance(framelet_lines, bool) or not isinstance(framelet_lines, int | np.integer) \
            or framelet_lines < 1:
        raise InputError(f"framelet_lines must be an integer >= 1, got {framelet_lines!r}")
    s = np.floor(y / framelet_lines).astype(np.int64)
    if np.any(s < 0):
        bad = tuple(int(i) for i in np.argwhere(s < 0)[0])
        raise InputError(f"swath_y entry {bad} = {float(y[bad])!r} is below the swath (y < 0)")
    return as_subframe_index(s, "subframe of swath_y", n_subframes=n_subframes)


@dataclass(frozen=True)
class SwathInversion:
    """Result of :func:`invert_swath`.

    Attributes
    ----------
    directions : ndarray, shape (..., 3)
        Unit J2000 directions (NaN where not converged, with ``on_invalid="mask"``).
    subframe : ndarray of int, shape (...)
        Subframe index used for each point.
    undistorted : ndarray, shape (..., 2)
        CCD position before distortion (the output of U6), px.
    residual_px : ndarray, shape (...)
        Final ``|U7(undistorted) - distorted|``, px (as the radial residual).
    iterations : ndarray of int, shape (...)
        Newton iterations used per point.
    converged : ndarray of bool, shape (...)
        ``residual_px <= tol`` with a locally invertible distortion.
    tol : float
        Tolerance used, px.
    """

    directions: np.ndarray
    subframe: np.ndarray
    undistorted: np.ndarray
    residual_px: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    tol: float


def _undistort(radial: RadialDistortion, w: np.ndarray, c: np.ndarray, k: np.ndarray,
               tol: float, max_iter: int):
    """Newton on the radius: solve ``r f(r) = rho`` with ``rho = |w - c|``."""
    dw = w - c
    rho = np.sqrt(np.sum(dw * dw, axis=-1))
    r = rho.copy()
    iterations = np.zeros(rho.shape, dtype=np.int64)
    f, fp = radial.radial_factor(r, k)
    phi = r * f - rho
    dphi = f + r * fp
    done = np.abs(phi) <= tol
    bad = ~done & ~(dphi > 0.0)
    for _ in range(max_iter):
        active = ~done & ~bad
        if not np.any(active):
            break
        step = np.where(active, phi / np.where(active, dphi, 1.0), 0.0)
        r_new = r - step
        r_new = np.where(r_new <= 0.0, 0.5 * r, r_new)  # stay on r > 0
        r = np.where(active, r_new, r)
        iterations += active
        f, fp = radial.radial_factor(r, k)
        phi = r * f - rho
        dphi = f + r * fp
        done = done | (active & (np.abs(phi) <= tol))
        bad = bad | (~done & ~(dphi > 0.0))
    # one polishing Newton step for the converged points (kept only where it helps):
    # Newton converges quadratically, so this takes the residual to round-off level
    ok = done & (dphi > 0.0)
    r_pol = np.where(ok, r - phi / np.where(ok, dphi, 1.0), r)
    f_pol, fp_pol = radial.radial_factor(r_pol, k)
    phi_pol = r_pol * f_pol - rho
    better = ok & (np.abs(phi_pol) < np.abs(phi)) & (r_pol > 0.0)
    r = np.where(better, r_pol, r)
    phi = np.where(better, phi_pol, phi)
    dphi = np.where(better, f_pol + r_pol * fp_pol, dphi)
    converged = done & (dphi > 0.0) & (np.abs(phi) <= tol)
    scale = np.where(rho > 0.0, r / np.where(rho > 0.0, rho, 1.0), 1.0)
    u = c + dw * scale[..., None]
    return u, np.abs(phi), iterations, converged


def invert_swath(swath_xy, params, config: JunoCamConfig | None = None, B1=None, *,
                 subframe=None, tol: float = DEFAULT_INVERSE_TOL_PX, max_iter: int = 50,
                 on_invalid: OnInvalid = "raise") -> SwathInversion:
    """Inverse of :func:`junocam_chain`: swath pixels -> unit J2000 directions, with diagnostics.

    Parameters
    ----------
    swath_xy : array_like, shape (..., 2)
        Swath positions, px.
    params : mapping or array_like of shape (..., n_params)
        Model parameters (names or chain order, see :func:`parameter_vector`).
    config : JunoCamConfig, optional
    B1 : array_like, shape (3, 3), optional
        Must be invertible.
    subframe : array_like of int, optional
        Subframe of each point; default ``subframe_of(swath_y)``.
    tol : float
        Stop the undistortion when ``|r f(r) - rho| <= tol`` px (default 1e-10 px).
    max_iter : int
        Newton iterations allowed per point.
    on_invalid : {"raise", "mask"}
        Non-converged points raise :class:`ConvergenceError` naming the first one,
        or become NaN rows with ``converged`` False.

    Returns
    -------
    SwathInversion
    """
    config = JunoCamConfig() if config is None else config
    if on_invalid not in ("raise", "mask"):
        raise InputError(f"on_invalid must be 'raise' or 'mask', got {on_invalid!r}")
    if not (np.isfinite(tol) and tol > 0):
        raise InputError(f"tol must be a positive number of px, got {tol!r}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, int | np.integer) or max_iter < 1:
        raise InputError(f"max_iter must be an integer >= 1, got {max_iter!r}")
    xy = as_finite_array(swath_xy, "swath_xy", last_dim=2)
    p = parameter_vector(params, config)
    b1 = _b1(B1)
    if abs(np.linalg.det(b1)) < 1e-12 * max(1.0, float(np.max(np.abs(b1)))) ** 3:
        raise InputError("B1 is singular: the inverse map needs an invertible B1")
    if subframe is None:
        s = subframe_of(xy[..., 1], config.framelet_lines, config.subframes)
    else:
        s = as_subframe_index(subframe, n_subframes=config.subframes)
    lead = lead_shape("swath_to_direction", xy.shape[:-1], p.shape[:-1], s.shape)
    xy = np.broadcast_to(xy, lead + (2,))
    p = np.broadcast_to(p, lead + (p.shape[-1],))
    s = np.broadcast_to(s, lead)
    p5 = p[..., 4]
    if np.any(p5 == 0.0):
        raise InputError("p5 = 0: the pinhole scale must be non-zero for the inverse map")
    # swath -> CCD (after TDI) -> CCD (before TDI): inverse of SwathMapping and TDIShift
    ccd = xy.copy()
    ccd[..., 1] += config.readout_start_line - config.framelet_lines * s
    ccd[..., 1] -= TDIShift(config.tdi_steps).shift
    # inverse of U7 (Newton on the radius)
    radial = config.radial()
    c = p[..., 5:7]
    u, residual, iterations, converged = _undistort(radial, ccd, c, p[..., 7:], tol, max_iter)
    if not np.all(converged) and on_invalid == "raise":
        idx = tuple(int(i) for i in np.argwhere(~converged)[0])
        raise ConvergenceError(
            f"swath_to_direction: undistortion (U7, Newton on the radius) did not reach "
            f"{tol:g} px for point {idx} at swath {xy[idx].tolist()} (residual "
            f"{float(residual[idx]):.3g} px after {int(iterations[idx])} iterations; "
            f"{int(np.count_nonzero(~converged))} point(s) failed): the distortion is not "
            "invertible there"
        )
    # inverse of U6 with z = -1: U6 = p5 (X, Y) + (p6, p7)
    cam = np.empty(lead + (3,))
    cam[..., :2] = (u - c) / p5[..., None]
    cam[..., 2] = -1.0
    # camera(s) -> camera(0) -> J2000: B5^T, then R0^-1 = B1^-1 B2^T B3^T B4^T
    b5 = elementary_matrix("x", s * p[..., 3])
    rot = elementary_matrix("x", p[..., 2]) @ elementary_matrix("y", p[..., 1]) \
        @ elementary_matrix("z", p[..., 0])  # B4 B3 B2, orthonormal
    w = np.einsum("...ji,...j->...i", rot, np.einsum("...ji,...j->...i", b5, cam))
    v = np.linalg.solve(b1, w[..., None])[..., 0]
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    if not np.all(converged):
        v = np.where(converged[..., None], v, np.nan)
        u = np.where(converged[..., None], u, np.nan)
    return SwathInversion(directions=v, subframe=np.array(s), undistorted=u,
                          residual_px=residual, iterations=iterations, converged=converged,
                          tol=float(tol))


def swath_to_direction(swath_xy, params, config: JunoCamConfig | None = None, B1=None, *,
                       subframe=None, tol: float = DEFAULT_INVERSE_TOL_PX, max_iter: int = 50,
                       on_invalid: OnInvalid = "raise") -> np.ndarray:
    """Unit J2000 directions of swath pixels (the inverse of :func:`junocam_chain`).

    Same arguments as :func:`invert_swath`; returns only ``directions``, shape
    ``(..., 3)``. The undistortion stops at ``|U7(u) - w| <= tol`` px (default
    1e-10 px); non-convergence raises :class:`ConvergenceError` (or NaN rows with
    ``on_invalid="mask"``).
    """
    return invert_swath(swath_xy, params, config, B1, subframe=subframe, tol=tol,
                        max_iter=max_iter, on_invalid=on_invalid).directions
