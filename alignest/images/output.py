"""Extracted stars as a star list (docs/catalogs.md) and its frames table.

:func:`extraction_starlist` turns the extractions of several images into one
:class:`~alignest.stars.starlist.StarList`: one frame per image, the frame
label being the image's 0-based index in the list given; ``star`` empty (not
identified); ``x, y`` the centroids (px; 0-based pixel centres, x right, y
down); ``sigma_x, sigma_y, rho_xy`` the formal covariance of each centroid and
``sigma = sqrt((sigma_x^2 + sigma_y^2) / 2)`` its per-axis RMS (px); the extra
columns ``mag`` (instrumental magnitude ``-2.5 log10(flux / ADU)``) and
``flag`` (``saturated`` for a star centred from its unsaturated wings, else
empty); ``note`` the image's file name. Rows are in frame order, brightest
first within a frame.

:func:`write_extraction` writes that star list and, beside it,
``STARLIST.frames.csv`` with one row per image: ``frame, file, time, width,
height`` (``time`` ISO 8601 or empty). Both files are written together
(temporary files renamed into place) and only after the output checks of
:func:`alignest.files.check_outputs`.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..stars.starlist import StarList, write_starlist
from .extraction import Extraction

__all__ = ["extraction_starlist", "extraction_summary", "frames_path", "frames_rows",
           "write_extraction", "FRAMES_COLUMNS"]

FRAMES_COLUMNS = ("frame", "file", "time", "width", "height")
"""Columns of ``STARLIST.frames.csv``."""


def frames_path(out: str | os.PathLike) -> Path:
    """``STARLIST.frames.csv`` beside the star list ``out`` (its suffix replaced:
    ``stars.csv`` -> ``stars.frames.csv``), where ``alignest identify`` looks."""
    from ..stars.frames_table import frames_table_path

    return frames_table_path(out)


def _frame_numbers(extractions: Sequence[Extraction],
                   frames: Sequence[int] | None) -> list[int]:
    """The frame of each extraction: ``frames``, or the index in ``extractions``."""
    if frames is None:
        return list(range(len(extractions)))
    frames = [int(k) for k in frames]
    if len(frames) != len(extractions) or len(set(frames)) != len(frames):
        raise ValueError(f"frames: {len(extractions)} distinct frame numbers expected, "
                         f"got {frames}")
    return frames


def extraction_starlist(extractions: Sequence[Extraction],
                        frames: Sequence[int] | None = None) -> StarList:
    """One star list of the stars of all ``extractions`` (frame = index, or ``frames[k]``
    for the k-th: ``alignest extract`` keeps the image's index in the arguments when an
    image before it was left out; see the module docstring)."""
    parts = list(extractions)
    numbers = _frame_numbers(parts, frames)
    n = [len(e) for e in parts]

    def cat(f):
        return np.concatenate([f(e) for e in parts]) if parts else np.zeros(0)

    frame = np.empty(sum(n), dtype=object)
    frame[:] = np.repeat(np.asarray(numbers, dtype=int), n).tolist()
    note = np.repeat(np.array([e.image.name for e in parts], dtype=object), n) if parts \
        else np.zeros(0, dtype=object)
    mag = cat(lambda e: e.mag)
    flag = np.concatenate([np.where(e.saturated, "saturated", "") for e in parts]) if parts \
        else np.zeros(0, dtype=str)
    return StarList(
        x=cat(lambda e: e.x), y=cat(lambda e: e.y), sigma=cat(lambda e: e.sigma),
        sigma_x=cat(lambda e: e.sigma_x), sigma_y=cat(lambda e: e.sigma_y),
        rho_xy=cat(lambda e: e.rho_xy), frame=frame, note=note.astype(str),
        extra={"mag": np.array([f"{m:.4f}" for m in mag], dtype=object).astype(str),
               "flag": flag.astype(str)},
    )


def frames_rows(extractions: Sequence[Extraction],
                frames: Sequence[int] | None = None) -> list[list[str]]:
    """The rows of ``STARLIST.frames.csv`` (header first); ``frames`` as in
    :func:`extraction_starlist`."""
    rows = [list(FRAMES_COLUMNS)]
    for k, e in zip(_frame_numbers(extractions, frames), extractions, strict=True):
        rows.append([str(k), str(e.image.path), e.image.time or "", str(e.image.width),
                     str(e.image.height)])
    return rows


def write_extraction(out: str | os.PathLike, extractions: Sequence[Extraction], *,
                     comments: list[str] | None = None,
                     frames: Sequence[int] | None = None) -> tuple[Path, Path]:
    """Write the star list ``out`` and ``frames_path(out)`` together, atomically
    (``frames``: the frame numbers, as in :func:`extraction_starlist`).

    The caller checks the outputs first (:func:`alignest.files.check_outputs`:
    no output over an input, an existing file only with ``--force``).

    Returns
    -------
    (Path, Path)
        The star list and the frames table.
    """
    from ..files import staged_paths

    out = Path(out)
    table = frames_path(out)
    starlist = extraction_starlist(extractions, frames)
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(frames_rows(extractions, frames))
    with staged_paths([out, table]) as (tmp_list, tmp_frames):
        write_starlist(tmp_list, starlist, comments=comments)
        tmp_frames.write_text(buf.getvalue(), encoding="utf-8")
    return out, table


def extraction_summary(extractions: Sequence[Extraction], *, out: str | os.PathLike | None = None,
                       frames: str | os.PathLike | None = None,
                       seconds: float | None = None,
                       frame_numbers: Sequence[int] | None = None,
                       left_out: Sequence[dict] = ()) -> dict:
    """The ``alignest extract --json`` object (keys in docs/images.md); ``left_out``:
    ``{"frame", "file", "reason"}`` of each image that could not be extracted."""
    images = []
    for k, e in zip(_frame_numbers(extractions, frame_numbers), extractions, strict=True):
        images.append({"frame": k, **e.summary()})
    return {
        "out": None if out is None else str(out),
        "frames": None if frames is None else str(frames),
        "n_images": len(images),
        "n_stars": int(sum(len(e) for e in extractions)),
        "threshold_sigma": float(extractions[0].threshold) if extractions else None,
        "seconds": None if seconds is None else round(float(seconds), 4),
        "images": images,
        "images_left_out": [dict(d) for d in left_out],
    }
