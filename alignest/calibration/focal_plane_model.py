"""The Shuster & Lopes sensor chain for rows grouped in frames of unequal size.

A :class:`~alignest.estimation.problem.MeasurementProblem` evaluates a
``rows_reshapable`` model (the plain :func:`~alignest.instruments.shuster_lopes.
sensor_chain`) frame by frame, one parameter vector per frame, only when every
frame has the same number of rows; a real star list has a different number of
stars in every frame, and the chain then computes the rotation matrix and its
derivatives once per *star*. :class:`FramedSensorModel` is the same chain with
the frame of each row as configuration (like the JunoCam model's subframes): it
pads the frames to equal size, evaluates the chain's first-order fused path
(:mod:`alignest.transforms._fused`, one rotation per frame) and gathers the rows
back. Values and derivatives are those of the chain to rounding (tested); when
the rows of one frame do not share a parameter vector, or second derivatives are
asked for, it evaluates the chain row by row. The chain may be any focal-plane
chain with the rotation first (the Brown-Conrady camera of
:mod:`alignest.instruments.brown_conrady` too); the fused first-order path is the
polynomial sensor's, the others take the chain's general path per frame block.
"""

from __future__ import annotations

import numpy as np

from ..instruments.shuster_lopes import sensor_chain
from ..transforms.base import Chain, Evaluation, Transform

__all__ = ["FramedSensorModel"]


class FramedSensorModel(Transform):
    """A sensor chain whose rows belong to frames (``frame[i]`` of row ``i``).

    Parameters
    ----------
    order : int or Chain
        Distortion order of ``sensor_chain(order)``, or the chain itself (e.g.
        :func:`~alignest.instruments.brown_conrady.camera_chain`).
    frame : array_like of int, shape (n_rows,)
        Frame of each row; rows of one frame must be given one parameter vector.

    Notes
    -----
    Input: a priori focal-plane point (2,); output: measured point (2,);
    parameters: the chain's (``theta1..3`` then every ``a_ij``, ``b_ij`` for the
    polynomial sensor).
    """

    n_in = 2
    n_out = 2
    supports_second = True
    rows_reshapable = False
    default_name = "sensor"

    def __init__(self, order: int | Chain, frame):
        if isinstance(order, Chain):
            self.order = None
            self.chain = order
        else:
            self.order = int(order)
            self.chain = sensor_chain(self.order)
        self.param_names = self.chain.param_names
        self.supports_second = self.chain.supports_second
        fr = np.asarray(frame, dtype=np.intp).reshape(-1)
        self.frame = fr
        uniq, local = np.unique(fr, return_inverse=True)
        self._local = local
        counts = np.bincount(local, minlength=len(uniq))
        order_rows = np.argsort(local, kind="stable")
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]) if len(uniq) else np.zeros(0, int)
        slot = np.empty(len(fr), dtype=np.intp)
        slot[order_rows] = np.arange(len(fr)) - starts[local[order_rows]]
        self._slot = slot
        self._n_blocks = len(uniq)
        self._width = int(counts.max()) if len(uniq) else 0
        self._first = np.unique(local, return_index=True)[1]  # first row of each frame

    @property
    def param_pattern(self) -> np.ndarray:
        return self.chain.param_pattern

    @property
    def input_pattern(self) -> np.ndarray:
        return self.chain.input_pattern

    def select_rows(self, rows) -> FramedSensorModel:
        """The model for the rows ``rows`` (indices into ``frame``)."""
        return FramedSensorModel(self.chain if self.order is None else self.order,
                                 self.frame[np.asarray(rows)])

    def _per_frame(self, x: np.ndarray, p: np.ndarray) -> np.ndarray | None:
        """One parameter vector per frame, or None when the grouping does not apply."""
        n = len(self.frame)
        if x.shape != (n, 2) or p.shape != (n, self.n_params) or n == 0:
            return None
        pf = p[self._first]
        if not np.array_equal(p, pf[self._local]):
            return None
        return pf

    def _padded(self, x: np.ndarray, pf: np.ndarray, jacobians: bool, input_jacobian: bool,
                on_invalid) -> Evaluation:
        xp = np.zeros((self._n_blocks, self._width, 2))
        xp[self._local, self._slot] = x
        ev = self.chain.evaluate(xp, pf[:, None, :], jacobians=jacobians,
                                 input_jacobian=input_jacobian, on_invalid=on_invalid)
        idx = (self._local, self._slot)

        def take(a):
            return None if a is None else np.ascontiguousarray(a[idx])

        return Evaluation(y=take(ev.y), dy_dx=take(ev.dy_dx), dy_dp=take(ev.dy_dp),
                          valid=take(ev.valid))

    def _evaluate_parameter_jacobian(self, x, p, on_invalid):
        pf = self._per_frame(x, p)
        if pf is None:
            return None
        return self._padded(x, pf, True, False, on_invalid)

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        pf = None if second else self._per_frame(x, p)
        if pf is None:
            return self.chain.evaluate(x, p, jacobians=jacobians, second=second,
                                       on_invalid=on_invalid)
        return self._padded(x, pf, jacobians, True, on_invalid)
