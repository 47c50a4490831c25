"""Seeded synthetic calibration problems of the Shuster & Lopes focal-plane sensor.

Used by the tests, the benchmarks and the examples: frames of random stars seen
through a known rotation and polynomial distortion, with Gaussian focal-plane
noise, packaged as a :class:`~alignest.estimation.problem.MeasurementProblem`
together with the truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..estimation.problem import MeasurementProblem
from ..geometry.star_field import sample_focal_plane
from ..instruments.shuster_lopes import THETA_NAMES, sensor_chain, sensor_layout

__all__ = ["SyntheticProblem", "focal_plane_problem"]


@dataclass(frozen=True)
class SyntheticProblem:
    """A synthetic problem and its truth.

    Attributes
    ----------
    problem : MeasurementProblem
    truth_global : ndarray, shape (n_free_global,)
        True free global parameters (``problem.layout.free_global`` order).
    truth_frame : ndarray, shape (n_frames, n_free_frame)
        True free frame parameters.
    truth_full : ndarray, shape (n_frames, n_full)
        True full parameter vector of every frame.
    """

    problem: MeasurementProblem
    truth_global: np.ndarray
    truth_frame: np.ndarray
    truth_full: np.ndarray


def focal_plane_problem(
    rng: np.random.Generator,
    *,
    n_frames: int = 4,
    stars_per_frame: int = 50,
    order: int = 2,
    constraints="shuster-lopes",
    attitude: Literal["known", "estimated"] = "known",
    fov_deg: float = 20.0,
    noise: float = 1e-3,
    theta_scale: float = 1e-2,
    coefficient_scale: float = 1e-3,
    frame_prior_sigma: float | None = None,
    start: Literal["truth", "zero"] = "zero",
) -> SyntheticProblem:
    """A seeded synthetic problem of the focal-plane sensor.

    Parameters
    ----------
    rng : numpy.random.Generator
    n_frames, stars_per_frame : int
    order : int
        Distortion order.
    constraints : str or mapping
        Constraint set (the truth satisfies it).
    attitude : {"known", "estimated"}
        Theta global (one alignment) or frame-specific (one attitude correction
        per frame).
    fov_deg : float
        Full width of the square field, degrees.
    noise : float
        1-sigma focal-plane noise per axis (focal-plane units).
    theta_scale, coefficient_scale : float
        Standard deviations of the random true angles (rad) and free
        coefficients.
    frame_prior_sigma : float, optional
        With estimated attitude: an a priori attitude covariance
        ``frame_prior_sigma^2 I`` (eq 41) centred on zero correction, and the true
        attitude corrections drawn from it.
    start : {"zero", "truth"}
        Initial values of the layout.
    """
    lay = sensor_layout(order, constraints, attitude=attitude)
    chain = sensor_chain(order)
    g_true = rng.normal(0.0, 1.0, lay.n_free_global)
    scales = np.array([theta_scale if n in THETA_NAMES else coefficient_scale
                       for n in lay.free_global])
    g_true *= scales
    f_true = rng.normal(0.0, frame_prior_sigma or theta_scale, (n_frames, lay.n_free_frame))
    full = np.broadcast_to(lay.full(g_true, f_true if lay.n_free_frame else None),
                           (n_frames, lay.n_full)) if lay.n_free_frame else np.broadcast_to(
        lay.full(g_true), (n_frames, lay.n_full))
    xy = sample_focal_plane(rng, stars_per_frame, fov_deg, size=(n_frames,))
    z = chain(xy, full[:, None, :])
    z = z + rng.normal(0.0, noise, z.shape)
    frame = np.repeat(np.arange(n_frames), stars_per_frame)
    if start == "truth":
        vals = dict(zip(lay.free_global, g_true, strict=True))
        vals.update({n: f_true[:, i] for i, n in enumerate(lay.free_frame)})
        lay = lay.with_values(vals)
    kw = {}
    if frame_prior_sigma is not None and lay.n_free_frame:
        kw = dict(frame_prior_mean=np.zeros((n_frames, lay.n_free_frame)),
                  frame_prior_cov=frame_prior_sigma**2 * np.eye(lay.n_free_frame))
    prob = MeasurementProblem(chain, lay, xy.reshape(-1, 2), z.reshape(-1, 2), frame=frame,
                              n_frames=n_frames, sigma=noise, **kw)
    return SyntheticProblem(prob, g_true, f_true, np.array(full))
