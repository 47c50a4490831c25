"""``alignest simulate-swath``: a synthetic JunoCam star list from known parameters.

(In ``calibration/`` because it writes the calibration's settings file beside the
star list; the sky and the camera come from :mod:`alignest.simulation.junocam_sky`.)

:func:`load_swath_config` reads the configuration (TOML; every key documented in
``docs/simulate_swath.md``), :func:`simulate_swath` predicts the catalog stars
brighter than the magnitude limit in every subframe of the swath
(:func:`~alignest.simulation.junocam_sky.visible_blips`) and adds Gaussian blip
noise, and :func:`write_simulated_swath` writes

* ``STARLIST.csv``: the star list (``star, mag, x, y[, sigma], frame, note``;
  Hipparcos identifiers, some left empty if asked);
* ``STARLIST.toml``: the settings file that ``alignest calibrate STARLIST.csv
  --model junocam`` finds beside the star list (camera, start values, epoch);
* ``STARLIST.truth.json``: the truth (parameters, ``R0``, and how it was made).

The same seed gives the same files.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..instruments.junocam import READOUT_LINE_LIMIT, SIZE_LIMITS, JunoCamConfig
from ..simulation.junocam_sky import (
    NAIF_INTRINSICS,
    PAPER_SPIN,
    attitude_from_spin_axis,
    nearest_rotation,
    paper_attitude,
    truth_vector,
    visible_blips,
)
from ..simulation.scenario import Table, read_text_file
from ..stars.catalog import julian_year
from ..stars.readers import load_catalog
from ..stars.starlist import StarList, write_starlist
from .junocam_settings import DEFAULT_INITIAL, MAG_LIMIT_MAX, observer_velocity

__all__ = ["SwathSimulation", "SimulatedSwath", "load_swath_config", "parse_swath_config",
           "simulate_swath", "write_simulated_swath", "DEFAULT_TRUTH", "output_paths"]

#: default true parameters: NAIF v03's red-filter intrinsics and Eichstädt's A.3 spin
DEFAULT_TRUTH: dict[str, float] = {"p1": 0.0, "p2": 0.0, "p3": 0.0, "p4": PAPER_SPIN,
                                   **NAIF_INTRINSICS}

_FILTERS = ("red", "green", "blue", "methane")


@dataclass(frozen=True)
class SwathSimulation:
    """A validated ``simulate-swath`` configuration (see ``docs/simulate_swath.md``).

    Attributes
    ----------
    config : JunoCamConfig
        Camera and readout region.
    truth : dict of str to float
        ``p1 .. p7, K1, K2`` (``p1 .. p3`` a rotation on top of ``R0``).
    R0 : ndarray, shape (3, 3)
        True J2000 -> camera(subframe 0) rotation (before ``p1 .. p3``).
    attitude_text : str
        How ``R0`` was given.
    epoch : float
        Observation epoch, Julian year.
    epoch_text : str
    velocity_km_s : tuple of 3 float or None
        Spacecraft velocity relative to the solar-system barycentre (km/s, ICRS
        axes): the catalogue directions are aberrated with it (and the settings
        file beside the star list carries it); None: no aberration.
    catalog : str
    mag_limit : float
    duplicates : bool
    edge_margin_px : float
    noise_px : float
    seed : int
    write_sigma : bool
    unidentified_fraction : float
    initial : dict of str to float
        Start values written into the settings file (default: the paper's
        pre-fit assumptions, :data:`~alignest.calibration.junocam_settings.
        DEFAULT_INITIAL`, with ``K2`` the true value, since the default
        calibration holds ``K2`` at its start value).
    source : str
    """

    config: JunoCamConfig
    truth: dict
    R0: np.ndarray
    attitude_text: str
    epoch: float
    epoch_text: str
    catalog: str = "hipparcos"
    mag_limit: float = 4.0
    duplicates: bool = True
    edge_margin_px: float = 0.0
    noise_px: float = 0.5
    seed: int = 0
    write_sigma: bool = True
    unidentified_fraction: float = 0.0
    initial: dict = field(default_factory=lambda: dict(DEFAULT_INITIAL))
    source: str = "<string>"
    velocity_km_s: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class SimulatedSwath:
    """The output of :func:`simulate_swath`.

    Attributes
    ----------
    starlist : StarList
    truth : dict
        The ``STARLIST.truth.json`` object.
    """

    starlist: StarList
    truth: dict


def _boolean(t: Table, key: str, default: bool) -> bool:
    if not t.has(key):
        return default
    v = t.raw(key)
    if not isinstance(v, bool):
        raise t.error(key, f"must be true or false, got {v!r}")
    return v


def _matrix(t: Table, key: str) -> np.ndarray:
    v = t.raw(key)
    try:
        m = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise t.error(key, f"must be a 3x3 array of numbers, got {v!r}") from None
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise t.error(key, f"must be a finite 3x3 array, got shape {m.shape}")
    u, s, vt = np.linalg.svd(m)
    if np.linalg.det(m) <= 0 or not np.allclose(s, 1.0, atol=1e-3):
        raise t.error(key, f"must be a rotation (orthonormal, det +1 to 1e-3), got singular "
                      f"values {np.round(s, 6).tolist()} and det {np.linalg.det(m):.6g}")
    return nearest_rotation(m)


def _camera(t: Table) -> JunoCamConfig:
    d = JunoCamConfig()
    readout = d.readout_start_line
    if t.has("filter") and t.has("readout_start_line"):
        raise t.error("filter", "and readout_start_line are alternatives: give one")
    if t.has("filter"):
        name = t.string("filter", choices=_FILTERS)
        from ..simulation.junocam_sky import READOUT_START_LINES
        readout = READOUT_START_LINES[name]
    elif t.has("readout_start_line"):
        readout = t.number("readout_start_line", minimum=-READOUT_LINE_LIMIT,
                           maximum=READOUT_LINE_LIMIT)
    kw = {k: t.integer(k, getattr(d, k), minimum=1, maximum=SIZE_LIMITS[k])
          for k in ("framelet_lines", "subframes", "tdi_steps", "width_px")}
    return JunoCamConfig(readout_start_line=readout, **kw)


def parse_swath_config(text: str, source: str = "<string>") -> SwathSimulation:
    """Validate a ``simulate-swath`` configuration (TOML text).

    Raises
    ------
    InputError
        Naming the file, table and key of the first problem (unknown tables and
        keys are errors).
    """
    top = Table.from_toml(text, source)
    cam = top.table("camera")
    config = _camera(cam)
    tt = top.table("truth")
    truth = dict(DEFAULT_TRUTH)
    for name in truth:
        if tt.has(name):
            truth[name] = tt.number(name)
    if truth["p5"] <= 0:
        raise tt.error("p5", f"must be > 0 (the focal length in px), got {truth['p5']!r}")
    at = top.table("attitude")
    given = [k for k in ("R0", "spin_axis_radec_deg") if at.has(k)]
    if len(given) > 1:
        raise at.error("R0", "and spin_axis_radec_deg are alternatives: give one")
    if at.has("R0"):
        R0, how = _matrix(at, "R0"), "[attitude] R0"
    elif at.has("spin_axis_radec_deg"):
        ra, dec = at.numbers("spin_axis_radec_deg", 2)
        if abs(dec) > 90:
            raise at.error("spin_axis_radec_deg", f"declination must be in [-90, 90], got {dec}")
        phase = at.number("phase_deg", 0.0)
        R0 = attitude_from_spin_axis(ra, dec, phase)
        how = f"spin axis RA {ra:g} deg, Dec {dec:g} deg, phase {phase:g} deg"
    else:
        R0, how = paper_attitude(), "Eichstaedt's A.3 rotation of frame 0 (nearest rotation)"
    if at.has("phase_deg") and not at.has("spin_axis_radec_deg"):
        raise at.error("phase_deg", "needs spin_axis_radec_deg")
    ob = top.table("observation")
    if not ob.has("epoch"):
        raise ob.error("epoch", "is required (date or Julian year of the swath: catalog "
                       "positions need it for proper motion)")
    raw_epoch = ob.raw("epoch")
    try:
        epoch = julian_year(raw_epoch)
    except InputError as exc:
        raise ob.error("epoch", f"is not a date or Julian year: {exc}") from None
    velocity = (observer_velocity(ob.raw("velocity_km_s"), f"{source}: [observation] "
                                  "velocity_km_s") if ob.has("velocity_km_s") else None)
    st = top.table("stars")
    catalog = st.string("catalog", "hipparcos")
    mag_limit = st.number("mag_limit", 4.0, maximum=MAG_LIMIT_MAX)
    duplicates = _boolean(st, "duplicates", True)
    margin = st.number("edge_margin_px", 0.0, minimum=0.0)
    if margin >= config.framelet_lines / 2:
        raise st.error("edge_margin_px", f"must be below half a framelet "
                       f"({config.framelet_lines / 2} px), got {margin}")
    unident = st.number("unidentified_fraction", 0.0, minimum=0.0)
    if unident >= 1.0:
        raise st.error("unidentified_fraction", f"must be < 1, got {unident}")
    nt = top.table("noise")
    noise = nt.number("sigma_px", 0.5, minimum=0.0)
    seed = nt.integer("seed", 0, minimum=0)
    write_sigma = _boolean(nt, "write_sigma", True)
    if write_sigma and noise <= 0:
        raise nt.error("write_sigma", "needs sigma_px > 0 (a sigma column must be > 0)")
    it = top.table("initial")
    # the default calibration holds K2 at its [initial] value: by default that is the
    # true K2 (as if known from the NAIF kernel); the rest starts from the paper's
    # pre-fit assumptions
    initial = dict(DEFAULT_INITIAL, K2=truth["K2"])
    for name in initial:
        if it.has(name):
            initial[name] = it.number(name)
    for t in (cam, tt, at, ob, st, nt, it):
        t.finish()
    top.finish()
    return SwathSimulation(config=config, truth=truth, R0=R0, attitude_text=how, epoch=epoch,
                           epoch_text=str(raw_epoch), catalog=catalog, mag_limit=mag_limit,
                           duplicates=duplicates, edge_margin_px=margin, noise_px=noise,
                           seed=seed, write_sigma=write_sigma, unidentified_fraction=unident,
                           initial=initial, source=source, velocity_km_s=velocity)


def load_swath_config(path: str | os.PathLike) -> SwathSimulation:
    """Read and validate a ``simulate-swath`` configuration file."""
    return parse_swath_config(read_text_file(path, "configuration file"), str(path))


def simulate_swath(sim: SwathSimulation, catalog=None) -> SimulatedSwath:
    """Simulate the star list of :class:`SwathSimulation` ``sim``.

    Parameters
    ----------
    sim : SwathSimulation
    catalog : Catalog, optional
        Default ``sim.catalog`` loaded with
        :func:`~alignest.stars.readers.load_catalog`.

    Returns
    -------
    SimulatedSwath
    """
    cat = load_catalog(sim.catalog if catalog is None else catalog)
    with np.errstate(invalid="ignore"):
        bright = np.flatnonzero(np.isfinite(cat.mag) & (cat.mag <= sim.mag_limit))
    v = cat.unit_vectors(sim.epoch, sim.velocity_km_s, indices=bright)
    p = truth_vector(sim.config, sim.truth)
    blips = visible_blips(v, sim.config, sim.R0, p, duplicates=sim.duplicates,
                          margin_px=sim.edge_margin_px)
    if len(blips) == 0:
        raise InputError(f"{sim.source}: no catalog star brighter than magnitude "
                         f"{sim.mag_limit:g} falls into the swath with this attitude")
    rng = np.random.default_rng(sim.seed)
    xy = blips.xy + rng.normal(scale=sim.noise_px, size=blips.xy.shape) \
        if sim.noise_px > 0 else blips.xy.copy()
    unident = rng.random(len(blips)) < sim.unidentified_fraction \
        if sim.unidentified_fraction > 0 else np.zeros(len(blips), dtype=bool)
    ids = cat.ids[bright][blips.star]
    star = np.where(unident, "", ids)
    mags = cat.mag[bright][blips.star]
    _, inverse, counts = np.unique(blips.star, return_inverse=True, return_counts=True)
    note = np.where(counts[inverse] > 1, "overlap", "")  # recorded in two framelets
    sl = StarList(x=xy[:, 0], y=xy[:, 1], star=star.astype(object),
                  sigma=np.full(len(blips), sim.noise_px) if sim.write_sigma else None,
                  frame=np.zeros(len(blips), dtype=np.int64).astype(object), note=note,
                  extra={"mag": np.array([f"{m:.2f}" for m in mags])})
    c = sim.config
    truth = {
        "parameters": {n: float(sim.truth[n]) for n in c.param_names},
        "R0": np.asarray(sim.R0).tolist(),
        "attitude": sim.attitude_text,
        "camera": {"readout_start_line": float(c.readout_start_line),
                   "framelet_lines": c.framelet_lines, "subframes": c.subframes,
                   "tdi_steps": c.tdi_steps, "width_px": c.width_px},
        "epoch": sim.epoch,
        "velocity_km_s": None if sim.velocity_km_s is None else list(sim.velocity_km_s),
        "catalog": cat.name,
        "mag_limit": sim.mag_limit,
        "noise_px": sim.noise_px,
        "seed": sim.seed,
        "duplicates": sim.duplicates,
        "n_blips": len(blips),
        "n_stars": int(len(np.unique(blips.star))),
        "n_unidentified": int(unident.sum()),
        "true_xy": blips.xy.tolist(),
        "subframe": blips.subframe.tolist(),
        "note": ("p1, p2, p3 are a rotation on top of R0 (0: R0 is the true J2000 -> camera "
                 "(subframe 0) rotation); a calibration's R0 = B4 B3 B2 B1 compares with it"),
        "source": sim.source,
    }
    return SimulatedSwath(starlist=sl, truth=truth)


def output_paths(out_csv: str | os.PathLike) -> tuple[Path, Path, Path]:
    """``(STARLIST.csv, STARLIST.toml, STARLIST.truth.json)`` for ``out_csv``."""
    p = Path(out_csv)
    if p.suffix.lower() != ".csv":
        raise InputError(f"--out {str(p)!r}: the star list must be a .csv file (its settings "
                         "and truth are written beside it)")
    return p, p.with_suffix(".toml"), p.with_name(p.stem + ".truth.json")


def _settings_text(sim: SwathSimulation) -> str:
    c = sim.config
    lines = [
        f"# Settings of the synthetic swath simulated from {sim.source}",
        "# (alignest simulate-swath); read by alignest calibrate STARLIST.csv --model junocam.",
        "",
        "[camera]",
        f"readout_start_line = {float(c.readout_start_line)!r}",
        f"framelet_lines = {c.framelet_lines}",
        f"subframes = {c.subframes}",
        f"tdi_steps = {c.tdi_steps}",
        f"width_px = {c.width_px}",
        "",
        "[initial]",
        *(f"{k} = {float(v)!r}" for k, v in sim.initial.items()),
        "",
        "[observation]",
        f"epoch = {float(sim.epoch)!r}   # {sim.epoch_text}",
        *([f"velocity_km_s = {[float(c) for c in sim.velocity_km_s]!r}   # km/s, ICRS, "
           "barycentric (stellar aberration)"] if sim.velocity_km_s is not None else []),
        "",
    ]
    return "\n".join(lines)


def write_simulated_swath(sim: SwathSimulation, out_csv: str | os.PathLike,
                          catalog=None, *, force: bool = False) -> tuple[Path, Path, Path]:
    """Simulate and write the star list, its settings and its truth (module docstring).

    The three files are written all or nothing (:func:`alignest.files.staged_paths`);
    none of them may be the configuration ``sim.source`` (or the catalog file), nor
    an existing file unless ``force``.

    Returns
    -------
    (Path, Path, Path)
        The star list, the settings TOML and the truth JSON.
    """
    from ..files import check_outputs, staged_paths

    csv_path, toml_path, truth_path = output_paths(out_csv)
    inputs = [("configuration", Path(sim.source))] if Path(sim.source).is_file() else []
    spec = str(catalog if isinstance(catalog, str) else sim.catalog if catalog is None else "")
    if ":" in spec and Path(spec.split(":", 1)[1]).is_file():
        inputs.append(("catalog", Path(spec.split(":", 1)[1])))
    check_outputs([("--out", csv_path), ("settings file (beside --out)", toml_path),
                   ("truth file (beside --out)", truth_path)], inputs, force=force,
                  create_parents=True)
    res = simulate_swath(sim, catalog)
    truth = dict(res.truth, starlist=str(csv_path), settings=str(toml_path))
    with staged_paths([csv_path, toml_path, truth_path]) as (c, t, j):
        write_starlist(c, res.starlist, comments=[
            f"Synthetic JunoCam swath simulated by alignest simulate-swath from {sim.source}",
            f"readout start line {sim.config.readout_start_line:g}, {len(res.starlist)} blips "
            f"of {res.truth['n_stars']} {res.truth['catalog']} stars brighter than "
            f"{sim.mag_limit:g} mag, noise {sim.noise_px:g} px per axis, seed {sim.seed}",
            f"truth: {truth_path.name}; settings: {toml_path.name}"])
        t.write_text(_settings_text(sim), encoding="utf-8")
        j.write_text(json.dumps(truth, indent=2) + "\n", encoding="utf-8")
    return csv_path, toml_path, truth_path
