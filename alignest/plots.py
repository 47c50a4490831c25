"""Figures of a Monte Carlo run: sample standard deviation against frame, with predictions.

One figure per ``[[output.figure]]`` of the scenario (or, without any, one per
``[output]`` quantity with every method): the Monte Carlo sample standard
deviation of each method's estimate (markers) and the analytic prediction
(lines), against the frame number, written as PNG and PDF. Quantities that are
angles at the centre of the field (``theta_i``, ``a00``, ``b00`` and their sums)
are shown in degrees (1 focal-plane unit = 1 rad there); other coefficients in
their unit from ``summary.json`` (focal-plane units; px, px^-2... for JunoCam).
The Shuster & Lopes scenario reproduces the paper's Figures 1-5.

A figure with ``view = "bias"`` (kinds that report their truth, ``summary.json``
``"truth"``) shows instead the bias, mean minus truth, with error bars of its
standard error (Monte Carlo std / sqrt(experiments)), and the predicted standard
deviation of one estimate as a dotted band for scale.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["figure_specs", "write_figures", "display_scale"]

_GREEK = {"theta1": r"$\theta_1$", "theta2": r"$\theta_2$", "theta3": r"$\theta_3$"}
_STYLES = ["--", "-.", "-", ":", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 1))]
_MARKERS = ["o", "s", "^", "D", "v", "P"]


def figure_specs(scenario):
    """The scenario's figures (explicit, or one per ``[output]`` quantity)."""
    from .simulation.scenario import FigureSpec

    if scenario.output.figures:
        return list(scenario.output.figures)
    return [FigureSpec(f"figure{i}_{_slug(q)}", (q,), (), f"Estimation of {q}")
            for i, q in enumerate(scenario.output.quantities, 1)]


def _slug(q: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in q).strip("_")


def _label(q: str) -> str:
    from .simulation.scenario import parse_quantity

    out = []
    for i, (n, c) in enumerate(parse_quantity(q).items()):
        name = _GREEK.get(n, f"${n[0]}_{{{n[1:]}}}$" if n[0] in "ab" and n[1:].isdigit() else n)
        coef = "" if abs(abs(c) - 1.0) < 1e-12 else f"{abs(c):g}"
        sign = ("-" if c < 0 else "") if i == 0 else (" - " if c < 0 else " + ")
        out.append(f"{sign}{coef}{name}")
    return "".join(out)


def display_scale(quantities, units: dict | None = None) -> tuple[float, str]:
    """Scale and unit label for a figure's quantities (``units``: summary.json's)."""
    from .simulation.scenario import parse_quantity

    angle = all(n.startswith("theta") or n in ("a00", "b00")
                for q in quantities for n in parse_quantity(q))
    if angle:
        return float(np.degrees(1.0)), "deg"
    if units:
        found = {units.get(q) for q in quantities}
        if len(found) == 1 and None not in found:
            return 1.0, found.pop()
        return 1.0, "parameter units"
    return 1.0, "focal-plane units"


def write_figures(summary: dict, scenario, out: str | Path) -> list[str]:
    """Write every figure of ``scenario`` from ``summary`` into ``out``.

    Returns
    -------
    list of str
        The files written.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    out = Path(out)
    frames = np.arange(1, summary["frames"] + 1)
    written = []
    for spec in figure_specs(scenario):
        methods = list(spec.methods) or list(summary["methods"])
        scale, unit = display_scale(spec.quantities, summary.get("units"))
        if getattr(spec, "view", "std") == "bias":
            written += _bias_figure(plt, spec, methods, summary, scale, unit, frames, out)
            continue
        fig, ax = plt.subplots(figsize=(7.0, 4.6), constrained_layout=True)
        series = [(m, q) for m in methods for q in spec.quantities]
        for i, (m, q) in enumerate(series):
            res = summary["methods"][m]
            std = np.asarray(res["std"][q]) * scale
            pred = np.asarray(res["predicted_std"][q]) * scale
            name = m if len(spec.quantities) == 1 else (
                _label(q) if len(methods) == 1 else f"{m}, {_label(q)}")
            color = f"C{i % 10}"
            ax.plot(frames, pred, linestyle=_STYLES[i % len(_STYLES)], color=color, lw=1.6,
                    label=f"{name}: predicted")
            ax.plot(frames, std, linestyle="none", marker=_MARKERS[i % len(_MARKERS)],
                    color=color, ms=5, label=f"{name}: Monte Carlo")
        what = _label(spec.quantities[0]) if len(spec.quantities) == 1 else "estimate"
        ax.set_xlabel("frame")
        ax.set_ylabel(f"standard deviation of {what} [{unit}]")
        ax.set_xlim(0.5, frames[-1] + 0.5)
        ax.set_ylim(bottom=0.0)
        ax.set_xticks(frames if len(frames) <= 20 else None)
        ax.grid(True, alpha=0.3)
        title = spec.title or f"Estimation of {', '.join(map(_label, spec.quantities))}"
        ax.set_title(f"{title}\n{summary['experiments']} experiments, "
                     f"{summary['scenario']}",
                     fontsize=10)
        ax.legend(fontsize=8, ncol=2 if len(series) > 2 else 1, loc="best", framealpha=0.9)
        _save(fig, out, spec.file, written)
        plt.close(fig)
    return written


def _save(fig, out: Path, name: str, written: list) -> None:
    """``NAME.png`` and ``NAME.pdf``, each written atomically (:mod:`alignest.files`)."""
    from .files import atomic_path

    for ext in ("png", "pdf"):
        path = out / f"{name}.{ext}"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=150 if ext == "png" else None, format=ext)
        written.append(path.name)


def _bias_figure(plt, spec, methods, summary, scale, unit, frames, out) -> list[str]:
    """Mean minus truth against frame (standard-error bars), predicted std band."""
    truth = summary.get("truth")
    if truth is None:
        raise ValueError("a bias figure needs summary['truth']")
    n = summary["experiments"]
    fig, ax = plt.subplots(figsize=(7.0, 4.6), constrained_layout=True)
    series = [(m, q) for m in methods for q in spec.quantities]
    width = 0.6 / max(len(series), 1)
    for i, (m, q) in enumerate(series):
        res = summary["methods"][m]
        bias = (np.asarray(res["mean"][q]) - truth[q]) * scale
        se = np.asarray(res["std"][q]) * scale / np.sqrt(n)
        pred = np.asarray(res["predicted_std"][q]) * scale
        name = m if len(spec.quantities) == 1 else (
            _label(q) if len(methods) == 1 else f"{m}, {_label(q)}")
        color = f"C{i % 10}"
        x = frames + (i - (len(series) - 1) / 2) * width
        ax.errorbar(x, bias, yerr=se, linestyle="none", marker=_MARKERS[i % len(_MARKERS)],
                    color=color, ms=5, capsize=3, label=f"{name}: mean - truth (+- std error)")
        ax.plot(frames, pred, linestyle=":", color=color, lw=1.2,
                label=f"{name}: +- predicted std of one estimate")
        ax.plot(frames, -pred, linestyle=":", color=color, lw=1.2)
    ax.axhline(0.0, color="0.5", lw=0.8)
    what = _label(spec.quantities[0]) if len(spec.quantities) == 1 else "estimate"
    ax.set_xlabel("frame")
    ax.set_ylabel(f"bias of {what} [{unit}]")
    ax.set_xlim(0.5, frames[-1] + 0.5)
    ax.set_xticks(frames if len(frames) <= 20 else None)
    ax.grid(True, alpha=0.3)
    title = spec.title or f"Bias of {', '.join(map(_label, spec.quantities))}"
    ax.set_title(f"{title}\n{n} experiments, {summary['scenario']}", fontsize=10)
    ax.legend(fontsize=7, loc="best", framealpha=0.9)
    written: list[str] = []
    _save(fig, out, spec.file, written)
    plt.close(fig)
    return written
