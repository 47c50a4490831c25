"""Stateless transforms with exact Jacobians, and their composition (Chain).

A :class:`Transform` maps an input point ``x`` (shape ``(..., n_in)``) and its own
parameters ``p`` (shape ``(..., n_p)``) to an output ``y`` (shape ``(..., n_out)``)
and returns, in one :class:`Evaluation`, the Jacobians

* ``dy_dx``  shape ``(..., n_out, n_in)``
* ``dy_dp``  shape ``(..., n_out, n_p)``

and, when asked and supported, the second derivatives ``d2y_dx2``
``(..., n_out, n_in, n_in)``, ``d2y_dxdp`` ``(..., n_out, n_in, n_p)`` and
``d2y_dp2`` ``(..., n_out, n_p, n_p)`` needed by the Newton method
(Eichstädt 2016, eqs 39 and 49). Leading axes of ``x`` and ``p`` broadcast
against each other (experiments, frames, stars).

A :class:`Chain` composes transforms by the chain rule (Eichstädt eqs 40-45):
with ``u = f(x, p_f)`` and ``y = g(u, p_g)``,

    dy/dx = G_u F_x,     dy/d(p_f, p_g) = [G_u F_p, G_p]

and for the second derivatives

    d2y/dp_f2 = G_uu[F_p, F_p] + G_u F_pp,  d2y/dp_f dp_g = G_up^T F_p, ...

Inside a chain every stage's parameters carry a qualified name
``"stage.local"``; the chain's public parameter names are the stages' plain
names (``theta1``, ``a10``, ``p5``...), optionally renamed per stage. Two stages
whose parameters have the same public name *share* that parameter (JunoCam's
optical centre p6, p7 enters both the pinhole and the radial distortion); its
derivative is the sum of the stages' derivatives.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .._validation import as_finite_array
from ..errors import InputError

__all__ = ["Evaluation", "Transform", "Stage", "Chain"]

OnInvalid = Literal["raise", "mask"]


@dataclass(frozen=True)
class Evaluation:
    """Output of :meth:`Transform.evaluate`.

    Attributes
    ----------
    y : ndarray, shape (..., n_out)
        Output point.
    dy_dx : ndarray, shape (..., n_out, n_in) or None
        Jacobian with respect to the input.
    dy_dp : ndarray, shape (..., n_out, n_p) or None
        Jacobian with respect to the transform's parameters.
    d2y_dx2 : ndarray, shape (..., n_out, n_in, n_in) or None
    d2y_dxdp : ndarray, shape (..., n_out, n_in, n_p) or None
    d2y_dp2 : ndarray, shape (..., n_out, n_p, n_p) or None
        Second derivatives, present when ``second=True`` was asked.
    valid : ndarray of bool, shape (...) or None
        With ``on_invalid="mask"``: which rows are defined (invalid rows are NaN).
        ``None`` means every row is valid.
    """

    y: np.ndarray
    dy_dx: np.ndarray | None = None
    dy_dp: np.ndarray | None = None
    d2y_dx2: np.ndarray | None = None
    d2y_dxdp: np.ndarray | None = None
    d2y_dp2: np.ndarray | None = None
    valid: np.ndarray | None = None


class Transform:
    """Base class of the stateless transforms.

    Subclasses set ``n_in``, ``n_out``, ``param_names`` (the plain paper names of
    their parameters, in order) and ``supports_second`` and implement
    :meth:`_evaluate`. Configuration that is not estimated (a reference attitude,
    the number of TDI steps...) is given to the constructor; parameters are never
    stored.

    ``rows_reshapable`` (default False) declares that the transform holds no
    per-row configuration, so that each output row depends only on its own input
    and parameters and the leading axes may be reshaped freely. A
    :class:`~alignest.estimation.problem.MeasurementProblem` then evaluates rows
    grouped by frame as ``(frames, stars)`` with one parameter vector per frame,
    so that parameter-only work (rotation matrices and their derivatives) is done
    once per frame instead of once per star.
    """

    n_in: int
    n_out: int
    param_names: tuple[str, ...] = ()
    supports_second: bool = False
    #: no per-row configuration: leading axes may be reshaped (see class docstring)
    rows_reshapable: bool = False
    #: short stage name used to qualify parameter names inside a Chain
    default_name: str = "transform"

    @property
    def n_params(self) -> int:
        return len(self.param_names)

    # -- public API -------------------------------------------------------------------
    def evaluate(
        self,
        x,
        p=None,
        *,
        jacobians: bool = True,
        second: bool = False,
        on_invalid: OnInvalid = "raise",
        input_jacobian: bool = True,
    ) -> Evaluation:
        """Evaluate the transform and its derivatives.

        Parameters
        ----------
        x : array_like, shape (..., n_in)
            Input points.
        p : array_like, shape (..., n_params), optional
            Parameter values (default all zero), broadcast against ``x``.
        jacobians : bool
            Compute ``dy_dx`` and ``dy_dp``.
        second : bool
            Also compute second derivatives; raises if the transform has none.
        on_invalid : {"raise", "mask"}
            Points outside the transform's domain raise an error naming them, or
            are returned as NaN with ``valid`` False.
        input_jacobian : bool
            With False the caller does not need ``dy_dx``: a transform with a
            faster parameter-Jacobian-only path may then return ``dy_dx=None``
            (others compute it anyway).
        """
        x = as_finite_array(x, "x", last_dim=self.n_in)
        p = self._check_params(p)
        if second and not self.supports_second:
            raise InputError(f"{type(self).__name__} does not provide second derivatives")
        if on_invalid not in ("raise", "mask"):
            raise InputError(f"on_invalid must be 'raise' or 'mask', got {on_invalid!r}")
        if jacobians and not second and not input_jacobian:
            ev = self._evaluate_parameter_jacobian(x, p, on_invalid)
            if ev is not None:
                return ev
        return self._evaluate(x, p, jacobians or second, second, on_invalid)

    @property
    def param_pattern(self) -> np.ndarray:
        """Structural non-zeros of ``dy_dp``, bool array (n_out, n_params).

        ``False`` promises that the entry is exactly zero for every input and
        parameter value (e.g. ``dx'/db_ij`` of the polynomial distortion); estimators
        may skip those products. The default is dense (always correct).
        """
        return np.ones((self.n_out, self.n_params), dtype=bool)

    @property
    def input_pattern(self) -> np.ndarray:
        """Structural non-zeros of ``dy_dx``, bool array (n_out, n_in); dense by default."""
        return np.ones((self.n_out, self.n_in), dtype=bool)

    def _evaluate_parameter_jacobian(self, x, p, on_invalid) -> Evaluation | None:
        """Optional fast path for ``y`` and ``dy_dp`` only (``dy_dx=None``); None: no such
        path, the general ``_evaluate`` is used."""
        return None

    def __call__(self, x, p=None) -> np.ndarray:
        """Output only: ``evaluate(x, p, jacobians=False).y``."""
        return self.evaluate(x, p, jacobians=False).y

    def _check_params(self, p) -> np.ndarray:
        if p is None:
            return np.zeros(self.n_params)
        return as_finite_array(p, "p", last_dim=self.n_params) if self.n_params else np.zeros(0)

    # -- to implement -----------------------------------------------------------------
    def _evaluate(
        self, x: np.ndarray, p: np.ndarray, jacobians: bool, second: bool, on_invalid: OnInvalid
    ) -> Evaluation:  # pragma: no cover - abstract
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(params={list(self.param_names)})"


@dataclass(frozen=True)
class Stage:
    """A transform placed in a :class:`Chain`.

    Attributes
    ----------
    transform : Transform
    name : str
        Stage name, unique in the chain; qualifies parameter names
        (``"rotation.theta1"``).
    rename : mapping of str to str
        Public names for some of the transform's parameters (plain name -> public
        name). Unmapped parameters keep their plain names.
    """

    transform: Transform
    name: str
    rename: Mapping[str, str] = field(default_factory=dict)

    @property
    def public_names(self) -> tuple[str, ...]:
        return tuple(self.rename.get(n, n) for n in self.transform.param_names)


def _broadcast_lead(*shapes: tuple[int, ...]) -> tuple[int, ...]:
    return np.broadcast_shapes(*shapes)


def _small_matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` over stacks of small matrices (inner dimension <= 4).

    A stacked ``matmul`` of 2x2 blocks pays a per-block overhead; an explicit sum
    over the inner index is a few vectorised passes instead. Same result to rounding.
    """
    q = a.shape[-1]
    if q > 4 or q == 0:
        return a @ b
    out = a[..., :, 0:1] * b[..., 0:1, :]
    for j in range(1, q):
        out += a[..., :, j:j + 1] * b[..., j:j + 1, :]
    return out


class Chain(Transform):
    """Composition of transforms, first stage applied first (chain rule, Eichstädt eqs 40-49).

    Parameters
    ----------
    stages : sequence of Transform, (name, Transform) or Stage
        The transforms in order of application. Unnamed stages are named by their
        ``default_name``, with a numeric suffix if needed for uniqueness.
    rename : mapping of str to mapping, optional
        ``{stage_name: {plain_name: public_name}}``, applied to stages given as plain
        transforms or tuples.
    param_order : sequence of str, optional
        Order of the public parameters (a permutation of the default order of
        first appearance).

    Notes
    -----
    ``param_names`` are the public names, in order of first appearance;
    ``qualified_names`` the per-stage names ``"stage.param"``. A public name that
    appears in several stages is one shared parameter.
    """

    default_name = "chain"

    def __init__(self, stages: Sequence, rename: Mapping[str, Mapping[str, str]] | None = None,
                 param_order: Sequence[str] | None = None):
        rename = dict(rename or {})
        built: list[Stage] = []
        used: set[str] = set()
        for item in stages:
            if isinstance(item, Stage):
                st = item
            elif isinstance(item, tuple):
                name, tr = item
                st = Stage(tr, name, rename.get(name, {}))
            elif isinstance(item, Transform):
                base = item.default_name
                name, k = base, 2
                while name in used:
                    name, k = f"{base}{k}", k + 1
                st = Stage(item, name, rename.get(name, {}))
            else:
                raise InputError(f"a chain stage must be a Transform, got {item!r}")
            if st.name in used:
                raise InputError(f"duplicate stage name {st.name!r} in chain")
            unknown = set(st.rename) - set(st.transform.param_names)
            if unknown:
                raise InputError(
                    f"stage {st.name!r}: cannot rename unknown parameter(s) {sorted(unknown)}"
                )
            used.add(st.name)
            built.append(st)
        if not built:
            raise InputError("a chain needs at least one stage")
        for a, b in zip(built[:-1], built[1:], strict=False):
            if a.transform.n_out != b.transform.n_in:
                raise InputError(
                    f"stage {a.name!r} outputs {a.transform.n_out} values but stage "
                    f"{b.name!r} takes {b.transform.n_in}"
                )
        self.stages: tuple[Stage, ...] = tuple(built)
        self.n_in = built[0].transform.n_in
        self.n_out = built[-1].transform.n_out
        self.qualified_names = tuple(
            f"{st.name}.{n}" for st in built for n in st.transform.param_names
        )
        public: list[str] = []
        for st in built:
            for n in st.public_names:
                if n not in public:
                    public.append(n)
        if param_order is not None:
            if sorted(param_order) != sorted(public) or len(set(param_order)) != len(public):
                raise InputError(
                    f"param_order {list(param_order)} must be a permutation of {public}"
                )
            public = list(param_order)
        self.param_names = tuple(public)
        # qualified -> public index map (M: n_q x n_pub, 0/1)
        self._q_to_pub = np.array(
            [public.index(n) for st in built for n in st.public_names], dtype=int
        )
        # True when the qualified and public vectors differ (sharing or reordering)
        self._shared = len(self._q_to_pub) != len(public) or bool(
            np.any(self._q_to_pub != np.arange(len(public)))
        )
        offsets = np.cumsum([0] + [st.transform.n_params for st in built])
        self._slices = tuple(slice(int(a), int(b)) for a, b in zip(offsets[:-1], offsets[1:],
                                                                    strict=True))
        self.supports_second = all(st.transform.supports_second for st in built)
        self.rows_reshapable = all(st.transform.rows_reshapable for st in built)
        self._fused = None
        from .distortion import PolynomialDistortion
        from .rotation import FocalPlaneRotation

        if (len(built) == 2 and not self._shared
                and type(built[0].transform) is FocalPlaneRotation
                and type(built[1].transform) is PolynomialDistortion):
            # the focal-plane sensor (misalign-then-distort): fused first-order path
            from ._fused import evaluate_rotation_distortion

            self._fused = evaluate_rotation_distortion

    # ------------------------------------------------------------------------------------
    def stage(self, name: str) -> Stage:
        """The stage called ``name``."""
        for st in self.stages:
            if st.name == name:
                return st
        raise InputError(f"no stage {name!r} in chain (stages: {[s.name for s in self.stages]})")

    def public_name(self, qualified: str) -> str:
        """Public name of a qualified ``"stage.param"`` name."""
        try:
            k = self.qualified_names.index(qualified)
        except ValueError:
            raise InputError(f"no parameter {qualified!r} in chain") from None
        return self.param_names[self._q_to_pub[k]]

    def _stage_params(self, p: np.ndarray) -> list[np.ndarray]:
        q = p[..., self._q_to_pub] if self._shared else p
        return [q[..., sl] for sl in self._slices]

    @property
    def param_pattern(self) -> np.ndarray:
        """Structural non-zeros of the chain's ``dy_dp`` by the chain rule (eq 42)."""
        pat = None
        for k, st in enumerate(self.stages):
            tr = st.transform
            own = np.zeros((tr.n_out, len(self.qualified_names)), dtype=bool)
            own[:, self._slices[k]] = tr.param_pattern
            if pat is None:
                pat = own
            else:
                pat = ((tr.input_pattern.astype(int) @ pat.astype(int)) > 0) | own
        if not self._shared:
            return pat
        out = np.zeros((pat.shape[0], len(self.param_names)), dtype=bool)
        for q, pub in enumerate(self._q_to_pub):
            out[:, pub] |= pat[:, q]
        return out

    @property
    def input_pattern(self) -> np.ndarray:
        pat = None
        for st in self.stages:
            ip = st.transform.input_pattern.astype(int)
            pat = ip if pat is None else ip @ pat
        return pat > 0

    def _evaluate_parameter_jacobian(self, x, p, on_invalid):
        if self._fused is None:
            return None
        return self._fused(self.stages[0].transform, self.stages[1].transform, x, p, True,
                           input_jacobian=False)

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        if self._fused is not None and not second:
            ev = self._fused(self.stages[0].transform, self.stages[1].transform, x, p,
                             jacobians)
            if ev is not None:
                return ev
        stage_p = self._stage_params(p)
        n_q = len(self.qualified_names)
        y = x
        jx = jp = hxx = hxp = hpp = None
        valid = None
        for k, (st, pk) in enumerate(zip(self.stages, stage_p, strict=True)):
            ev = st.transform._evaluate(y, pk, jacobians, second, on_invalid)
            if ev.valid is not None:
                valid = ev.valid if valid is None else (valid & ev.valid)
            if not jacobians:
                y = ev.y
                continue
            sl = self._slices[k]
            gx, gp = ev.dy_dx, ev.dy_dp
            if k == 0:
                lead = ev.y.shape[:-1]
                jx = np.broadcast_to(gx, lead + gx.shape[-2:])
                if not second:
                    # first-order path: keep only the columns filled so far (the
                    # earlier stages'); the later ones are zero until their stage
                    jp = np.broadcast_to(gp, lead + gp.shape[-2:])
                    if len(self.stages) == 1:
                        jp = jp.copy()
                else:
                    jp = np.zeros(lead + (st.transform.n_out, n_q))
                    jp[..., sl] = gp
                    hxx = np.broadcast_to(ev.d2y_dx2, lead + ev.d2y_dx2.shape[-3:])
                    hxp = np.zeros(lead + (st.transform.n_out, self.n_in, n_q))
                    hxp[..., sl] = ev.d2y_dxdp
                    hpp = np.zeros(lead + (st.transform.n_out, n_q, n_q))
                    hpp[..., sl, sl] = ev.d2y_dp2
            else:
                lead = _broadcast_lead(gx.shape[:-2], jx.shape[:-2])
                if second:
                    guu, gup, gpp = ev.d2y_dx2, ev.d2y_dxdp, ev.d2y_dp2
                    # y = g(u, q); u has derivatives (jx, jp, hxx, hxp, hpp)
                    n_o = st.transform.n_out
                    new_hxx = np.einsum("...ou,...uab->...oab", gx, hxx) + np.einsum(
                        "...ouv,...ua,...vb->...oab", guu, jx, jx
                    )
                    new_hxp = np.einsum("...ou,...uaq->...oaq", gx, hxp) + np.einsum(
                        "...ouv,...ua,...vq->...oaq", guu, jx, jp
                    )
                    new_hpp = np.einsum("...ou,...uqr->...oqr", gx, hpp) + np.einsum(
                        "...ouv,...uq,...vr->...oqr", guu, jp, jp
                    )
                    new_hxp = np.broadcast_to(new_hxp, lead + (n_o, self.n_in, n_q)).copy()
                    new_hpp = np.broadcast_to(new_hpp, lead + (n_o, n_q, n_q)).copy()
                    # cross terms with this stage's own parameters
                    new_hxp[..., sl] += np.einsum("...oup,...ua->...oap", gup, jx)
                    cross = np.einsum("...oup,...uq->...oqp", gup, jp)
                    new_hpp[..., :, sl] += cross
                    new_hpp[..., sl, :] += np.swapaxes(cross, -1, -2)
                    new_hpp[..., sl, sl] += gpp
                    hxx, hxp, hpp = new_hxx, new_hxp, new_hpp
                if second:
                    new_jp = gx @ jp
                    new_jp = np.broadcast_to(new_jp, lead + (st.transform.n_out, n_q)).copy()
                    new_jp[..., sl] += gp
                else:
                    # chain rule (eq 42) on the earlier stages' columns only; this
                    # stage's own columns are its parameter Jacobian
                    new_jp = np.empty(lead + (st.transform.n_out, sl.stop))
                    new_jp[..., :sl.start] = _small_matmul(gx, jp)
                    new_jp[..., sl] = gp
                jx = _small_matmul(gx, jx)
                jp = new_jp
            y = ev.y
        if not jacobians:
            return Evaluation(y=y, valid=valid)
        if self._shared:
            n_pub = len(self.param_names)
            m = np.zeros((n_q, n_pub))
            m[np.arange(n_q), self._q_to_pub] = 1.0
            jp = jp @ m
            if second:
                hxp = hxp @ m
                hpp = np.einsum("qa,...oqr,rb->...oab", m, hpp, m)
        return Evaluation(y=y, dy_dx=jx, dy_dp=jp, d2y_dx2=hxx, d2y_dxdp=hxp, d2y_dp2=hpp,
                          valid=valid)

    def __repr__(self) -> str:
        inner = ", ".join(f"{s.name}={type(s.transform).__name__}" for s in self.stages)
        return f"Chain({inner})"
