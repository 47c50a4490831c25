"""``alignest calibrate --export spice|sip``: a calibration in the formats other tools read.

=============  =================  ============================================================
``--export``   model              writes
=============  =================  ============================================================
``spice``      ``junocam``        ``DIR/junocam.ti``: SPICE IK keywords ``INS-615nn_FOCAL_LENGTH``,
                                  ``_PIXEL_SIZE``, ``_DISTORTION_K1/K2/X/Y``
                                  (:func:`alignest.export.spice.junocam_ik_keywords`)
``sip``        ``junocam``        ``DIR/sip.hdr`` (FITS TAN-SIP header of one framelet, subframe
                                  ``--sip-frame``, default 0) and ``DIR/sip.txt`` (what the
                                  header cannot represent, fit errors)
``sip``        ``focal-plane``    ``DIR/sip.hdr`` (the sensor with the attitude of frame
                                  ``--sip-frame``, default the first) and ``DIR/sip.txt``;
                                  needs pixel coordinates (``--focal-px``, ``--centre``) and
                                  ``--detector-size W,H``; with ``--distortion brown-conrady``
                                  the camera as its exact polynomial of degree 7
``opencv``     ``focal-plane``    ``DIR/opencv_camera.yaml``: camera matrix, distortion
                                  coefficients ``(k1, k2, p1, p2, k3)``, image size, as
                                  ``cv2.FileStorage`` YAML (:mod:`alignest.export.opencv`);
                                  needs ``--distortion brown-conrady``, pixel coordinates
                                  and the image size (``--detector-size W,H``, else the
                                  star list's frames table ``STARLIST.frames.csv``)
=============  =================  ============================================================

``--detector-size W,H`` (alias ``--detector-px``) is one option of ``--model
focal-plane`` for every use on the command: it screens the rows before the fit,
its edge judges the fit, and it is the SIP header's ``NAXIS1``, ``NAXIS2`` and the
OpenCV file's image size (:func:`detector_size`).

A joint calibration of several JunoCam star lists (``alignest calibrate A.csv
B.csv --model junocam``) exports too:

* ``spice``: one ``DIR/junocam.ti`` with the shared intrinsics and one
  ``INS-615nn`` block per filter of the swaths
  (:func:`alignest.export.spice.junocam_swaths_ik_keywords`); each swath's
  filter comes from its readout start line, or from ``--ik-filter F1,F2,...``
  (one per star list, in order). Swaths of one filter share its block (said in
  the kernel comments); if their readout regions differ, the export is refused
  naming both star lists.
* ``sip``: ``DIR/sip_sK.hdr`` and ``DIR/sip_sK.txt`` for swath ``K`` = 1, 2, ...:
  one framelet (subframe ``--sip-frame``) of that swath, with the joint
  intrinsics and that swath's attitude, spin and readout region.

The focal-plane model has no SPICE export (the NAIF keywords written here are
JunoCam's camera model); ``--export spice`` with it is refused before the fit, as
is any export whose options are missing. Conventions: ``docs/exports.md``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import InputError

if TYPE_CHECKING:  # NumPy is imported where it is used: building the parser needs none
    import numpy as np

__all__ = ["EXPORTS", "add_arguments", "check_exports", "write_exports", "JUNOCAM_FILTERS",
           "ik_filters", "detector_size"]

EXPORTS = ("spice", "sip", "opencv")

#: the file of --export opencv
OPENCV_FILE = "opencv_camera.yaml"

#: first CCD line of each JunoCam filter's readout region (bottom-up), docs/exports.md
JUNOCAM_FILTERS = {306: "RED", 461: "GREEN", 616: "BLUE", 773: "METHANE"}


def add_arguments(group) -> None:
    """The ``--export`` options of ``alignest calibrate``."""
    group.add_argument("--export", action="append", default=[], metavar="KIND",
                       help="also write the calibration as spice (junocam: DIR/junocam.ti), "
                            "sip (DIR/sip.hdr, DIR/sip.txt) or opencv (focal-plane with "
                            "--distortion brown-conrady: DIR/opencv_camera.yaml); repeatable or "
                            "comma-separated")
    group.add_argument("--sip-frame", metavar="LABEL",
                       help="--export sip: the frame (focal-plane; default the first) or the "
                            "subframe (junocam; default 0) the header describes")
    group.add_argument("--sip-order", type=int, metavar="N",
                       help="--export sip: A_ORDER = B_ORDER, 2-9 (default: focal-plane the "
                            "lowest order from max(order, 2) whose pixel -> world error is <= "
                            "0.01 px over the detector; junocam 9); sip.txt reports the error "
                            "and a warning says when it exceeds 0.01 px")
    group.add_argument("--ik-filter", metavar="NAME",
                       help="--export spice: JunoCam filter of the swath (RED, GREEN, BLUE, "
                            "METHANE; default from the readout start line); with several star "
                            "lists one per list, comma-separated, in order")


def _kinds(args: argparse.Namespace) -> list[str]:
    kinds: list[str] = []
    for item in getattr(args, "export", None) or []:
        for k in str(item).split(","):
            k = k.strip().lower()
            if not k:
                continue
            if k not in EXPORTS:
                raise InputError(f"--export {k!r}: unknown export; known: {', '.join(EXPORTS)}")
            if k not in kinds:
                kinds.append(k)
    return kinds


def detector_size(text: str) -> tuple[int, int]:
    """``--detector-size W,H`` (alias ``--detector-px``), the detector in whole pixels.

    One option for every use on one command (``--model focal-plane``): rows outside
    the detector are excluded before the fit and its edge judges the fit
    (:mod:`.focal_plane.screening`, :mod:`.focal_plane.quality`), the SIP header's
    ``NAXIS1``, ``NAXIS2`` and the OpenCV file's image size are it.

    Raises
    ------
    InputError
        Not two positive integers.
    """
    parts = [s.strip() for s in str(text).split(",")]
    try:
        vals = [int(s) for s in parts]
    except ValueError:
        raise InputError(f"--detector-size {text!r}: expected two integers W,H") from None
    if len(vals) != 2 or min(vals) < 1:
        raise InputError(f"--detector-size {text!r}: expected two positive integers W,H")
    return vals[0], vals[1]


def ik_filters(text: str, starlists) -> list[str]:
    """``--ik-filter F1,F2,...`` of a joint calibration: one known filter per star list.

    Parameters
    ----------
    text : str
        The option's value.
    starlists : sequence
        The star lists (their number and names, for the message).

    Returns
    -------
    list of str
        Upper-case filter names, in star-list order.

    Raises
    ------
    InputError
        Another count than one per star list, or an unknown filter name.
    """
    from ..export.spice import NAIF_IDS

    names = [t.strip().upper() for t in str(text).split(",")]
    n = len(starlists)
    if len(names) != n or not all(names):
        raise InputError(f"--ik-filter {text!r}: with {n} star lists give one filter per "
                         f"star list, comma-separated, in order ({', '.join(map(str, starlists))})")
    known = [k for k in NAIF_IDS if k != "JUNOCAM"]
    for name, sl in zip(names, starlists, strict=True):
        if name not in known:
            raise InputError(f"--ik-filter {text!r}: unknown JunoCam filter {name!r} for {sl}; "
                             f"known: {', '.join(known)}")
    return names


def check_exports(model: str, args: argparse.Namespace, options: dict,
                  starlists=None) -> list[str]:
    """Validate the export options before the fit; return the export kinds.

    Parameters
    ----------
    model : str
        ``--model``.
    args : argparse.Namespace
    options : dict
        The model's own options (:func:`alignest.calibration.model_options`).
    starlists : sequence, optional
        The star lists of a joint calibration (two or more); checks
        ``--ik-filter`` as one filter per star list.

    Raises
    ------
    InputError
        An unknown kind, an export the model cannot make, a missing option, or an
        export option without its export.
    """
    kinds = _kinds(args)
    if getattr(args, "sip_order", None) is not None or getattr(args, "sip_frame", None) \
            is not None:
        if "sip" not in kinds:
            flag = "--sip-order" if args.sip_order is not None else "--sip-frame"
            raise InputError(f"{flag} applies only with --export sip")
    if getattr(args, "ik_filter", None) is not None and "spice" not in kinds:
        raise InputError("--ik-filter applies only with --export spice")
    if getattr(args, "detector_size", None) is not None:
        detector_size(args.detector_size)
    if "opencv" in kinds and model != "focal-plane":
        raise InputError(f"--export opencv writes OpenCV's pinhole camera with Brown-Conrady "
                         f"distortion: only --model focal-plane --distortion brown-conrady has "
                         f"it, not --model {model}")
    if model == "focal-plane":
        if "opencv" in kinds:
            if options.get("distortion", "polynomial") != "brown-conrady":
                raise InputError("--export opencv needs --distortion brown-conrady: OpenCV's "
                                 "camera model is Brown-Conrady's k1, k2, k3, p1, p2; the "
                                 "polynomial distortion (the default) has no OpenCV form")
            if options.get("focal_px") is None:
                raise InputError("--export opencv needs pixel coordinates: give --focal-px F and "
                                 "--centre CX,CY (OpenCV's camera matrix is in pixels)")
            if getattr(args, "detector_size", None) is None:
                _frames_table_size(args)
        if "spice" in kinds:
            raise InputError("--export spice writes JunoCam's SPICE IK keywords (INS-615nn_*); "
                             "the focal-plane model has no SPICE export: use --export sip")
        if "sip" in kinds:
            if options.get("focal_px") is None:
                raise InputError("--export sip needs pixel coordinates: give --focal-px F and "
                                 "--centre CX,CY (a SIP header maps detector pixels)")
            if getattr(args, "detector_size", None) is None:
                raise InputError("--export sip with --model focal-plane needs --detector-size "
                                 "W,H (the pixels the header covers)")
    if starlists is not None and len(starlists) > 1 and getattr(args, "ik_filter", None) \
            is not None:
        ik_filters(args.ik_filter, starlists)
    return kinds


def _frame_label(cal, text: str | None):
    if text is None:
        return cal.frames[0].label
    for f in cal.frames:
        if str(f.label) == str(text).strip():
            return f.label
    raise InputError(f"--sip-frame {text!r}: no such frame in the calibration (frames "
                     f"{[f.label for f in cal.frames[:5]]}"
                     + (" ...)" if len(cal.frames) > 5 else ")"))


def _notes_text(export, head: list[str]) -> str:
    lines = list(head)
    lines += [
        f"A_ORDER = B_ORDER = {export.sip_order}, AP_ORDER = BP_ORDER = {export.inverse_order}, "
        f"fitting grid {export.grid_shape[0]} x {export.grid_shape[1]}",
        f"orders: {export.order_choice()}",
        f"pixel -> world (A/B) error: rms {export.fit_rms_px:.3g} px, max "
        f"{export.fit_max_px:.3g} px",
        f"world -> pixel (AP/BP) error: rms {export.inverse_fit_rms_px:.3g} px, max "
        f"{export.inverse_fit_max_px:.3g} px",
        # the largest pixel -> world error over the detector, for programs (issue 13)
        f"fit_max_px: {export.fit_max_px:.6g}",
    ]
    lines += [f"warning: {w}" for w in export.warnings]
    lines += [
        "",
        "Not held as SIP coefficients (item, status, where: detail):",
    ]
    if not export.unrepresented:
        lines.append("  (nothing: every nonzero parameter is a SIP coefficient)")
    for n in export.unrepresented:
        lines.append(f"  {n.item}: {n.status} ({n.where}): {n.detail}")
    return "\n".join(lines) + "\n"


def _warn(export, what: str) -> None:
    """The export's warnings (an error above 0.01 px) on stderr."""
    for w in export.warnings:
        print(f"alignest: warning: --export sip ({what}): {w.replace('sip_order', '--sip-order')}",
              file=sys.stderr)


def _write_sip(export, d: Path, head: list[str]) -> list[Path]:
    _warn(export, "sip.hdr")
    hdr, txt = d / "sip.hdr", d / "sip.txt"
    hdr.write_text(export.header_text + "\n", encoding="ascii")
    txt.write_text(_notes_text(export, head), encoding="utf-8")
    return [hdr, txt]


def write_exports(model: str, cal, out_dir: str | os.PathLike, args: argparse.Namespace,
                  kinds: list[str]) -> list[Path]:
    """Write the exports ``kinds`` of a calibration into ``out_dir``; return the paths."""
    d = Path(out_dir)
    written: list[Path] = []
    joint = model == "junocam" and hasattr(cal, "swaths")  # a MultiSwathCalibration
    for kind in kinds:
        if model == "focal-plane" and kind == "opencv":
            written.append(_focal_plane_opencv(cal, d, args))
            continue
        if joint and kind == "sip":
            written += _junocam_swaths_sip(cal, d, args)
        elif joint and kind == "spice":
            written.append(_junocam_swaths_spice(cal, d, args))
        elif model == "focal-plane" and kind == "sip":
            written += _focal_plane_sip(cal, d, args)
        elif model == "junocam" and kind == "sip":
            written += _junocam_sip(cal, d, args)
        elif model == "junocam" and kind == "spice":
            written.append(_junocam_spice(cal, d, args))
        else:  # pragma: no cover - check_exports refuses these
            raise InputError(f"--export {kind} is not available for --model {model}")
    return written


def _focal_plane_sip(cal, d: Path, args) -> list[Path]:
    from ..export.sip import sip_header
    from .focal_plane import coefficient_values

    label = _frame_label(cal, getattr(args, "sip_frame", None))
    fr = cal.frame(label)
    size = detector_size(args.detector_size)
    px = cal.pixels
    export = sip_header(
        coefficient_values(cal), focal_length_px=px.focal_px,
        crpix=(px.centre[0] + 1.0, px.centre[1] + 1.0), detector_size=size,
        theta=tuple(float(t) for t in fr.theta), order=cal.sensor.polynomial_order,
        sip_order=getattr(args, "sip_order", None), attitude=fr.apriori)
    head = [f"FITS TAN-SIP header of the focal-plane calibration of {cal.starlist.path}",
            f"frame {label!r}: a priori attitude from {fr.apriori_source}, theta = "
            f"{[float(t) for t in fr.theta]} rad (attitude {cal.attitude_mode})",
            f"pixels: FITS pixel = star-list pixel + 1 (star-list pixel 0 is the centre of the "
            f"first pixel); CRPIX of the a priori boresight = ({px.centre[0] + 1.0:g}, "
            f"{px.centre[1] + 1.0:g}); detector {size[0]} x {size[1]} px; focal length "
            f"{px.focal_px:g} px",
            "The header describes this frame's pointing; the distortion (A/B, AP/BP) is that "
            "of every frame."]
    if cal.distortion == "brown-conrady":
        head.append("Brown-Conrady camera: written as its exact polynomial of degree 7 "
                    "(a_ij, b_ij of (1 + dfocal) BC(x) + (ppx, ppy)); --export opencv writes "
                    "the camera itself")
    return _write_sip(export, d, head)


def _frames_table_size(args) -> tuple[int, int]:
    """The image size of every frame from the frames table beside the star list."""
    from ..stars.frames_table import frames_table_path, read_frames_table

    starlist = args.starlist if isinstance(args.starlist, str | os.PathLike) else \
        args.starlist[0]
    path = frames_table_path(starlist)
    if not path.is_file():
        raise InputError(f"--export opencv needs the image size: give --detector-size W,H (no "
                         f"frames table {path} beside the star list)")
    sizes = {(f.width, f.height) for f in read_frames_table(path).values()}
    if len(sizes) != 1:
        raise InputError(f"--export opencv: the frames of {path} have {len(sizes)} image sizes "
                         f"({', '.join(f'{w}x{h}' for w, h in sorted(sizes))}); one camera "
                         "model has one: give --detector-size W,H")
    return sizes.pop()


def _parameter_covariance(cal, names) -> np.ndarray:
    """The covariance of the global parameters ``names`` of a focal-plane calibration (as
    reported: scaled like its sigmas; 0 for a held parameter)."""
    import numpy as np

    lay = cal.layout
    t = lay.T_global
    full = t @ (np.asarray(cal.estimate.covariance, dtype=float) * cal.scale**2) @ t.T
    idx = [list(lay.names).index(n) for n in names]
    return 0.5 * (full[np.ix_(idx, idx)] + full[np.ix_(idx, idx)].T)


def _focal_plane_opencv(cal, d: Path, args) -> Path:
    """``DIR/opencv_camera.yaml`` of a Brown-Conrady calibration."""
    import numpy as np

    from ..export.opencv import OpenCVCamera, opencv_yaml, rotation_vector_opencv

    size = (detector_size(args.detector_size) if getattr(args, "detector_size", None)
            is not None else _frames_table_size(args))
    it = cal.intrinsics
    v, s = cal.values, cal.sigma
    order = ("k1", "k2", "p1", "p2", "k3")
    camera = OpenCVCamera(
        focal_px=it.focal_px, principal_point=it.principal_point,
        distortion=tuple(float(v[n]) for n in order), image_size=size,
        focal_px_sigma=it.focal_px_sigma, principal_point_sigma=it.principal_point_sigma,
        distortion_sigma=tuple(0.0 if s[n] is None else float(s[n]) for n in order),
        rms_px=float(cal.rms),
        rotation_vectors=rotation_vector_opencv(np.array([f.attitude for f in cal.frames])),
        frame_labels=tuple(str(f.label) for f in cal.frames),
        distortion_covariance=_parameter_covariance(cal, order))
    comments = [
        f"OpenCV camera model of the alignest focal-plane calibration of {cal.starlist.path}",
        f"{len(cal.frames)} frames, {cal.n_used} stars, RMS {cal.rms:.4g} px, attitude "
        f"{cal.attitude_mode}",
        "read with cv2.FileStorage(path, cv2.FILE_STORAGE_READ)",
        "pixels: 0-based, (0, 0) the centre of the first pixel, x right, y down",
        "distortion_coefficients: k1, k2, p1, p2, k3 (OpenCV's order); their 1-sigmas and "
        "covariance (same order) below",
        "principal point " + ("held at --centre (sigma 0)" if it.principal_point_fixed
                              else "fitted"),
        "frame_rotation_vectors: cv2.Rodrigues of each frame's calibrated attitude",
        "(inertial ICRS -> camera), with tvec = 0 (stars at infinity)",
    ]
    p = d / OPENCV_FILE
    p.write_text(opencv_yaml(camera, comments), encoding="utf-8")
    return p


def _sip_subframe(args, config) -> int:
    text = getattr(args, "sip_frame", None)
    if text is None:
        return 0
    try:
        return int(str(text).strip())
    except ValueError:
        raise InputError(f"--sip-frame {text!r}: for --model junocam give a subframe "
                         f"number 0 .. {config.subframes - 1}") from None


def _junocam_sip(cal, d: Path, args) -> list[Path]:
    from ..export.sip import junocam_sip_header

    config = cal.settings.config
    s = _sip_subframe(args, config)
    order = getattr(args, "sip_order", None)
    export = junocam_sip_header(cal.values, config, subframe=s, B1=cal.B1,
                                sip_order=9 if order is None else order)
    head = [f"FITS TAN-SIP header of the JunoCam calibration of {cal.starlist.path}",
            f"subframe {s} of {config.subframes} (readout from CCD line "
            f"{config.readout_start_line:g}); one header describes one framelet"]
    return _write_sip(export, d, head)


def _filter_of_line(start: float) -> str | None:
    return JUNOCAM_FILTERS.get(int(start)) if float(start).is_integer() else None


def _junocam_spice(cal, d: Path, args) -> Path:
    from ..export.spice import junocam_ik_keywords

    config = cal.settings.config
    filt = getattr(args, "ik_filter", None)
    if filt is None:
        start = config.readout_start_line
        filt = _filter_of_line(start)
        if filt is None:
            known = ", ".join(f"{v} {k}" for k, v in JUNOCAM_FILTERS.items())
            raise InputError(f"--export spice: readout start line {start:g} is none of the "
                             f"filters' ({known}): give --ik-filter NAME")
    # every intrinsic the model used: a fixed K2 with its value (0 unless the settings
    # hold it elsewhere), so that the kernel is the fitted model
    params = dict(cal.values)
    sigmas = {n: s for n, s in cal.sigma.items() if s is not None and n in params}
    text = junocam_ik_keywords(params, filter=filt, config=config, sigmas=sigmas,
                               fixed=[n for n in ("p5", "p6", "p7", "K1", "K2")
                                      if cal.fixed.get(n, False)],
                               source=f"alignest calibrate {cal.starlist.path}")
    p = d / "junocam.ti"
    p.write_text(text, encoding="ascii")
    return p


# ------------------------------------------------------------------ several star lists
def _joint_filters(args, swaths) -> list[str]:
    """The NAIF filter of each swath ``(label, config)`` of a joint calibration: from
    ``--ik-filter F1,F2,...`` or from each readout start line."""
    labels = [label for label, _ in swaths]
    given = getattr(args, "ik_filter", None)
    if given is not None:
        return ik_filters(given, labels)
    filters = []
    for k, (label, config) in enumerate(swaths):
        start = config.readout_start_line
        filt = _filter_of_line(start)
        if filt is None:
            known = ", ".join(f"{v} {kk}" for kk, v in JUNOCAM_FILTERS.items())
            raise InputError(f"--export spice: {label} (swath {k + 1} of {len(swaths)}): "
                             f"readout start line {start:g} is none of the filters' ({known}): "
                             "give --ik-filter F1,F2,... (one filter per star list, in order)")
        filters.append(filt)
    return filters


def _joint_sip_subframes(args, swaths) -> list[int]:
    """``--sip-frame`` for every swath ``(label, config)``, checked against its subframes."""
    out = []
    for k, (label, config) in enumerate(swaths):
        s = _sip_subframe(args, config)
        if not 0 <= s < config.subframes:
            raise InputError(f"--sip-frame {s}: {label} (swath {k + 1} of {len(swaths)}) has "
                             f"subframes 0 .. {config.subframes - 1}")
        out.append(s)
    return out


#: stand-in intrinsics with which the joint SPICE layout is checked before the fit
_PROBE_INTRINSICS = {"p5": 1500.0, "p6": 800.0, "p7": 600.0, "K1": 0.0, "K2": 0.0}


def check_joint_exports(model: str, kinds: list[str], args: argparse.Namespace,
                        swaths) -> None:
    """Before a joint fit: every check of the exports that the settings decide.

    Parameters
    ----------
    model : str
    kinds : list of str
        From :func:`check_exports`.
    args : argparse.Namespace
    swaths : sequence of (str, JunoCamConfig)
        Each star list and its settings' camera configuration, in order.

    Raises
    ------
    InputError
        A swath whose readout region is no filter's (without ``--ik-filter``), one
        filter with two readout regions, or a ``--sip-frame`` outside a swath, so
        that the fit is not run for outputs that cannot be written.
    """
    if model != "junocam":
        return
    if "spice" in kinds:
        from ..export.spice import junocam_swaths_ik_keywords

        filters = _joint_filters(args, swaths)
        junocam_swaths_ik_keywords(_PROBE_INTRINSICS, [
            (label, f, config) for (label, config), f in zip(swaths, filters, strict=True)])
    if "sip" in kinds:
        _joint_sip_subframes(args, swaths)


def _junocam_swaths_spice(cal, d: Path, args) -> Path:
    """``junocam.ti`` of a joint calibration: the shared intrinsics, one block per filter."""
    from ..export.spice import junocam_swaths_ik_keywords

    labels = [s.label for s in cal.swaths]
    filters = _joint_filters(args, [(s.label, s.config) for s in cal.swaths])
    # every intrinsic the joint model used, a fixed K2 with its value (not 0)
    params = {n: float(cal.values[n]) for n in ("p5", "p6", "p7", "K1", "K2")}
    sigmas = {n: s for n, s in cal.sigma.items() if s is not None and n in params}
    source = (f"alignest calibrate, joint calibration of {len(labels)} star lists "
              f"(estimator {cal.estimator})")
    text = junocam_swaths_ik_keywords(
        params, [(s.label, f, s.config) for s, f in zip(cal.swaths, filters, strict=True)],
        sigmas=sigmas, fixed=[n for n in params if cal.fixed.get(n, False)], source=source)
    p = d / "junocam.ti"
    p.write_text(text, encoding="ascii")
    return p


def _junocam_swaths_sip(cal, d: Path, args) -> list[Path]:
    """``sip_sK.hdr`` / ``sip_sK.txt`` per swath: its framelet with the joint intrinsics."""
    from ..export.sip import junocam_sip_header

    order = getattr(args, "sip_order", None)
    n = len(cal.swaths)
    shared = {nm: float(cal.values[nm]) for nm in ("p5", "p6", "p7", "K1", "K2")}
    written: list[Path] = []
    subframes = _joint_sip_subframes(args, [(sw.label, sw.config) for sw in cal.swaths])
    for sw, s in zip(cal.swaths, subframes, strict=True):
        params = {**shared, **{nm: float(v) for nm, v in sw.values.items()}}
        export = junocam_sip_header(params, sw.config, subframe=s, B1=sw.B1,
                                    sip_order=9 if order is None else order)
        k = sw.index + 1
        head = [f"FITS TAN-SIP header of swath {k} of {n}, {sw.label}, of the joint JunoCam "
                f"calibration of {', '.join(x.label for x in cal.swaths)} (estimator "
                f"{cal.estimator})",
                f"subframe {s} of {sw.config.subframes} (readout from CCD line "
                f"{sw.config.readout_start_line:g}); one header describes one framelet",
                "intrinsics p5, p6, p7, K1, K2: the joint fit's, shared by every swath; "
                f"attitude p1, p2, p3 on top of B1, and spin p4: swath {k}'s own"]
        hdr, txt = d / f"sip_s{k}.hdr", d / f"sip_s{k}.txt"
        _warn(export, hdr.name)
        hdr.write_text(export.header_text + "\n", encoding="ascii")
        txt.write_text(_notes_text(export, head), encoding="utf-8")
        written += [hdr, txt]
    return written
