"""Synthetic star lists of a framing sensor from known parameters and the real catalog.

``alignest simulate-starlist SCENARIO.toml --out STARLIST.csv`` reads a scenario
file of the schema in ``docs/star_tracker_calibration.md`` (the Monte Carlo
scenario tables ``[scenario]``, ``[sensor]``, ``[truth]`` and ``[frames]``
where they fit, plus ``[observation]``), and for every frame

1. takes a pointing -- given (boresight RA, Dec and roll) or random (uniform
   over rotations, from the scenario's seed) -- as the a priori attitude
   ``A*_k`` (inertial -> sensor; what the attitude file reports);
2. turns it into the true sensor attitude ``A_k = R(theta) E_k A*_k``, with
   ``theta`` the true alignment correction (``[truth] theta_deg``) and ``E_k`` a
   random attitude-knowledge error of ``[frames] attitude_noise_deg`` per axis
   (default 0: the reported attitude is exact up to the alignment);
3. projects every catalog star brighter than ``[sensor] mag_limit`` (Hipparcos
   by default, propagated to ``[observation] epoch``) through the exact model
   of :mod:`alignest.instruments.shuster_lopes` -- ``x = focal(A*_k V)`` (with
   ``E_k``), the collinearity rotation ``R(theta)`` and the polynomial
   distortion (eq 29), or with ``[sensor] distortion_model = "brown-conrady"``
   the camera of :mod:`alignest.instruments.brown_conrady` (Brown-Conrady
   ``k1, k2, k3, p1, p2``, then the focal length ``1 + dfocal``) -- and keeps the
   stars whose noise-free point falls inside the square field of ``fov_deg`` (and
   on the detector, in pixel mode), brightest first up to ``max_stars_per_frame``;
4. adds isotropic Gaussian noise of ``radians(noise_deg)`` focal-plane units per
   axis (eq 51), and writes the points in focal-plane units or, with
   ``[sensor] focal_px``, in pixels (``x = cx + F x_fp``).

The truth (every parameter, both attitudes of every frame, the noise, the seed)
is returned as :meth:`SimulatedStarList.truth_json` and written beside the star
list. Randomness comes only from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..constraints import constraint_set
from ..errors import InputError, InsufficientDataError
from ..geometry.focal_plane import unit_to_focal
from ..geometry.monomials import coefficient_names
from ..geometry.rotations import rotation_matrix
from ..geometry.star_field import STAR_DISTRIBUTIONS
from ..instruments.shuster_lopes import THETA_NAMES, sensor_chain, sensor_layout
from ..stars.attitude_file import matrix_to_quaternion, quaternion_to_matrix
from ..stars.catalog import Catalog, julian_year, radec_to_unit
from ..stars.starlist import StarList
from .scenario import Table, read_text_file

__all__ = ["StarListScenario", "SimulatedStarList", "parse_starlist_scenario",
           "load_starlist_scenario", "simulate_starlist", "pointing_attitude",
           "random_attitudes"]

_MAX_REDRAWS = 1000


@dataclass(frozen=True)
class StarListScenario:
    """A validated ``simulate-starlist`` scenario (keys in docs/star_tracker_calibration.md).

    Attributes
    ----------
    name, description : str
    seed : int
    fov_deg : float
        Full width of the square field, degrees.
    mag_limit : float
        Catalog stars with ``mag <= mag_limit`` are seen.
    noise_deg : float
        1-sigma noise per focal-plane axis, degrees.
    order : int or None
        Polynomial distortion order (None for Brown-Conrady).
    distribution : str
        Star distribution for field-dependent constraint sets (``orthogonal``).
    max_stars : int or None
        Keep only the brightest ``max_stars`` of a frame.
    min_stars : int
        Random pointings are redrawn until a frame has this many stars; a given
        pointing with fewer is an error.
    focal_px : float or None
        Write pixels ``x = cx + focal_px * x_fp`` (else focal-plane units).
    centre_px : (float, float) or None
    detector_px : (int, int) or None
        Detector width and height: pixel mode keeps only points with
        ``0 <= x < width``, ``0 <= y < height`` (besides the field).
    theta_deg : (float, float, float)
        True alignment correction, degrees.
    distortion : dict of str to float
        Given true coefficients (focal-plane units; Brown-Conrady: ``k1, k2, k3, p1,
        p2, dfocal, ppx, ppy``).
    distortion_model : {"polynomial", "brown-conrady"}
    constraints : str or mapping
        The set the truth satisfies: its fixed values and ties complete
        ``distortion``.
    count : int
        Frames.
    pointings : tuple of (ra, dec, roll) degrees, or None (random)
    attitude_noise_deg : float
    epoch : float or None
        Julian year of the observation (None: the catalog epoch).
    catalog : str
    source, text : str
    """

    name: str
    description: str
    seed: int
    fov_deg: float
    mag_limit: float
    noise_deg: float
    order: int | None
    distribution: str = "uniform-angle"
    max_stars: int | None = None
    min_stars: int = 3
    focal_px: float | None = None
    centre_px: tuple[float, float] | None = None
    detector_px: tuple[int, int] | None = None
    theta_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    distortion: Mapping[str, float] = field(default_factory=dict)
    constraints: Any = "shuster-lopes"
    count: int = 1
    pointings: tuple[tuple[float, float, float], ...] | None = None
    attitude_noise_deg: float = 0.0
    epoch: float | None = None
    catalog: str = "hipparcos"
    source: str = "<string>"
    text: str = ""
    distortion_model: str = "polynomial"

    def chain(self):
        """The measurement chain of the scenario's sensor."""
        if self.distortion_model == "brown-conrady":
            from ..instruments.brown_conrady import camera_chain

            return camera_chain()
        return sensor_chain(self.order)

    @property
    def sigma(self) -> float:
        """Noise per axis in focal-plane units."""
        return math.radians(self.noise_deg)

    def truth_parameters(self) -> dict[str, float]:
        """Every parameter's true value (theta in rad, then every coefficient), completed by
        the constraint set's fixed values and ties."""
        if self.distortion_model == "brown-conrady":
            from ..instruments.brown_conrady import CAMERA_NAMES

            th = dict(zip(THETA_NAMES, (math.radians(t) for t in self.theta_deg), strict=True))
            return {n: float(th[n]) if n in th else float(self.distortion.get(n, 0.0))
                    for n in CAMERA_NAMES}
        cs = constraint_set(self.constraints, self.order, fov_deg=self.fov_deg,
                            distribution=self.distribution)
        lay = sensor_layout(self.order, cs)
        given = dict(self.distortion)
        for n, v in given.items():
            p = lay.param(n)
            if p.fixed and v != float(p.value):
                raise InputError(f"{self.source}: [truth.distortion] {n} = {v!r}, but the "
                                 f"constraint set {cs.name!r} fixes it at {float(p.value)!r}")
            if p.tie is not None:
                raise InputError(f"{self.source}: [truth.distortion] {n} is tied by the "
                                 f"constraint set {cs.name!r} (computed from the other "
                                 "coefficients): remove it")
        th = [math.radians(t) for t in self.theta_deg]
        g = np.array([th[THETA_NAMES.index(n)] if n in THETA_NAMES else given.get(n, 0.0)
                      for n in lay.free_global])
        full = lay.full(g)
        return {n: float(v) for n, v in zip(lay.names, full, strict=True)}


#: upper bounds of the sizes in a star-list scenario (generous: the memory of a list is
#: frames x stars per frame)
MAX_FRAMES, MAX_STARS_PER_FRAME, MAX_DETECTOR_PX, MAX_MAG = 100_000, 100_000, 1_000_000, 15.0


def _pair(t: Table, key: str, kind=float):
    if not t.has(key):
        return None
    vals = t.numbers(key, 2)
    if kind is int:
        if any(v != int(v) or v < 1 for v in vals):
            raise t.error(key, f"must be two positive integers, got {list(vals)!r}")
        if any(v > MAX_DETECTOR_PX for v in vals):
            raise t.error(key, f"must be at most {MAX_DETECTOR_PX} px each, got {list(vals)!r}")
        return int(vals[0]), int(vals[1])
    return float(vals[0]), float(vals[1])


def parse_starlist_scenario(text: str, source: str = "<string>") -> StarListScenario:
    """Validate the TOML text of a ``simulate-starlist`` scenario.

    Raises
    ------
    InputError
        Naming the file, the table and the key of the first problem.
    """
    top = Table.from_toml(text, source)
    sc = top.table("scenario")
    name = sc.string("name")
    description = sc.string("description", "")
    seed = sc.integer("seed", 0, minimum=0)
    sc.finish()

    se = top.table("sensor")
    fov = se.number("fov_deg", positive=True, below=180.0)
    mag = se.number("mag_limit", maximum=MAX_MAG)
    noise = se.number("noise_deg", positive=True)
    model = se.string("distortion_model", "polynomial", choices=("polynomial", "brown-conrady"))
    if model == "brown-conrady":
        if se.has("distortion_order"):
            raise se.error("distortion_order", "does not apply to distortion_model = "
                           "\"brown-conrady\" (its terms are k1, k2, k3, p1, p2 and dfocal, "
                           "in [truth.distortion])")
        order = None
    else:
        order = se.integer("distortion_order", minimum=1, maximum=9)
    dist = se.string("star_distribution", "uniform-angle", choices=STAR_DISTRIBUTIONS)
    max_stars = se.integer("max_stars_per_frame", minimum=1, maximum=MAX_STARS_PER_FRAME) \
        if se.has("max_stars_per_frame") else None
    min_stars = se.integer("min_stars_per_frame", 3, minimum=1, maximum=MAX_STARS_PER_FRAME)
    if max_stars is not None and max_stars < min_stars:
        raise se.error("max_stars_per_frame", f"({max_stars}) must be >= min_stars_per_frame "
                       f"({min_stars})")
    focal_px = se.number("focal_px", positive=True) if se.has("focal_px") else None
    centre = _pair(se, "centre_px")
    detector = _pair(se, "detector_px", int)
    if focal_px is None and (centre is not None or detector is not None):
        raise se.error("centre_px" if centre is not None else "detector_px",
                       "needs focal_px (pixel mode)")
    if focal_px is not None and centre is None:
        if detector is None:
            raise se.error("centre_px", "is required with focal_px (or give detector_px: the "
                           "centre is then its middle)")
        centre = ((detector[0] - 1) / 2.0, (detector[1] - 1) / 2.0)
    se.finish()

    tr = top.table("truth")
    theta = tr.numbers("theta_deg", 3, default=(0.0, 0.0, 0.0))
    if model == "brown-conrady" and tr.has("constraints"):
        raise tr.error("constraints", "applies to the polynomial distortion only (the "
                       "Brown-Conrady truth is given term by term in [truth.distortion])")
    cons = tr.raw("constraints", "shuster-lopes")
    if not isinstance(cons, str | Mapping):
        raise tr.error("constraints", f"must be a set name or a table, got {cons!r}")
    dt = tr.table("distortion", "[truth.distortion]")
    if model == "brown-conrady":
        from ..instruments.brown_conrady import CAMERA_NAMES

        known = set(CAMERA_NAMES) - set(THETA_NAMES)
    else:
        known = set(coefficient_names(order))
    dist_vals = {}
    for key in list(dt.data):
        if key not in known:
            if model == "brown-conrady":
                raise dt.error(key, "is not a Brown-Conrady camera parameter (k1, k2, k3, p1, "
                               "p2, dfocal, ppx, ppy)")
            raise dt.error(key, f"is not a coefficient of order {order} (a_ij, b_ij with "
                           f"i + j <= {order})")
        dist_vals[key] = dt.number(key)
    dt.finish()
    tr.finish()

    fr = top.table("frames")
    noise_att = fr.number("attitude_noise_deg", 0.0, minimum=0.0)
    pointings = None
    if fr.has("pointings_deg"):
        rawp = fr.raw("pointings_deg")
        ok = isinstance(rawp, list) and rawp and all(
            isinstance(p, list) and len(p) == 3 and all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                for v in p) for p in rawp)
        if not ok:
            raise fr.error("pointings_deg", "must be a non-empty list of [ra, dec, roll] "
                           f"triples of degrees, got {rawp!r}")
        for i, (_, dec, _) in enumerate(rawp):
            if abs(dec) > 90:
                raise fr.error("pointings_deg", f"entry {i + 1}: declination {dec} is outside "
                               "[-90, 90]")
        pointings = tuple(tuple(float(v) for v in p) for p in rawp)
    if pointings is None:
        count = fr.integer("count", minimum=1, maximum=MAX_FRAMES)
    else:
        count = fr.integer("count", len(pointings), minimum=1, maximum=MAX_FRAMES)
        if count != len(pointings):
            raise fr.error("count", f"is {count} but pointings_deg has {len(pointings)} entries")
    fr.finish()

    epoch = None
    catalog = "hipparcos"
    if top.has("observation"):
        ob = top.table("observation")
        if ob.has("epoch"):
            v = ob.raw("epoch")
            try:
                epoch = julian_year(v if not isinstance(v, int) else float(v))
            except InputError as exc:
                raise ob.error("epoch", f"is not a date or Julian year: {exc}") from None
        catalog = ob.string("catalog", "hipparcos")
        ob.finish()
    top.finish()
    scen = StarListScenario(
        name=name, description=description, seed=seed, fov_deg=fov, mag_limit=mag,
        noise_deg=noise, order=order, distribution=dist, max_stars=max_stars,
        min_stars=min_stars, focal_px=focal_px, centre_px=centre, detector_px=detector,
        theta_deg=tuple(theta), distortion=dist_vals, constraints=cons, count=count,
        pointings=pointings, attitude_noise_deg=noise_att, epoch=epoch, catalog=catalog,
        source=source, text=text, distortion_model=model)
    try:
        scen.truth_parameters()
    except InputError as exc:
        msg = str(exc)
        raise InputError(msg if msg.startswith(source) else f"{source}: [truth] {msg}") from None
    return scen


def load_starlist_scenario(path: str | Path) -> StarListScenario:
    """Read and validate a ``simulate-starlist`` scenario file."""
    return parse_starlist_scenario(read_text_file(path, "scenario file"), str(path))


# ------------------------------------------------------------------------------ attitudes
def pointing_attitude(ra_deg: float, dec_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """Attitude (inertial -> sensor) of a sensor pointing at (RA, Dec) with a roll.

    At roll 0 the sensor axes are x east, y north and z the boresight (a
    right-handed set: east x north = boresight); the roll turns the frame about
    the boresight, ``A = R((0, 0, roll)) A_0`` in Shuster's convention, which
    moves the sensor x axis from east toward north.

    Returns
    -------
    ndarray, shape (3, 3)
        Rows: the sensor axes in inertial components.
    """
    ra, dec = math.radians(ra_deg), math.radians(dec_deg)
    b = radec_to_unit(ra, dec)
    east = np.array([-math.sin(ra), math.cos(ra), 0.0])
    north = np.cross(b, east)
    a0 = np.stack([east, north, b])
    return rotation_matrix(np.array([0.0, 0.0, math.radians(roll_deg)])) @ a0


def random_attitudes(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` rotations uniform over SO(3) (normalised Gaussian quaternions), (n, 3, 3)."""
    q = rng.normal(size=(n, 4))
    return quaternion_to_matrix(q / np.linalg.norm(q, axis=1, keepdims=True))


# ------------------------------------------------------------------------------ simulation
@dataclass(frozen=True, eq=False)
class SimulatedStarList:
    """A simulated star list and its truth.

    Attributes
    ----------
    scenario : StarListScenario
    starlist : StarList
        ``star, mag, x, y, sigma, frame`` rows, frame by frame.
    labels : tuple of int
        Frame labels ``0 .. count - 1``.
    apriori : ndarray, shape (count, 3, 3)
        Reported attitudes ``A*_k`` (inertial -> sensor), the attitude file's.
    attitude : ndarray, shape (count, 3, 3)
        True sensor attitudes ``R(theta) E_k A*_k``.
    parameters : dict of str to float
        Every true parameter (theta1..3 in rad, every coefficient).
    pointings : ndarray, shape (count, 3) or None
        The pointing of each frame (RA, Dec, roll in degrees) when given.
    redraws : int
        Random pointings redrawn for having fewer than ``min_stars`` stars.
    epoch : float
    catalog_name : str
    """

    scenario: StarListScenario
    starlist: StarList
    labels: tuple[int, ...]
    apriori: np.ndarray
    attitude: np.ndarray
    parameters: dict
    pointings: np.ndarray | None
    redraws: int
    epoch: float
    catalog_name: str

    @property
    def units(self) -> str:
        return "px" if self.scenario.focal_px is not None else "focal-plane units"

    @property
    def sigma(self) -> float:
        """Noise per axis in the star list's units."""
        s = self.scenario
        return s.sigma * (s.focal_px if s.focal_px is not None else 1.0)

    def truth_json(self) -> dict:
        """The truth file (keys in docs/star_tracker_calibration.md)."""
        s = self.scenario
        counts = np.bincount(np.asarray(self.starlist.frame, dtype=int),
                             minlength=len(self.labels))
        frames = []
        for k, lab in enumerate(self.labels):
            frames.append({
                "frame": lab, "n_stars": int(counts[k]),
                "apriori_quaternion": matrix_to_quaternion(self.apriori[k]).tolist(),
                "apriori_matrix": self.apriori[k].tolist(),
                "quaternion": matrix_to_quaternion(self.attitude[k]).tolist(),
                "matrix": self.attitude[k].tolist(),
                "pointing_deg": None if self.pointings is None else self.pointings[k].tolist(),
            })
        return {
            "scenario": s.name, "source": s.source, "seed": s.seed,
            "order": s.order,
            "distortion_model": s.distortion_model,
            "constraints": s.constraints if isinstance(s.constraints, str) else dict(
                s.constraints),
            "fov_deg": s.fov_deg, "star_distribution": s.distribution,
            "mag_limit": s.mag_limit, "noise_deg": s.noise_deg,
            "sigma": self.sigma, "units": self.units,
            "focal_px": s.focal_px, "centre_px": None if s.centre_px is None else list(
                s.centre_px),
            "detector_px": None if s.detector_px is None else list(s.detector_px),
            "attitude_noise_deg": s.attitude_noise_deg,
            "epoch": self.epoch, "catalog": self.catalog_name,
            "parameters": dict(self.parameters),
            "n_rows": len(self.starlist), "redraws": int(self.redraws),
            "frames": frames,
        }


def _project(chain, p: np.ndarray, att_apriori: np.ndarray, err: np.ndarray, v: np.ndarray):
    """Noise-free measured points of directions ``v`` for one frame: (points, valid)."""
    w = v @ (err @ att_apriori).T
    x0, _, ok = unit_to_focal(w, on_invalid="mask", jacobian=False)
    z = np.full_like(x0, np.nan)
    if np.any(ok):
        z[ok] = chain(x0[ok], p)
    return z, ok


def simulate_starlist(scenario: StarListScenario, catalog: str | Catalog | None = None
                      ) -> SimulatedStarList:
    """Simulate the star list of a scenario (module docstring).

    Parameters
    ----------
    scenario : StarListScenario
    catalog : str or Catalog, optional
        Overrides ``[observation] catalog``.

    Raises
    ------
    InsufficientDataError
        A given pointing sees fewer than ``min_stars_per_frame`` stars, or random
        pointings keep doing so.
    """
    from ..stars.readers import load_catalog

    s = scenario
    cat = load_catalog(s.catalog if catalog is None else catalog)
    epoch = cat.epoch if s.epoch is None else s.epoch
    with np.errstate(invalid="ignore"):
        bright = np.flatnonzero(np.isfinite(cat.mag) & (cat.mag <= s.mag_limit))
    if bright.size == 0:
        raise InsufficientDataError(f"{s.source}: [sensor] mag_limit = {s.mag_limit:g}: no star "
                                    f"of catalog {cat.name!r} is that bright")
    v = cat.unit_vectors(epoch, indices=bright)
    mags = cat.mag[bright]
    ids = cat.ids[bright]
    params = s.truth_parameters()
    chain = s.chain()
    p = np.array([params[n] for n in chain.param_names])
    rot = rotation_matrix(np.array([params[n] for n in THETA_NAMES]))
    half = math.tan(math.radians(s.fov_deg) / 2.0)
    cos_cone = math.cos(min(math.atan(half * math.sqrt(2.0)) * 1.5 + math.radians(1.0),
                            math.pi / 2))
    rng = np.random.default_rng(s.seed)
    sig = s.sigma
    rows_star, rows_mag, rows_xy, rows_frame = [], [], [], []
    apriori, truth = [], []
    redraws = 0
    noise_att = math.radians(s.attitude_noise_deg)
    for k in range(s.count):
        tries = 0
        while True:
            if s.pointings is None:
                a0 = random_attitudes(rng, 1)[0]
            else:
                a0 = pointing_attitude(*s.pointings[k])
            err = (rotation_matrix(rng.normal(0.0, noise_att, 3)) if noise_att > 0
                   else np.eye(3))
            near = np.flatnonzero(v @ (err @ a0)[2] > cos_cone)
            z, ok = _project(chain, p, a0, err, v[near])
            with np.errstate(invalid="ignore"):
                inside = ok & (np.abs(z[:, 0]) <= half) & (np.abs(z[:, 1]) <= half)
            if s.focal_px is not None and s.detector_px is not None:
                pix = np.array(s.centre_px) + s.focal_px * np.where(ok[:, None], z, 0.0)
                inside &= ((pix[:, 0] >= 0) & (pix[:, 0] < s.detector_px[0])
                           & (pix[:, 1] >= 0) & (pix[:, 1] < s.detector_px[1]))
            idx = near[inside]
            zz = z[inside]
            order = np.argsort(mags[idx], kind="stable")
            if s.max_stars is not None:
                order = order[:s.max_stars]
            idx, zz = idx[order], zz[order]
            if idx.size >= s.min_stars:
                break
            if s.pointings is not None:
                ra, dec, roll = s.pointings[k]
                raise InsufficientDataError(
                    f"{s.source}: [frames] pointings_deg entry {k + 1} (RA {ra:g}, Dec {dec:g}, "
                    f"roll {roll:g}) sees {idx.size} star(s) brighter than mag {s.mag_limit:g}, "
                    f"fewer than min_stars_per_frame = {s.min_stars}")
            tries += 1
            redraws += 1
            if tries >= _MAX_REDRAWS:
                raise InsufficientDataError(
                    f"{s.source}: {_MAX_REDRAWS} random pointings in a row saw fewer than "
                    f"min_stars_per_frame = {s.min_stars} stars brighter than mag "
                    f"{s.mag_limit:g} in a {s.fov_deg:g} deg field: raise mag_limit or fov_deg")
        meas = zz + rng.normal(0.0, sig, zz.shape)
        rows_star += ids[idx].tolist()
        rows_mag += mags[idx].tolist()
        rows_xy.append(meas)
        rows_frame += [k] * idx.size
        apriori.append(a0)
        truth.append(rot @ err @ a0)
    xy = np.concatenate(rows_xy, axis=0)
    unit = 1.0
    if s.focal_px is not None:
        xy = np.array(s.centre_px) + s.focal_px * xy
        unit = s.focal_px
    frame = np.empty(len(rows_frame), dtype=object)
    frame[:] = rows_frame
    sl = StarList(x=xy[:, 0], y=xy[:, 1], star=np.array(rows_star, dtype=object),
                  sigma=np.full(len(xy), sig * unit), frame=frame,
                  extra={"mag": np.array([f"{m:.2f}" for m in rows_mag], dtype=object)})
    pts = None if s.pointings is None else np.array(s.pointings, dtype=float)
    return SimulatedStarList(scenario=s, starlist=sl, labels=tuple(range(s.count)),
                             apriori=np.array(apriori), attitude=np.array(truth),
                             parameters=params, pointings=pts, redraws=redraws, epoch=epoch,
                             catalog_name=cat.name)
