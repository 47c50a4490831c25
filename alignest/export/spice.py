"""JunoCam calibration as SPICE instrument-kernel (IK) keywords, and a kernel-pool reader.

NAIF's JunoCam IK (``juno_junocam_v03.ti``) describes the camera with six
keywords per NAIF instrument id ``INS-615nn_...``: ``FOCAL_LENGTH`` (mm),
``PIXEL_SIZE`` (mm), ``DISTORTION_K1``, ``DISTORTION_K2``, ``DISTORTION_X`` and
``DISTORTION_Y``. Its camera model maps a vector ``v`` in the ``JUNO_JUNOCAM``
frame (boresight +Z) to framelet coordinates (origin at the upper-left corner of
the filter's framelet, x to the right, y downward, px)::

    fl  = FOCAL_LENGTH / PIXEL_SIZE                           (px)
    u   = fl (v_x, v_y) / v_z                                 undistorted offset (px)
    d   = u (1 + K1 |u|^2 + K2 |u|^4)                         distorted offset (px)
    x   = d_x + DISTORTION_X,   y = d_y + DISTORTION_Y

Eichstädt's U6/U7 (``alignest.instruments.junocam``) is the same camera written in
bottom-up CCD coordinates: ``U = -(p5/z) (c_x, c_y) + (p6, p7)`` for a camera
vector ``c`` with ``c_z < 0``, distorted about ``(p6, p7)`` with ``r`` measured in
the *undistorted* image -- the same direction (ideal -> observed) and the same
units (px) as NAIF's K1, K2. The two frames differ by a 180 degree rotation about
x (``v = (c_x, -c_y, -c_z)``), which is exactly the flip of the image y axis, and
the TDI shift of Eichstädt's eq 98 moves the measured blip ``(w - 1)/2`` lines
down (bottom-up). Hence, for a filter whose readout region starts at CCD line
``L`` (bottom-up) with framelets of ``H`` lines::

    FOCAL_LENGTH  = p5 * PIXEL_SIZE                          mm
    DISTORTION_K1 = K1                                       px^-2
    DISTORTION_K2 = K2                                       px^-4
    DISTORTION_X  = p6                                       px
    DISTORTION_Y  = (L + H) - (p7 - t),  t = (w - 1) / 2     px (t = 0 with fold_tdi=False)

``docs/exports.md`` gives the derivation, the sources and the assumptions
(corner-based pixel coordinates in both systems).

:func:`junocam_swaths_ik_keywords` writes a joint calibration of several swaths
(shared ``p5, p6, p7, K1, K2``): the shared keywords once per filter id and each
filter's ``DISTORTION_Y`` from its own swath's ``L``, ``H`` and ``t``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence

from .. import __version__
from ..errors import InputError
from ..instruments.junocam import JunoCamConfig

__all__ = [
    "NAIF_IDS",
    "NAIF_PIXEL_SIZE_MM",
    "junocam_ik_keywords",
    "junocam_swaths_ik_keywords",
    "junocam_params_from_ik",
    "read_ik_keywords",
    "format_kernel_value",
]

#: NAIF instrument ids of JunoCam (camera and filters), from the JunoCam IK naming section
NAIF_IDS: dict[str, int] = {
    "JUNOCAM": -61500,
    "BLUE": -61501,
    "GREEN": -61502,
    "RED": -61503,
    "METHANE": -61504,
}
#: JunoCam pixel pitch used by the NAIF IK, mm (7.4 micrometre)
NAIF_PIXEL_SIZE_MM = 0.0074

#: limits of the SPICE text-kernel format (Kernel Required Reading)
MAX_NAME_CHARS = 32
MAX_LINE_CHARS = 132
MAX_STRING_CHARS = 80

_IGNORED_PARAMS = ("p1", "p2", "p3", "p4")


# --------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------
def format_kernel_value(value: float | str) -> str:
    """One kernel-pool value in text-kernel syntax.

    Numbers are written with the shortest representation that reads back to the
    same double (``repr``), with an upper-case ``E`` exponent; strings are quoted
    with ``'`` and embedded quotes doubled.

    Raises
    ------
    InputError
        For a non-finite number or a string longer than 80 characters.
    """
    if isinstance(value, str):
        if len(value) > MAX_STRING_CHARS:
            raise InputError(f"kernel string values are limited to {MAX_STRING_CHARS} "
                             f"characters, got {len(value)}: {value[:20]!r}...")
        return "'" + value.replace("'", "''") + "'"
    if isinstance(value, bool):
        raise InputError(f"kernel values are numbers or strings, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise InputError(f"kernel values must be finite, got {value!r}")
    return repr(x).upper()


def _assignment(name: str, value: float | str, width: int = 30) -> str:
    _check_name(name, None)
    line = f"   {name.ljust(width)} = {format_kernel_value(value)}"
    if len(line) > MAX_LINE_CHARS:  # pragma: no cover - names and numbers are short
        raise InputError(f"assignment to {name} is longer than {MAX_LINE_CHARS} characters")
    return line


def _normalise_filter(name: str) -> str:
    key = str(name).strip().upper()
    if key not in NAIF_IDS or key == "JUNOCAM":
        raise InputError(f"unknown JunoCam filter {name!r}; known: "
                         f"{[k for k in NAIF_IDS if k != 'JUNOCAM']}")
    return key


def _finite(value, name: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise InputError(f"{name} must be finite, got {value!r}")
    return x


def _tdi_shift(config: JunoCamConfig, fold_tdi: bool) -> float:
    return (config.tdi_steps - 1) / 2.0 if fold_tdi else 0.0


def _brown_config(config, what: str) -> JunoCamConfig:
    config = JunoCamConfig() if config is None else config
    if not isinstance(config, JunoCamConfig):
        raise InputError(f"{what} must be a JunoCamConfig, got {config!r}")
    if config.distortion != "brown":
        pre = "" if what == "config" else f"{what}: "
        raise InputError(f"{pre}the NAIF JunoCam model has K1 (r^2) and K2 (r^4) only; a "
                         "Taylor distortion series (JunoCamConfig(distortion='taylor')) cannot "
                         "be exported to it")
    return config


def _checked_values(params, sigmas, pixel_size_mm):
    """Validated ``p5, p6, p7, K1, K2`` (K2 0 when absent), their sigmas and the pixel size."""
    allowed = {"p5", "p6", "p7", "K1", "K2", *_IGNORED_PARAMS}
    unknown = sorted(set(params) - allowed)
    if unknown:
        raise InputError(f"unknown JunoCam parameter(s) {unknown} for the IK export "
                         f"(expected p5, p6, p7, K1 and optionally K2; p1..p4 are ignored)")
    missing = [n for n in ("p5", "p6", "p7", "K1") if n not in params]
    if missing:
        raise InputError(f"JunoCam IK export needs {missing}")
    v = {n: _finite(params[n], n) for n in ("p5", "p6", "p7", "K1")}
    v["K2"] = _finite(params["K2"], "K2") if "K2" in params else 0.0
    if v["p5"] <= 0:
        raise InputError(f"p5 (focal length, px) must be > 0, got {v['p5']!r}")
    pix = _finite(pixel_size_mm, "pixel_size_mm")
    if pix <= 0:
        raise InputError(f"pixel_size_mm must be > 0, got {pixel_size_mm!r}")
    sig = {}
    for n, s in (sigmas or {}).items():
        if n not in allowed:
            raise InputError(f"sigma given for unknown parameter {n!r}")
        sig[n] = _finite(s, f"sigma of {n}")
        if sig[n] < 0:
            raise InputError(f"sigma of {n} must be >= 0, got {s!r}")
    return v, sig, pix


def _g(x: float) -> str:
    return repr(float(x))


def _parameter_lines(params, v, sig, fixed) -> list[str]:
    """Comment lines: each exported parameter, its 1-sigma and whether it was fixed."""
    lines = []
    for n in ("p5", "p6", "p7", "K1", "K2"):
        if n == "K2" and "K2" not in params:
            lines.append("      K2 = not estimated (written as 0)")
            continue
        unit = {"p5": "px", "p6": "px", "p7": "px", "K1": "px^-2", "K2": "px^-4"}[n]
        s = f"  +/- {_g(sig[n])}" if n in sig else ""
        s += " (held fixed)" if n in fixed else ""
        lines.append(f"      {n} = {_g(v[n])} {unit}{s}")
    return lines


def _conversion_lines(pix: float, y_note: str, not_exported: str) -> list[str]:
    """Comment lines: the conversions of module docstring and ``docs/exports.md``."""
    return [
        "   Conversions (docs/exports.md):",
        "      FOCAL_LENGTH  = p5 * PIXEL_SIZE         mm",
        f"      PIXEL_SIZE    = {_g(pix):<24s} mm",
        "      DISTORTION_K1 = K1                      px^-2",
        "      DISTORTION_K2 = K2                      px^-4",
        "      DISTORTION_X  = p6                      px",
        f"      DISTORTION_Y  = (L + H) - (p7 - t)      px{y_note}",
        "   NAIF's framelet coordinates have their origin at the upper-left corner of",
        "   the filter's framelet with y downward; both models distort the undistorted",
        "   pinhole offset from (DISTORTION_X, DISTORTION_Y) by 1 + K1 r^2 + K2 r^4.",
        "   The JUNO_JUNOCAM frame is Eichstaedt's camera frame turned by 180 degrees",
        f"   about x. Not exported: p1..p4 {not_exported}.",
    ]


def _keyword_sigmas(sig, pix: float) -> dict:
    """1-sigma of each keyword from the parameters' (None where not estimated)."""
    return {
        "FOCAL_LENGTH": sig["p5"] * pix if "p5" in sig else None,
        "DISTORTION_K1": sig.get("K1"),
        "DISTORTION_K2": sig.get("K2"),
        "DISTORTION_X": sig.get("p6"),
        "DISTORTION_Y": sig.get("p7"),
    }


def _sigma_lines(sig_kw: dict, head: list[str]) -> list[str]:
    """Comment lines: the heading, then each keyword's 1-sigma that is known."""
    return (["", *(f"   {h}" for h in head)]
            + [f"      {kw:<14} +/- {_g(s)}" for kw, s in sig_kw.items() if s is not None])


def _data_lines(values: dict, blocks) -> list[str]:
    """The ``\\begindata`` block: for each ``(filter, DISTORTION_Y or None)`` the five
    filter-independent keywords, then its ``DISTORTION_Y`` when given."""
    lines = ["", "\\begindata", ""]
    for key, y in blocks:
        naif = NAIF_IDS[key]
        for kw in ("FOCAL_LENGTH", "PIXEL_SIZE", "DISTORTION_K1", "DISTORTION_K2",
                   "DISTORTION_X"):
            lines.append(_assignment(f"INS{naif}_{kw}", values[kw]))
        if y is not None:
            lines.append(_assignment(f"INS{naif}_DISTORTION_Y", y))
        lines.append("")
    return lines + ["\\begintext", ""]


_CAMERA_NOTE = [
    "",
    "   JUNO_JUNOCAM (-61500) gets the filter-independent keywords only; its",
    "   DISTORTION_Y (reference region of the whole camera) is not written.",
]


def junocam_ik_keywords(
    params: Mapping[str, float],
    *,
    filter: str = "RED",
    config: JunoCamConfig | None = None,
    sigmas: Mapping[str, float] | None = None,
    pixel_size_mm: float = NAIF_PIXEL_SIZE_MM,
    fold_tdi: bool = True,
    other_filters: Mapping[str, float] | None = None,
    camera_keywords: bool = True,
    source: str | None = None,
    fixed: Sequence[str] = (),
) -> str:
    """SPICE IK keywords (a text-kernel fragment) for a JunoCam calibration.

    Parameters
    ----------
    params : mapping of str to float
        Calibrated values by name: ``p5`` (px), ``p6``, ``p7`` (px, Eichstädt's
        bottom-up CCD coordinates), ``K1`` (px^-2) and, optionally, ``K2``
        (px^-4; written as 0 when absent). ``p1`` .. ``p4`` (attitude and spin)
        may be present and are not exported (they belong in frame and C-kernels).
    filter : {"RED", "GREEN", "BLUE", "METHANE"}
        Filter whose readout region ``config`` describes; selects the NAIF id
        (red: -61503).
    config : JunoCamConfig, optional
        Readout region (``readout_start_line`` L, bottom-up; ``framelet_lines`` H)
        and ``tdi_steps`` w of the calibrated swath; default ``JunoCamConfig()``
        (red: L = 306, H = 128, w = 80). Must use the Brown-Conrady form.
    sigmas : mapping of str to float, optional
        One-sigma uncertainties by parameter name, propagated to the keywords
        and written in the comment block (NAIF defines no keywords for them).
    pixel_size_mm : float
        ``PIXEL_SIZE``; default 0.0074 mm, the value of the NAIF IK.
    fold_tdi : bool
        Fold the TDI centroid shift ``(w - 1)/2`` lines (Eichstädt eq 98) into
        ``DISTORTION_Y`` (default), so that the NAIF recipe reproduces the
        measured blip positions. With ``False`` the optical centre itself is
        written.
    other_filters : mapping of str to float, optional
        Further filters to write, each with the first CCD line of its readout
        region in the same bottom-up coordinates; they share the optics and
        differ only in ``DISTORTION_Y``.
    camera_keywords : bool
        Also write the filter-independent keywords (``FOCAL_LENGTH``,
        ``PIXEL_SIZE``, ``DISTORTION_K1/K2/X``) for ``JUNO_JUNOCAM`` (-61500).
        Its ``DISTORTION_Y`` is not written: the reference region of that id is
        not defined by any source used here (see ``docs/exports.md``).
    source : str, optional
        Where the calibration came from (run, star list, date); written in the
        comment header.
    fixed : sequence of str
        Parameters the fit held fixed: written with their values like the
        others (a ``K2`` held at a nonzero value is exported as that value, so
        the kernel is the model that was fitted) and marked "held fixed" in the
        comments.

    Returns
    -------
    str
        A text kernel: ``KPL/IK``, a comment block, one ``\\begindata`` block and
        a final ``\\begintext``.

    Raises
    ------
    InputError
        For missing, unknown or non-finite parameters, an unknown filter, a Taylor
        distortion model, or a non-positive pixel size.
    """
    config = _brown_config(config, "config")
    filt = _normalise_filter(filter)
    v, sig, pix = _checked_values(params, sigmas, pixel_size_mm)
    fixed = {str(n) for n in fixed}
    regions = {filt: _finite(config.readout_start_line, "config.readout_start_line")}
    for name, line in (other_filters or {}).items():
        key = _normalise_filter(name)
        if key in regions:
            raise InputError(f"filter {key} is given twice (the calibrated filter is {filt})")
        regions[key] = _finite(line, f"readout start line of {key}")
    t = _tdi_shift(config, fold_tdi)
    h = float(config.framelet_lines)
    p7_eff = v["p7"] - t

    values = {
        "FOCAL_LENGTH": v["p5"] * pix,
        "PIXEL_SIZE": pix,
        "DISTORTION_K1": v["K1"],
        "DISTORTION_K2": v["K2"],
        "DISTORTION_X": v["p6"],
    }
    sig_kw = _keyword_sigmas(sig, pix)

    g = _g

    lines = [
        "KPL/IK",
        "",
        "JunoCam camera-model keywords exported by alignest",
        "=" * 78,
        "",
        f"   Written by alignest {__version__}, alignest.export.junocam_ik_keywords.",
        "   Source of the calibration: "
        + (str(source).encode("ascii", "backslashreplace").decode("ascii") if source
           else "not stated"),
        "",
        "   Estimated parameters (Eichstaedt 2016 JunoCam model, U6 and U7; CCD",
        "   coordinates bottom-up, origin at the lower-left corner, px):",
        "",
    ]
    lines += _parameter_lines(params, v, sig, fixed)
    lines += [
        "",
        f"   Calibrated filter: {filt} (NAIF id {NAIF_IDS[filt]}), readout region from",
        f"   CCD line L = {g(regions[filt])} (bottom-up), framelets of H = {g(h)} lines,",
        f"   TDI steps w = {config.tdi_steps}; "
        + (f"the centroid shift t = (w - 1)/2 = {g(t)} lines"
           if fold_tdi else "the TDI shift is not folded into DISTORTION_Y"),
        "   is folded into DISTORTION_Y." if fold_tdi else "   (t = 0).",
        "",
        *_conversion_lines(pix, "", "(camera attitude and spin; frame/C-kernel)"),
    ]
    if sig:
        lines += _sigma_lines(sig_kw, ["One-sigma uncertainties of the keywords "
                                       "(not kernel-pool variables):"])
    if camera_keywords:
        lines += _CAMERA_NOTE
    blocks = [(key, start + h - p7_eff) for key, start in regions.items()]
    lines += _data_lines(values, ([("JUNOCAM", None)] if camera_keywords else []) + blocks)
    return "\n".join(lines)


def junocam_swaths_ik_keywords(
    params: Mapping[str, float],
    swaths: Sequence[tuple[str, str, JunoCamConfig]],
    *,
    sigmas: Mapping[str, float] | None = None,
    fixed: Sequence[str] = (),
    pixel_size_mm: float = NAIF_PIXEL_SIZE_MM,
    fold_tdi: bool = True,
    camera_keywords: bool = True,
    source: str | None = None,
) -> str:
    """SPICE IK keywords of a joint calibration of several JunoCam swaths.

    The swaths share the intrinsics ``p5, p6, p7, K1, K2`` (one joint fit,
    :mod:`alignest.calibration.junocam_multiswath`); each swath was read out from
    its own filter's region. Every filter of the swaths gets one ``INS-615nn``
    block with the shared ``FOCAL_LENGTH``, ``PIXEL_SIZE``, ``DISTORTION_K1/K2/X``
    and its own ``DISTORTION_Y = (L + H) - (p7 - t)`` from that swath's readout
    start line ``L``, framelet height ``H`` and TDI shift ``t = (w - 1)/2``, as
    :func:`junocam_ik_keywords` writes for one swath.

    Parameters
    ----------
    params : mapping of str to float
        The joint ``p5`` (px), ``p6``, ``p7`` (px, bottom-up CCD coordinates),
        ``K1`` (px^-2) and optionally ``K2`` (px^-4; 0 when absent). ``p1 .. p4``
        may be present and are not exported.
    swaths : sequence of (label, filter, config)
        One per swath, in order: the star list (for the comments and messages),
        the JunoCam filter (RED, GREEN, BLUE, METHANE) and the swath's
        :class:`~alignest.instruments.junocam.JunoCamConfig` (Brown form).
    sigmas : mapping of str to float, optional
        One-sigma uncertainties by parameter (comments only, as for one swath).
    fixed : sequence of str
        Parameters the fit held fixed (said in the comments; their values are
        written as given, e.g. a ``K2`` held at a nonzero value).
    pixel_size_mm : float
        ``PIXEL_SIZE``, mm (default 0.0074, NAIF's).
    fold_tdi : bool
        Fold each swath's TDI shift into its ``DISTORTION_Y`` (default).
    camera_keywords : bool
        Also write the filter-independent keywords for ``JUNO_JUNOCAM`` (-61500).
    source : str, optional
        Where the calibration came from (comment header).

    Returns
    -------
    str
        A text kernel (``KPL/IK``, comments, one ``\\begindata`` block, a final
        ``\\begintext``). Swaths of one filter write its block once, and the
        comments say which star lists share it.

    Raises
    ------
    InputError
        No swath, bad parameters (as :func:`junocam_ik_keywords`), an unknown
        filter, a Taylor distortion form, or two swaths of one filter whose
        readout regions differ (``L``, ``H`` or, with ``fold_tdi``, ``w``):
        naming both star lists, since one block holds one ``DISTORTION_Y``.
    """
    swaths = list(swaths)
    fixed = {str(n) for n in fixed}
    if not swaths:
        raise InputError("junocam_swaths_ik_keywords needs at least one swath")
    v, sig, pix = _checked_values(params, sigmas, pixel_size_mm)
    # filter -> (L, H, w, t, [labels]) in order of first appearance
    regions: dict[str, list] = {}
    entries: list[tuple[str, str]] = []  # (label, filter) per swath
    for k, item in enumerate(swaths):
        if not isinstance(item, tuple | list) or len(item) != 3:
            raise InputError(f"swath {k + 1}: expected (label, filter, config), got {item!r}")
        label, filt, config = item
        label = str(label).encode("ascii", "backslashreplace").decode("ascii")  # kernel text
        config = _brown_config(config, f"{label} (swath {k + 1})")
        key = _normalise_filter(filt)
        entries.append((label, key))
        start = _finite(config.readout_start_line, f"{label}: readout start line")
        geom = (start, float(config.framelet_lines), int(config.tdi_steps),
                _tdi_shift(config, fold_tdi))
        if key not in regions:
            regions[key] = [*geom, [label]]
            continue
        old = regions[key]
        same = old[0] == geom[0] and old[1] == geom[1] and (old[2] == geom[2] or not fold_tdi)
        if not same:
            raise InputError(
                f"{old[4][0]} and {label} are both filter {key} but their readout regions "
                f"differ (L = {old[0]:g}, H = {old[1]:g}, w = {old[2]} against L = "
                f"{geom[0]:g}, H = {geom[1]:g}, w = {geom[2]}): one INS{NAIF_IDS[key]} block "
                "holds one DISTORTION_Y; correct the settings or give each swath its own "
                "filter")
        old[4].append(label)

    g = _g

    values = {
        "FOCAL_LENGTH": v["p5"] * pix,
        "PIXEL_SIZE": pix,
        "DISTORTION_K1": v["K1"],
        "DISTORTION_K2": v["K2"],
        "DISTORTION_X": v["p6"],
    }
    lines = [
        "KPL/IK",
        "",
        "JunoCam camera-model keywords exported by alignest (several swaths)",
        "=" * 78,
        "",
        f"   Written by alignest {__version__}, alignest.export.junocam_swaths_ik_keywords.",
        "   Source of the calibration: "
        + (str(source).encode("ascii", "backslashreplace").decode("ascii") if source
           else "not stated"),
        "",
        f"   One joint fit of {len(swaths)} swaths: the intrinsics are shared, every swath",
        "   has its own attitude and spin (not exported). Estimated parameters",
        "   (Eichstaedt 2016 JunoCam model, U6 and U7; CCD coordinates bottom-up,",
        "   origin at the lower-left corner, px):",
        "",
    ]
    lines += _parameter_lines(params, v, sig, fixed)
    lines += ["", "   Swaths (star list: filter, NAIF id, readout region from CCD line L",
              "   bottom-up, framelets of H lines, w TDI steps):", ""]
    for k, (label, key) in enumerate(entries):
        L, H, w, _t, _labels = regions[key]
        lines.append(f"      {k + 1}. {label}")
        lines.append(f"         {key} ({NAIF_IDS[key]}), L = {g(L)}, H = {g(H)}, w = {w}")
    shared = [(key, r[4]) for key, r in regions.items() if len(r[4]) > 1]
    for key, labels in shared:
        lines += ["", f"   {key} (INS{NAIF_IDS[key]}) is written once for the {len(labels)} "
                      "swaths of that filter,"]
        lines += [f"      {lab}" for lab in labels]
        lines.append("   which share its readout region, hence its DISTORTION_Y.")
    lines += [
        "",
        ("   TDI: the centroid shift t = (w - 1)/2 lines of each swath is folded into its"
         if fold_tdi else "   TDI: the shift is not folded into DISTORTION_Y (t = 0)."),
    ]
    if fold_tdi:
        lines.append("   filter's DISTORTION_Y.")
    lines += [
        "",
        *_conversion_lines(pix, ", L, H, t of the filter's swath",
                           "of every swath (frame/C-kernel)"),
    ]
    sig_kw = _keyword_sigmas(sig, pix)
    if any(s is not None for s in sig_kw.values()):
        lines += _sigma_lines(sig_kw, ["One-sigma uncertainties of the keywords "
                                       "(not kernel-pool variables;",
                                       "the same for every filter):"])
    if camera_keywords:
        lines += _CAMERA_NOTE
    blocks = [(key, L + H - (v["p7"] - t)) for key, (L, H, _w, t, _labels) in regions.items()]
    lines += _data_lines(values, ([("JUNOCAM", None)] if camera_keywords else []) + blocks)
    return "\n".join(lines)


def junocam_params_from_ik(
    keywords: Mapping[str, float | str | tuple],
    *,
    filter: str = "RED",
    config: JunoCamConfig | None = None,
    fold_tdi: bool = True,
) -> dict[str, float]:
    """Eichstädt's ``p5, p6, p7, K1, K2`` from the IK keywords of one filter.

    The inverse of :func:`junocam_ik_keywords`: ``p5 = FOCAL_LENGTH / PIXEL_SIZE``,
    ``p6 = DISTORTION_X``, ``p7 = (L + H) - DISTORTION_Y + t``, ``K1``, ``K2``
    unchanged.

    Parameters
    ----------
    keywords : mapping
        Kernel-pool variables, e.g. from :func:`read_ik_keywords`.
    filter : str
        Filter whose keywords (``INS-615nn_...``) are read.
    config : JunoCamConfig, optional
        Readout region and TDI steps of the swath geometry wanted (default red).
    fold_tdi : bool
        Whether ``DISTORTION_Y`` includes the TDI shift (as written by default).

    Returns
    -------
    dict
        ``{"p5": px, "p6": px, "p7": px, "K1": px^-2, "K2": px^-4}``.
    """
    config = JunoCamConfig() if config is None else config
    filt = _normalise_filter(filter)
    naif = NAIF_IDS[filt]

    def get(kw: str) -> float:
        name = f"INS{naif}_{kw}"
        if name not in keywords:
            raise InputError(f"IK keyword {name} is missing")
        value = keywords[name]
        if isinstance(value, tuple):
            if len(value) != 1:
                raise InputError(f"IK keyword {name} has {len(value)} values, expected 1")
            value = value[0]
        if isinstance(value, str):
            raise InputError(f"IK keyword {name} is a string, expected a number")
        return float(value)

    pix = get("PIXEL_SIZE")
    if pix <= 0:
        raise InputError(f"INS{naif}_PIXEL_SIZE must be > 0, got {pix!r}")
    t = _tdi_shift(config, fold_tdi)
    return {
        "p5": get("FOCAL_LENGTH") / pix,
        "p6": get("DISTORTION_X"),
        "p7": float(config.readout_start_line) + float(config.framelet_lines)
        - get("DISTORTION_Y") + t,
        "K1": get("DISTORTION_K1"),
        "K2": get("DISTORTION_K2"),
    }


# --------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[EeDd][+-]?\d+)?$")
_FORBIDDEN_NAME = set(" ,()=\t")


def _where(source: str | None, line: int) -> str:
    return f"{source}, line {line}" if source else f"line {line}"


def _check_name(name: str, where: str | None) -> None:
    pre = f"{where}: " if where else ""
    if not name:
        raise InputError(f"{pre}empty kernel variable name")
    bad = sorted(set(name) & _FORBIDDEN_NAME)
    if bad or not name.isprintable():
        raise InputError(f"{pre}kernel variable name {name!r} contains forbidden "
                         f"character(s) {bad or 'non-printable'}")
    if len(name) > MAX_NAME_CHARS:
        raise InputError(f"{pre}kernel variable name {name!r} has {len(name)} characters; "
                         f"at most {MAX_NAME_CHARS} are allowed")


def _tokens(text: str, first_line: int, source: str | None):
    """Tokens of one data block: (kind, value, line). Kinds: word, op, open, close, str."""
    for offset, raw in enumerate(text.split("\n")):
        lineno = first_line + offset
        where = _where(source, lineno)
        if "\t" in raw:
            raise InputError(f"{where}: TAB characters are not allowed in a data block")
        if len(raw.rstrip()) > MAX_LINE_CHARS:
            raise InputError(f"{where}: data line has {len(raw.rstrip())} characters; at most "
                             f"{MAX_LINE_CHARS} are allowed")
        i, n = 0, len(raw)
        while i < n:
            c = raw[i]
            if c in " ,\r":
                i += 1
            elif c == "(":
                yield "open", c, lineno
                i += 1
            elif c == ")":
                yield "close", c, lineno
                i += 1
            elif c == "=":
                yield "op", "=", lineno
                i += 1
            elif c == "+" and i + 1 < n and raw[i + 1] == "=":
                yield "op", "+=", lineno
                i += 2
            elif c == "'":
                j, chars = i + 1, []
                while True:
                    if j >= n:
                        raise InputError(f"{where}: unterminated string (strings may not "
                                         "span lines; use continuation)")
                    if raw[j] == "'":
                        if j + 1 < n and raw[j + 1] == "'":
                            chars.append("'")
                            j += 2
                            continue
                        break
                    chars.append(raw[j])
                    j += 1
                value = "".join(chars)
                if len(value) > MAX_STRING_CHARS:
                    raise InputError(f"{where}: string value longer than {MAX_STRING_CHARS} "
                                     "characters")
                yield "str", value, lineno
                i = j + 1
            else:
                j = i
                while j < n and raw[j] not in " ,()='\r":
                    if raw[j] == "+" and j + 1 < n and raw[j + 1] == "=":
                        break
                    j += 1
                yield "word", raw[i:j], lineno
                i = j


def _value(kind: str, token: str, line: int, source: str | None):
    if kind == "str":
        return token
    if token.startswith("@"):
        raise InputError(f"{_where(source, line)}: @-date values ({token}) are not supported "
                         "by this reader")
    if not _NUMBER.match(token):
        raise InputError(f"{_where(source, line)}: {token!r} is not a number, a quoted string "
                         "or a vector in parentheses")
    return float(token.replace("D", "E").replace("d", "e"))


def read_ik_keywords(text: str, *, source: str | None = None) -> dict[str, float | str | tuple]:
    """Kernel-pool variables assigned in the data blocks of a SPICE text kernel.

    Follows the text-kernel rules of NAIF's Kernel Required Reading: data lie
    between ``\\begindata`` and ``\\begintext`` (each alone on its line, white space
    allowed; text before the first ``\\begindata`` is comment); assignments are
    ``NAME = value`` (direct) or ``NAME += value`` (appends); a value is a
    number (``E``/``e``/``D``/``d`` exponents, e.g. ``1.0D-8``), a quoted string
    (``''`` for a quote) or a vector ``( ... )`` of either, separated by blanks or
    commas and possibly spread over several lines.

    Parameters
    ----------
    text : str
        The kernel text.
    source : str, optional
        File name used in error messages.

    Returns
    -------
    dict
        ``{name: value}`` in order of first assignment: a variable holding one
        value gives that ``float`` or ``str``; one holding several a ``tuple``.

    Raises
    ------
    InputError
        Naming the line: malformed assignments, unbalanced parentheses, names
        longer than 32 characters or with forbidden characters, lines longer than
        132 characters, TABs, strings and numbers mixed in one variable, and
        ``@``-dates (not supported).
    """
    if not isinstance(text, str):
        raise InputError(f"kernel text must be a str, got {type(text).__name__}")
    pool: dict[str, list] = {}
    lines = text.replace("\r\n", "\n").split("\n")
    in_data = False
    block: list[str] = []
    block_start = 0
    for k, raw in enumerate(lines, start=1):
        word = raw.strip()
        if word == "\\begindata":
            if in_data:
                _parse_block("\n".join(block), block_start, pool, source)
            in_data, block, block_start = True, [], k + 1
        elif word == "\\begintext":
            if in_data:
                _parse_block("\n".join(block), block_start, pool, source)
            in_data, block = False, []
        elif in_data:
            block.append(raw)
    if in_data:
        _parse_block("\n".join(block), block_start, pool, source)
    return {n: (v[0] if len(v) == 1 else tuple(v)) for n, v in pool.items()}


def _parse_block(text: str, first_line: int, pool: dict[str, list], source: str | None) -> None:
    toks = list(_tokens(text, first_line, source))
    i, n = 0, len(toks)
    while i < n:
        kind, name, line = toks[i]
        where = _where(source, line)
        if kind != "word":
            raise InputError(f"{where}: expected a variable name, found {name!r}")
        _check_name(name, where)
        if i + 1 >= n or toks[i + 1][0] != "op":
            raise InputError(f"{where}: expected '=' or '+=' after {name}")
        op = toks[i + 1][1]
        i += 2
        if i >= n:
            raise InputError(f"{where}: assignment to {name} has no value")
        values = []
        if toks[i][0] == "open":
            i += 1
            while True:
                if i >= n:
                    raise InputError(f"{where}: vector value of {name} is not closed with ')'")
                k2, tok, ln = toks[i]
                if k2 == "close":
                    i += 1
                    break
                if k2 not in ("word", "str"):
                    raise InputError(f"{_where(source, ln)}: unexpected {tok!r} in the vector "
                                     f"value of {name}")
                values.append(_value(k2, tok, ln, source))
                i += 1
            if not values:
                raise InputError(f"{where}: empty vector assigned to {name}")
        else:
            k2, tok, ln = toks[i]
            if k2 not in ("word", "str"):
                raise InputError(f"{_where(source, ln)}: unexpected {tok!r} as the value of {name}")
            values.append(_value(k2, tok, ln, source))
            i += 1
        old = pool.get(name, []) if op == "+=" else []
        merged = old + values
        if len({isinstance(x, str) for x in merged}) > 1:
            raise InputError(f"{where}: variable {name} mixes numeric and string values")
        pool[name] = merged
