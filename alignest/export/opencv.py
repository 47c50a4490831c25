"""OpenCV camera model: the camera matrix and distortion coefficients as ``cv2.FileStorage`` YAML.

A Brown-Conrady focal-plane calibration (``--distortion brown-conrady``) is
OpenCV's pinhole camera with five distortion coefficients: a direction ``X`` in
inertial axes, the calibrated attitude ``A_k`` of frame k (inertial -> camera,
``R(theta_k) A*_k``) and

    (x, y) = (X_c / Z_c, Y_c / Z_c),   X_c = A_k X
    (x', y') = BC(x, y; k1, k2, k3, p1, p2)
    (u, v) = (f x' + cx, f y' + cy)

which is ``cv2.projectPoints(X, rvec_k, 0, K, dist)`` with ``rvec_k =
cv2.Rodrigues(A_k)``, ``K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]`` and ``dist =
(k1, k2, p1, p2, k3)`` (OpenCV's order). Pixels are the star list's: 0-based,
the centre of the first pixel at (0, 0), x right, y down -- OpenCV's convention.

The file is written here (no OpenCV at run time) in the YAML dialect of OpenCV's
``FileStorage`` (``%YAML:1.0`` header, ``!!opencv-matrix`` nodes with ``rows``,
``cols``, ``dt: d`` and row-major ``data``), numbers with 17 significant digits
so that they read back exactly. Keys (docs/exports.md):

``image_width``, ``image_height``
    The image (detector) size in pixels.
``camera_matrix``
    3 x 3 ``K``.
``distortion_coefficients``
    1 x 5 ``(k1, k2, p1, p2, k3)``.
``focal_length_sigma_px``, ``principal_point_sigma_px``, ``distortion_coefficients_sigma``
    1-sigma of ``f``, of ``(cx, cy)`` (0 where the calibration holds it) and of the
    five coefficients (same order).
``distortion_coefficients_covariance``
    5 x 5, the covariance of the five coefficients (same order; rows and columns of
    a held coefficient 0): the radial terms of one field are strongly correlated
    (``k2``, ``k3`` about -0.99 on the example's 20-degree field), so the sigmas
    alone overstate how uncertain the distortion is.
``avg_reprojection_error``
    The calibration's RMS error, px (OpenCV's sample writes this key).
``frame_rotation_vectors``
    n x 3: each calibrated frame's ``rvec`` (``A_k`` as a rotation vector,
    OpenCV's Rodrigues convention: active rotation by ``|r|`` about ``r``);
    ``frame_labels`` the frames in that order (strings).

A test reads the file with ``cv2.FileStorage`` and checks ``cv2.projectPoints``
against alignest's own predicted points to 1e-6 px.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["OpenCVCamera", "opencv_yaml", "rotation_vector_opencv"]


@dataclass(frozen=True)
class OpenCVCamera:
    """OpenCV's camera model of a calibration.

    Attributes
    ----------
    focal_px : float
    principal_point : (float, float)
        ``(cx, cy)``, px.
    distortion : (float, float, float, float, float)
        ``(k1, k2, p1, p2, k3)`` (OpenCV's order).
    image_size : (int, int)
        Width and height, px.
    focal_px_sigma : float
    principal_point_sigma : (float, float)
    distortion_sigma : (float, ...)
        Same order as ``distortion``.
    rms_px : float or None
    rotation_vectors : ndarray, shape (n, 3)
        Frames' ``rvec``.
    frame_labels : tuple of str
    distortion_covariance : ndarray, shape (5, 5), optional
        Covariance of ``distortion`` (same order).
    """

    focal_px: float
    principal_point: tuple[float, float]
    distortion: tuple[float, float, float, float, float]
    image_size: tuple[int, int]
    focal_px_sigma: float = 0.0
    principal_point_sigma: tuple[float, float] = (0.0, 0.0)
    distortion_sigma: tuple[float, float, float, float, float] = (0.0,) * 5
    rms_px: float | None = None
    rotation_vectors: np.ndarray | None = None
    frame_labels: tuple[str, ...] = ()
    distortion_covariance: np.ndarray | None = None

    def __post_init__(self):
        vals = [self.focal_px, *self.principal_point, *self.distortion]
        if not all(math.isfinite(float(v)) for v in vals) or not float(self.focal_px) > 0:
            raise InputError("the OpenCV camera needs a finite focal length > 0, principal point "
                             "and distortion coefficients")
        w, h = self.image_size
        if int(w) < 1 or int(h) < 1:
            raise InputError(f"the image size must be positive, got {self.image_size}")
        if self.distortion_covariance is not None:
            c = np.asarray(self.distortion_covariance, dtype=float)
            if c.shape != (5, 5) or not np.all(np.isfinite(c)):
                raise InputError("the distortion coefficients' covariance must be a finite "
                                 f"5 x 5 matrix, got shape {c.shape}")

    @property
    def camera_matrix(self) -> np.ndarray:
        f, (cx, cy) = float(self.focal_px), self.principal_point
        return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def rotation_vector_opencv(matrix: np.ndarray) -> np.ndarray:
    """``cv2.Rodrigues(matrix)``: the rotation vector ``r`` with ``matrix = exp([r]_x)``.

    ``[r]_x`` is the usual cross-product matrix, the negative of Shuster's ``[[r]]``
    (eq 12), so this is ``-theta`` of :func:`alignest.geometry.rotations.
    rotation_vector_from_matrix`.

    Parameters
    ----------
    matrix : ndarray, shape (..., 3, 3)
    """
    from ..geometry.rotations import rotation_vector_from_matrix

    return -np.asarray(rotation_vector_from_matrix(np.asarray(matrix, dtype=float)))


def _num(v: float) -> str:
    v = float(v)
    text = repr(v)
    if "e" in text or "E" in text:
        mant, exp = text.lower().split("e")
        if "." not in mant:
            mant += ".0"
        return f"{mant}e{int(exp):+03d}"
    return text


def _matrix(name: str, a: np.ndarray) -> list[str]:
    a = np.atleast_2d(np.asarray(a, dtype=float))
    data = ", ".join(_num(v) for v in a.reshape(-1))
    return [f"{name}: !!opencv-matrix", f"   rows: {a.shape[0]}", f"   cols: {a.shape[1]}",
            "   dt: d", f"   data: [ {data} ]"]


def _string(s: str) -> str:
    return '"' + str(s).replace("\\", "\\\\").replace('"', '\\"') + '"'


def opencv_yaml(camera: OpenCVCamera, comments: Sequence[str] = ()) -> str:
    """The ``cv2.FileStorage`` YAML text of ``camera`` (module docstring).

    Parameters
    ----------
    camera : OpenCVCamera
    comments : sequence of str
        Lines written as ``#`` comments after the header.
    """
    w, h = (int(v) for v in camera.image_size)
    lines = ["%YAML:1.0", "---"]
    lines += [f"# {c}" if c else "#" for c in comments]
    lines += [f"image_width: {w}", f"image_height: {h}"]
    lines += _matrix("camera_matrix", camera.camera_matrix)
    lines += _matrix("distortion_coefficients", np.array([camera.distortion]))
    lines.append(f"focal_length_sigma_px: {_num(camera.focal_px_sigma)}")
    lines += _matrix("principal_point_sigma_px", np.array([camera.principal_point_sigma]))
    lines += _matrix("distortion_coefficients_sigma", np.array([camera.distortion_sigma]))
    if camera.distortion_covariance is not None:
        lines += _matrix("distortion_coefficients_covariance", camera.distortion_covariance)
    if camera.rms_px is not None:
        lines.append(f"avg_reprojection_error: {_num(camera.rms_px)}")
    if camera.rotation_vectors is not None and len(camera.rotation_vectors):
        lines += _matrix("frame_rotation_vectors", camera.rotation_vectors)
        lines.append("frame_labels: [ " + ", ".join(_string(s) for s in camera.frame_labels)
                     + " ]")
    return "\n".join(lines) + "\n"
