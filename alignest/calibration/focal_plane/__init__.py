"""Calibration of a framing sensor of the Shuster & Lopes kind from a star list of many frames.

:func:`calibrate_focal_plane` fits the sensor of
:mod:`alignest.instruments.shuster_lopes` -- a rotation correction ``theta`` and a
polynomial distortion of order ``N`` with a named constraint set (eq 26
``shuster-lopes``, ``orthogonal``, ...) -- to the measured points of a star list
(``frame, star, x, y[, sigma, note]``; one frame per exposure):

``known`` attitude (``--attitude known``)
    An attitude file gives each frame's rotation ``A_k`` from inertial to
    sensor axes. ``theta`` is the alignment correction (global: one for all
    frames) and the distortion is global: every parameter is global (Shuster &
    Lopes, "The measurement model"). All rows then share one parameter vector
    and are evaluated as one block (the chain's fused path).
``estimated`` attitude (``--attitude estimated``)
    ``theta_k`` is frame ``k``'s attitude correction (eq 46), frame-specific; the
    distortion is global. Rows are evaluated frame by frame
    (:class:`~alignest.calibration.focal_plane_model.FramedSensorModel`).

Both are solved by the Schur batch (:func:`~alignest.estimation.schur.solve_schur`,
Levenberg-Marquardt: frames eliminated in closed form, cost linear in the number
of frames; with every parameter global it is the plain batch solution) or, with
``kalman=True``, by the iterated Kalman filter
(:func:`~alignest.estimation.kalman.solve_kalman`, frames in star-list order,
passes until converged).

Pipeline
--------
1. **Units.** ``x, y`` are specific focal-plane coordinates (``X/f``, eq 5) or,
   with a :class:`PixelGeometry`, pixels: ``x_fp = (x - cx) / F``,
   ``y_fp = (y - cy) / F`` (sigma divided by ``F``), pixel axes along the sensor
   x and y axes.
2. **Rows.** Each identified row is looked up in the catalog (its ``star``, or
   an identifier in another column); an unknown identifier is an error naming
   file, line and star. Catalog directions are propagated to the observation
   epoch. Unidentified blips are excluded and reported -- unless a match radius
   is given (2b).

   1b. **Screening** (:mod:`.screening`, before anything is fitted): exact repeats
   of an earlier row (:mod:`~alignest.calibration.screening`), rows outside the
   detector (``detector_px``) or far outside the field are excluded and reported.

   2b. **Identification** (``match_radius``,
   :mod:`~alignest.calibration.focal_plane_identify`). Each frame's a priori
   attitude is the attitude file's, or QUEST on the frame's identified stars (at
   least two; a frame with fewer is noted and its blips stay unidentified). The
   catalog stars brighter than ``mag_limit`` are predicted at ``focal(A*_k V)``
   (no distortion) in front of the sensor and inside the field, and the frame's
   blips are matched to them within the radius; ambiguous matches (runner-up
   within ``match_ratio`` x the nearest distance) and matches to a star already
   identified in the frame stay unidentified. Matched rows then enter the fit
   like identified ones.
3. **Attitudes.** With an attitude file every frame of the star list must be in
   it (an error names the file and the missing frame). Every frame with two or
   more stars also gets a QUEST attitude from its own stars
   (:func:`~alignest.estimation.attitude.solve_wahba`, directions of the measured
   points, distortion neglected); the file's attitude of a frame must agree with
   it to ``attitude_tolerance_deg`` (default 1 degree), else an error names
   file, line, frame and angle, and says whether the transpose or a scalar-first
   quaternion would fit. Without a file (estimated attitude only) the QUEST
   attitudes are the a priori attitudes ``A*_k`` (eq 41).
4. **A priori points.** ``x = focal(A_k V)`` (eqs 6, 40, 44); a star behind the
   sensor with the a priori attitude is excluded and reported.
5. **Frames.** With estimated attitude a frame needs at least two stars (its
   three angles); a sparser frame is an error naming the file, the frame and
   its lines, or is dropped and reported with ``drop_sparse_frames``.
6. **Fit.** Levenberg-Marquardt with analytic Jacobians from ``theta = 0`` and
   zero distortion, wrapped by the outlier rule of
   :func:`~alignest.estimation.robust.reject_outliers` (reject the worst row
   while its error exceeds ``k`` times the RMS, ``k = 3``).
7. **Uncertainties.** With a ``sigma`` column the stated noise is used
   unscaled; without one the rows are weighted equally (by the scatter of a first
   fit, so that the convergence tests in sigmas mean what they say) and the
   covariance is scaled by ``s^2 = sum |r|^2 / (2 n_used - n_free)``, ``n_free``
   counting every frame's angles.

   2c. **Wild rows** (:mod:`.screening`): in every frame of three or more rows, a
   row whose angles to the frame's other stars disagree with the catalog's far
   beyond the star list's typical disagreement is excluded and reported, so that
   QUEST (step 3, the start and the attitude-file check) is robust to it.

8. **Observability.** The report of
   :func:`~alignest.estimation.observability.observability_report` on the global
   parameters at the solution, frames marginalised (the Schur-reduced
   information ``S = V - sum_k W_k U_k^-1 W_k^T`` with estimated attitude), with
   the findings in words (:func:`explain_observability`).

9. **Fit quality** (:mod:`.quality`): converged and chi2 / dof against its band
   (:func:`~alignest.estimation.fit_quality.judge_fit`), the model not
   determined in practice (the 1-sigma error of its prediction at the field edge,
   full covariance, against the noise; correlated parameters whose combination is
   determined are a note), with Brown-Conrady and the principal point held a
   score test of it (:mod:`.principal_point`), an error floor that did not
   converge, and with known attitude each frame's own attitude fitted through the
   calibrated model against ``R(theta) A_file`` (:mod:`.attitude_check`, warned
   beyond :data:`~.attitude_check.ATTITUDE_CHECK_SIGMAS` of its own sigma); every
   warning in ``FocalPlaneCalibration.warnings``, the unidentified blips in one
   line (a note in an extracted star list, :func:`~.rows.unidentified_summary`),
   remarks in ``quality.notes``.

With ``calibration`` (``--calibration FILE``) every global parameter of an
earlier calibration is held at its value (:func:`~.fit.apply_held`); another
``--focal-px`` or ``--centre`` than the file's is refused
(:func:`~.fit.check_earlier_pixels`).

RMS is ``sqrt(sum_i |r_i|^2 / n_used)`` in the star list's units (and in arcsec).

Modules
-------
:mod:`.records` (the result and its rows), :mod:`.rows` (steps 1-2, 5),
:mod:`.screening` (1b, 2c), :mod:`.attitudes` (step 3), :mod:`.fit` (steps 4-6),
:mod:`.words` (step 8 in words), :mod:`.quality` (step 9), :mod:`.pipeline`
(:func:`calibrate_focal_plane`, steps 7-9), :mod:`.attitude_check` and
:mod:`.principal_point` (parts of step 9); :mod:`.where` names rows and frames in
messages.
"""

from .attitudes import frame_quest
from .fit import reduced_information
from .pipeline import calibrate_focal_plane
from .records import (
    MAX_FOCAL_PLANE,
    MIN_STARS_ESTIMATED,
    FocalPlaneCalibration,
    FocalPlaneResidual,
    FrameAttitude,
    PixelGeometry,
    coefficient_values,
)
from .words import THETA_DESCRIPTIONS, explain_observability

__all__ = [
    "PixelGeometry",
    "FocalPlaneResidual",
    "FrameAttitude",
    "FocalPlaneCalibration",
    "calibrate_focal_plane",
    "explain_observability",
    "reduced_information",
    "THETA_DESCRIPTIONS",
    "coefficient_values",
    "frame_quest",
    "MIN_STARS_ESTIMATED",
    "MAX_FOCAL_PLANE",
]
