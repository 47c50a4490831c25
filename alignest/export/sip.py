"""FITS WCS ``TAN-SIP`` headers for the focal-plane model and for one JunoCam framelet.

The SIP convention (Shupe et al. 2005) writes a pixel -> sky map as

    u = p - CRPIX                                   pixel offset (FITS pixels, 1-based p)
    q = u + f(u),   f_k = sum A_p_q u^p v^q         2 <= p + q <= A_ORDER   (B for k = 2)
    (x, y) = CD q                                   intermediate world coordinates, deg
    (RA, Dec) = TAN^-1(x, y; CRVAL, LONPOLE = 180)

and optionally the reverse polynomials ``u = q + g(q)``, ``g = sum AP_p_q q^p q^q``
(``BP``). Our models run the other way (direction -> ideal -> distorted -> pixel),
so the header is built as follows (every model, the same code):

1. the reference direction ``b`` (the model's boresight) gives ``CRVAL``; its
   image is ``CRPIX`` exactly;
2. the exact Jacobian ``L = d pixel / d(xi, eta)`` at ``b`` (``xi, eta``: the
   gnomonic standard coordinates about ``b``, rad) gives ``CD = (180/pi) L^-1``;
3. on a dense grid of pixels over the detector, the model's inverse gives the
   directions, hence ``q = L (xi, eta)``; ``A/B`` are the least-squares fit of
   ``q - u`` in ``u`` (terms of degree 2..A_ORDER) and ``AP/BP`` that of
   ``u - q`` in ``q`` (degree 1..AP_ORDER);
4. the fit errors are measured through the model on a grid twice as dense:
   pixel -> SIP world -> model pixel (``fit_*_px``) and model world -> SIP pixel
   (``inverse_fit_*_px``), in detector pixels.

What the header cannot carry is returned as :class:`SipNote` items. Details and
measured accuracies: ``docs/exports.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .. import __version__
from .._validation import as_finite_array
from ..errors import ConvergenceError, InputError
from ..geometry.focal_plane import focal_to_unit, unit_to_focal
from ..geometry.monomials import MAX_ORDER, coefficient_names, parse_coefficient_name
from ..geometry.rotations import is_rotation_matrix, rotation_matrix
from ..instruments.junocam import (
    JunoCamConfig,
    junocam_chain,
    parameter_vector,
    reference_rotation,
    swath_to_direction,
)
from ..instruments.shuster_lopes import THETA_NAMES, Composition, sensor_chain
from ..transforms.elementary import elementary_matrix

__all__ = ["SipNote", "SipExport", "sip_header", "junocam_sip_header", "DEFAULT_ATTITUDE",
           "TARGET_PX"]

Status = Literal["absorbed", "approximated", "truncated", "not representable"]

#: a priori attitude used when none is given: boresight (sensor +z) at RA = Dec = 0,
#: sensor x toward +RA (east), sensor y toward +Dec (north); rows are the sensor axes
DEFAULT_ATTITUDE = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])

_DEG = 180.0 / math.pi

#: largest export error (px over the detector) the default orders aim at, and above which
#: the export warns (issue 13: 0.01 px)
TARGET_PX = 0.01
_NEWTON_TOL_PX = 1e-10
_NEWTON_MAX_ITER = 50


@dataclass(frozen=True)
class SipNote:
    """One thing the SIP header does not hold as a SIP coefficient.

    Attributes
    ----------
    item : str
        A parameter name (``"theta1"``, ``"a00"``, ``"K2"``) or a model feature
        (``"subframes"``, ``"pixel -> world"``).
    status : {"absorbed", "approximated", "truncated", "not representable"}
        ``absorbed``: carried exactly by other keywords (``where``);
        ``approximated``: represented by a least-squares fit (error in ``detail``);
        ``truncated``: beyond the polynomial order, only its fitted effect remains;
        ``not representable``: outside what one TAN-SIP header can describe.
    where : str
        The header keywords that carry it, or ``"-"``.
    detail : str
        What exactly happens.
    """

    item: str
    status: Status
    where: str
    detail: str


@dataclass(frozen=True)
class SipExport:
    """Result of :func:`sip_header` and :func:`junocam_sip_header`.

    Attributes
    ----------
    header_text : str
        The header: 80-character FITS cards separated by newlines, ending with
        ``END`` (read with ``astropy.io.fits.Header.fromstring(text, sep="\\n")``).
    unrepresented : tuple of SipNote
        What is absorbed into other keywords, approximated, truncated or not
        representable (nonzero parameters only).
    fit_rms_px, fit_max_px : float
        Error of the pixel -> world direction (A/B): a pixel mapped to the sky by
        the header and back to the detector by the model, detector px, over a check
        grid twice as dense as the fitting grid.
    inverse_fit_rms_px, inverse_fit_max_px : float
        Error of the world -> pixel direction (AP/BP) against the model, px.
    keywords : dict
        The header's keyword values by name (COMMENT cards excluded).
    sip_order, inverse_order : int
        ``A_ORDER = B_ORDER`` and ``AP_ORDER = BP_ORDER``.
    grid_shape : tuple of int
        Points of the fitting grid along x and y.
    order_search, inverse_order_search : tuple of (int, float)
        The orders tried and the largest error of each (px), when the order was
        chosen (not given): the lowest order whose largest error over the detector
        is at most :data:`TARGET_PX`, else the one with the smallest error.
    """

    header_text: str
    unrepresented: tuple[SipNote, ...]
    fit_rms_px: float
    fit_max_px: float
    inverse_fit_rms_px: float
    inverse_fit_max_px: float
    keywords: dict = field(repr=False)
    sip_order: int = 0
    inverse_order: int = 0
    grid_shape: tuple[int, int] = (0, 0)
    order_search: tuple[tuple[int, float], ...] = ()
    inverse_order_search: tuple[tuple[int, float], ...] = ()

    @property
    def warnings(self) -> tuple[str, ...]:
        """What to tell the user: each direction whose largest error over the detector
        exceeds :data:`TARGET_PX` (with the order that would help, if any)."""
        out = []
        for what, err, order, key in (
                ("pixel -> world (A/B)", self.fit_max_px, self.sip_order, "sip_order"),
                ("world -> pixel (AP/BP)", self.inverse_fit_max_px, self.inverse_order,
                 "inverse_order")):
            if err > TARGET_PX:
                hint = (f"raise the order ({key}, at most {MAX_ORDER})" if order < MAX_ORDER
                        else f"order {MAX_ORDER} is the highest")
                out.append(f"the SIP header's {what} error reaches {err:.3g} px over the "
                           f"detector, more than {TARGET_PX:g} px at order {order}: {hint}")
        return tuple(out)

    def order_choice(self) -> str:
        """How ``A_ORDER`` and ``AP_ORDER`` were chosen, in words."""
        parts = []
        for what, order, search in (("A_ORDER = B_ORDER", self.sip_order, self.order_search),
                                    ("AP_ORDER = BP_ORDER", self.inverse_order,
                                     self.inverse_order_search)):
            if not search:
                parts.append(f"{what} = {order} as given")
                continue
            tried = ", ".join(f"{k}: {e:.2g} px" for k, e in search)
            parts.append(f"{what} = {order}, the lowest order from {search[0][0]} whose "
                         f"largest error over the detector is <= {TARGET_PX:g} px (tried "
                         f"{tried})" if search[-1][1] <= TARGET_PX else
                         f"{what} = {order}, the order with the smallest error (none from "
                         f"{search[0][0]} reaches {TARGET_PX:g} px; tried {tried})")
        return "; ".join(parts)

    def items(self, status: Status | None = None) -> tuple[str, ...]:
        """Items of :attr:`unrepresented`, optionally only those with ``status``."""
        return tuple(n.item for n in self.unrepresented if status is None or n.status == status)

    def fits_block(self) -> str:
        """The cards without separators, padded with blanks to a multiple of 2880 bytes."""
        raw = "".join(self.header_text.split("\n"))
        return raw + " " * (-len(raw) % 2880)


# --------------------------------------------------------------------------------------
# FITS cards
# --------------------------------------------------------------------------------------
def _fits_float(x: float) -> str:
    """A real value in at most 20 characters, with as many digits as fit (>= 13)."""
    x = float(x)
    if not math.isfinite(x):
        raise InputError(f"a FITS header value must be finite, got {x!r}")
    for digits in [None, *range(17, 9, -1)]:
        s = repr(x).upper() if digits is None else f"{x:.{digits}G}"
        mant, _, exp = s.partition("E")
        if "." not in mant:
            mant += ".0"
        s = mant + ("E" + exp if exp else "")
        if len(s) <= 20:
            return s
    raise AssertionError(x)  # pragma: no cover


def _card(key: str, value=None, comment: str | None = None) -> str:
    key = key.upper()
    if len(key) > 8:  # pragma: no cover - internal keywords are short
        raise InputError(f"FITS keyword {key!r} is longer than 8 characters")
    if isinstance(value, str):
        v = ("'" + value.replace("'", "''").ljust(8) + "'").ljust(20)
    elif isinstance(value, bool):
        v = ("T" if value else "F").rjust(20)
    elif isinstance(value, int | np.integer):
        v = str(int(value)).rjust(20)
    else:
        v = _fits_float(value).rjust(20)
    card = f"{key:<8}= {v}"
    if comment:
        card += " / " + comment
    return card[:80].ljust(80)


def _comment_cards(text: str) -> list[str]:
    words, out, line = text.split(), [], ""
    for w in words:
        if line and len(line) + 1 + len(w) > 72:
            out.append(("COMMENT " + line).ljust(80))
            line = w
        else:
            line = f"{line} {w}" if line else w
    if line:
        out.append(("COMMENT " + line[:72]).ljust(80))
    return out


# --------------------------------------------------------------------------------------
# the generic fit
# --------------------------------------------------------------------------------------
@dataclass
class _Model:
    """A camera model for the fit: reference direction, forward (with Jacobian), inverse."""

    b: np.ndarray
    forward: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
    inverse: Callable[[np.ndarray], np.ndarray]
    size: tuple[int, int]


def _exponents(order: int, min_degree: int) -> list[tuple[int, int]]:
    return [(d - j, j) for d in range(min_degree, order + 1) for j in range(d + 1)]


def _design(z: np.ndarray, ex: list[tuple[int, int]], scale: float) -> np.ndarray:
    zs = z / scale
    top = max(p + q for p, q in ex)
    xp = np.ones((top + 1, len(zs)))
    yp = np.ones((top + 1, len(zs)))
    for k in range(1, top + 1):
        xp[k] = xp[k - 1] * zs[:, 0]
        yp[k] = yp[k - 1] * zs[:, 1]
    return np.stack([xp[p] * yp[q] for p, q in ex], axis=-1)


def _fit(z: np.ndarray, target: np.ndarray, order: int, min_degree: int):
    """Least-squares coefficients (real units) of ``target ~ sum c_pq z^p z^q``."""
    ex = _exponents(order, min_degree)
    scale = float(np.max(np.abs(z))) or 1.0
    design = _design(z, ex, scale)
    coef, *_ = np.linalg.lstsq(design, target, rcond=None)
    factor = np.array([scale ** (p + q) for p, q in ex])
    return ex, coef / factor[:, None]


def _evaluate(z: np.ndarray, ex: list[tuple[int, int]], coef: np.ndarray) -> np.ndarray:
    return _design(z, ex, 1.0) @ coef


def _grid(size: tuple[int, int], step: float) -> tuple[np.ndarray, tuple[int, int]]:
    nx, ny = size
    mx = max(int(math.ceil(nx / step)) + 1, 12)
    my = max(int(math.ceil(ny / step)) + 1, 12)
    gx = np.linspace(0.5, nx + 0.5, mx)
    gy = np.linspace(0.5, ny + 0.5, my)
    xx, yy = np.meshgrid(gx, gy, indexing="xy")
    return np.stack([xx.ravel(), yy.ravel()], axis=-1), (mx, my)


def _tangent_basis(b: np.ndarray):
    ra = math.atan2(b[1], b[0]) % (2.0 * math.pi)
    dec = math.asin(max(-1.0, min(1.0, float(b[2]))))
    e = np.array([-math.sin(ra), math.cos(ra), 0.0])
    n = np.array([-math.sin(dec) * math.cos(ra), -math.sin(dec) * math.sin(ra), math.cos(dec)])
    b = np.array([math.cos(dec) * math.cos(ra), math.cos(dec) * math.sin(ra), math.sin(dec)])
    return ra, dec, b, e, n


def _standard(d: np.ndarray, b, e, n, what: str) -> np.ndarray:
    db = d @ b
    if np.any(db <= 1e-12):
        k = int(np.argmin(db))
        raise InputError(f"{what}: direction {k} is 90 degrees or more from the reference "
                         "direction; the TAN projection cannot represent it")
    return np.stack([d @ e, d @ n], axis=-1) / db[:, None]


def _choose(orders: Sequence[int], errors: Callable[[int], tuple]):
    """Fit each order in turn until one's largest error is at most :data:`TARGET_PX`.

    Returns the chosen ``(order, fit, errors)`` and the search ``((order, max), ...)``
    (empty when a single order was given): the lowest order meeting the target, else
    the one with the smallest largest error.
    """
    tried = []
    for order in orders:
        fit, err = errors(order)
        tried.append((order, fit, err))
        if float(np.max(err)) <= TARGET_PX:
            break
    best = tried[-1] if float(np.max(tried[-1][2])) <= TARGET_PX else min(
        tried, key=lambda t: float(np.max(t[2])))
    search = tuple((o, float(np.max(e))) for o, _, e in tried) if len(orders) > 1 else ()
    return best, search


def _build(model: _Model, sip_orders: Sequence[int], inverse_orders: Sequence[int],
           step: float, radesys: str, notes_for: Callable[[int], list[SipNote]], title: str,
           nonlinear: bool) -> SipExport:
    """The header, with ``A_ORDER`` chosen from ``sip_orders`` and ``AP_ORDER`` from
    ``inverse_orders`` (:func:`_choose`; one order each: that order)."""
    ra, dec, b, e, n = _tangent_basis(model.b / np.linalg.norm(model.b))
    crpix, jac = model.forward(b[None])
    crpix, jac = crpix[0], jac[0]
    lin = jac @ np.stack([e, n], axis=-1)  # d pixel / d(xi, eta), px per rad
    det = float(np.linalg.det(lin))
    if not math.isfinite(det) or abs(det) < 1e-12 * float(np.max(np.abs(lin))) ** 2:
        raise InputError("the model's Jacobian at the reference direction is singular")
    lin_inv = np.linalg.inv(lin)
    cd = _DEG * lin_inv

    pix, shape = _grid(model.size, step)
    dirs = model.inverse(pix)
    u = pix - crpix
    q = _standard(dirs, b, e, n, "detector grid") @ lin.T
    # errors are measured through the model on a grid twice as dense
    pix2, _ = _grid(model.size, step / 2.0)
    u2 = pix2 - crpix
    q_true = _standard(model.inverse(pix2), b, e, n, "check grid") @ lin.T

    def forward_errors(order):
        ex_a, coef_a = _fit(u, q - u, order, 2)
        xi_eta = (u2 + _evaluate(u2, ex_a, coef_a)) @ lin_inv.T
        d_sip = b + xi_eta[:, :1] * e + xi_eta[:, 1:] * n
        back, _ = model.forward(d_sip)
        return (ex_a, coef_a), np.linalg.norm(back - pix2, axis=-1)

    def inverse_errors(order):
        ex_ap, coef_ap = _fit(q, u - q, order, 1)
        pix_sip = crpix + q_true + _evaluate(q_true, ex_ap, coef_ap)
        return (ex_ap, coef_ap), np.linalg.norm(pix_sip - pix2, axis=-1)

    (sip_order, (ex_a, coef_a), err_fwd), search = _choose(sip_orders, forward_errors)
    (inverse_order, (ex_ap, coef_ap), err_inv), inv_search = _choose(inverse_orders,
                                                                     inverse_errors)
    stats = (float(np.sqrt(np.mean(err_fwd ** 2))), float(np.max(err_fwd)),
             float(np.sqrt(np.mean(err_inv ** 2))), float(np.max(err_inv)))
    notes = notes_for(inverse_order)

    notes = list(notes)
    if nonlinear:
        notes.append(SipNote(
            "pixel -> world", "approximated", "A_p_q, B_p_q",
            f"the inverse of the model (pixel -> ideal) is not a polynomial; A/B are its "
            f"least-squares fit of order {sip_order}: rms {stats[0]:.3g} px, max "
            f"{stats[1]:.3g} px over the detector"))

    kw: dict[str, float | int | str] = {}
    cards: list[str] = []

    def put(key, value, comment=None):
        kw[key] = value
        cards.append(_card(key, value, comment))

    put("NAXIS", 2, "number of image axes")
    put("NAXIS1", int(model.size[0]), "image width, px (the detector the fit covers)")
    put("NAXIS2", int(model.size[1]), "image height, px")
    put("WCSAXES", 2, "two image axes")
    put("CTYPE1", "RA---TAN-SIP", "gnomonic projection with SIP distortion")
    put("CTYPE2", "DEC--TAN-SIP", "gnomonic projection with SIP distortion")
    put("CUNIT1", "deg", "unit of CRVAL1 and CD1_j")
    put("CUNIT2", "deg", "unit of CRVAL2 and CD2_j")
    put("CRPIX1", float(crpix[0]), "image of the reference direction (1-based)")
    put("CRPIX2", float(crpix[1]), "image of the reference direction (1-based)")
    put("CRVAL1", ra * _DEG, "RA of the reference direction, deg")
    put("CRVAL2", dec * _DEG, "Dec of the reference direction, deg")
    put("CD1_1", float(cd[0, 0]), "deg per px")
    put("CD1_2", float(cd[0, 1]), "deg per px")
    put("CD2_1", float(cd[1, 0]), "deg per px")
    put("CD2_2", float(cd[1, 1]), "deg per px")
    put("LONPOLE", 180.0, "native longitude of the celestial pole, deg")
    put("RADESYS", radesys, "celestial reference system of the directions")
    for letter, col in (("A", 0), ("B", 1)):
        put(f"{letter}_ORDER", sip_order, "SIP pixel -> world polynomial order")
        for (p, qq), c in zip(ex_a, coef_a[:, col], strict=True):
            put(f"{letter}_{p}_{qq}", float(c))
    for letter, col in (("AP", 0), ("BP", 1)):
        put(f"{letter}_ORDER", inverse_order, "SIP world -> pixel polynomial order")
        for (p, qq), c in zip(ex_ap, coef_ap[:, col], strict=True):
            put(f"{letter}_{p}_{qq}", float(c))
    cards += _comment_cards(f"{title}. Written by alignest {__version__} "
                            "(alignest.export). Pixel coordinates are FITS 1-based "
                            "(centre of the first pixel = 1.0).")
    cards += _comment_cards(f"Fit on a {shape[0]} x {shape[1]} grid over "
                            f"{model.size[0]} x {model.size[1]} px. Pixel -> world: rms "
                            f"{stats[0]:.3g} px, max {stats[1]:.3g} px; world -> pixel "
                            f"(AP/BP): rms {stats[2]:.3g} px, max {stats[3]:.3g} px.")
    for note in notes:
        cards += _comment_cards(f"{note.item}: {note.status} ({note.where}).")
    cards.append("END".ljust(80))
    return SipExport(
        header_text="\n".join(cards), unrepresented=tuple(notes), fit_rms_px=stats[0],
        fit_max_px=stats[1], inverse_fit_rms_px=stats[2], inverse_fit_max_px=stats[3],
        keywords=kw, sip_order=sip_order, inverse_order=inverse_order, grid_shape=shape,
        order_search=search, inverse_order_search=inv_search)


def _order_arg(value, name: str, default: int) -> int:
    if value is None:
        return default
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not (
            2 <= value <= MAX_ORDER):
        raise InputError(f"{name} must be an integer from 2 to {MAX_ORDER}, got {value!r}")
    return int(value)


def _positive(value, name: str) -> float:
    x = float(as_finite_array(value, name))
    if x <= 0:
        raise InputError(f"{name} must be > 0, got {value!r}")
    return x


def _check_radesys(radesys: str) -> str:
    if not isinstance(radesys, str) or not radesys or len(radesys) > 68:
        raise InputError(f"radesys must be a non-empty string, got {radesys!r}")
    return radesys


# --------------------------------------------------------------------------------------
# the polynomial focal-plane model (Shuster & Lopes)
# --------------------------------------------------------------------------------------
def _coefficients(coefficients: Mapping[str, float], order: int | None):
    if not isinstance(coefficients, Mapping):
        raise InputError("coefficients must be a mapping {name: value}, e.g. {'a20': 1e-3}")
    parsed = {}
    for name in coefficients:
        pc = parse_coefficient_name(str(name))
        if pc is None:
            raise InputError(f"{name!r} is not a distortion coefficient name (a00, a10, ...)")
        parsed[name] = pc
    top = max((i + j for _, i, j in parsed.values()), default=0)
    if order is None:
        order = max(top, 1)
    if isinstance(order, bool) or not isinstance(order, int | np.integer) or not (
            0 <= order <= MAX_ORDER):
        raise InputError(f"order must be an integer from 0 to {MAX_ORDER}, got {order!r}")
    if top > order:
        raise InputError(f"coefficients of degree {top} given for order {order}")
    names = coefficient_names(int(order))
    values = np.array([float(as_finite_array(coefficients.get(n, 0.0), n)) for n in names])
    return int(order), names, values


def _newton(fun, x0: np.ndarray, target: np.ndarray, scale: float, what: str) -> np.ndarray:
    """Solve ``fun(x) = target`` (2-vectors, vectorised); ``scale`` converts to px."""
    x = x0.copy()
    for _ in range(_NEWTON_MAX_ITER):
        y, jac = fun(x)
        r = y - target
        err = np.max(np.abs(r)) * scale if r.size else 0.0
        if err <= _NEWTON_TOL_PX:
            return x
        x = x - np.linalg.solve(jac, r[..., None])[..., 0]
    y, _ = fun(x)
    r = np.linalg.norm(y - target, axis=-1) * scale
    k = int(np.argmax(r))
    if r[k] <= _NEWTON_TOL_PX:
        return x
    raise ConvergenceError(f"{what}: the model inverse did not converge for grid point {k} "
                           f"(residual {r[k]:.3g} px after {_NEWTON_MAX_ITER} Newton steps)")


def sip_header(
    coefficients: Mapping[str, float],
    *,
    focal_length_px: float,
    crpix: Sequence[float],
    detector_size: Sequence[int],
    theta: Sequence[float] = (0.0, 0.0, 0.0),
    order: int | None = None,
    sip_order: int | None = None,
    inverse_order: int | None = None,
    attitude=None,
    composition: Composition = "misalign-then-distort",
    grid_step_px: float | None = None,
    radesys: str = "ICRS",
) -> SipExport:
    """TAN-SIP header of the Shuster & Lopes focal-plane model (rotation, then distortion).

    The model: a direction ``d`` (inertial) has a priori sensor coordinates
    ``W = A d`` and ideal focal-plane point ``x = (W1, W2)/W3``; the rotation
    correction (collinearity with ``R(theta)``) and the distortion
    ``x' = x_m + F(x_m)`` (eq 29; eq 30 with ``composition``) give the observed
    point, and the pixel is ``crpix + focal_length_px * x'``.

    Parameters
    ----------
    coefficients : mapping of str to float
        Distortion coefficients by name (``a00, a10, ..., b00, ...``, focal-plane
        units); missing ones are zero.
    focal_length_px : float
        Focal length in pixels (pixel scale: px per focal-plane unit).
    crpix : (float, float)
        FITS pixel (1-based) of the a priori boresight ``x = 0`` without distortion.
        Pixel axis 1 runs along focal-plane x, axis 2 along y.
    detector_size : (int, int)
        ``(NAXIS1, NAXIS2)``: detector width (along x) and height (along y), px. The
        fit covers ``[0.5, NAXIS1 + 0.5] x [0.5, NAXIS2 + 0.5]``.
    theta : (float, float, float)
        Rotation correction ``theta1, theta2, theta3``, rad.
    order : int, optional
        Distortion order (default: the highest degree among ``coefficients``).
    sip_order : int, optional
        ``A_ORDER = B_ORDER``, 2 to 9. Default: the lowest order from
        ``max(order, 2)`` whose pixel -> world error is at most :data:`TARGET_PX`
        (0.01 px) everywhere on the check grid, else the order with the smallest
        error (``SipExport.order_search`` lists the orders tried, and
        ``SipExport.warnings`` says when the error exceeds the target). The inverse
        of the distortion is not a polynomial: a few px of cubic distortion need
        order 5 for 1e-3 px (``docs/exports.md``).
    inverse_order : int, optional
        ``AP_ORDER = BP_ORDER``, 2 to 9; default chosen like ``sip_order`` (the
        distortion itself is a polynomial of degree ``order``, represented exactly
        from that order on).
    attitude : array_like, shape (3, 3), optional
        A priori attitude ``A`` (inertial -> sensor axes, a rotation matrix);
        default :data:`DEFAULT_ATTITUDE` (boresight at RA = Dec = 0, x east, y north).
    composition : {"misalign-then-distort", "distort-then-misalign"}
        eq 29 (default; theta is absorbed exactly) or eq 30 (theta approximated).
    grid_step_px : float, optional
        Spacing of the fitting grid, px (default ``max(size) / 64``).
    radesys : str
        ``RADESYS`` of the inertial frame (default ``"ICRS"``).

    Returns
    -------
    SipExport

    Raises
    ------
    InputError
        Unknown coefficient names, bad orders, non-positive focal length or sizes,
        an attitude that is not a rotation, detector pixels 90 degrees or more from
        the boresight.
    ConvergenceError
        If the model cannot be inverted on the detector grid (a distortion that
        folds over).
    """
    order, names, lam = _coefficients(coefficients, order)
    f = _positive(focal_length_px, "focal_length_px")
    c0 = as_finite_array(crpix, "crpix")
    if c0.shape != (2,):
        raise InputError(f"crpix must be two numbers, got shape {c0.shape}")
    size = _size(detector_size)
    th = as_finite_array(theta, "theta")
    if th.shape != (3,):
        raise InputError(f"theta must be three angles (rad), got shape {th.shape}")
    a = DEFAULT_ATTITUDE if attitude is None else as_finite_array(attitude, "attitude")
    if a.shape != (3, 3) or not is_rotation_matrix(a, atol=1e-9):
        raise InputError("attitude must be a 3x3 rotation matrix (inertial -> sensor)")
    lowest = max(order, 2)
    sip_orders = _orders(sip_order, "sip_order", lowest)
    inverse_orders = _orders(inverse_order, "inverse_order", lowest)
    step = _step(grid_step_px, size)
    radesys = _check_radesys(radesys)
    if composition not in ("misalign-then-distort", "distort-then-misalign"):
        raise InputError(f"composition must be 'misalign-then-distort' or "
                         f"'distort-then-misalign', got {composition!r}")

    chain = sensor_chain(order, composition)
    p = np.concatenate([th, lam])
    n_terms = len(names) // 2
    const = lam[[0, n_terms]]

    def model_xy(x):
        ev = chain.evaluate(x, p)
        return ev.y, ev.dy_dx

    def forward(d):
        w = d @ a.T
        xy, jxy, _ = unit_to_focal(w, name="direction")
        y, jx = model_xy(xy)
        return c0 + f * y, f * (jx @ jxy @ a)

    def inverse(pix):
        target = (pix - c0) / f
        x = _newton(model_xy, target - const, target, f, "sip_header")
        w, _ = focal_to_unit(x, jacobian=False)
        return w @ a

    if composition == "misalign-then-distort":
        b = (rotation_matrix(th) @ a)[2]
    else:
        b = a[2]
    model = _Model(b=b, forward=forward, inverse=inverse, size=size)

    def notes_for(inverse_order):
        return _polynomial_notes(names, lam, th, order, inverse_order, composition, f)

    title = (f"Shuster & Lopes focal-plane model, distortion order {order}, "
             f"{'eq 29' if composition == 'misalign-then-distort' else 'eq 30'}")
    degrees = np.array([sum(parse_coefficient_name(n)[1:]) for n in names])
    nonlinear = bool(np.any(lam[degrees >= 2] != 0.0)) or (
        composition == "distort-then-misalign" and bool(np.any(th != 0.0)))
    return _build(model, sip_orders, inverse_orders, step, radesys, notes_for, title, nonlinear)


def _orders(value, name: str, lowest: int) -> tuple[int, ...]:
    """The orders to try: the one given, else ``lowest`` .. :data:`MAX_ORDER`."""
    if value is None:
        return tuple(range(lowest, MAX_ORDER + 1))
    return (_order_arg(value, name, lowest),)


def _size(detector_size) -> tuple[int, int]:
    try:
        nx, ny = detector_size
    except (TypeError, ValueError):
        raise InputError(f"detector_size must be (NAXIS1, NAXIS2), got {detector_size!r}") \
            from None
    for v in (nx, ny):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
            raise InputError(f"detector_size must be two integers >= 1, got {detector_size!r}")
    return int(nx), int(ny)


def _step(grid_step_px, size) -> float:
    if grid_step_px is None:
        return max(size) / 64.0
    return _positive(grid_step_px, "grid_step_px")


def _polynomial_notes(names, lam, th, order, inverse_order, composition, f) -> list[SipNote]:
    notes: list[SipNote] = []
    eq29 = composition == "misalign-then-distort"
    for k, name in enumerate(THETA_NAMES):
        if th[k] == 0.0:
            continue
        if eq29:
            where = "CD1_1..CD2_2" if name == "theta3" else "CRVAL1, CRVAL2, CD1_1..CD2_2"
            what = ("the roll about the boresight turns CD" if name == "theta3" else
                    "the tilt moves the reference direction (CRVAL) and turns CD")
            notes.append(SipNote(name, "absorbed", where,
                                 f"exactly: R(theta) is part of the attitude R(theta) A; {what}"))
        else:
            notes.append(SipNote(
                name, "approximated", "CRPIX, CD1_1..CD2_2, A/B, AP/BP",
                "the rotation acts after the distortion (eq 30): its value and slope at the "
                "reference pixel go into CRPIX and CD, its perspective remainder into the "
                "fitted polynomials"))
    for name, value in zip(names, lam, strict=True):
        if value == 0.0:
            continue
        letter, i, j = parse_coefficient_name(name)
        axis = "1" if letter == "a" else "2"
        if i + j == 0:
            notes.append(SipNote(
                name, "absorbed", f"CRPIX{axis}",
                f"exactly: CRPIX{axis} = crpix{axis} + focal_length_px * {name}, "
                f"{f * value:.6g} px from crpix{axis}" if eq29 else
                "exactly: CRPIX is the image of the a priori boresight, which the constant "
                "term moves (through the rotation of eq 30)"))
        elif i + j == 1:
            notes.append(SipNote(name, "absorbed", "CD1_1..CD2_2",
                                 "exactly: CD = (180/pi) / f * M^T (I + [[a10, a01], [b10, "
                                 "b01]])^-1, M the sky-to-sensor rotation at the boresight"))
        elif i + j > inverse_order:
            notes.append(SipNote(name, "truncated", "-",
                                 f"degree {i + j} exceeds AP_ORDER = BP_ORDER = {inverse_order}: "
                                 "only its least-squares effect on lower-order terms remains "
                                 "(see the AP/BP fit error)"))
    return notes


# --------------------------------------------------------------------------------------
# JunoCam: one framelet's static camera geometry
# --------------------------------------------------------------------------------------
def junocam_sip_header(
    params: Mapping[str, float],
    config: JunoCamConfig | None = None,
    *,
    subframe: int = 0,
    B1=None,
    sip_order: int | None = 9,
    inverse_order: int | None = None,
    grid_step_px: float = 8.0,
    radesys: str = "ICRS",
) -> SipExport:
    """TAN-SIP header of one JunoCam framelet (Eichstädt's model at subframe ``s``).

    The framelet image is the ``framelet_lines x width_px`` strip of subframe ``s``
    in the swath, with FITS pixel ``(p1, p2) = (swath_x + 0.5, swath_y - H s + 0.5)``
    (row 1 at the bottom, as in the swath). The world coordinates are J2000
    directions (``B1`` maps J2000 to the camera frame of subframe 0).

    Parameters
    ----------
    params : mapping of str to float
        All model parameters (``config.param_names``, e.g. ``p1 .. p7, K1, K2``).
    config : JunoCamConfig, optional
        Default ``JunoCamConfig()`` (red filter, Brown K1 and K2, 80 TDI steps).
    subframe : int
        Subframe ``s`` whose framelet the header describes.
    B1 : array_like, shape (3, 3), optional
        Initial J2000 -> camera transformation (default identity).
    sip_order : int or None
        ``A_ORDER = B_ORDER`` (default 9: the inverse of the radial distortion
        over a framelet that lies off the optical centre needs many more terms
        than the distortion's own degree 5; see ``docs/exports.md``). None: the
        lowest order from 2 whose largest error over the framelet is at most
        :data:`TARGET_PX`.
    inverse_order : int, optional
        ``AP_ORDER = BP_ORDER``; default the degree of the radial distortion (5
        with K2, 3 with K1 only), which represents it exactly.
    grid_step_px : float
        Spacing of the fitting grid, px.
    radesys : str
        ``RADESYS`` (default ``"ICRS"``).

    Returns
    -------
    SipExport
    """
    config = JunoCamConfig() if config is None else config
    if not isinstance(config, JunoCamConfig):
        raise InputError(f"config must be a JunoCamConfig, got {config!r}")
    p = parameter_vector(params, config)
    if p.ndim != 1:
        raise InputError("params must be one parameter set")
    if isinstance(subframe, bool) or not isinstance(subframe, int | np.integer) or not (
            0 <= subframe < config.subframes):
        raise InputError(f"subframe must be an integer from 0 to {config.subframes - 1}, "
                         f"got {subframe!r}")
    s = int(subframe)
    sip_orders = _orders(sip_order, "sip_order", 2)
    degree = max([pw + 1 if pw % 2 == 0 else sip_orders[-1]
                  for pw, k in zip(config.radial().powers, p[7:], strict=True) if k != 0.0]
                 + [2])
    inverse_order = _order_arg(inverse_order, "inverse_order", degree)
    step = _positive(grid_step_px, "grid_step_px")
    radesys = _check_radesys(radesys)
    chain = junocam_chain(config, subframe=s, B1=B1)
    h = config.framelet_lines
    b1 = np.eye(3) if B1 is None else as_finite_array(B1, "B1")

    def forward(d):
        ev = chain.evaluate(d, p)
        pix = ev.y + np.array([0.5, 0.5 - h * s])
        return pix, ev.dy_dx

    def inverse(pix):
        sw = pix + np.array([-0.5, h * s - 0.5])
        return swath_to_direction(sw, params, config, B1, subframe=s)

    r = elementary_matrix("x", s * p[3]) @ reference_rotation(p, b1)
    b = np.linalg.solve(r, np.array([0.0, 0.0, -1.0]))
    model = _Model(b=b, forward=forward, inverse=inverse, size=(config.width_px, h))

    def notes_for(inverse_order):
        return _junocam_notes(p, config, s, b1, inverse_order)

    title = (f"JunoCam (Eichstaedt 2016) framelet of subframe {s}, readout from CCD line "
             f"{config.readout_start_line:g}")
    nonlinear = bool(np.any(p[7:] != 0.0)) or any(n.item == "B1" and n.status == "approximated"
                                                  for n in notes_for(inverse_order))
    return _build(model, sip_orders, (inverse_order,), step, radesys, notes_for, title,
                  nonlinear)


def _junocam_notes(p, config: JunoCamConfig, s: int, b1, inverse_order: int) -> list[SipNote]:
    names = config.param_names
    v = dict(zip(names, p, strict=True))
    notes: list[SipNote] = []
    for n in ("p1", "p2", "p3"):
        if v[n] != 0.0:
            notes.append(SipNote(n, "absorbed", "CRVAL1, CRVAL2, CD1_1..CD2_2",
                                 "exactly: part of the camera attitude B5(s p4) B4 B3 B2 B1"))
    if not np.array_equal(b1, np.eye(3)):
        orth = np.allclose(b1 @ b1.T, np.eye(3), atol=1e-12) and np.linalg.det(b1) > 0
        if orth:
            notes.append(SipNote("B1", "absorbed", "CRVAL1, CRVAL2, CD1_1..CD2_2",
                                 "exactly: part of the camera attitude"))
        else:
            notes.append(SipNote("B1", "approximated", "CRVAL, CD, A/B, AP/BP",
                                 "B1 is not a rotation: the projection is a general "
                                 "perspective map; its linear part is in CD, the rest is "
                                 "fitted by the polynomials"))
    if v["p4"] != 0.0:
        notes.append(SipNote("p4", "absorbed", "CRVAL1, CRVAL2, CD1_1..CD2_2",
                             f"only the spin angle s p4 of subframe s = {s}, as part of its "
                             "attitude"))
    notes.append(SipNote(
        "subframes", "not representable", "-",
        f"a swath holds {config.subframes} framelets taken at spin angles s p4 "
        f"(B5(s p4)); one SIP header describes the static geometry of one framelet "
        f"(subframe {s}); write one header per subframe"))
    notes.append(SipNote("p5", "absorbed", "CD1_1..CD2_2", "exactly: the pixel scale"))
    notes.append(SipNote("p6", "absorbed", "CRPIX1", "exactly: CRPIX1 = p6 + 0.5"))
    notes.append(SipNote(
        "p7", "absorbed", "CRPIX2",
        f"exactly: CRPIX2 = p7 + (1 - w)/2 - L + 0.5 with L = {config.readout_start_line:g}"))
    notes.append(SipNote("TDI", "absorbed", "CRPIX2",
                         f"exactly: the centroid shift (1 - w)/2 = {(1 - config.tdi_steps) / 2:g} "
                         "lines"))
    for k, (n, power) in enumerate(zip(names[7:], config.radial().powers, strict=True)):
        if p[7 + k] == 0.0:
            continue
        if power % 2:
            notes.append(SipNote(n, "approximated", "A/B, AP/BP",
                                 f"an odd power r^{power} times the offset is not a polynomial "
                                 "in the pixel offsets: fitted in both directions"))
        elif power + 1 > inverse_order:
            notes.append(SipNote(n, "truncated", "-",
                                 f"its r^{power} term is of degree {power + 1} > AP_ORDER = "
                                 f"{inverse_order}: only its least-squares effect remains"))
    return notes
