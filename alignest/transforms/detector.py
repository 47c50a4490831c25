"""Detector readout: TDI shift U9 (Eichstädt 2016, eqs 98-100) and the swath mapping.

Pixel coordinates follow Eichstädt's Appendix A: origin at the lower-left corner,
x to the right, y upward; CCD lines are counted bottom-up.

* :class:`TDIShift` (eqs 98-100): ``(x, y) -> (x, y + (1 - w) / 2)`` for ``w``
  TDI steps: the blip centroid of a star moving along y during the ``w`` TDI
  steps is displaced by ``(w - 1) / 2`` lines. Jacobian ``I`` (eq 100).
* :class:`SwathMapping`: CCD position (after the TDI shift) -> position in the
  assembled swath image, ``(x, framelet_lines * s + y - readout_start_line)``
  for a point recorded in subframe ``s`` (per-point configuration). For
  JunoCam's red filter: first CCD line of the readout region 306, framelets of
  128 lines, so subframe ``s`` fills swath lines ``128 s`` to ``128 s + 127``.
  Jacobian ``I``.

Neither has parameters; readout start, framelet height and TDI steps are
configuration (other filters use other readout regions).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ._perpoint import as_subframe_index, lead_shape
from .base import Evaluation, Transform

__all__ = ["TDIShift", "SwathMapping"]


def _identity_evaluation(y, lead, jacobians, second):
    if not jacobians:
        return Evaluation(y=y)
    dy_dx = np.broadcast_to(np.eye(2), lead + (2, 2))
    dy_dp = np.zeros(lead + (2, 0))
    if not second:
        return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp)
    return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp, d2y_dx2=np.zeros(lead + (2, 2, 2)),
                      d2y_dxdp=np.zeros(lead + (2, 2, 0)), d2y_dp2=np.zeros(lead + (2, 0, 0)))


def _positive_int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise InputError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


class TDIShift(Transform):
    """TDI centroid shift U9 (eqs 98-100): ``(x, y) -> (x, y + (1 - w) / 2)``.

    Parameters
    ----------
    steps : int
        Number ``w >= 1`` of TDI steps (80 for the swath of Appendix A, giving a
        shift of -39.5 lines).
    """

    n_in = 2
    n_out = 2
    param_names = ()
    supports_second = True
    default_name = "tdi"

    def __init__(self, steps: int):
        self.steps = _positive_int(steps, "steps")
        #: the shift added to y, (1 - w) / 2 lines
        self.shift = (1.0 - self.steps) / 2.0

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        lead = lead_shape(repr(self), x.shape[:-1], p.shape[:-1])
        y = np.broadcast_to(x, lead + (2,)).copy()
        y[..., 1] += self.shift
        return _identity_evaluation(y, lead, jacobians, second)

    def __repr__(self) -> str:
        return f"TDIShift(steps={self.steps})"


class SwathMapping(Transform):
    """CCD (after TDI) -> swath: ``(x, y) -> (x, framelet_lines * s + y - readout_start_line)``.

    Parameters
    ----------
    readout_start_line : float
        First CCD line of the filter's readout region (306 for JunoCam red), px.
    framelet_lines : int
        Height of one framelet in lines (128).
    subframe : array_like of int
        Subframe index ``s >= 0`` of each point, broadcasting against the leading
        axes of the input (the same convention as
        :class:`~alignest.transforms.elementary.SubframeRotation`).
    n_subframes : int, optional
        If given, every ``s`` must be below it (40 for the Appendix A swath).
    """

    n_in = 2
    n_out = 2
    param_names = ()
    supports_second = True
    default_name = "swath"

    def __init__(self, readout_start_line: float, framelet_lines: int, subframe,
                 n_subframes: int | None = None):
        start = float(readout_start_line)
        if not np.isfinite(start):
            raise InputError(f"readout_start_line must be finite, got {readout_start_line!r}")
        self.readout_start_line = start
        self.framelet_lines = _positive_int(framelet_lines, "framelet_lines")
        self.n_subframes = None if n_subframes is None else _positive_int(n_subframes,
                                                                          "n_subframes")
        self.subframe = as_subframe_index(subframe, n_subframes=self.n_subframes)
        self.subframe.setflags(write=False)

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        lead = lead_shape(repr(self), x.shape[:-1], p.shape[:-1], self.subframe.shape)
        y = np.broadcast_to(x, lead + (2,)).copy()
        y[..., 1] += self.framelet_lines * self.subframe - self.readout_start_line
        return _identity_evaluation(y, lead, jacobians, second)

    def __repr__(self) -> str:
        return (f"SwathMapping(readout_start_line={self.readout_start_line:g}, "
                f"framelet_lines={self.framelet_lines}, subframe shape={self.subframe.shape})")
