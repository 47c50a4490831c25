"""Synthetic JunoCam swaths from the star catalog: attitudes, readout regions, visible blips.

Shared by the Monte Carlo kind ``junocam`` (:mod:`alignest.simulation.junocam`),
``alignest simulate-swath`` (:mod:`alignest.calibration.junocam_simulate`) and the
tests.

Readout regions
---------------
:data:`READOUT_START_LINES` gives the first CCD line (bottom-up) of each
filter's readout region: red 306 (Eichstädt 2016, Appendix A header), green
461, blue 616 and methane 773. The last three are *derived* from NAIF's
instrument kernel ``juno_junocam_v03.ti``: its per-filter ``DISTORTION_Y``
values (METHANE 315.48, BLUE 158.48, GREEN 3.48, RED -151.52, px below the top
of each filter's framelet) put the one optical centre at bottom-up line 585.52
only if the regions start 155, 310 and 467 lines above red's (see
``docs/exports.md`` and :mod:`alignest.export.spice`, whose tests reproduce all
four v03 values from these lines). They are not read from a document.

True camera
-----------
:data:`NAIF_INTRINSICS` are NAIF v03's red-filter intrinsics converted to
Eichstädt's coordinates by :func:`alignest.export.spice.junocam_params_from_ik`
(``alignest.reproductions.eichstaedt_2016.naif_parameters``): ``p5 = 1480.59``
px, ``p6 = 814.21`` px, ``p7 = 625.02`` px (TDI shift folded in), ``K1``,
``K2``. :data:`PAPER_SPIN` is Eichstädt's A.3 spin ``p4``.

Attitude of subframe 0
----------------------
``R0`` maps J2000 to the camera frame of subframe 0; its first row is the
camera x axis, the spin axis, in J2000, and the camera looks along ``-z``.
:func:`paper_attitude` is the nearest proper rotation to Eichstädt's printed A.3
"Rotation of frame 0"; :func:`attitude_from_spin_axis` builds ``R0`` from the
spin axis (RA, Dec) and a phase about it; :func:`random_attitude` draws a
uniformly distributed rotation.

Visible blips
-------------
:func:`visible_blips` predicts every catalog star in every subframe
(:func:`~alignest.instruments.junocam_swaths.swath_pixels`, vectorised over stars
and subframes) and keeps those inside the subframe's framelet: ``0 <= x < width``
and ``framelet_lines * s <= y < framelet_lines * (s + 1)`` in the swath (the
readout strip ``L <= CCD y < L + framelet_lines`` after the TDI shift), with the
star in front of the camera and inside the radius where the distortion folds over
(:func:`~alignest.instruments.junocam_swaths.fold_radius2`: with ``K1 < 0`` and
no ``K2`` stars 70-90 deg off the axis would otherwise land on the CCD mirrored).
Consecutive framelets overlap by about 12 lines (the spin per subframe, ~116 px, is
less than a framelet), so a star there is recorded twice, in subframes ``s`` and
``s + 1`` (``duplicates=True``, as in real swaths: seven stars of the Appendix A
list appear twice); ``duplicates=False`` keeps only the first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import as_finite_array
from ..errors import InputError
from ..geometry.rotations import nearest_rotation
from ..instruments.junocam import JunoCamConfig
from ..instruments.junocam_swaths import fold_radius2, swath_offset, swath_pixels

__all__ = ["READOUT_START_LINES", "NAIF_INTRINSICS", "PAPER_SPIN", "PAPER_A3_ROTATION",
           "paper_attitude", "attitude_from_spin_axis", "random_attitude", "Blips",
           "visible_blips", "nearest_rotation", "truth_vector"]

#: first CCD line (bottom-up) of each filter's readout region; green, blue and
#: methane derived from NAIF v03's DISTORTION_Y (module docstring)
READOUT_START_LINES: dict[str, float] = {"red": 306.0, "green": 461.0, "blue": 616.0,
                                         "methane": 773.0}

#: NAIF juno_junocam_v03.ti red-filter intrinsics in Eichstädt's coordinates
NAIF_INTRINSICS: dict[str, float] = {
    "p5": 10.95637 / 0.0074,         # px: FOCAL_LENGTH / PIXEL_SIZE = 1480.5905
    "p6": 814.21,                    # px: DISTORTION_X
    "p7": 625.02,                    # px: 306 + 128 - (-151.52) + 39.5 (TDI folded in)
    "K1": -5.9624209455667325e-08,   # px^-2
    "K2": 2.7381910042256151e-14,    # px^-4
}

#: Eichstädt's A.3 spin, rad per subframe
PAPER_SPIN = -0.077835602103

#: Eichstädt's printed A.3 "Rotation of frame 0" (not exactly orthonormal)
PAPER_A3_ROTATION = np.array([[0.2506242196, 0.8307643699, 0.4859616074],
                              [-0.6347046579, -0.2466465099, 0.7355383620],
                              [0.7309839244, -0.4989950509, 0.4720430427]])


def paper_attitude() -> np.ndarray:
    """The nearest proper rotation to Eichstädt's printed A.3 rotation of frame 0."""
    return nearest_rotation(PAPER_A3_ROTATION)


def attitude_from_spin_axis(ra_deg: float, dec_deg: float, phase_deg: float = 0.0
                            ) -> np.ndarray:
    """``R0`` from the spin axis (camera +x) and the phase of the view direction about it.

    Parameters
    ----------
    ra_deg, dec_deg : float
        J2000 right ascension and declination of the spin axis (camera +x), deg.
    phase_deg : float
        The view direction of subframe 0 (camera -z) is ``cos(phase) n + sin(phase)
        (a x n)``, with ``a`` the spin axis and ``n`` the unit component of J2000
        +Z (the celestial pole) perpendicular to it (of J2000 +X when the axis is
        within 1e-6 rad of a pole), deg.

    Returns
    -------
    ndarray, shape (3, 3)
        Rows: camera x, y, z axes in J2000 (a proper rotation).
    """
    for name, v in (("ra_deg", ra_deg), ("dec_deg", dec_deg), ("phase_deg", phase_deg)):
        if isinstance(v, bool) or not np.isfinite(float(v)):
            raise InputError(f"{name} must be a finite number, got {v!r}")
    if abs(float(dec_deg)) > 90.0:
        raise InputError(f"dec_deg must be in [-90, 90], got {dec_deg!r}")
    ra, dec, ph = np.radians([float(ra_deg), float(dec_deg), float(phase_deg)])
    a = np.array([np.cos(dec) * np.cos(ra), np.cos(dec) * np.sin(ra), np.sin(dec)])
    ref = np.array([0.0, 0.0, 1.0])
    n = ref - a * (a @ ref)
    if np.linalg.norm(n) < 1e-6:
        ref = np.array([1.0, 0.0, 0.0])
        n = ref - a * (a @ ref)
    n /= np.linalg.norm(n)
    view = np.cos(ph) * n + np.sin(ph) * np.cross(a, n)
    z = -view
    y = np.cross(z, a)
    return np.stack([a, y, z])


def random_attitude(rng: np.random.Generator) -> np.ndarray:
    """A uniformly distributed proper rotation (from a normalised Gaussian quaternion)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def truth_vector(config: JunoCamConfig, values) -> np.ndarray:
    """The chain-order parameter vector ``p1 .. p7, K1[, K2]`` from a mapping
    (``p1, p2, p3`` default 0)."""
    vals = {"p1": 0.0, "p2": 0.0, "p3": 0.0}
    vals.update(dict(values))
    names = config.param_names
    missing = [n for n in names if n not in vals]
    if missing:
        raise InputError(f"no value for {', '.join(missing)}")
    return as_finite_array([vals[n] for n in names], "parameters")


@dataclass(frozen=True)
class Blips:
    """The blips of one swath (model positions, before noise).

    Attributes
    ----------
    star : ndarray of int, shape (n,)
        Index into the star directions given to :func:`visible_blips`.
    subframe : ndarray of int, shape (n,)
    xy : ndarray, shape (n, 2)
        Swath pixels, px (noise-free).
    """

    star: np.ndarray
    subframe: np.ndarray
    xy: np.ndarray

    def __len__(self) -> int:
        return int(self.star.shape[0])


def visible_blips(v, config: JunoCamConfig, R0, params, *, duplicates: bool = True,
                  margin_px: float = 0.0) -> Blips:
    """Blips of the stars ``v`` in every subframe of a swath (module docstring).

    Parameters
    ----------
    v : array_like, shape (m, 3)
        J2000 unit vectors of the candidate stars.
    config : JunoCamConfig
        Readout region and swath geometry (Brown-Conrady distortion).
    R0 : array_like, shape (3, 3)
        J2000 -> camera(subframe 0); used as ``B1`` with the attitude ``p1 .. p3``
        of ``params`` on top.
    params : array_like, shape (n_p,)
        ``p1 .. p7, K1[, K2]`` (chain order).
    duplicates : bool
        Keep both blips of a star recorded in two overlapping framelets.
    margin_px : float
        Keep only blips at least this far inside the framelet edges and the swath
        sides (so that noise does not carry them out), px.

    Returns
    -------
    Blips
        Sorted by subframe, then by star index.
    """
    if config.distortion != "brown":
        raise InputError("visible_blips needs the Brown-Conrady distortion form")
    v = as_finite_array(v, "v", last_dim=3)
    if v.ndim != 2:
        raise InputError(f"v must have shape (m, 3), got {v.shape}")
    p = as_finite_array(params, "params", last_dim=len(config.param_names))
    b1 = as_finite_array(R0, "R0")
    if b1.shape != (3, 3):
        raise InputError(f"R0 must be a 3x3 matrix, got shape {b1.shape}")
    s = np.arange(config.subframes)
    y, _, z, rho = swath_pixels(v[None, :, :], p, s[:, None],
                                swath_offset(config, s)[:, None], b1, jacobian=False,
                                radius=True)
    k2 = p[8] if len(p) > 8 else 0.0
    lines = config.framelet_lines
    m = float(margin_px)
    with np.errstate(invalid="ignore"):
        inside = ((z < 0.0) & (rho < fold_radius2(p[7], k2))
                  & (y[..., 0] >= m) & (y[..., 0] < config.width_px - m)
                  & (y[..., 1] >= s[:, None] * lines + m)
                  & (y[..., 1] < (s[:, None] + 1) * lines - m))
    ss, jj = np.nonzero(inside)  # subframe-major order
    if not duplicates and ss.size:
        order = np.lexsort((ss, jj))
        _, first = np.unique(jj[order], return_index=True)
        keep = np.sort(order[first])
        ss, jj = ss[keep], jj[keep]
    return Blips(star=jj.astype(np.int64), subframe=ss.astype(np.int64), xy=y[ss, jj])
