"""Figures of the calibration report, drawn from stored JSON (matplotlib, Agg, PNG).

Unlike :mod:`orchestrator.plots_doe` and :mod:`orchestrator.plots_signal`, which take
result objects, these take what the campaign store holds (the indices JSON with its
``signal_preview``, the screening JSON) or refitted surfaces, and label every axis with
the factor's readable name and unit (``shear modulus G (GPa)``). Colours are fixed per
meaning across all figures (see :data:`COLORS`). Each function writes one PNG and returns
its path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path
from typing import Any, Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from orchestrator.bands import consistent_mask  # noqa: E402
from orchestrator.desirability import overall_desirability  # noqa: E402
from orchestrator.plots_signal import PICK_STYLE, _force_scale  # noqa: E402

#: one colour per meaning, used by every report figure
COLORS = {
    "signal": "black",
    "gate": "tab:green",
    "first_wave": "tab:blue",
    "whole_record": "gray",
    "drive": "tab:red",
    "positive": "tab:orange",
    "negative": "tab:blue",
    "runs": "tab:blue",
    "predicted": "tab:blue",
    "simulated": "tab:orange",
    "measured": "tab:green",
    "optimum": "red",
    "target": "tab:green",
}

DPI = 110


@dataclass(frozen=True)
class Axis:
    """How a quantity is shown: readable name, display unit and the factor that turns
    SI values into display values (``display = si * scale``)."""

    name: str
    unit: str
    scale: float = 1.0

    @property
    def label(self) -> str:
        return f"{self.name} ({self.unit})" if self.unit else f"{self.name} (-)"


def _save(fig: plt.Figure, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=DPI)
    plt.close(fig)
    return p


def _side_legend(ax: plt.Axes) -> None:
    """The legend right of the axes, if anything on them is labelled (a signal with no
    picks and no stored preview has nothing to name, and matplotlib warns on an empty one)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)


def _finite(x: Any) -> bool:
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


# --- signals ------------------------------------------------------------------------------


def signal_figure(preview: Mapping[str, Sequence[float]] | None, indices: Mapping[str, Any], path: str | Path,
                  title: str) -> Path:
    """Received force with every picker's arrival and the first-wave gate (top), and the
    first-wave / whole-record spectra with the dominant frequency (bottom), from the
    stored indices JSON. ``preview``: {time (s), force (N)}; None draws the spectrum only
    with a note that the signal is not stored."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 7.5), constrained_layout=True)
    if preview and len(preview.get("time", [])):
        t_us = np.asarray(preview["time"], dtype=float) * 1e6
        force = np.asarray(preview["force"], dtype=float)
        scale, unit = _force_scale(force)
        ax1.plot(t_us, force * scale, color=COLORS["signal"], lw=0.9, label="receiver force")
        ax1.set_ylabel(f"receiver force, excited - reference ({unit})")
    else:
        ax1.text(0.5, 0.5, "received signal not stored for this case", ha="center", va="center",
                 transform=ax1.transAxes, color="tab:red")
        ax1.set_ylabel("receiver force (N)")
    gate = indices.get("gate") or None
    if gate and _finite(gate.get("start")) and _finite(gate.get("end")):
        ax1.axvspan(gate["start"] * 1e6, gate["end"] * 1e6, color=COLORS["gate"], alpha=0.15,
                    label=f"first-wave gate ({gate.get('samples', '?')} samples)")
    chosen = indices.get("picker")
    for name, pick in (indices.get("pickers") or {}).items():
        at = pick.get("arrival_time")
        if not _finite(at):
            continue
        color, ls = PICK_STYLE.get(name, ("gray", "-"))
        v = pick.get("velocity")
        vtxt = f"{v:.4g} m/s" if _finite(v) else "n/a"
        sel = " (selected)" if name == chosen else ""
        ax1.axvline(at * 1e6, color=color, ls=ls, lw=2.0 if sel else 1.1,
                    label=f"{name}: {at * 1e6:.2f} us, {vtxt}{sel}")
    ax1.axvline(0.0, color="gray", lw=0.8)
    ax1.axhline(0.0, color="gray", lw=0.5)
    ax1.set_xlabel("time since excitation start (us)")
    v, f = indices.get("velocity"), indices.get("dominant_frequency")
    ax1.set_title(f"Received signal: velocity {v:.4g} m/s" if _finite(v) else "Received signal: no velocity",
                  fontsize=10)
    _side_legend(ax1)
    ax1.grid(alpha=0.3)

    spec = indices.get("spectrum") or {}
    fk = np.asarray(spec.get("frequency") or [], dtype=float) * 1e-3
    first = np.asarray(spec.get("first_wave") or [], dtype=float)
    whole = np.asarray(spec.get("whole_record") or [], dtype=float)
    if fk.size:
        ax2.plot(fk, first / (first.max() or 1.0), color=COLORS["first_wave"], lw=1.5, label="first wave (gated)")
        ax2.plot(fk, whole / (whole.max() or 1.0), color=COLORS["whole_record"], lw=1.0, ls="--",
                 label="whole record")
    if _finite(f):
        ax2.axvline(f * 1e-3, color=COLORS["first_wave"], lw=1.2, label=f"dominant {f * 1e-3:.2f} kHz")
    wf = indices.get("whole_record_frequency")
    if _finite(wf):
        ax2.axvline(wf * 1e-3, color=COLORS["whole_record"], lw=1.0, ls=":", label=f"whole record {wf * 1e-3:.2f} kHz")
    drive = indices.get("drive_frequency")
    if _finite(drive):
        ax2.axvline(drive * 1e-3, color=COLORS["drive"], lw=0.8, ls="-.", label=f"drive {drive * 1e-3:.3g} kHz")
        ax2.set_xlim(0, min(fk[-1] if fk.size else 3 * drive * 1e-3, 3 * drive * 1e-3))
    ax2.set_xlabel("frequency (kHz)")
    ax2.set_ylabel("amplitude (normalised to max, -)")
    ax2.set_title(f"Spectrum: dominant frequency {f * 1e-3:.3g} kHz" if _finite(f) else "Spectrum", fontsize=10)
    _side_legend(ax2)
    ax2.grid(alpha=0.3)
    flags = indices.get("flags") or []
    fig.suptitle(title + ("   [flags: " + ", ".join(flags) + "]" if flags else ""), fontsize=11,
                 color="tab:red" if flags else "black")
    return _save(fig, path)


def seeds_figure(indices_by_seed: Mapping[int, Mapping[str, Any]], path: str | Path, title: str) -> Path:
    """The received signal of every packing seed overlaid (top, each with its selected
    arrival marked) and their first-wave spectra (bottom), from the stored indices JSON
    (``signal_preview``, ``spectrum``): how far one realisation of the soil is from the
    next."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 7.5), constrained_layout=True)
    cmap = plt.get_cmap("viridis", max(len(indices_by_seed), 2))
    forces = [np.asarray((ind.get("signal_preview") or {}).get("force") or [], dtype=float)
              for ind in indices_by_seed.values()]
    scale, unit = _force_scale(np.concatenate(forces) if forces else np.zeros(0))
    for k, (seed, ind) in enumerate(sorted(indices_by_seed.items())):
        color = cmap(k)
        preview = ind.get("signal_preview") or {}
        if preview.get("time"):
            ax1.plot(np.asarray(preview["time"], dtype=float) * 1e6, np.asarray(preview["force"], dtype=float) * scale,
                     color=color, lw=0.8, label=f"seed {seed}")
        if _finite(ind.get("arrival_time")):
            ax1.axvline(ind["arrival_time"] * 1e6, color=color, lw=0.8, ls=":")
        spec = ind.get("spectrum") or {}
        fk = np.asarray(spec.get("frequency") or [], dtype=float) * 1e-3
        first = np.asarray(spec.get("first_wave") or [], dtype=float)
        if fk.size:
            ax2.plot(fk, first / (first.max() or 1.0), color=color, lw=1.0,
                     label=f"seed {seed}: {ind['dominant_frequency'] * 1e-3:.3g} kHz"
                     if _finite(ind.get("dominant_frequency")) else f"seed {seed}")
        drive = ind.get("drive_frequency")
    ax1.axvline(0.0, color="gray", lw=0.8)
    ax1.axhline(0.0, color="gray", lw=0.5)
    ax1.set_xlabel("time since excitation start (us)  (dotted: each seed's selected arrival)")
    ax1.set_ylabel(f"receiver force, excited - reference ({unit})")
    _side_legend(ax1)
    ax1.grid(alpha=0.3)
    if indices_by_seed and _finite(drive):
        ax2.set_xlim(0, 3 * drive * 1e-3)
    ax2.set_xlabel("frequency (kHz)")
    ax2.set_ylabel("first-wave amplitude (normalised to max, -)")
    _side_legend(ax2)
    ax2.grid(alpha=0.3)
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)


# --- screening ----------------------------------------------------------------------------


def pareto_figure(screen: Mapping[str, Any], labels: Mapping[str, str], response: Axis, path: str | Path) -> Path:
    """Pareto chart of |standardised effects| from a stored screening ANOVA JSON, largest
    on top, with the critical value."""
    std = {k: v for k, v in (screen.get("standardized_effects") or {}).items() if _finite(v)}
    items = sorted(std.items(), key=lambda kv: abs(kv[1]))
    names = [labels.get(k, k) for k, _ in items]
    vals = [abs(v) for _, v in items]
    colors = [COLORS["positive"] if v > 0 else COLORS["negative"] for _, v in items]
    fig, ax = plt.subplots(figsize=(7.5, 0.45 * len(names) + 2.0), constrained_layout=True)
    ax.barh(range(len(names)), vals, color=colors)
    ax.set_yticks(range(len(names)), names)
    tc = screen.get("t_critical")
    handles = [Patch(color=COLORS["positive"], label="positive effect"),
               Patch(color=COLORS["negative"], label="negative effect")]
    if _finite(tc):
        line = ax.axvline(tc, color="k", ls="--", lw=1, label=f"critical value {tc:.3g}")
        handles.append(line)
    test = screen.get("effect_test", "t")
    ax.set_xlabel("|standardised effect| (t value, -)" if test == "t" else "|effect / Lenth PSE| (-)")
    ax.set_title(f"Pareto chart of standardised effects: {response.name}", fontsize=10)
    ax.legend(handles=handles, loc="lower right", fontsize=8)
    ax.grid(axis="x", alpha=0.3)
    return _save(fig, path)


# --- response surface ---------------------------------------------------------------------


def predicted_vs_actual_figure(actual: Sequence[float], predicted: Sequence[float], response: Axis,
                               path: str | Path, r2: float | None = None) -> Path:
    y = np.asarray(actual, dtype=float) * response.scale
    yh = np.asarray(predicted, dtype=float) * response.scale
    lo, hi = float(min(y.min(), yh.min())), float(max(y.max(), yh.max()))
    pad = 0.05 * (hi - lo or 1.0)
    fig, ax = plt.subplots(figsize=(5.2, 5), constrained_layout=True)
    ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], "k--", lw=1, label="1:1")
    ax.scatter(y, yh, color=COLORS["runs"], zorder=3, label="design runs")
    ax.set_xlim(lo - pad, hi + pad)
    ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlabel(f"simulated {response.label}")
    ax.set_ylabel(f"predicted {response.label}")
    ax.set_title(f"Predicted vs actual: {response.name}" + (f" (R2 = {r2:.4f})" if _finite(r2) else ""), fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def response_curves_figure(fit, axes_of: Mapping[str, Axis], response: Axis, hold: Mapping[str, float],
                           bounds: Mapping[str, Sequence[float]], path: str | Path, target: float | None = None,
                           n: int = 101) -> Path:
    """One panel per factor: the fitted response over that factor's (coded) bounds, in
    natural units, the other factors held at ``hold`` (coded)."""
    names = fit.names
    k = len(names)
    fig, axs = plt.subplots(1, k, figsize=(3.6 * k, 3.6), sharey=True, squeeze=False, constrained_layout=True)
    for j, (ax, f) in enumerate(zip(axs[0], fit.factors)):
        c = np.linspace(*bounds.get(f.name, (-1.0, 1.0)), n)
        pts = np.tile([hold.get(nm, 0.0) for nm in names], (n, 1))
        pts[:, j] = c
        a = axes_of[f.name]
        ax.plot(np.asarray(f.to_natural(c)) * a.scale, fit.predict(pts) * response.scale,
                color=COLORS["predicted"], label="fitted")
        if target is not None:
            ax.axhline(target * response.scale, color=COLORS["target"], ls="--", lw=1, label="measured target")
        h = hold.get(f.name)
        if h is not None:
            ax.axvline(float(f.to_natural(h)) * a.scale, color=COLORS["optimum"], ls=":", lw=1, label="optimum")
        ax.set_xlabel(a.label, fontsize=9)
        ax.grid(alpha=0.3)
    axs[0][0].set_ylabel(f"predicted {response.label}", fontsize=9)
    handles, labels_ = axs[0][-1].get_legend_handles_labels()
    fig.legend(handles, labels_, loc="outside right upper", fontsize=8)
    fig.suptitle(f"One-factor curves: {response.name} (other factors at the combined optimum)", fontsize=10)
    return _save(fig, path)


def desirability_maps_figure(fits: Mapping[str, Any], goals: Sequence[Any], axes_of: Mapping[str, Axis],
                             hold: Mapping[str, float], bounds: Mapping[str, Sequence[float]],
                             optimum_natural: Mapping[str, float] | None, title: str, path: str | Path,
                             n: int = 61, band: Mapping[str, Any] | None = None) -> Path:
    """Overall desirability over every pair of factors (one panel each), the remaining
    factor(s) held at ``hold`` (coded, the optimum); the optimum starred. ``band``
    (``targets``, ``sd``, ``per_point``): each target's line (predicted = target, dashed)
    and the points consistent with every target's band (hatched, red outline)."""
    f0 = next(iter(fits.values()))
    names = f0.names
    pairs = list(combinations(range(len(names)), 2))
    fig, axs = plt.subplots(1, len(pairs), figsize=(4.6 * len(pairs) + 0.8, 4.3), squeeze=False,
                            constrained_layout=True)
    cs = None
    for ax, (i, j) in zip(axs[0], pairs):
        x, y = names[i], names[j]
        gx = np.linspace(*bounds.get(x, (-1.0, 1.0)), n)
        gy = np.linspace(*bounds.get(y, (-1.0, 1.0)), n)
        X, Y = np.meshgrid(gx, gy)
        pts = np.tile([hold.get(nm, 0.0) for nm in names], (X.size, 1))
        pts[:, i] = X.ravel()
        pts[:, j] = Y.ravel()
        D = overall_desirability(fits, goals, pts).reshape(X.shape)
        ax_x, ax_y = axes_of[x], axes_of[y]
        NX = np.asarray(f0.factors[i].to_natural(X)) * ax_x.scale
        NY = np.asarray(f0.factors[j].to_natural(Y)) * ax_y.scale
        cs = ax.contourf(NX, NY, D, levels=np.linspace(0, 1, 11), cmap="viridis", vmin=0, vmax=1)
        ax.contour(NX, NY, D, levels=[0.5, 0.8, 0.95], colors="w", linewidths=0.7)
        if band is not None:
            for r, t in band["targets"].items():
                if r in fits:
                    yhat = fits[r].predict(pts).reshape(X.shape)
                    if yhat.min() < t < yhat.max():
                        ax.contour(NX, NY, yhat, levels=[t], colors="k", linestyles="--", linewidths=0.8)
            mask, _ = consistent_mask(fits, pts, {r: t for r, t in band["targets"].items() if r in fits},
                                      band.get("sd") or {}, band.get("per_point", 1))
            inside = mask.reshape(X.shape).astype(float)
            if inside.any():
                ax.contourf(NX, NY, inside, levels=[0.5, 1.5], colors="none", hatches=["////"])
                ax.contour(NX, NY, inside, levels=[0.5], colors=COLORS["optimum"], linewidths=1.2)
        if optimum_natural is not None:
            ax.plot(optimum_natural[x] * ax_x.scale, optimum_natural[y] * ax_y.scale, "*",
                    color=COLORS["optimum"], ms=13, mec="k", clip_on=False, zorder=5)
        others = [nm for nm in names if nm not in (x, y)]
        ax.set_title("held at optimum: " + ", ".join(
            f"{axes_of[o].name} = {float(f0.factors[names.index(o)].to_natural(hold.get(o, 0.0))) * axes_of[o].scale:.4g}"
            f" {axes_of[o].unit}" for o in others) if others else "", fontsize=8)
        ax.set_xlabel(ax_x.label, fontsize=9)
        ax.set_ylabel(ax_y.label, fontsize=9)
    if cs is not None:
        fig.colorbar(cs, ax=list(axs[0]), label="overall desirability D (-)", shrink=0.9)
    fig.suptitle(title + ("; red star = optimum" if optimum_natural is not None else "")
                 + ("; dashed: predicted = target; hatched: within every target's band" if band is not None else ""),
                 fontsize=10)
    return _save(fig, path)


# --- verification -------------------------------------------------------------------------


def _optimum_tick(label: str) -> str:
    """An optimum's label as a two-line tick: "all" (, round k) reads "both"."""
    if label == "all" or label.startswith("all,"):
        label = "both" + label[len("all"):]
    return label.replace(" alone", "\nalone").replace(", round", "\nround")


def verification_figure(rows: Sequence[Mapping[str, Any]], responses: Mapping[str, Axis], path: str | Path) -> Path:
    """Per response, grouped bars of predicted / simulated / measured for each optimum."""
    resp = [r for r in responses if any(row["response"] == r for row in rows)]
    fig, axs = plt.subplots(1, len(resp), figsize=(5.2 * len(resp), 4.2), squeeze=False, constrained_layout=True)
    for ax, r in zip(axs[0], resp):
        a = responses[r]
        sub = [row for row in rows if row["response"] == r]
        labels = [row["optimum"] for row in sub]
        x = np.arange(len(sub))
        w = 0.27
        for k, key in enumerate(("predicted", "simulated", "measured")):
            vals = [(row[key] if _finite(row.get(key)) else np.nan) * a.scale for row in sub]
            err = None
            if key == "simulated":
                # the 95 % CI of the mean of the verification runs (none for one run)
                lo = [v - row["ci_low"] * a.scale if _finite(row.get("ci_low")) else 0.0 for v, row in zip(vals, sub)]
                hi = [row["ci_high"] * a.scale - v if _finite(row.get("ci_high")) else 0.0 for v, row in zip(vals, sub)]
                err = np.array([lo, hi])
            ax.bar(x + (k - 1) * w, vals, w, color=COLORS[key], label=key + (" (95 % CI)" if err is not None else ""),
                   yerr=err, capsize=3 if err is not None else 0)
        for xi, row in zip(x, sub):
            e = row.get("error_pct")
            if _finite(e) and _finite(row.get("simulated")):
                ax.text(xi, row["simulated"] * a.scale, f"{e:.1f} %", ha="center", va="bottom", fontsize=8)
        ax.set_xticks(x, [_optimum_tick(lb) for lb in labels], fontsize=8)
        ax.set_ylabel(a.label)
        ax.set_xlabel("optimised for")
        ax.set_title(f"{a.name} (numbers: error of simulated vs measured)", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
        ax.margins(y=0.12)
    handles, labels_ = axs[0][0].get_legend_handles_labels()
    fig.legend(handles, labels_, loc="outside right upper", fontsize=8)
    return _save(fig, path)
