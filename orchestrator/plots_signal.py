"""Figures of the receiver signal and its spectrum (matplotlib, Agg backend, PNG).

What a user looks at first: the received force with every picker's arrival and the
first-wave gate marked, and the first-wave (and whole-record) amplitude spectrum with the
dominant frequencies marked. Time in microseconds, force in the record's unit (N; mN when
small), frequency in kHz.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

if TYPE_CHECKING:  # pragma: no cover
    from orchestrator.indices import Indices
    from orchestrator.signals import ReceiverSignal

PICK_STYLE = {
    "threshold": ("tab:red", "-"),
    "peak_fraction": ("tab:orange", "--"),
    "aic": ("tab:purple", "-."),
    "first_extremum": ("tab:brown", ":"),
}


def _force_scale(s: np.ndarray) -> tuple[float, str]:
    peak = float(np.max(np.abs(s))) if s.size else 0.0
    if 0 < peak < 1e-3:
        return 1e6, "uN"
    if 0 < peak < 1.0:
        return 1e3, "mN"
    return 1.0, "N"


def _fmt(x: float, unit: str, scale: float = 1.0, digits: int = 4) -> str:
    return f"{x * scale:.{digits}g} {unit}" if x is not None and math.isfinite(x) else "n/a"


def signal_axes(ax: plt.Axes, signal: ReceiverSignal, ind: Indices) -> None:
    """Draw the received signal, picks and gate on ``ax``."""
    t_us = np.asarray(signal.time) * 1e6
    scale, unit = _force_scale(np.asarray(signal.force))
    ax.plot(t_us, np.asarray(signal.force) * scale, color="black", lw=0.9, label="receiver force")
    if ind.gate is not None:
        g = ind.gate
        ax.axvspan(g.start * 1e6, g.end * 1e6, color="tab:green", alpha=0.15,
                   label=f"first-wave gate ({g.samples} samples)")
    for name, pick in ind.pickers.items():
        if not math.isfinite(pick.arrival_time):
            continue
        color, ls = PICK_STYLE.get(name, ("gray", "-"))
        chosen = " (selected)" if name == ind.picker else ""
        ax.axvline(pick.arrival_time * 1e6, color=color, ls=ls, lw=2.0 if chosen else 1.2,
                   label=f"{name}: {pick.arrival_time * 1e6:.2f} us, {_fmt(pick.velocity, 'm/s')}{chosen}")
    ax.axvline(0.0, color="gray", lw=0.8)
    ax.axhline(0.0, color="gray", lw=0.5)
    ax.set_xlabel("time since excitation start (us)")
    ax.set_ylabel(f"receiver force, excited - reference ({unit})")
    ax.set_title(f"Received signal: velocity {_fmt(ind.velocity, 'm/s')} ({ind.picker}),"
                 f" dominant frequency {_fmt(ind.dominant_frequency, 'kHz', 1e-3)}")
    ax.legend(loc="upper right", fontsize="small")
    ax.grid(alpha=0.3)


def spectrum_axes(ax: plt.Axes, ind: Indices) -> None:
    """Draw the first-wave and whole-record spectra and their dominant frequencies."""
    f_k = np.asarray(ind.spectrum_frequency) * 1e-3
    first = np.asarray(ind.spectrum_amplitude)
    whole = np.asarray(ind.whole_spectrum_amplitude)
    norm_f = first.max() if first.size and first.max() > 0 else 1.0
    norm_w = whole.max() if whole.size and whole.max() > 0 else 1.0
    ax.plot(f_k, first / norm_f, color="tab:blue", lw=1.5, label="first wave (gated)")
    ax.plot(f_k, whole / norm_w, color="gray", lw=1.0, ls="--", label="whole record (t >= 0)")
    if math.isfinite(ind.dominant_frequency):
        ax.axvline(ind.dominant_frequency * 1e-3, color="tab:blue", lw=1.2,
                   label=f"dominant {ind.dominant_frequency * 1e-3:.2f} kHz")
    if math.isfinite(ind.whole_record_frequency):
        ax.axvline(ind.whole_record_frequency * 1e-3, color="gray", lw=1.0, ls=":",
                   label=f"whole record {ind.whole_record_frequency * 1e-3:.2f} kHz")
    ax.axvline(ind.drive_frequency * 1e-3, color="tab:red", lw=0.8, ls="-.",
               label=f"drive {ind.drive_frequency * 1e-3:.3g} kHz")
    ax.set_xlim(0, min(f_k[-1] if f_k.size else 1.0, 3 * ind.drive_frequency * 1e-3))
    ax.set_xlabel("frequency (kHz)")
    ax.set_ylabel("amplitude spectrum (normalised to its maximum)")
    ax.set_title("Amplitude spectrum (Tukey-tapered, zero-padded)")
    ax.legend(loc="upper right", fontsize="small")
    ax.grid(alpha=0.3)


def indices_figure(signal: ReceiverSignal, ind: Indices, title: str | None = None) -> Figure:
    """Signal (top) and spectrum (bottom) in one figure; flags in the footer."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 9), constrained_layout=True)
    signal_axes(ax1, signal, ind)
    spectrum_axes(ax2, ind)
    footer = "flags: " + (", ".join(ind.flags) if ind.flags else "none")
    fig.suptitle(title or "asdem indices", fontsize="large")
    fig.text(0.01, 0.002, footer, fontsize="small", color="tab:red" if ind.flags else "black")
    return fig


def save_indices_plot(signal: ReceiverSignal, ind: Indices, path: str | Path,
                      title: str | None = None) -> Path:
    """Write the figure of :func:`indices_figure` as a PNG; returns the path."""
    path = Path(path)
    fig = indices_figure(signal, ind, title)
    try:
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)
    return path
