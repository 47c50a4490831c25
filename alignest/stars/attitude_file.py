"""Per-frame attitude files: CSV of quaternions or rotation matrices, inertial -> sensor.

An attitude file gives, for every frame of a star list, the rotation from
inertial (catalog, ICRS/J2000) axes to the sensor axes: the *passive* attitude
matrix ``A`` of Shuster & Lopes (1994, eq 31) with ``U = A V`` for a catalog
direction ``V`` and its direction ``U`` in sensor axes. A header line names the
columns (case-insensitive, any order); blank lines and lines starting with
``#`` are skipped. Two forms:

``frame, q1, q2, q3, q4``
    A unit quaternion, vector part first and scalar ``q4`` last (Shuster, "A
    Survey of Attitude Representations", 1993), with::

        A(q) = (q4^2 - |q|^2) I + 2 q q^T + 2 q4 [[q]]

    where ``q = (q1, q2, q3)`` and ``[[.]]`` is Shuster's skew matrix (eq 12 of
    Shuster & Lopes, the *negative* of the cross-product matrix), so that
    ``q = (n sin(t/2), cos(t/2))`` is the rotation ``exp([[t n]])`` of
    :func:`alignest.geometry.rotations.rotation_matrix`. ``q`` and ``-q`` give the
    same attitude. A quaternion whose norm differs from 1 by more than
    :data:`UNIT_TOLERANCE` is an error naming file, line and frame; within it
    the quaternion is normalised.
``frame, m11, m12, m13, m21, ..., m33``
    The matrix ``A`` row by row (``m_ij`` is row ``i``, column ``j``: row ``i`` is
    sensor axis ``i`` in inertial components). A matrix with
    ``max |A A^T - I| > ORTHONORMAL_TOLERANCE`` or ``det A < 0`` is an error naming
    file, line and frame; within the tolerance it is replaced by the nearest
    rotation (``U V^T`` of its SVD).

``frame`` labels are read like those of a star list (an integer, else a string),
so ``3`` in the attitude file is frame ``3`` of the star list. A label given
twice is an error naming both lines. Other columns are refused (a misspelt
``q4`` must not silently fall back to another form).
"""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ._csvio import csv_records, number, read_header
from ._csvio import frame_label as _frame_label

__all__ = ["AttitudeFile", "read_attitude_file", "write_attitude_file",
           "quaternion_to_matrix", "matrix_to_quaternion", "UNIT_TOLERANCE",
           "ORTHONORMAL_TOLERANCE", "QUATERNION_COLUMNS", "MATRIX_COLUMNS"]

#: largest accepted ``| |q| - 1 |`` of a quaternion (then normalised)
UNIT_TOLERANCE = 1e-5
#: largest accepted ``max |A A^T - I|`` of a matrix (then made orthonormal)
ORTHONORMAL_TOLERANCE = 1e-5

QUATERNION_COLUMNS = ("q1", "q2", "q3", "q4")
MATRIX_COLUMNS = tuple(f"m{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))


def quaternion_to_matrix(q) -> np.ndarray:
    """``A(q) = (q4^2 - |q|^2) I + 2 q q^T + 2 q4 [[q]]``, ``q = (q1, q2, q3, q4)`` scalar last.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Unit quaternions (not normalised here).

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    from ..estimation.attitude import attitude_from_quaternion

    return attitude_from_quaternion(q)


def matrix_to_quaternion(a) -> np.ndarray:
    """Quaternions ``(q1, q2, q3, q4)``, scalar last, ``q4 >= 0``, of matrices (..., 3, 3)."""
    from ..estimation.attitude import quaternion_from_attitude

    return quaternion_from_attitude(a)


def _nearest_rotation(m: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(m)
    return u @ vt


@dataclass(frozen=True, eq=False)
class AttitudeFile:
    """The attitudes of an attitude file.

    Attributes
    ----------
    path : pathlib.Path or None
    labels : tuple of (int or str)
        Frame labels, file order.
    matrices : ndarray, shape (n, 3, 3)
        Proper rotation matrices, inertial -> sensor (normalised or made
        orthonormal within the tolerances).
    lines : tuple of int
        1-based line of each frame in the file.
    form : {"quaternion", "matrix"}
        The form the file used.
    defect : ndarray, shape (n,)
        ``| |q| - 1 |`` (quaternion form) or ``max |A A^T - I|`` (matrix form) of
        each row as written.
    """

    path: Path | None
    labels: tuple
    matrices: np.ndarray
    lines: tuple[int, ...]
    form: str
    defect: np.ndarray

    def __len__(self) -> int:
        return len(self.labels)

    def where(self, k: int) -> str:
        """``"PATH, line N (frame F)"`` of entry ``k``."""
        src = str(self.path) if self.path is not None else "attitude file"
        return f"{src}, line {self.lines[k]} (frame {self.labels[k]!r})"

    def index(self) -> dict:
        """``{label: entry}``."""
        return {lab: k for k, lab in enumerate(self.labels)}

    def for_frames(self, frames: Sequence, *, starlist: str = "the star list"
                   ) -> tuple[np.ndarray, list[int]]:
        """Matrices of the given frame labels, in that order, and their entries.

        Raises
        ------
        InputError
            Naming the attitude file and the first frame of ``frames`` it lacks
            (with the count of such frames).
        """
        idx = self.index()
        missing = [f for f in frames if f not in idx]
        if missing:
            more = f" ({len(missing) - 1} more frame(s) missing)" if len(missing) > 1 else ""
            src = str(self.path) if self.path is not None else "the attitude file"
            raise InputError(
                f"{src}: no attitude for frame {missing[0]!r} ({starlist}){more}; the file "
                f"has {len(self)} frame(s)" + (f", e.g. {list(self.labels[:3])}"
                                               if len(self) else ""))
        entries = [idx[f] for f in frames]
        return self.matrices[entries], entries


def read_attitude_file(path: str | os.PathLike, *, unit_tolerance: float = UNIT_TOLERANCE,
                       orthonormal_tolerance: float = ORTHONORMAL_TOLERANCE) -> AttitudeFile:
    """Read an attitude file (schema in the module docstring).

    Parameters
    ----------
    path : path-like
    unit_tolerance : float
        Largest accepted ``| |q| - 1 |``.
    orthonormal_tolerance : float
        Largest accepted ``max |A A^T - I|``.

    Raises
    ------
    InputError
        Naming file and line (and frame) of: a header that is neither form or mixes
        both, unknown columns, a row with the wrong number of fields, a
        non-numeric or non-finite value, an empty or repeated frame label, a
        non-unit quaternion, a non-orthonormal matrix or a reflection.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read attitude file {str(p)!r}: {exc}") from None
    records = csv_records(str(p), text)
    head_line, names, col = read_header(str(p), records, ("frame",))
    has_q = [c in col for c in QUATERNION_COLUMNS]
    has_m = [c in col for c in MATRIX_COLUMNS]
    where0 = f"{p}, line {head_line}"
    if any(has_q) and any(has_m):
        raise InputError(f"{where0}: the header mixes quaternion (q1..q4) and matrix "
                         "(m11..m33) columns; give one form")
    if all(has_q):
        form, cols = "quaternion", QUATERNION_COLUMNS
    elif all(has_m):
        form, cols = "matrix", MATRIX_COLUMNS
    else:
        got = [c for c in QUATERNION_COLUMNS + MATRIX_COLUMNS if c in col]
        need = (QUATERNION_COLUMNS if any(has_q) else MATRIX_COLUMNS if any(has_m)
                else QUATERNION_COLUMNS)
        missing = [c for c in need if c not in col]
        raise InputError(
            f"{where0}: expected the columns frame, q1, q2, q3, q4 (unit quaternion, scalar "
            f"last) or frame, m11, ..., m33 (matrix row by row); missing {', '.join(missing)}"
            + (f" (has {', '.join(got)})" if got else ""))
    unknown = [n for n in names if n.lower() not in ("frame",) + cols]
    if unknown:
        raise InputError(f"{where0}: unknown column(s) {', '.join(unknown)}; an attitude file "
                         f"has frame and {', '.join(cols)}")
    labels, mats, lines, defects = [], [], [], []
    seen: dict = {}
    for lineno, fields in records:
        where = f"{p}, line {lineno}"
        if len(fields) != len(names):
            raise InputError(f"{where}: expected {len(names)} fields as in the header, "
                             f"got {len(fields)}")
        raw = fields[col["frame"]]
        if not raw:
            raise InputError(f"{where}: frame is empty")
        label = _frame_label(raw)
        where = f"{where} (frame {label!r})"
        if label in seen:
            raise InputError(f"{where}: frame {label!r} is given twice (first on line "
                             f"{seen[label]})")
        seen[label] = lineno
        vals = np.array([number(fields[col[c]], c, where) for c in cols])
        if form == "quaternion":
            norm = float(np.linalg.norm(vals))
            defect = abs(norm - 1.0)
            if not defect <= unit_tolerance:
                raise InputError(
                    f"{where}: the quaternion {vals.tolist()} has norm {norm:.9g}, not 1 "
                    f"(tolerance {unit_tolerance:g}); give a unit quaternion (q1, q2, q3 the "
                    "vector part, q4 the scalar)")
            m = quaternion_to_matrix(vals / norm)
        else:
            m = vals.reshape(3, 3)
            defect = float(np.abs(m @ m.T - np.eye(3)).max())
            if not defect <= orthonormal_tolerance:
                raise InputError(
                    f"{where}: the matrix is not orthonormal: max |A A^T - I| = {defect:.3g} "
                    f"> {orthonormal_tolerance:g} (rows m11..m13, m21..m23, m31..m33 must be "
                    "orthogonal unit vectors)")
            det = float(np.linalg.det(m))
            if det < 0:
                raise InputError(f"{where}: the matrix has determinant {det:.6g}: a "
                                 "reflection, not a rotation (a left-handed axis set?)")
            m = _nearest_rotation(m)
        labels.append(label)
        mats.append(m)
        lines.append(lineno)
        defects.append(defect)
    if not labels:
        raise InputError(f"{p}: the attitude file has a header but no frames")
    return AttitudeFile(path=p, labels=tuple(labels), matrices=np.array(mats),
                        lines=tuple(lines), form=form, defect=np.array(defects))


def write_attitude_file(path: str | os.PathLike, labels: Sequence, matrices, *,
                        form: str = "quaternion", comments: Sequence[str] = ()) -> Path:
    """Write an attitude file.

    Parameters
    ----------
    path : path-like
    labels : sequence of int or str
        Frame labels.
    matrices : array_like, shape (n, 3, 3)
        Attitude matrices, inertial -> sensor.
    form : {"quaternion", "matrix"}
        ``frame, q1, q2, q3, q4`` (scalar last, ``q4 >= 0``) or ``frame, m11 .. m33``.
    comments : sequence of str
        Lines written first, each prefixed with ``"# "``.
    """
    m = np.asarray(matrices, dtype=float)
    if m.ndim != 3 or m.shape[1:] != (3, 3) or len(m) != len(labels):
        raise InputError(f"matrices must have shape ({len(labels)}, 3, 3), got {m.shape}")
    if form not in ("quaternion", "matrix"):
        raise InputError(f"form must be 'quaternion' or 'matrix', got {form!r}")
    p = Path(path)
    if form == "quaternion":
        header = ["frame", *QUATERNION_COLUMNS]
        rows = matrix_to_quaternion(m)
    else:
        header = ["frame", *MATRIX_COLUMNS]
        rows = m.reshape(len(m), 9)
    with p.open("w", newline="", encoding="utf-8") as fh:
        for line in comments:
            for part in str(line).splitlines() or [""]:
                fh.write(f"# {part}".rstrip() + "\n")
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        for lab, row in zip(labels, rows, strict=True):
            w.writerow([str(lab), *(repr(float(v)) for v in row)])
    return p
