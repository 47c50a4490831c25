"""JunoCam image settings: the TOML file beside a star list.

Schema (every section and key optional unless marked; unknown sections or keys
are errors, so that a typo cannot silently fall back to a default)::

    [camera]                       # JunoCamConfig
    readout_start_line = 306       # first CCD line of the filter's readout region, px
    framelet_lines = 128           # lines per framelet
    subframes = 40                 # framelets (subframes) in the swath
    tdi_steps = 80                 # TDI steps w (shift (1 - w)/2 lines)
    width_px = 1648                # CCD / swath width, px

    [initial]                      # start values (p1, p2, p3 always start at 0)
    p4 = -0.07757                  # rad per subframe
    p5 = 1443.2                    # px
    p6 = 822.0                     # px
    p7 = 600.0                     # px
    K1 = -3.839251e-8              # px^-2
    K2 = 0.0                       # px^-4

    [observation]
    epoch = "2014-02-07"           # date or Julian year of the image (proper motion)
    velocity_km_s = [vx, vy, vz]   # optional: spacecraft velocity w.r.t. the solar-system
                                   # barycentre, ICRS axes, km/s (stellar aberration)

    [assignment]
    seam_margin_px = 4.0           # blips this close to a seam also try the next subframe

    [identification]
    match_radius_px = 8.0          # unidentified blips: match radius, px (0 = no matching)
    ratio = 2.0                    # ambiguity ratio (runner-up must be this much farther)
    mag_limit = 6.5                # catalog stars considered, magnitude

    [replica]                      # only for --replica-paper (the paper's own setup)
    B1 = [[...], [...], [...]]     # the printed rotation of frame 0, applied as B1
    discard_note = "paper-discarded"

Defaults are the values shown (the red readout region of JunoCam and the
paper's pre-fit assumptions, section 4.1.1); ``[observation] epoch`` and
``[replica] B1`` have none. Without ``velocity_km_s`` no aberration is applied
(about 20 arcsec, 0.14 px, at 30 km/s; almost all of it absorbed by the attitude
over JunoCam's field); with it the catalogue directions are aberrated
(:func:`alignest.stars.catalog.aberrate`) in corrected runs; the paper's
replica setup (defect a) ignores it. The file is read with :mod:`tomllib`; every error
names the file and the key.
"""

from __future__ import annotations

import difflib
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..instruments.junocam import READOUT_LINE_LIMIT, SIZE_LIMITS, JunoCamConfig
from ..stars.catalog import SPEED_OF_LIGHT_KM_S, julian_year

__all__ = ["JunoCamSettings", "ReplicaSettings", "load_settings", "DEFAULT_INITIAL",
           "settings_beside", "observer_velocity"]

#: start values of the intrinsic parameters: the paper's pre-fit assumptions (sec 4.1.1)
DEFAULT_INITIAL: dict[str, float] = {
    "p4": -2.0 * np.pi / 81.0,   # rad per subframe: a full turn in about 81 subframes
    "p5": 1443.2,                # px: 58 deg over 1600 px
    "p6": 822.0,                 # px
    "p7": 600.0,                 # px
    "K1": -3.839251e-8,          # px^-2
    "K2": 0.0,                   # px^-4
}

#: the faintest identification magnitude accepted (the catalogs end near 12)
MAG_LIMIT_MAX = 15.0
_CAMERA_KEYS = ("readout_start_line", "framelet_lines", "subframes", "tdi_steps", "width_px")
_SECTIONS = {
    "camera": _CAMERA_KEYS,
    "initial": tuple(DEFAULT_INITIAL),
    "observation": ("epoch", "velocity_km_s"),
    "assignment": ("seam_margin_px",),
    "identification": ("match_radius_px", "ratio", "mag_limit"),
    "replica": ("B1", "discard_note"),
}


@dataclass(frozen=True)
class ReplicaSettings:
    """The paper's own setup, for ``--replica-paper``.

    Attributes
    ----------
    B1 : ndarray, shape (3, 3)
        PAPER DEFECT (b): the printed rotation of frame 0, applied as the general
        linear map B1 (eq 50), not orthonormal.
    discard_note : str
        Star-list rows with this note are the paper's discard set.
    """

    B1: np.ndarray
    discard_note: str = "paper-discarded"


@dataclass(frozen=True)
class JunoCamSettings:
    """Settings of one JunoCam image (see the module docstring).

    Attributes
    ----------
    config : JunoCamConfig
    initial : dict of str to float
        Start values of p4, p5, p6, p7 (rad, px), K1, K2.
    epoch : float or None
        Observation epoch, Julian year.
    epoch_text : str or None
        The epoch as written.
    velocity_km_s : tuple of 3 float or None
        Spacecraft velocity relative to the solar-system barycentre (km/s, ICRS
        axes) for stellar aberration; None: none applied.
    seam_margin_px : float
    match_radius_px, ratio, mag_limit : float
        Identification of unidentified blips.
    replica : ReplicaSettings or None
    path : pathlib.Path or None
        The TOML file (None for built-in defaults).
    """

    config: JunoCamConfig = field(default_factory=JunoCamConfig)
    initial: dict = field(default_factory=lambda: dict(DEFAULT_INITIAL))
    epoch: float | None = None
    epoch_text: str | None = None
    velocity_km_s: tuple[float, float, float] | None = None
    seam_margin_px: float = 4.0
    match_radius_px: float = 8.0
    ratio: float = 2.0
    mag_limit: float = 6.5
    replica: ReplicaSettings | None = None
    path: Path | None = None

    def describe(self) -> str:
        """Where the settings came from, for reports."""
        return str(self.path) if self.path is not None else "built-in defaults (red filter)"


def observer_velocity(value, where: str) -> tuple[float, float, float]:
    """An observer velocity ``[vx, vy, vz]`` (km/s): three finite numbers, slower than
    light; errors name ``where`` (file and key)."""
    if not isinstance(value, list | tuple) or len(value) != 3 or any(
            isinstance(v, bool) or not isinstance(v, int | float) for v in value):
        raise InputError(f"{where} must be three numbers [vx, vy, vz] (km/s), got {value!r}")
    v = tuple(float(c) for c in value)
    if not all(np.isfinite(v)):
        raise InputError(f"{where} must be finite, got {value!r}")
    speed = float(np.linalg.norm(v))
    if speed >= SPEED_OF_LIGHT_KM_S:
        raise InputError(f"{where}: |v| = {speed:g} km/s is not slower than light")
    return v  # type: ignore[return-value]


def _number(value, where: str, *, integer: bool = False, positive: bool = False,
            nonneg: bool = False, maximum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{where} must be a number, got {value!r}")
    if integer and not isinstance(value, int):
        raise InputError(f"{where} must be an integer, got {value!r}")
    v = float(value)
    if not np.isfinite(v):
        raise InputError(f"{where} must be finite, got {value!r}")
    if positive and v <= 0:
        raise InputError(f"{where} must be > 0, got {value!r}")
    if nonneg and v < 0:
        raise InputError(f"{where} must be >= 0, got {value!r}")
    if maximum is not None and abs(v) > maximum:
        raise InputError(f"{where} must be {'<=' if positive or nonneg else 'within +-'} "
                         f"{maximum:g}, got {value!r}")
    return int(value) if integer else v


def _did_you_mean(name: str, known, form: str = "{!r}") -> str:
    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return f" (did you mean {form.format(close[0])}?)" if close else ""


def settings_beside(starlist_path: str | os.PathLike) -> Path | None:
    """The TOML file with the star list's name (``X.csv`` -> ``X.toml``), if it exists."""
    p = Path(starlist_path).with_suffix(".toml")
    return p if p.is_file() else None


def load_settings(path: str | os.PathLike | None = None) -> JunoCamSettings:
    """Read a JunoCam settings TOML file (schema in the module docstring).

    Parameters
    ----------
    path : path-like, optional
        The file; ``None`` gives the built-in defaults (no epoch, no replica).

    Returns
    -------
    JunoCamSettings

    Raises
    ------
    InputError
        Naming the file and key of a TOML syntax error, an unknown section or key,
        a non-numeric, non-finite or out-of-range value, or a malformed B1.
    """
    if path is None:
        return JunoCamSettings()
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8-sig"))  # a BOM is accepted
    except OSError as exc:
        raise InputError(f"cannot read settings file {str(p)!r}: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: not a valid TOML file: {exc}") from None
    for section, body in data.items():
        if section not in _SECTIONS:
            hint = _did_you_mean(section, _SECTIONS, "[{}]")
            raise InputError(f"{p}: unknown section [{section}]{hint} "
                             f"(known: {', '.join(f'[{s}]' for s in _SECTIONS)})")
        if not isinstance(body, dict):
            raise InputError(f"{p}: {section} must be a table [{section}]")
        for key in body:
            if key not in _SECTIONS[section]:
                raise InputError(f"{p}: unknown key {key!r} in [{section}]"
                                 f"{_did_you_mean(key, _SECTIONS[section])} (known: "
                                 f"{', '.join(_SECTIONS[section])})")
    cam = data.get("camera", {})
    defaults = JunoCamConfig()
    kwargs = {}
    for key in _CAMERA_KEYS:
        if key in cam:
            kwargs[key] = _number(cam[key], f"{p}: [camera] {key}",
                                  integer=key != "readout_start_line",
                                  positive=key != "readout_start_line",
                                  maximum=SIZE_LIMITS.get(key, READOUT_LINE_LIMIT))
    config = JunoCamConfig(**{k: kwargs.get(k, getattr(defaults, k)) for k in _CAMERA_KEYS})
    initial = dict(DEFAULT_INITIAL)
    for key, value in data.get("initial", {}).items():
        initial[key] = _number(value, f"{p}: [initial] {key}")
    if initial["p5"] == 0:
        raise InputError(f"{p}: [initial] p5 must be non-zero (the pinhole scale)")
    epoch = epoch_text = None
    obs = data.get("observation", {})
    if "epoch" in obs:
        raw = obs["epoch"]
        epoch_text = str(raw)
        try:
            epoch = julian_year(raw)
        except InputError as exc:
            raise InputError(f"{p}: [observation] epoch: {exc}") from None
    velocity = (observer_velocity(obs["velocity_km_s"], f"{p}: [observation] velocity_km_s")
                if "velocity_km_s" in obs else None)
    assign = data.get("assignment", {})
    margin = _number(assign.get("seam_margin_px", 4.0), f"{p}: [assignment] seam_margin_px",
                     nonneg=True)
    if margin >= config.framelet_lines / 2:
        raise InputError(f"{p}: [assignment] seam_margin_px = {margin} must be below half a "
                         f"framelet ({config.framelet_lines / 2} px)")
    ident = data.get("identification", {})
    radius = _number(ident.get("match_radius_px", 8.0), f"{p}: [identification] match_radius_px",
                     nonneg=True)
    ratio = _number(ident.get("ratio", 2.0), f"{p}: [identification] ratio", positive=True)
    if ratio < 1:
        raise InputError(f"{p}: [identification] ratio must be >= 1, got {ratio}")
    mag = _number(ident.get("mag_limit", 6.5), f"{p}: [identification] mag_limit",
                  maximum=MAG_LIMIT_MAX)
    replica = None
    if "replica" in data:
        rep = data["replica"]
        if "B1" not in rep:
            raise InputError(f"{p}: [replica] needs B1 (the paper's rotation of frame 0, 3x3)")
        try:
            b1 = np.array(rep["B1"], dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"{p}: [replica] B1 must be a 3x3 array of numbers") from None
        if b1.shape != (3, 3) or not np.all(np.isfinite(b1)):
            raise InputError(f"{p}: [replica] B1 must be a finite 3x3 array, got shape "
                             f"{b1.shape}")
        if abs(np.linalg.det(b1)) < 1e-6:
            raise InputError(f"{p}: [replica] B1 is singular")
        note = rep.get("discard_note", "paper-discarded")
        if not isinstance(note, str) or not note.strip():
            raise InputError(f"{p}: [replica] discard_note must be a non-empty string")
        replica = ReplicaSettings(B1=b1, discard_note=note.strip())
    return JunoCamSettings(config=config, initial=initial, epoch=epoch, epoch_text=epoch_text,
                           velocity_km_s=velocity, seam_margin_px=margin,
                           match_radius_px=radius, ratio=ratio, mag_limit=mag, replica=replica,
                           path=p)
