"""Star catalogs: positions, proper motions, epochs, aberration and identifiers.

A :class:`Catalog` holds one row per star: an identifier (``"HIP 46390"``,
``"HR 3748"``), ICRS right ascension and declination in radians at the catalog
``epoch`` (a Julian year, e.g. 1991.25 for Hipparcos, 2000.0 for the BSC), a
magnitude, and proper motions in rad/yr (``pm_ra_cosdec`` is
``mu_alpha * cos(delta)``; zero when the catalog gives none).

Directions at another epoch
---------------------------
:meth:`Catalog.unit_vectors` propagates by the *space motion of the unit
vector*: with ``p0`` the catalog unit vector and the local tangent-plane basis

    e_alpha = (-sin a, cos a, 0),   e_delta = (-sin d cos a, -sin d sin a, cos d),

the direction at ``t`` is ``p(t) = p0 + (t - t0) * (mu_a* e_alpha + mu_d e_delta)``,
renormalised (linear motion in the tangent plane at the catalog epoch).
Parallax and radial velocity are ignored: the unit vectors are barycentric
(BCRS/ICRS) directions, and perspective acceleration, which needs the radial
velocity, is neglected (it grows as t**2 and matters only for nearby stars with
large proper motion and radial velocity: 0.34 arcsec for Barnard's star between
J1991.25 and 2014.1).

Stellar aberration
------------------
With an observer velocity ``v`` (km/s, ICRS axes, relative to the solar-system
barycentre), ``beta = v / c`` and ``gamma = 1 / sqrt(1 - |beta|^2)``, the apparent
direction of a star with (barycentric) unit vector ``u`` is the special-relativistic
formula

    u' = (u / gamma + (1 + (u . beta) / (1 + 1 / gamma)) beta) / (1 + u . beta),

which is exactly of unit length. For ``v`` perpendicular to ``u`` the star moves by
``arcsin(|beta|)`` towards the velocity (20.64 arcsec for 30 km/s; the classical
annual aberration constant 20.4955 arcsec corresponds to Earth's mean 29.78 km/s).
Light deflection by the Sun and planets is not modelled.

Identifiers
-----------
An identifier is a catalog prefix of letters and a number, optionally with
dash-separated groups (``TYC 4617-1044-1``). :func:`normalize_identifier` upper-cases
the prefix, puts one space before the number and strips leading zeros:
``"hip046390"``, ``"HIP46390"``, ``"hip 46390"`` and ``"HIP_46390"`` all become
``"HIP 46390"``. A bare number is rejected (is it HIP or HR?). A :class:`Catalog`
normalises its identifiers when it is built: those already canonical (all of
Hipparcos) are recognised by array operations on their characters and kept, only the
others are normalised one by one, with the same results (building the Hipparcos
catalog of 117,955 stars takes about 12 ms instead of 0.3-0.5 s).
"""

from __future__ import annotations

import datetime as _dt
import re
from collections.abc import Iterable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike

from .._validation import as_finite_array
from ..errors import InputError

__all__ = [
    "Catalog",
    "julian_year",
    "EpochLike",
    "normalize_identifier",
    "radec_to_unit",
    "unit_to_radec",
    "propagate_unit_vectors",
    "aberrate",
    "angular_separation",
    "J2000_JD",
    "JULIAN_YEAR_DAYS",
    "SPEED_OF_LIGHT_KM_S",
    "MAS_PER_RAD",
    "ARCSEC_PER_RAD",
]

J2000_JD = 2451545.0
"""Julian date of J2000.0 (2000 January 1, 12h TT)."""

JULIAN_YEAR_DAYS = 365.25
"""Length of the Julian year in days."""

SPEED_OF_LIGHT_KM_S = 299792.458
"""Speed of light in km/s."""

ARCSEC_PER_RAD = 180.0 * 3600.0 / np.pi
MAS_PER_RAD = ARCSEC_PER_RAD * 1000.0

EpochLike = float | str | _dt.date
"""A Julian year (float), a string ('J2000.0', '2014-02-07') or a date/datetime."""

_J2000_DATETIME = _dt.datetime(2000, 1, 1, 12, 0, 0)
_JEPOCH_RE = re.compile(r"^\s*[Jj]\s*([0-9]+(?:\.[0-9]*)?)\s*$")
_ID_RE = re.compile(r"^\s*([A-Za-z]{1,16})[\s_]*([0-9]+(?:-[0-9]+)*)\s*$")


# ----------------------------------------------------------------------------- epochs
def julian_year(date: EpochLike) -> float:
    """Return an epoch as a Julian year (``J2000.0 = 2000.0 = JD 2451545.0``).

    Parameters
    ----------
    date : float, str, datetime.date or datetime.datetime
        A Julian year (``2014.1``), a string ``"J1991.25"`` / ``"2000.0"``, an ISO
        date or date-time string (``"2014-02-07"``, ``"2014-02-07T12:34:56"``,
        optionally with ``Z`` or an offset), or a date/datetime object. A date
        without a time means 0h of that day. Naive date-times are taken as UTC
        and treated as TT: the difference (about a minute) moves a star by less
        than 1e-5 mas at 10 arcsec/yr.

    Returns
    -------
    float
        ``2000.0 + (JD - 2451545.0) / 365.25``.

    Raises
    ------
    InputError
        If ``date`` is not one of the forms above.
    """
    if isinstance(date, bool):
        raise InputError(f"epoch must be a Julian year or a date, got {date!r}")
    if isinstance(date, int | float | np.integer | np.floating):
        year = float(date)
        if not np.isfinite(year):
            raise InputError(f"epoch must be finite, got {date!r}")
        return year
    if isinstance(date, _dt.datetime):
        moment = date
    elif isinstance(date, _dt.date):
        moment = _dt.datetime(date.year, date.month, date.day)
    elif isinstance(date, str):
        text = date.strip()
        match = _JEPOCH_RE.match(text)
        if match:
            return float(match.group(1))
        try:
            year = float(text)
        except ValueError:
            pass
        else:
            if not np.isfinite(year):
                raise InputError(f"epoch must be finite, got {date!r}")
            return year
        try:
            moment = _dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
        except ValueError as exc:
            raise InputError(
                f"cannot read epoch {date!r}: give a Julian year (2014.1, 'J2000.0') "
                "or an ISO date ('2014-02-07', '2014-02-07T12:00:00')"
            ) from exc
    else:
        raise InputError(f"epoch must be a Julian year or a date, got {date!r}")
    if moment.tzinfo is not None:
        moment = moment.astimezone(_dt.UTC).replace(tzinfo=None)
    days = (moment - _J2000_DATETIME) / _dt.timedelta(days=1)
    return 2000.0 + days / JULIAN_YEAR_DAYS


# ------------------------------------------------------------------------ identifiers
def normalize_identifier(identifier: str) -> str:
    """Return the canonical form ``"PREFIX NUMBER"`` of a star identifier.

    Parameters
    ----------
    identifier : str
        E.g. ``"HIP46390"``, ``"hip 46390"``, ``"HR 3748"``, ``"TYC 4617-1044-1"``.

    Returns
    -------
    str
        Upper-case prefix, one space, number groups without leading zeros.

    Raises
    ------
    InputError
        If the text is not a letter prefix followed by a number (the message
        quotes the text; callers add the file and line).
    """
    if not isinstance(identifier, str):
        raise InputError(f"star identifier must be a string, got {identifier!r}")
    match = _ID_RE.match(identifier)
    if match is None:
        raise InputError(
            f"malformed star identifier {identifier!r}: expected a catalog prefix and a "
            "number such as 'HIP 46390' or 'HR 3748'"
        )
    prefix, number = match.groups()
    groups = "-".join(str(int(g)) for g in number.split("-"))
    return f"{prefix.upper()} {groups}"


#: above this many characters an identifier takes the per-id path (Python's int() refuses
#: numbers of more than 4300 digits; the fast path must not accept what it refuses)
_FAST_ID_WIDTH = 256
#: rows checked at a time by the fast path (bounds its scratch memory)
_FAST_ID_ROWS = 1 << 16
# character classes of the fast path: NUL (the padding of numpy strings), A-Z, blank,
# the digit 0, the digits 1-9, dash, anything else
_NUL, _UPPER, _BLANK, _ZERO, _DIGIT, _DASH, _OTHER = range(7)
_CLASS_OF = np.full(129, _OTHER, dtype=np.uint8)
_CLASS_OF[0] = _NUL
_CLASS_OF[ord("A"):ord("Z") + 1] = _UPPER
_CLASS_OF[ord(" ")] = _BLANK
_CLASS_OF[ord("0")] = _ZERO
_CLASS_OF[ord("1"):ord("9") + 1] = _DIGIT
_CLASS_OF[ord("-")] = _DASH
# the neighbours (class of a character, class of the next) a canonical identifier has:
# UPPER+ BLANK digits (DASH digits)* NUL*, where digits is ZERO or DIGIT+ of ZERO/DIGIT
_NEXT_OK = np.zeros((8, 8), dtype=bool)
for _this, _nexts in ((_UPPER, (_UPPER, _BLANK)), (_BLANK, (_ZERO, _DIGIT)),
                      (_ZERO, (_ZERO, _DIGIT, _DASH, _NUL)),
                      (_DIGIT, (_ZERO, _DIGIT, _DASH, _NUL)),
                      (_DASH, (_ZERO, _DIGIT)), (_NUL, (_NUL,))):
    _NEXT_OK[_this, list(_nexts)] = True
# three neighbours: both pairs allowed, and no group (after the blank or a dash) that
# starts with 0 followed by a digit
_THREE_OK = _NEXT_OK[:, :, None] & _NEXT_OK[None, :, :]
_THREE_OK[[_BLANK, _DASH], _ZERO, _ZERO] = False
_THREE_OK[[_BLANK, _DASH], _ZERO, _DIGIT] = False
_THREE_OK = _THREE_OK.ravel()
del _this, _nexts


def _canonical_identifiers(ids: np.ndarray) -> np.ndarray:
    """Which entries of a unicode array are already canonical (boolean, shape (n,)).

    Canonical is what :func:`normalize_identifier` returns: 1-16 upper-case ASCII
    letters, one blank, then number groups of ASCII digits separated by single dashes,
    none with a leading zero unless it is ``0``; nothing else. Checked without a Python
    loop on the classes of the code points (an ``(n, width)`` view of the array,
    trailing NULs its padding): every three neighbours must be three a canonical
    identifier has (which also excludes a group starting with 0 followed by a digit),
    the first character a letter, the last a digit (or padding) and the 17th not a
    letter. An entry marked True is returned unchanged by :func:`normalize_identifier`;
    one marked False may still be canonical (the caller normalises it one by one).
    """
    n = ids.shape[0]
    width = ids.dtype.itemsize // 4
    if (ids.dtype.kind != "U" or not ids.dtype.isnative or n == 0 or width < 3
            or width > _FAST_ID_WIDTH):
        return np.zeros(n, dtype=bool)
    if n > _FAST_ID_ROWS:
        return np.concatenate([_canonical_identifiers(ids[i:i + _FAST_ID_ROWS])
                               for i in range(0, n, _FAST_ID_ROWS)])
    codes = np.ascontiguousarray(ids).view(np.uint32).reshape(n, width)
    cls = _CLASS_OF.take(codes, mode="clip").astype(np.uint16)  # above 127: _OTHER
    three = (cls[:, :-2] << 6) | (cls[:, 1:-1] << 3) | cls[:, 2:]
    ok = np.all(_THREE_OK[three], axis=1)
    ok &= cls[:, 0] == _UPPER
    ok &= (cls[:, -1] == _NUL) | (cls[:, -1] == _ZERO) | (cls[:, -1] == _DIGIT)
    if width > 16:
        ok &= cls[:, 16] != _UPPER
    return ok


def _normalize_identifiers(ids: np.ndarray) -> np.ndarray:
    """:func:`normalize_identifier` of every entry of a 1-D array, as a unicode array.

    Entries already canonical (:func:`_canonical_identifiers`, e.g. all 117,955
    ``"HIP <n>"`` of Hipparcos) are kept as they are, the others normalised one by
    one; the result equals ``np.array([normalize_identifier(str(s)) for s in ids])``
    exactly (values, and the dtype: as wide as the longest identifier), and the first
    malformed entry raises the same error.
    """
    if ids.shape[0] == 0:
        return np.zeros(0, dtype="<U1")
    canonical = _canonical_identifiers(ids)
    if canonical.all():
        longest = int(np.max(np.char.str_len(ids)))
        return ids.astype(f"<U{max(longest, 1)}")
    items = ids.tolist()
    for i in np.flatnonzero(~canonical).tolist():
        items[i] = normalize_identifier(str(items[i]))
    return np.array(items, dtype=str)


# -------------------------------------------------------------------------- geometry
def radec_to_unit(ra: ArrayLike, dec: ArrayLike) -> np.ndarray:
    """Unit vectors ``(cos d cos a, cos d sin a, sin d)`` from angles in radians.

    Parameters
    ----------
    ra, dec : array_like
        Right ascension and declination (rad), broadcast together.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    ra = np.asarray(ra, dtype=float)
    dec = np.asarray(dec, dtype=float)
    cd = np.cos(dec)
    return np.stack(np.broadcast_arrays(cd * np.cos(ra), cd * np.sin(ra), np.sin(dec)), -1)


def unit_to_radec(u: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Right ascension in [0, 2 pi) and declination (rad) of vectors ``(..., 3)``.

    The vectors need not be normalised.
    """
    u = as_finite_array(u, "u", last_dim=3)
    x, y, z = u[..., 0], u[..., 1], u[..., 2]
    ra = np.mod(np.arctan2(y, x), 2.0 * np.pi)
    dec = np.arctan2(z, np.hypot(x, y))
    return ra, dec


def angular_separation(u: ArrayLike, v: ArrayLike) -> np.ndarray:
    """Angle (rad) between direction vectors, accurate at all separations.

    Parameters
    ----------
    u, v : array_like, shape (..., 3)
        Direction vectors (normalisation not required), broadcast together.

    Returns
    -------
    ndarray
        ``atan2(|u x v|, u . v)`` in [0, pi].
    """
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    cross = np.linalg.norm(np.cross(u, v), axis=-1)
    dot = np.sum(u * v, axis=-1)
    return np.arctan2(cross, dot)


def propagate_unit_vectors(ra: ArrayLike, dec: ArrayLike, pm_ra_cosdec: ArrayLike,
                           pm_dec: ArrayLike, dt_yr: ArrayLike) -> np.ndarray:
    """Unit vectors moved by their proper motion over ``dt_yr`` years.

    ``p(t) = p0 + dt * (pm_ra_cosdec * e_alpha + pm_dec * e_delta)``, renormalised
    (linear space motion of the unit vector in the tangent plane; parallax and
    radial velocity ignored).

    Parameters
    ----------
    ra, dec : array_like
        Catalog positions (rad).
    pm_ra_cosdec, pm_dec : array_like
        Proper motions (rad/yr); ``pm_ra_cosdec = mu_alpha cos(delta)``.
    dt_yr : float or array_like
        Target epoch minus catalog epoch (Julian years), broadcast with the rest.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    ra = np.asarray(ra, dtype=float)
    dec = np.asarray(dec, dtype=float)
    sa, ca = np.sin(ra), np.cos(ra)
    sd, cd = np.sin(dec), np.cos(dec)
    p0 = np.stack([cd * ca, cd * sa, sd], -1)
    e_a = np.stack([-sa, ca, np.zeros_like(ra)], -1)
    e_d = np.stack([-sd * ca, -sd * sa, cd], -1)
    dt = np.asarray(dt_yr, dtype=float)[..., None]
    p = p0 + dt * (np.asarray(pm_ra_cosdec, float)[..., None] * e_a
                   + np.asarray(pm_dec, float)[..., None] * e_d)
    return p / np.linalg.norm(p, axis=-1, keepdims=True)


def aberrate(u: ArrayLike, velocity_km_s: ArrayLike) -> np.ndarray:
    """Apply relativistic stellar aberration for an observer velocity.

    ``u' = (u / gamma + (1 + (u . beta) / (1 + 1 / gamma)) beta) / (1 + u . beta)``
    with ``beta = v / c`` (see the module docstring).

    Parameters
    ----------
    u : array_like, shape (..., 3)
        Barycentric unit vectors towards the stars (ICRS axes).
    velocity_km_s : array_like, shape (3,) or (..., 3)
        Observer velocity relative to the solar-system barycentre (km/s, ICRS
        axes), broadcast against ``u``.

    Returns
    -------
    ndarray, shape (..., 3)
        Apparent (proper) unit vectors as seen by the moving observer.

    Raises
    ------
    InputError
        If the velocity is non-finite or not slower than light.
    """
    u = as_finite_array(u, "u", last_dim=3)
    v = as_finite_array(velocity_km_s, "velocity_km_s", last_dim=3)
    beta = v / SPEED_OF_LIGHT_KM_S
    b2 = np.sum(beta * beta, axis=-1, keepdims=True)
    if np.any(b2 >= 1.0):
        raise InputError(
            f"velocity_km_s must be slower than light ({SPEED_OF_LIGHT_KM_S} km/s), got "
            f"{float(np.sqrt(np.max(b2)) * SPEED_OF_LIGHT_KM_S)} km/s"
        )
    inv_gamma = np.sqrt(1.0 - b2)
    ub = np.sum(u * beta, axis=-1, keepdims=True)
    w = u * inv_gamma + (1.0 + ub / (1.0 + inv_gamma)) * beta
    w = w / (1.0 + ub)
    return w / np.linalg.norm(w, axis=-1, keepdims=True)


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, copy=True)
    arr.setflags(write=False)
    return arr


# --------------------------------------------------------------------------- catalog
@dataclass(frozen=True, eq=False)
class Catalog:
    """An immutable star catalog (one row per star; arrays are read-only).

    Attributes
    ----------
    ids : ndarray of str, shape (n,)
        Canonical identifiers (``"HIP 46390"``), unique; see
        :func:`normalize_identifier`.
    ra, dec : ndarray, shape (n,)
        ICRS right ascension and declination (rad) at ``epoch``.
    mag : ndarray, shape (n,)
        Magnitude (Hipparcos Hp, BSC V, ...; NaN where the catalog gives none).
    pm_ra_cosdec, pm_dec : ndarray, shape (n,)
        Proper motion ``mu_alpha cos(delta)`` and ``mu_delta`` (rad/yr); zero
        where unknown.
    epoch : float
        Epoch of the positions (Julian year; Hipparcos 1991.25, BSC 2000.0).
    name : str
        Human-readable catalog name, used in error messages.
    """

    ids: np.ndarray
    ra: np.ndarray
    dec: np.ndarray
    mag: np.ndarray
    pm_ra_cosdec: np.ndarray
    pm_dec: np.ndarray
    epoch: float
    name: str = "catalog"

    def __post_init__(self):
        set_ = object.__setattr__
        ids = np.asarray(self.ids)
        if ids.ndim != 1:
            raise InputError(f"catalog {self.name!r}: ids must be 1-D, got shape {ids.shape}")
        n = ids.shape[0]
        ids = _normalize_identifiers(ids)
        ordered = np.sort(ids, kind="stable")  # a merge sort: fast on runs (Hipparcos)
        repeated = ordered[1:] == ordered[:-1]
        if np.any(repeated):
            dup = str(ordered[1:][repeated][0])  # the first in sorted order
            raise InputError(f"catalog {self.name!r}: identifier {dup!r} appears "
                             f"{int(np.count_nonzero(ids == dup))} times")
        set_(self, "ids", _readonly(ids))
        for field in ("ra", "dec", "pm_ra_cosdec", "pm_dec"):
            arr = as_finite_array(getattr(self, field), f"catalog {self.name!r} {field}")
            if arr.shape != (n,):
                raise InputError(f"catalog {self.name!r}: {field} must have shape ({n},), "
                                 f"got {arr.shape}")
            set_(self, field, _readonly(arr))
        if np.any(np.abs(self.dec) > np.pi / 2 + 1e-12):
            i = int(np.argmax(np.abs(self.dec) > np.pi / 2 + 1e-12))
            raise InputError(f"catalog {self.name!r}: star {str(ids[i])!r} has declination "
                             f"{self.dec[i]} rad outside [-pi/2, pi/2]")
        try:
            mag = np.asarray(self.mag, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputError(f"catalog {self.name!r}: mag must be numeric") from exc
        if mag.shape != (n,):
            raise InputError(f"catalog {self.name!r}: mag must have shape ({n},), got {mag.shape}")
        if np.any(np.isinf(mag)):
            raise InputError(f"catalog {self.name!r}: mag contains infinite values")
        set_(self, "mag", _readonly(mag))
        set_(self, "epoch", julian_year(self.epoch))
        set_(self, "name", str(self.name))

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def __repr__(self) -> str:
        return f"Catalog(name={self.name!r}, n={len(self)}, epoch={self.epoch})"

    @cached_property
    def _index(self) -> dict[str, int]:
        return {s: i for i, s in enumerate(self.ids.tolist())}

    def lookup(self, ids: str | Iterable[str]) -> int | np.ndarray:
        """Row indices of identifiers (normalised first: ``"hip46390"`` works).

        Parameters
        ----------
        ids : str or iterable of str

        Returns
        -------
        int or ndarray of int
            An int for a single string, else an array of the same length.

        Raises
        ------
        InputError
            Naming the first malformed or unknown identifier and its position.
        """
        single = isinstance(ids, str)
        items = [ids] if single else list(ids)
        out = np.empty(len(items), dtype=np.intp)
        index = self._index
        for k, item in enumerate(items):
            if isinstance(item, np.str_):
                item = str(item)
            where = "" if single else f" (item {k})"
            try:
                key = normalize_identifier(item)
            except InputError as exc:
                raise InputError(f"{exc}{where}") from None
            try:
                out[k] = index[key]
            except KeyError:
                raise InputError(
                    f"unknown star identifier {item!r}{where}: not in catalog {self.name!r} "
                    f"({len(self)} stars)"
                ) from None
        return int(out[0]) if single else out

    def __contains__(self, identifier: object) -> bool:
        if not isinstance(identifier, str):
            return False
        try:
            return normalize_identifier(identifier) in self._index
        except InputError:
            return False

    def subset(self, indices: ArrayLike) -> Catalog:
        """A new catalog with the rows ``indices`` (int array or boolean mask)."""
        idx = np.asarray(indices)
        if idx.dtype == bool:
            if idx.shape != (len(self),):
                raise InputError(f"subset mask must have shape ({len(self)},), got {idx.shape}")
        elif idx.size and not np.issubdtype(idx.dtype, np.integer):
            raise InputError(f"subset indices must be integers or a mask, got {idx.dtype}")
        return Catalog(self.ids[idx], self.ra[idx], self.dec[idx], self.mag[idx],
                       self.pm_ra_cosdec[idx], self.pm_dec[idx], self.epoch, self.name)

    def unit_vectors(self, epoch: EpochLike | None = None,
                     velocity_km_s: ArrayLike | None = None, *,
                     indices: ArrayLike | None = None) -> np.ndarray:
        """ICRS unit vectors, propagated to ``epoch`` and optionally aberrated.

        Parameters
        ----------
        epoch : float or str, optional
            Target epoch (Julian year or date, see :func:`julian_year`); default
            the catalog epoch (no propagation).
        velocity_km_s : array_like, shape (3,), optional
            Observer velocity relative to the solar-system barycentre (km/s, ICRS
            axes); when given, relativistic stellar aberration is applied
            (:func:`aberrate`).
        indices : array_like of int, optional
            Only these rows (default all).

        Returns
        -------
        ndarray, shape (n, 3)
            Directions in the ICRS (J2000) axes. Parallax and radial velocity are
            ignored.
        """
        sel = slice(None) if indices is None else np.asarray(indices, dtype=np.intp)
        dt = 0.0 if epoch is None else julian_year(epoch) - self.epoch
        u = propagate_unit_vectors(self.ra[sel], self.dec[sel],
                                   self.pm_ra_cosdec[sel], self.pm_dec[sel], dt)
        if velocity_km_s is not None:
            u = aberrate(u, velocity_km_s)
        return u

    def radec(self, epoch: EpochLike | None = None, velocity_km_s: ArrayLike | None = None,
              *, indices: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Right ascension and declination (rad) at ``epoch``; see :meth:`unit_vectors`."""
        return unit_to_radec(self.unit_vectors(epoch, velocity_km_s, indices=indices))

    def cone(self, direction: ArrayLike, radius_rad: float, *, epoch: EpochLike | None = None,
             velocity_km_s: ArrayLike | None = None,
             mag_limit: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Stars within ``radius_rad`` of a direction, nearest first.

        Parameters
        ----------
        direction : array_like, shape (3,)
            Centre of the cone (ICRS; need not be normalised).
        radius_rad : float
            Cone radius (rad), in (0, pi].
        epoch, velocity_km_s
            As in :meth:`unit_vectors`.
        mag_limit : float, optional
            Keep only stars with ``mag <= mag_limit`` (stars without a magnitude
            are dropped when a limit is given).

        Returns
        -------
        indices : ndarray of int
            Catalog rows, sorted by separation.
        separation_rad : ndarray
            Their angular distance from ``direction`` (rad).
        """
        d = as_finite_array(direction, "direction", last_dim=3)
        if d.shape != (3,) or not np.linalg.norm(d) > 0:
            raise InputError(f"direction must be a non-zero 3-vector, got {direction!r}")
        radius = float(radius_rad)
        if not np.isfinite(radius) or radius <= 0 or radius > np.pi:
            raise InputError(f"radius_rad must be in (0, pi], got {radius_rad!r}")
        u = self.unit_vectors(epoch, velocity_km_s)
        sep = angular_separation(u, d)
        keep = sep <= radius
        if mag_limit is not None:
            with np.errstate(invalid="ignore"):
                keep &= self.mag <= float(mag_limit)
        idx = np.flatnonzero(keep)
        order = np.argsort(sep[idx], kind="stable")
        return idx[order], sep[idx][order]
