"""Parameters, their scope, fixed values, linear ties and priors: the Layout.

A :class:`Layout` describes every parameter of a model (in the model's own order,
e.g. a :class:`~alignest.transforms.base.Chain`'s ``param_names``): its value,
whether it is **global** (one value for all frames: alignment, distortion) or
**frame**-specific (one value per frame: attitude), whether it is fixed, tied
linearly to other parameters, or carries a Gaussian prior.

Fixed and tied parameters are one affine map from the free parameters to the full
per-frame parameter vector (the idea of Ceres's manifolds):

    full_k = T_g @ g + T_f @ f_k + c_k

with ``g`` the free global parameters, ``f_k`` the free frame parameters of frame
``k`` and ``c_k`` the constants (fixed values and tie offsets). The Jacobians with
respect to the free parameters are then exactly ``J_full @ T_g`` and
``J_full @ T_f``, so every estimator sees correct derivatives for tied
parameters (the Shuster & Lopes tie ``b10 = a01`` gives the column ``(y, x)`` of
eq 60c).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Literal

import numpy as np

from .errors import InputError

__all__ = ["Prior", "Tie", "Param", "Layout"]

Scope = Literal["global", "frame"]


@dataclass(frozen=True)
class Prior:
    """Gaussian prior ``N(mean, sigma^2)`` on one free parameter (parameter units)."""

    mean: float
    sigma: float

    def __post_init__(self):
        if not (np.isfinite(self.mean) and np.isfinite(self.sigma)) or self.sigma <= 0:
            raise InputError(f"prior needs finite mean and sigma > 0, got {self}")


@dataclass(frozen=True)
class Tie:
    """Linear tie ``value = offset + sum(coefficient * other)``.

    Attributes
    ----------
    terms : mapping of str to float
        ``{other_parameter_name: coefficient}``.
    offset : float
    """

    terms: Mapping[str, float]
    offset: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "terms", dict(self.terms))
        for k, v in self.terms.items():
            if not np.isfinite(v):
                raise InputError(f"tie coefficient of {k!r} must be finite, got {v!r}")


@dataclass(frozen=True)
class Param:
    """One parameter of a model.

    Attributes
    ----------
    name : str
        Public (paper) name: ``theta1``, ``a10``, ``p5``...
    value : float or ndarray
        Initial value (free parameter) or fixed value. For a frame parameter an
        array of shape ``(n_frames,)`` gives a value per frame.
    scope : {"global", "frame"}
    fixed : bool
    tie : Tie or None
        Ties the parameter to others of the same scope.
    prior : Prior or None
        Gaussian prior (free parameters only).
    unit : str
        Unit, for reports (``"rad"``, ``"focal-plane units"``, ``"px"``).
    """

    name: str
    value: float | np.ndarray = 0.0
    scope: Scope = "global"
    fixed: bool = False
    tie: Tie | None = None
    prior: Prior | None = None
    unit: str = ""

    def __post_init__(self):
        if self.scope not in ("global", "frame"):
            raise InputError(f"parameter {self.name!r}: scope must be 'global' or 'frame', "
                             f"got {self.scope!r}")
        val = np.asarray(self.value, dtype=float)
        if not np.all(np.isfinite(val)):
            raise InputError(f"parameter {self.name!r}: value must be finite, got {self.value!r}")
        if val.ndim > 1 or (val.ndim == 1 and self.scope == "global"):
            raise InputError(f"parameter {self.name!r}: a global value must be a scalar")
        if self.fixed and self.tie is not None:
            raise InputError(f"parameter {self.name!r} cannot be both fixed and tied")
        if self.prior is not None and (self.fixed or self.tie is not None):
            raise InputError(f"parameter {self.name!r}: a prior needs a free parameter")

    @property
    def is_free(self) -> bool:
        return not self.fixed and self.tie is None


@dataclass(frozen=True)
class Layout:
    """The parameters of a model and the affine map from free to full parameters.

    Parameters
    ----------
    params : sequence of Param
        In the model's parameter order.
    n_frames : int, optional
        Number of frames; needed only when a frame parameter has per-frame values.

    Attributes
    ----------
    names : tuple of str
        All parameter names (model order).
    free_global : tuple of str
        Free global parameter names (order of ``g``).
    free_frame : tuple of str
        Free frame parameter names (order of ``f_k``).
    T_global : ndarray, shape (n_full, n_free_global)
    T_frame : ndarray, shape (n_full, n_free_frame)
    offset : ndarray, shape (n_full,) or (n_frames, n_full)
        Constants ``c`` (``c_k`` per frame when a frame value varies by frame).
    """

    params: tuple[Param, ...]
    n_frames: int | None = None
    names: tuple[str, ...] = field(init=False)
    free_global: tuple[str, ...] = field(init=False)
    free_frame: tuple[str, ...] = field(init=False)
    T_global: np.ndarray = field(init=False, repr=False)
    T_frame: np.ndarray = field(init=False, repr=False)
    offset: np.ndarray = field(init=False, repr=False)
    _position: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        params = tuple(self.params)
        object.__setattr__(self, "params", params)
        names = tuple(p.name for p in params)
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise InputError(f"duplicate parameter name(s) {dup}")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "_position", {n: i for i, n in enumerate(names)})
        by_name = {p.name: p for p in params}
        for p in params:
            if p.tie is None:
                continue
            for other in p.tie.terms:
                if other not in by_name:
                    raise InputError(
                        f"parameter {p.name!r} is tied to {other!r}, which does not exist "
                        f"(parameters: {list(names)})"
                    )
                if by_name[other].scope != p.scope:
                    raise InputError(
                        f"parameter {p.name!r} ({p.scope}) cannot be tied to {other!r} "
                        f"({by_name[other].scope}): ties stay within one scope"
                    )
        if self.n_frames is not None and (int(self.n_frames) != self.n_frames or
                                          self.n_frames < 1):
            raise InputError(f"n_frames must be a positive integer, got {self.n_frames!r}")
        for p in params:
            v = np.asarray(p.value, dtype=float)
            if v.ndim == 1:
                if self.n_frames is None:
                    object.__setattr__(self, "n_frames", len(v))
                if len(v) != self.n_frames:
                    raise InputError(
                        f"parameter {p.name!r} has {len(v)} per-frame values but the layout "
                        f"has {self.n_frames} frames"
                    )
        fg = tuple(p.name for p in params if p.is_free and p.scope == "global")
        ff = tuple(p.name for p in params if p.is_free and p.scope == "frame")
        object.__setattr__(self, "free_global", fg)
        object.__setattr__(self, "free_frame", ff)
        n = len(params)
        col_g = {name: i for i, name in enumerate(fg)}
        col_f = {name: i for i, name in enumerate(ff)}
        tg = np.zeros((n, len(fg)))
        tf = np.zeros((n, len(ff)))
        per_frame = any(np.ndim(p.value) == 1 for p in params)
        k = self.n_frames if per_frame else None
        c = np.zeros((k, n)) if per_frame else np.zeros(n)

        def resolve(name: str, stack: tuple[str, ...]):
            """(row of T_g, row of T_f, constant) for parameter ``name``."""
            if name in stack:
                raise InputError(f"circular tie: {' -> '.join(stack + (name,))}")
            p = by_name[name]
            rg, rf = np.zeros(len(fg)), np.zeros(len(ff))
            if p.is_free:
                if p.scope == "global":
                    rg[col_g[name]] = 1.0
                else:
                    rf[col_f[name]] = 1.0
                return rg, rf, 0.0
            if p.fixed:
                val = np.asarray(p.value, dtype=float)
                return rg, rf, (np.broadcast_to(val, (k,)) if per_frame else float(val))
            const = p.tie.offset
            for other, coeff in p.tie.terms.items():
                og, of, oc = resolve(other, stack + (name,))
                rg, rf, const = rg + coeff * og, rf + coeff * of, const + coeff * oc
            return rg, rf, const

        for i, p in enumerate(params):
            rg, rf, const = resolve(p.name, ())
            tg[i], tf[i] = rg, rf
            if per_frame:
                c[:, i] = const
            else:
                c[i] = const
        for arr in (tg, tf, c):
            arr.setflags(write=False)
        object.__setattr__(self, "T_global", tg)
        object.__setattr__(self, "T_frame", tf)
        object.__setattr__(self, "offset", c)

    # -- construction helpers -------------------------------------------------------
    @classmethod
    def from_names(
        cls,
        names: Iterable[str],
        *,
        frame: Iterable[str] = (),
        values: Mapping[str, float] | None = None,
        units: Mapping[str, str] | None = None,
    ) -> Layout:
        """All-free layout of ``names``; the names in ``frame`` are frame parameters."""
        frame = set(frame)
        values = dict(values or {})
        units = dict(units or {})
        names = list(names)
        unknown = (frame | set(values)) - set(names)
        if unknown:
            raise InputError(f"unknown parameter name(s) {sorted(unknown)}; known: {names}")
        return cls(tuple(Param(n, values.get(n, 0.0), "frame" if n in frame else "global",
                               unit=units.get(n, "")) for n in names))

    def param(self, name: str) -> Param:
        """The :class:`Param` called ``name``."""
        return self.params[self.index(name)]

    def index(self, name: str) -> int:
        """Position of ``name`` in the full parameter vector."""
        try:
            return self._position[name]
        except KeyError:
            raise InputError(f"unknown parameter {name!r}; known: {list(self.names)}") from None

    def _replace(self, name: str, **changes) -> Layout:
        self.index(name)
        params = tuple(replace(p, **changes) if p.name == name else p for p in self.params)
        return Layout(params, self.n_frames)

    def fix(self, name: str, value: float | np.ndarray | None = None) -> Layout:
        """Fix ``name`` (at ``value``, default its current value)."""
        p = self.param(name)
        return self._replace(name, fixed=True, tie=None, prior=None,
                             value=p.value if value is None else value)

    def fix_many(self, values: Mapping[str, float]) -> Layout:
        """Fix several parameters at once."""
        out = self
        for k, v in values.items():
            out = out.fix(k, v)
        return out

    def free(self, name: str, value: float | None = None) -> Layout:
        """Make ``name`` free (optionally with a new initial value)."""
        p = self.param(name)
        return self._replace(name, fixed=False, tie=None,
                             value=p.value if value is None else value)

    def tie(self, name: str, tie: Tie | Mapping[str, float], offset: float = 0.0) -> Layout:
        """Tie ``name`` linearly: ``name = offset + sum(c * other)``."""
        if not isinstance(tie, Tie):
            tie = Tie(dict(tie), offset)
        return self._replace(name, tie=tie, fixed=False, prior=None)

    def with_prior(self, name: str, mean: float, sigma: float) -> Layout:
        """Attach a Gaussian prior to the free parameter ``name``."""
        return self._replace(name, prior=Prior(float(mean), float(sigma)))

    def with_values(self, values: Mapping[str, float | np.ndarray]) -> Layout:
        """New initial (or fixed) values."""
        out = self
        for k, v in values.items():
            out = out._replace(k, value=v)
        return out

    def with_scope(self, name: str, scope: Scope) -> Layout:
        """Change a parameter's scope (global or frame)."""
        return self._replace(name, scope=scope)

    # -- the affine map ---------------------------------------------------------------
    @property
    def n_full(self) -> int:
        return len(self.names)

    @property
    def n_free_global(self) -> int:
        return len(self.free_global)

    @property
    def n_free_frame(self) -> int:
        return len(self.free_frame)

    @property
    def free_names(self) -> tuple[str, ...]:
        """Free global names followed by free frame names."""
        return self.free_global + self.free_frame

    def initial_global(self) -> np.ndarray:
        """Initial values of the free global parameters."""
        return np.array([float(self.param(n).value) for n in self.free_global])

    def initial_frame(self, n_frames: int | None = None) -> np.ndarray:
        """Initial values of the free frame parameters, shape (n_frames, n_free_frame)."""
        k = n_frames or self.n_frames or 1
        cols = [np.broadcast_to(np.asarray(self.param(n).value, dtype=float), (k,))
                for n in self.free_frame]
        return np.stack(cols, axis=-1) if cols else np.zeros((k, 0))

    def full(self, g=None, f=None) -> np.ndarray:
        """Full parameter vector(s) from free values.

        Parameters
        ----------
        g : array_like, shape (..., n_free_global), optional
            Free global values (default: initial values).
        f : array_like, shape (..., n_frames, n_free_frame), optional
            Free frame values. Without frame parameters the result has shape
            ``(..., n_full)``; with them ``(..., n_frames, n_full)``.
        """
        g = self.initial_global() if g is None else np.asarray(g, dtype=float)
        out = g @ self.T_global.T
        if self.n_free_frame or np.ndim(self.offset) == 2:
            if f is None:
                f = self.initial_frame()
            f = np.asarray(f, dtype=float)
            out = out[..., None, :] + f @ self.T_frame.T
        return out + self.offset

    def split_jacobian(self, jac_full, out=None, scale: float = 1.0):
        """``(J_full @ T_global, J_full @ T_frame)`` for ``J_full`` of shape (..., m, n_full).

        ``T`` is mostly a selection (each free parameter is its own column) plus a few
        tie terms, so the product is computed as a gather plus one scaled addition per
        tie term instead of a dense matrix product (same values to rounding).

        Parameters
        ----------
        jac_full : array_like, shape (..., m, n_full)
        out : tuple of two ndarrays, optional
            Arrays (possibly views) of shapes (..., m, n_free_global) and
            (..., m, n_free_frame) to write the results into.
        scale : float
            Factor applied to both results (e.g. a whitening ``1 / sigma``).
        """
        jac_full = np.asarray(jac_full)
        og, of = (None, None) if out is None else out
        return (_apply_map(jac_full, self._plan_global, og, scale),
                _apply_map(jac_full, self._plan_frame, of, scale))

    @cached_property
    def _plan_global(self):
        return _map_plan(self.T_global)

    @cached_property
    def _plan_frame(self):
        return _map_plan(self.T_frame)

    def free_from_full(self, full) -> tuple[np.ndarray, np.ndarray]:
        """Free values that reproduce ``full`` (least squares; exact when consistent).

        Parameters
        ----------
        full : array_like, shape (n_full,) or (n_frames, n_full)
        """
        full = np.atleast_2d(np.asarray(full, dtype=float))
        glob = np.array([self.index(n) for n in self.free_global], dtype=int)
        frm = np.array([self.index(n) for n in self.free_frame], dtype=int)
        g = full[0, glob] if len(glob) else np.zeros(0)
        f = full[:, frm] if len(frm) else np.zeros((full.shape[0], 0))
        return g, f

    def priors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Priors on free global parameters: (indices into g, means, sigmas)."""
        idx, mean, sig = [], [], []
        for i, n in enumerate(self.free_global):
            pr = self.param(n).prior
            if pr is not None:
                idx.append(i)
                mean.append(pr.mean)
                sig.append(pr.sigma)
        return np.array(idx, dtype=int), np.array(mean), np.array(sig)

    def frame_priors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Priors on free frame parameters: (indices into f_k, means, sigmas)."""
        idx, mean, sig = [], [], []
        for i, n in enumerate(self.free_frame):
            pr = self.param(n).prior
            if pr is not None:
                idx.append(i)
                mean.append(pr.mean)
                sig.append(pr.sigma)
        return np.array(idx, dtype=int), np.array(mean), np.array(sig)

    def describe(self) -> list[str]:
        """One line per parameter: name, scope, status."""
        lines = []
        for p in self.params:
            if p.fixed:
                status = f"fixed at {np.asarray(p.value).tolist()}"
            elif p.tie is not None:
                terms = " + ".join(f"{c:g}*{n}" for n, c in p.tie.terms.items())
                status = f"tied = {terms}" + (f" + {p.tie.offset:g}" if p.tie.offset else "")
            else:
                status = "free" + (f", prior N({p.prior.mean:g}, {p.prior.sigma:g}^2)"
                                   if p.prior else "")
            lines.append(f"{p.name} [{p.scope}] {status}")
        return lines


def _map_plan(t: np.ndarray):
    """Sparse form of a free-to-full map ``T`` (n_full, n_free) for :func:`_apply_map`.

    Returns ``(rows, coef, extras)``: for free column ``j`` the full row ``rows[j]``
    with coefficient ``coef[j]`` (the parameter itself), and the remaining non-zeros
    as ``(row, column, coefficient)`` triples (the tie terms).
    """
    n_free = t.shape[1]
    rows = np.zeros(n_free, dtype=np.intp)
    coef = np.zeros(n_free)
    extras = []
    for j in range(n_free):
        nz = np.flatnonzero(t[:, j])
        if not len(nz):
            continue
        unit = [i for i in nz if t[i, j] == 1.0]
        first = unit[0] if unit else nz[0]
        rows[j], coef[j] = first, t[first, j]
        extras.extend((int(i), j, float(t[i, j])) for i in nz if i != first)
    unit = bool(np.all(coef == 1.0))
    runs = []  # (first free column, first full row, length) of consecutive selections
    for j in range(n_free):
        if runs and rows[j] == runs[-1][1] + runs[-1][2] and j == runs[-1][0] + runs[-1][2]:
            runs[-1][2] += 1
        else:
            runs.append([j, int(rows[j]), 1])
    return rows, coef, unit, tuple(extras), tuple(tuple(r) for r in runs)


def _apply_map(jac: np.ndarray, plan, out: np.ndarray | None = None,
               scale: float = 1.0) -> np.ndarray:
    """``scale * (jac @ T)`` from the plan of :func:`_map_plan` (into ``out`` if given)."""
    rows, coef, unit, extras, runs = plan
    if out is None:
        out = np.empty(jac.shape[:-1] + (len(rows),))
    if len(runs) <= 4:  # a few slice copies beat a gather
        for j, i, n in runs:
            if scale == 1.0:
                out[..., j:j + n] = jac[..., i:i + n]
            else:
                np.multiply(jac[..., i:i + n], scale, out=out[..., j:j + n])
    else:
        np.take(jac, rows, axis=-1, out=out, mode="clip")
        if scale != 1.0:
            out *= scale
    if not unit:
        out *= coef
    for i, j, c in extras:
        if c * scale == 1.0:
            out[..., j] += jac[..., i]
        else:
            out[..., j] += (c * scale) * jac[..., i]
    return out


def layout_for(names: Sequence[str], **kwargs) -> Layout:
    """Shorthand for :meth:`Layout.from_names`."""
    return Layout.from_names(names, **kwargs)
