"""Figures for designs of experiments (matplotlib, Agg backend; files only).

Each function takes result objects and an output path, writes the figure and returns
the path. Axes are labelled with factor names and units ("coded" or natural units as
given by the factor ranges).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from orchestrator.analysis import ScreeningResult, SurfaceFit, screening_from_fit  # noqa: E402
from orchestrator.desirability import Goal, Optimum, overall_desirability  # noqa: E402

__all__ = ["pareto", "desirability_contour", "response_curves", "predicted_vs_actual"]


def _save(fig: plt.Figure, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(p, dpi=120)
    plt.close(fig)
    return p


def _is_coded(f) -> bool:
    return f.low == -1.0 and f.high == 1.0


def _axis_label(f, scale: float = 1.0) -> str:
    if _is_coded(f):
        return f"{f.name} (coded)"
    return f"{f.name} (natural units" + (f", x{scale:.0e})" if scale != 1.0 else ")")


def _scale(f) -> float:
    """Power of ten to divide natural values by, so ticks carry no offset text (which
    would overlap the axis label)."""
    m = max(abs(f.low), abs(f.high))
    if m == 0 or 1e-2 <= m < 1e4:
        return 1.0
    return float(10.0 ** math.floor(math.log10(m)))


def pareto(result: ScreeningResult | SurfaceFit, path: str | Path, alpha: float = 0.05) -> Path:
    """Pareto chart of |standardised effects| (t values, or Lenth's for saturated
    designs), largest on top, with the two-sided critical value at ``alpha``."""
    res = result if isinstance(result, ScreeningResult) else screening_from_fit(result, alpha)
    items = sorted(res.standardized_effects.items(), key=lambda kv: abs(kv[1]))
    names = [k for k, _ in items]
    vals = np.array([abs(v) for _, v in items])
    colors = ["tab:orange" if v > 0 else "tab:blue" for _, v in items]
    fig, ax = plt.subplots(figsize=(7, 0.45 * len(names) + 1.8))
    ax.barh(range(len(names)), vals, color=colors)
    ax.set_yticks(range(len(names)), names)
    ax.axvline(res.t_critical, color="k", ls="--", lw=1)
    ax.text(res.t_critical, len(names) - 0.4, f" t crit = {res.t_critical:.3g} (alpha {alpha:g})",
            va="bottom", ha="left", fontsize=8)
    ax.set_xlabel("|standardised effect| (t value, dimensionless)" if res.method == "t"
                  else "|effect / Lenth PSE| (dimensionless)")
    ax.set_ylabel("term")
    ax.set_title(f"Pareto chart: {res.response}")
    from matplotlib.patches import Patch

    ax.legend(handles=[Patch(color="tab:orange", label="positive"), Patch(color="tab:blue", label="negative")],
              loc="lower right", fontsize=8)
    ax.set_ylim(-0.6, len(names) + 0.4)
    return _save(fig, path)


def desirability_contour(
    fits: Mapping[str, SurfaceFit],
    goals: Sequence[Goal],
    x: str,
    y: str,
    path: str | Path,
    hold: Mapping[str, float] | None = None,
    bounds_coded: Mapping[str, tuple[float, float]] | None = None,
    optimum: Optimum | None = None,
    n: int = 81,
) -> Path:
    """Overall desirability over factors ``x`` and ``y`` (axes in natural units), the
    other factors held at ``hold`` (coded; default 0, or the optimum if given)."""
    f0 = next(iter(fits.values()))
    names = [f.name for f in f0.factors]
    for v in (x, y):
        if v not in names:
            from orchestrator.errors import ConfigError

            raise ConfigError(f"contour: {v!r} is not a factor ({names})")
    held = {nm: 0.0 for nm in names}
    if optimum is not None:
        held.update(optimum.coded)
    held.update(hold or {})
    b = {nm: (-1.0, 1.0) for nm in names}
    if optimum is not None:
        b.update(optimum.bounds_coded)
    b.update(bounds_coded or {})
    i, j = names.index(x), names.index(y)
    gx = np.linspace(*b[x], n)
    gy = np.linspace(*b[y], n)
    X, Y = np.meshgrid(gx, gy)
    pts = np.tile([held[nm] for nm in names], (X.size, 1))
    pts[:, i] = X.ravel()
    pts[:, j] = Y.ravel()
    D = overall_desirability(fits, goals, pts).reshape(X.shape)
    fx, fy = f0.factors[i], f0.factors[j]
    sx, sy = _scale(fx), _scale(fy)
    NX, NY = fx.to_natural(X) / sx, fy.to_natural(Y) / sy
    fig, ax = plt.subplots(figsize=(6.4, 5))
    cs = ax.contourf(NX, NY, D, levels=np.linspace(0, 1, 11), cmap="viridis")
    ax.contour(NX, NY, D, levels=[0.5, 0.8, 0.95], colors="w", linewidths=0.7)
    fig.colorbar(cs, ax=ax, label="overall desirability D (0-1)")
    if optimum is not None:
        ax.plot(optimum.natural[x] / sx, optimum.natural[y] / sy, "r*", ms=12, label=f"optimum D={optimum.desirability:.3f}")
        ax.legend(loc="upper right", fontsize=8)
    others = [f"{nm}={held[nm]:.2g}" for nm in names if nm not in (x, y)]
    ax.set_title("Desirability" + (f" (coded: {', '.join(others)})" if others else ""), fontsize=9)
    ax.set_xlabel(_axis_label(fx, sx))
    ax.set_ylabel(_axis_label(fy, sy))
    return _save(fig, path)


def response_curves(fit: SurfaceFit, path: str | Path, hold: Mapping[str, float] | None = None,
                    bounds_coded: Mapping[str, tuple[float, float]] | None = None, n: int = 101) -> Path:
    """One panel per factor: the predicted response as that factor moves over its
    range (natural units on x), the others held at ``hold`` (coded, default 0)."""
    names = fit.names
    held = {nm: 0.0 for nm in names}
    held.update(hold or {})
    b = {nm: (-1.0, 1.0) for nm in names}
    b.update(bounds_coded or {})
    k = len(names)
    fig, axes = plt.subplots(1, k, figsize=(3.3 * k, 3.2), sharey=True, squeeze=False)
    for j, (ax, f) in enumerate(zip(axes[0], fit.factors)):
        c = np.linspace(*b[f.name], n)
        pts = np.tile([held[nm] for nm in names], (n, 1))
        pts[:, j] = c
        sc = _scale(f)
        ax.plot(f.to_natural(c) / sc, fit.predict(pts), color="tab:blue")
        ax.set_xlabel(_axis_label(f, sc), fontsize=9)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(f"predicted {fit.response} (response units)")
    fig.suptitle(f"One-factor response curves: {fit.response} (others at coded hold values)", fontsize=9)
    return _save(fig, path)


def predicted_vs_actual(fit: SurfaceFit, path: str | Path) -> Path:
    """Predicted against observed response with the 1:1 line."""
    y, yh = np.asarray(fit.y), fit.fitted
    lo, hi = float(min(y.min(), yh.min())), float(max(y.max(), yh.max()))
    pad = 0.05 * (hi - lo or 1.0)
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], "k--", lw=1, label="1:1")
    ax.scatter(y, yh, color="tab:red", zorder=3, label="runs")
    ax.set_xlim(lo - pad, hi + pad)
    ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlabel(f"actual {fit.response} (response units)")
    ax.set_ylabel(f"predicted {fit.response} (response units)")
    ax.set_title(f"{fit.response}: R2={fit.r2:.4f}", fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_aspect("equal")
    return _save(fig, path)


