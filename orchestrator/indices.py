"""The two acoustic indices from a receiver signal: wave velocity and dominant frequency.

Pure functions: arrays in, values out (no files, no clock). SI units throughout (s, Hz,
m, m/s, N). Time 0 is the start of the excitation. The signal comes from
:func:`orchestrator.signals.receiver_signal` (excited - reference, baseline removed).

Definitions (full discussion in ``docs/indices.md``):

- **First wave.** ``A_max`` = largest ``|force|`` after t = 0. The first wave is the
  first lobe (run of samples of one sign) that reaches ``detect_fraction * A_max`` and
  ``threshold_k * noise``; its extremum is the *first peak*, time ``t1``, amplitude
  ``A1``, polarity ``p``. No such lobe: flag ``no_arrival``.
- **Pickers** (all computed, one selected by ``picker``):

  - ``threshold``: first sample after t = 0 where ``|force| >= max(threshold_k * noise,
    threshold_floor * A1)``, linearly interpolated. The floor matters because a
    referenced DEM record has pre-trigger noise exactly 0.
  - ``peak_fraction``: walking back from the first peak, where ``p * force`` last rose
    through ``peak_fraction * A1`` (start of the first peak's rising flank).
  - ``aic``: Maeda's AIC, ``AIC(k) = k log var(x[:k]) + (N-k-1) log var(x[k:])``,
    minimised on the window from ``aic_window`` drive periods before the threshold pick
    to the first peak; both variances get ``(1e-3 * A1)**2`` added so a window that
    starts with exact zeros is well posed.
  - ``first_extremum``: the first peak's time (parabolic refinement). Not an onset: it
    is later than the onset by about a quarter period of the received wave.

- **Velocity** of a picker: ``path_length / arrival``.
- **Gate** for the first-wave spectrum: from the selected pick (for
  ``first_extremum``, from the ``peak_fraction`` pick, since a gate must start at an
  onset) to the end of the ``gate``'s wave: by default (``two_cycles``) the second full
  cycle after the first peak. A cycle: the next zero crossing, then (after the signal
  has passed ``-p * threshold level``, a hysteresis that ignores noise wiggles;
  ``cycle_hysteresis x A_max`` when that is higher, which also ignores a notch in a
  lobe) the next zero crossing. Other gates: ``GATES``. Tukey taper (``tukey_alpha``),
  zero-padded to the smallest FFT-friendly length ``>= max(n, 1 / (dt *
  frequency_resolution))``, i.e. bins at most ``frequency_resolution`` apart.
- **Dominant frequency**: the maximum of the amplitude spectrum within
  ``[spectrum_min_ratio, spectrum_max_ratio] x drive frequency``, refined by parabolic
  interpolation through the peak bin and its neighbours. The whole-record frequency is
  the same on every sample with t >= 0.

Settings (the ``"indices"`` object of ``case.json``; any missing key takes its default,
an unknown key is a :class:`~orchestrator.errors.ConfigError`):

=====================  ==============  ================================================
name                   default         meaning
=====================  ==============  ================================================
picker                 ``"threshold"`` which picker gives ``arrival_time``/``velocity``
threshold_k            5.0             threshold = k x pre-trigger RMS noise ...
threshold_floor        0.002           ... but at least this fraction of A_max
threshold_basis        ``"record_max"`` ... or of A1 (``"first_wave"``)
peak_fraction          0.1             fraction of A1 for the ``peak_fraction`` picker
detect_fraction        0.1             first wave must reach this fraction of A_max
                                       (above the precursor lobes: docs/indices.md)
aic_window             1.0             AIC window starts this many drive periods
                                       before the threshold pick
tukey_alpha            0.25            Tukey taper parameter of the gate (0 = box)
frequency_resolution   50.0            Hz, bin spacing after zero padding
spectrum_min_ratio     0.05            search band low edge / drive frequency
spectrum_max_ratio     5.0             search band high edge / drive frequency
max_velocity           3000.0          m/s; faster is flagged ``implausible_velocity``
max_picker_spread      0.4             (max - min) / median of the onset picks
                                       (not first_extremum); above: flag (the
                                       precursor-vs-main-lobe gap of the demo's
                                       records is 22-36 %: docs/indices.md)
min_snr                10.0            A1 / noise below this: flag ``low_snr``
min_gate_samples       8               fewer gate samples: flag ``gate_short``
baseline               ``"mean"``      ``"mean"`` or ``"linear"`` (used by signals.py)
gate                   ``"two_cycles"`` first-wave gate (``GATES``; all are computed)
gate_periods           8.0             length of the ``drive_periods`` gate (periods)
cycle_hysteresis       0.1             a swing counts in a gate's cycle once it
                                       passes this fraction of A_max (0: the
                                       threshold level)
min_first_wave_margin  1.5             the first peak and every lobe before it must
                                       sit this factor from the detection level;
                                       closer: flag ``first_wave_marginal`` (1: off)
=====================  ==============  ================================================

Default picker: ``threshold``. It is the literal reading of "first arrival" (the first
time the receiver feels the wave above noise), needs no window or regularisation, is
exactly shift- and scale-equivariant, and on referenced DEM records (noise exactly 0)
reduces to a 1 % of first-peak level, which sits at the foot of the wavefront. ``aic``
is the robust choice for noisy (measured or unreferenced) records; ``peak_fraction``
and ``first_extremum`` are later-phase picks reported for the spread.

Flags (``Indices.flags``; the index is still reported, each flag explained in
``Indices.flag_details``): ``no_arrival``, ``implausible_velocity``, ``gate_short``,
``pickers_disagree``, ``low_snr``, ``frequency_at_search_edge``, ``no_reference``,
``no_pretrigger``, ``first_wave_marginal``.

**First-wave margin**: ``min(A1 / level, level / P)``, with ``level`` the detection level
and ``P`` the largest ``|force|`` of the lobes before the first wave (after t = 0). Near 1,
which lobe is the first wave depends on a few per cent of amplitude: on another packing
the first wave is another lobe and the gate's frequency another feature's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import fft as sfft

from orchestrator.errors import ConfigError

if TYPE_CHECKING:  # pragma: no cover
    from orchestrator.signals import ReceiverSignal

PICKERS: tuple[str, ...] = ("threshold", "peak_fraction", "aic", "first_extremum")
#: first-wave gate definitions (all computed, one selected by ``gate``); see first_wave_gates
GATES: tuple[str, ...] = ("one_cycle", "two_cycles", "envelope", "drive_periods")
ONSET_PICKERS: tuple[str, ...] = ("threshold", "peak_fraction", "aic")
AIC_REGULARISATION = 1e-3  # x A1: the variance floor of the AIC picker (see docstring)
JSON_SPECTRUM_POINTS = 256

FLAG_CODES: tuple[str, ...] = (
    "no_arrival",
    "implausible_velocity",
    "gate_short",
    "pickers_disagree",
    "low_snr",
    "frequency_at_search_edge",
    "no_reference",
    "no_pretrigger",
    "first_wave_marginal",
)


@dataclass(frozen=True)
class IndexSettings:
    """Index settings (the ``"indices"`` object of a case file); see module docstring."""

    picker: str = "threshold"
    threshold_k: float = 5.0
    threshold_floor: float = 0.002
    peak_fraction: float = 0.1
    detect_fraction: float = 0.1
    aic_window: float = 1.0
    tukey_alpha: float = 0.25
    frequency_resolution: float = 50.0
    spectrum_min_ratio: float = 0.05
    spectrum_max_ratio: float = 5.0
    max_velocity: float = 3000.0
    max_picker_spread: float = 0.4
    min_snr: float = 10.0
    min_gate_samples: int = 8
    baseline: str = "mean"
    gate: str = "two_cycles"
    gate_periods: float = 8.0
    threshold_basis: str = "record_max"
    cycle_hysteresis: float = 0.1
    min_first_wave_margin: float = 1.5

    def __post_init__(self) -> None:
        if self.picker not in PICKERS:
            raise ConfigError(f"indices.picker must be one of {', '.join(PICKERS)}; got {self.picker!r}")
        if self.threshold_basis not in ("first_wave", "record_max"):
            raise ConfigError(f"indices.threshold_basis must be 'first_wave' or 'record_max'; got {self.threshold_basis!r}")
        if self.gate not in GATES:
            raise ConfigError(f"indices.gate must be one of {', '.join(GATES)}; got {self.gate!r}")
        if self.baseline not in ("mean", "linear"):
            raise ConfigError(f"indices.baseline must be 'mean' or 'linear'; got {self.baseline!r}")
        positive = ("threshold_k", "frequency_resolution", "spectrum_max_ratio", "max_velocity",
                    "max_picker_spread", "aic_window", "gate_periods")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ConfigError(f"indices.{name} must be > 0; got {getattr(self, name)!r}")
        for name in ("threshold_floor", "peak_fraction", "detect_fraction"):
            v = getattr(self, name)
            if not 0 < v < 1:
                raise ConfigError(f"indices.{name} must be in (0, 1); got {v!r}")
        if not 0 <= self.cycle_hysteresis < 1:
            raise ConfigError(f"indices.cycle_hysteresis must be in [0, 1); got {self.cycle_hysteresis!r}")
        if not self.min_first_wave_margin >= 1:
            raise ConfigError("indices.min_first_wave_margin must be >= 1 (1: never flag); got"
                              f" {self.min_first_wave_margin!r}")
        if not 0 <= self.tukey_alpha <= 1:
            raise ConfigError(f"indices.tukey_alpha must be in [0, 1]; got {self.tukey_alpha!r}")
        if not 0 <= self.spectrum_min_ratio < self.spectrum_max_ratio:
            raise ConfigError("indices.spectrum_min_ratio must be >= 0 and < spectrum_max_ratio")
        if self.min_snr < 0 or self.min_gate_samples < 3:
            raise ConfigError("indices.min_snr must be >= 0 and indices.min_gate_samples >= 3")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None, **overrides: Any) -> IndexSettings:
        """Settings from a case file's ``"indices"`` object (None or {} = defaults).

        ``overrides`` whose value is None are ignored (e.g. an unset ``--picker``).

        >>> IndexSettings.from_mapping({"picker": "aic"}).picker
        'aic'
        """
        merged = dict(data or {})
        merged.update({k: v for k, v in overrides.items() if v is not None})
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(merged) - set(known))
        if unknown:
            raise ConfigError(
                f"unknown indices setting(s) {', '.join(unknown)}; known: {', '.join(known)}"
            )
        kwargs: dict[str, Any] = {}
        for name, value in merged.items():
            default = getattr(cls, name)
            try:
                if isinstance(default, str):
                    if not isinstance(value, str):
                        raise TypeError
                    kwargs[name] = value
                elif isinstance(default, int) and not isinstance(default, bool):
                    if isinstance(value, bool) or int(value) != value:
                        raise TypeError
                    kwargs[name] = int(value)
                else:
                    if isinstance(value, bool) or isinstance(value, str):
                        raise TypeError
                    kwargs[name] = float(value)
            except (TypeError, ValueError):
                raise ConfigError(
                    f"indices.{name} must be {type(default).__name__}; got {value!r}"
                ) from None
        return cls(**kwargs)

    @classmethod
    def filled(cls, data: Mapping[str, Any] | None) -> dict[str, Any]:
        """Every setting a case's records are read with, as a plain dict: ``data`` (a case
        file's ``"indices"`` object, checked as :meth:`from_mapping` checks it) with the
        unset ones at today's defaults. What a recorded reading is compared by.

        >>> IndexSettings.filled({"picker": "aic"})["picker"], IndexSettings.filled(None)["picker"]
        ('aic', 'threshold')
        """
        return asdict(cls.from_mapping(data))


@dataclass(frozen=True)
class FirstWave:
    """The first lobe that reaches the detection level (see module docstring)."""

    peak_index: int
    peak_time: float  # s, parabolic refinement
    amplitude: float  # N, A1 > 0 (|force| at the peak)
    polarity: int  # +1 or -1
    record_max: float  # N, A_max
    level: float  # N, the detection level it reached
    precursor: float  # N, the largest |force| of the lobes before it after t = 0 (0: none)

    @property
    def margin(self) -> float:
        """How far the reading is from picking another lobe: ``min(A1 / level, level /
        precursor)``, >= 1."""
        return min(self.amplitude / self.level,
                   self.level / self.precursor if self.precursor > 0 else math.inf)


@dataclass(frozen=True)
class Pick:
    """One picker's result; NaN when it found nothing."""

    name: str
    arrival_time: float
    velocity: float
    plausible: bool

    def to_json(self) -> dict[str, Any]:
        return {"arrival_time": _num(self.arrival_time), "velocity": _num(self.velocity),
                "plausible": self.plausible}


@dataclass(frozen=True)
class Gate:
    """The first-wave gate: samples ``start_index..end_index`` inclusive."""

    start: float  # s
    end: float  # s
    start_index: int
    end_index: int
    samples: int
    complete: bool  # the first full cycle ended inside the record
    tukey_alpha: float
    nfft: int

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["taper"] = "tukey"
        return d


@dataclass(frozen=True, eq=False)
class Indices:
    """Acoustic indices of one receiver signal (frozen; arrays are read-only)."""

    velocity: float  # m/s, from ``picker``; NaN without arrival
    dominant_frequency: float  # Hz, of the gated first wave
    arrival_time: float  # s after the excitation start
    picker: str
    pickers: Mapping[str, Pick]
    flags: tuple[str, ...]
    flag_details: Mapping[str, str]
    whole_record_frequency: float  # Hz
    snr: float  # A1 / noise (inf when the pre-trigger noise is exactly 0)
    noise: float  # N, pre-trigger RMS
    picker_spread: float  # (max - min) / median of the onset picks (threshold, peak_fraction, aic)
    picker_spread_all: float  # the same including first_extremum (a later phase)
    first_peak_time: float  # s
    first_peak_amplitude: float  # N, signed (polarity x A1)
    first_wave_margin: float  # min(A1 / level, level / largest earlier lobe); NaN without arrival
    gate: Gate | None
    spectrum_frequency: np.ndarray  # Hz, first-wave spectrum within [0, search max]
    spectrum_amplitude: np.ndarray  # N s (|DFT| x dt)
    whole_spectrum_amplitude: np.ndarray  # N s, on the same frequencies
    path_length: float  # m
    drive_frequency: float  # Hz
    plate_force: float  # N, mean plate force over the excited record
    settings: IndexSettings = field(default_factory=IndexSettings)
    #: every gate definition's (start s, end s, dominant frequency Hz); ``gate`` and
    #: ``dominant_frequency`` are the selected one's
    gates: Mapping[str, tuple[float, float, float]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (NaN and inf become null; spectrum down-sampled)."""
        f = np.asarray(self.spectrum_frequency)
        if f.size > 1:
            fj = np.linspace(0.0, float(f[-1]), JSON_SPECTRUM_POINTS)
            aj = np.interp(fj, f, self.spectrum_amplitude)
            wj = np.interp(fj, f, self.whole_spectrum_amplitude)
        else:
            fj = aj = wj = np.zeros(0)
        return {
            "velocity": _num(self.velocity),
            "dominant_frequency": _num(self.dominant_frequency),
            "arrival_time": _num(self.arrival_time),
            "picker": self.picker,
            "pickers": {k: v.to_json() for k, v in self.pickers.items()},
            "flags": list(self.flags),
            "flag_details": dict(self.flag_details),
            "whole_record_frequency": _num(self.whole_record_frequency),
            "snr": _num(self.snr),
            "noise": _num(self.noise),
            "picker_spread": _num(self.picker_spread),
            "picker_spread_all": _num(self.picker_spread_all),
            "first_peak_time": _num(self.first_peak_time),
            "first_peak_amplitude": _num(self.first_peak_amplitude),
            "first_wave_margin": _num(self.first_wave_margin),
            "gate": self.gate.to_json() if self.gate else None,
            "gates": {k: {"start": _num(a), "end": _num(b), "dominant_frequency": _num(f)}
                      for k, (a, b, f) in self.gates.items()},
            "path_length": self.path_length,
            "drive_frequency": self.drive_frequency,
            "plate_force": _num(self.plate_force),
            "settings": asdict(self.settings),
            "spectrum": {
                "frequency": [_sig(x) for x in fj],
                "first_wave": [_sig(x) for x in aj],
                "whole_record": [_sig(x) for x in wj],
                "units": {"frequency": "Hz", "amplitude": "N s"},
            },
        }


def _num(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def _sig(x: float) -> float:
    return float(f"{x:.6g}")


# ----------------------------------------------------------------------------- pieces


def first_wave(t: np.ndarray, s: np.ndarray, noise: float, settings: IndexSettings) -> FirstWave | None:
    """Find the first wave's peak (None when nothing rises above the detection level)."""
    post = np.flatnonzero(t >= 0)
    if post.size == 0:
        return None
    a = np.abs(s)
    a_max = float(a[post].max())
    level = max(settings.detect_fraction * a_max, settings.threshold_k * noise)
    if a_max == 0 or a_max <= settings.threshold_k * noise:
        return None
    det = post[np.flatnonzero(a[post] >= level)[0]]
    p = 1 if s[det] > 0 else -1
    ps = p * s
    # the first wave's lobe starts after the last sample of the other sign before det; the
    # lobes before that are the precursors, each below the level
    other = np.flatnonzero(ps[post[0]:det] <= 0)
    start = post[0] + other[-1] + 1 if other.size else post[0]
    precursor = float(a[post[0]:start].max()) if start > post[0] else 0.0
    after = np.flatnonzero(ps[det:] <= 0)
    end = det + after[0] if after.size else s.size
    k = det + int(np.argmax(ps[det:end]))
    tk, ak = float(t[k]), float(ps[k])
    if 0 < k < s.size - 1:
        y0, y1, y2 = ps[k - 1], ps[k], ps[k + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            d = 0.5 * (y0 - y2) / den
            tk = float(t[k] + d * (t[k + 1] - t[k]))
            ak = float(y1 - 0.25 * (y0 - y2) * d)
    return FirstWave(peak_index=int(k), peak_time=tk, amplitude=ak, polarity=p, record_max=a_max,
                     level=level, precursor=precursor)


def threshold_level(noise: float, fw: FirstWave, settings: IndexSettings) -> float:
    """The threshold picker's level (N): ``max(k x noise, floor x A1)``, or with
    ``threshold_basis = "record_max"`` ``max(k x noise, floor x A_max)``: a level that does
    not move when another lobe becomes the first wave (floor is kept below the detection
    fraction, so the level stays under A1)."""
    if settings.threshold_basis == "record_max":
        return max(settings.threshold_k * noise, min(settings.threshold_floor * fw.record_max, fw.amplitude))
    return max(settings.threshold_k * noise, settings.threshold_floor * fw.amplitude)


def _crossing(t: np.ndarray, y: np.ndarray, i: int, level: float) -> float:
    """Time where ``y`` crosses ``level`` between samples ``i - 1`` and ``i``."""
    if i <= 0:
        return float(t[0])
    y0, y1 = float(y[i - 1]), float(y[i])
    if y1 == y0:
        return float(t[i])
    frac = min(max((level - y0) / (y1 - y0), 0.0), 1.0)
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def pick_threshold(t: np.ndarray, s: np.ndarray, level: float, fw: FirstWave) -> float:
    """First time after t = 0 (and not after the first peak) where |s| reaches ``level``."""
    a = np.abs(s)
    i0 = int(np.searchsorted(t, 0.0, side="left"))
    hits = np.flatnonzero(a[i0 : fw.peak_index + 1] >= level)
    if hits.size == 0:  # cannot happen when level <= A1; kept for safety
        return float(fw.peak_time)
    i = i0 + int(hits[0])
    return _crossing(t, a, i, level) if i > i0 else float(t[i])


def pick_peak_fraction(t: np.ndarray, s: np.ndarray, fw: FirstWave, fraction: float) -> float:
    """Where ``p x s`` last rose through ``fraction x A1`` before the first peak."""
    ps = fw.polarity * s
    level = fraction * fw.amplitude
    below = np.flatnonzero(ps[: fw.peak_index + 1] < level)
    if below.size == 0:
        return float(t[0])
    return _crossing(t, ps, int(below[-1]) + 1, level)


def aic_curve(x: np.ndarray, eps: float) -> np.ndarray:
    """Maeda's AIC for every split ``k = 1..N-1`` of ``x`` (array of length N - 1).

    ``AIC(k) = k log(var(x[:k]) + eps) + (N - k - 1) log(var(x[k:]) + eps)``; the splits
    with a one-sample segment (k = 1 and k = N - 1) are +inf.
    """
    x = np.asarray(x, dtype=np.float64)
    n = x.size
    k = np.arange(1, n)
    c1 = np.cumsum(x)[:-1]
    c2 = np.cumsum(x * x)[:-1]
    var1 = np.maximum(c2 / k - (c1 / k) ** 2, 0.0)
    r1 = x.sum() - c1
    r2 = (x * x).sum() - c2
    m = n - k
    var2 = np.maximum(r2 / m - (r1 / m) ** 2, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        curve = k * np.log(var1 + eps) + (n - k - 1) * np.log(var2 + eps)
    # a one-sample segment has no variance: those splits are not candidates
    curve[0] = np.inf
    curve[-1] = np.inf
    return curve


def pick_aic(t: np.ndarray, s: np.ndarray, fw: FirstWave, coarse: float, window: float) -> float:
    """AIC onset on ``[coarse - window, first peak]`` (window in s).

    The window start is counted in samples from the coarse pick's sample, so shifting the
    signal by whole samples shifts the window (and the pick) by exactly as many.
    """
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    i_coarse = int(np.searchsorted(t, coarse, side="left"))
    i_start = max(i_coarse - int(round(window / dt)), 0)
    i_end = fw.peak_index
    if i_end - i_start < 4:
        return float(coarse)
    x = s[i_start : i_end + 1]
    curve = aic_curve(x, (AIC_REGULARISATION * fw.amplitude) ** 2)
    k = int(np.argmin(curve)) + 1
    return float(t[i_start + k])


def picker_spread(arrivals: Mapping[str, float]) -> float:
    """``(max - min) / median`` of the finite, positive arrivals (NaN if none)."""
    v = np.array([a for a in arrivals.values() if math.isfinite(a)])
    if v.size == 0:
        return math.nan
    med = float(np.median(v))
    return float((v.max() - v.min()) / med) if med > 0 else math.inf


def _next_index(x: np.ndarray, j: int, mask: np.ndarray) -> int | None:
    """First index >= j where ``mask`` holds (None if nowhere)."""
    hit = np.flatnonzero(mask[j:])
    return j + int(hit[0]) if hit.size else None


def cycles_end(ps: np.ndarray, k: int, hysteresis: float, cycles: int) -> tuple[int, bool]:
    """End of the ``cycles``-th full cycle after the first peak at ``k`` of the
    polarity-corrected signal ``ps``: ``(index, complete)``.

    A cycle from the peak: down through zero, below ``-hysteresis`` (ignores noise
    wiggles), back up through zero. Each further cycle first rises above ``+hysteresis``.
    """
    n = ps.size
    j = k
    steps = (ps <= 0, ps <= -hysteresis, ps >= 0)
    for c in range(cycles):
        for mask in ((ps >= hysteresis,) if c else ()) + steps:
            found = _next_index(ps, j, mask)
            if found is None:
                return n - 1, False
            j = found
    return j, True


def envelope(x: np.ndarray) -> np.ndarray:
    """Amplitude envelope ``|x + i H(x)|`` (Hilbert transform by FFT, as
    ``scipy.signal.hilbert``, which costs half a second to import)."""
    n = x.size
    spec = sfft.fft(x)
    h = np.zeros(n)
    h[0] = 1.0
    if n % 2 == 0:
        h[n // 2] = 1.0
        h[1 : n // 2] = 2.0
    else:
        h[1 : (n + 1) // 2] = 2.0
    return np.abs(sfft.ifft(spec * h))


def envelope_end(env: np.ndarray, k: int) -> tuple[int, bool]:
    """End of the first wave packet: the first envelope maximum at or after the first
    peak ``k`` that reaches half the record's largest envelope (a precursor lobe's own
    small maximum does not end the packet), then where the envelope falls to half that
    maximum or has a local minimum below 70 % of it, whichever comes first:
    ``(index, complete)``."""
    n = env.size
    tail = env[k:]
    if tail.size < 3:
        return n - 1, False
    i = np.arange(1, tail.size - 1)
    peaks = i[(tail[i] >= tail[i - 1]) & (tail[i] > tail[i + 1]) & (tail[i] >= 0.5 * env.max())]
    if not peaks.size:
        return n - 1, False
    m = k + int(peaks[0])
    after = env[m:]
    j = np.arange(1, after.size - 1)
    # a local minimum counts only if deep (an envelope ripples: Gibbs wiggles, noise)
    deep = j[(after[j] <= after[j - 1]) & (after[j] < after[j + 1]) & (after[j] <= 0.7 * env[m])]
    half = np.flatnonzero(after <= 0.5 * env[m])
    ends = [m + int(a[0]) for a in (deep, half) if a.size]
    return (min(ends), True) if ends else (n - 1, False)


def first_wave_gates(t: np.ndarray, s: np.ndarray, fw: FirstWave, start: float, hysteresis: float,
                     drive_frequency: float, periods: float) -> dict[str, tuple[int, int, bool]]:
    """Every gate definition's ``(i0, i1, complete)``, all starting at ``start`` (an onset):

    - ``one_cycle``: to the end of the first full cycle after the first peak;
    - ``two_cycles``: to the end of the second full cycle (the default);
    - ``envelope``: to the end of the first strong wave packet (``envelope_end``);
    - ``drive_periods``: ``periods`` drive periods long.
    """
    n = s.size
    i0 = max(int(np.searchsorted(t, start, side="right")) - 1, 0)
    ps = fw.polarity * s
    one, one_ok = cycles_end(ps, fw.peak_index, hysteresis, 1)
    two, two_ok = cycles_end(ps, fw.peak_index, hysteresis, 2)
    post = t >= 0
    env = np.zeros(n)
    env[post] = envelope(np.where(post, s, 0.0)[post])
    env_end, env_ok = envelope_end(env, fw.peak_index)
    dt = float(t[1] - t[0]) if n > 1 else 1.0
    fixed = i0 + int(round(periods / (drive_frequency * dt)))
    return {"one_cycle": (i0, one, one_ok), "two_cycles": (i0, two, two_ok),
            "envelope": (i0, env_end, env_ok), "drive_periods": (i0, min(fixed, n - 1), fixed <= n - 1)}


def padded_length(n: int, dt: float, resolution: float) -> int:
    """FFT length: the smallest fast length >= max(n, 1 / (dt x resolution))."""
    return int(sfft.next_fast_len(max(n, int(math.ceil(1.0 / (dt * resolution)))), real=True))


def tukey_window(n: int, alpha: float) -> np.ndarray:
    """The symmetric Tukey window, as ``scipy.signal.windows.tukey(n, alpha)`` (tested
    equal): written out because importing ``scipy.signal`` costs half a second, paid by
    every ``asdem run`` for one window."""
    if alpha <= 0:
        return np.ones(n)
    if alpha >= 1:
        return np.hanning(n)
    x = np.arange(n) / (n - 1)
    w = np.ones(n)
    edge = alpha / 2
    rising, falling = x < edge, x > 1 - edge
    w[rising] = 0.5 * (1 + np.cos(np.pi * (2 * x[rising] / alpha - 1)))
    w[falling] = 0.5 * (1 + np.cos(np.pi * (2 * x[falling] / alpha - 2 / alpha + 1)))
    return w


def amplitude_spectrum(x: np.ndarray, dt: float, tukey_alpha: float,
                       resolution: float, nfft: int | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """Tukey-tapered, zero-padded amplitude spectrum ``(freq Hz, |DFT| x dt in N s, nfft)``.

    ``nfft`` defaults to :func:`padded_length`; bins are then at most ``resolution`` apart.
    """
    x = np.asarray(x, dtype=np.float64)
    n = x.size
    if nfft is None:
        nfft = padded_length(n, dt, resolution)
    w = tukey_window(n, tukey_alpha) if n > 1 else np.ones(n)
    amp = np.abs(sfft.rfft(x * w, n=nfft)) * dt
    return sfft.rfftfreq(nfft, dt), amp, nfft


def dominant_frequency(freq: np.ndarray, amp: np.ndarray, fmin: float,
                       fmax: float) -> tuple[float, bool]:
    """Spectrum maximum in ``[fmin, fmax]``, parabolic-refined: ``(Hz, at_band_edge)``."""
    band = np.flatnonzero((freq >= fmin) & (freq <= fmax))
    if band.size == 0 or not np.any(amp[band] > 0):
        return math.nan, True
    i = band[int(np.argmax(amp[band]))]
    edge = i == band[0] or i == band[-1]
    if edge or i == 0 or i == freq.size - 1:
        return float(freq[i]), True
    y0, y1, y2 = amp[i - 1], amp[i], amp[i + 1]
    den = y0 - 2 * y1 + y2
    d = 0.5 * (y0 - y2) / den if den < 0 else 0.0
    return float(freq[i] + d * (freq[i + 1] - freq[i])), False


# ------------------------------------------------------------------------------ main


def compute_indices(signal: ReceiverSignal, path_length: float, frequency: float,
                    settings: IndexSettings | Mapping[str, Any] | None = None) -> Indices:
    """All indices of a receiver signal.

    Args:
        signal: from :func:`orchestrator.signals.receiver_signal`.
        path_length: distance from the exciter face to the receiver face (m).
        frequency: the drive frequency (Hz); sets the AIC window and the search band.
        settings: :class:`IndexSettings`, or a case file's ``"indices"`` mapping.

    Never raises for a bad signal: problems become flags and NaN values.
    """
    if not isinstance(settings, IndexSettings):
        settings = IndexSettings.from_mapping(settings)
    if not path_length > 0 or not frequency > 0:
        raise ConfigError(f"path_length and frequency must be > 0; got {path_length!r}, {frequency!r}")
    t = np.asarray(signal.time, dtype=np.float64)
    s = np.asarray(signal.force, dtype=np.float64)
    dt = float(signal.sample_interval)
    noise = float(signal.noise)
    flags: dict[str, str] = {}
    if not signal.referenced:
        flags["no_reference"] = ("no reference (amplitude 0) record: the raw receiver force was"
                                 " used, packing creep is only removed by the baseline")
    if signal.pretrigger_samples == 0:
        flags["no_pretrigger"] = "no samples before t = 0: baseline and noise are unknown"
    fmin = settings.spectrum_min_ratio * frequency
    fmax = min(settings.spectrum_max_ratio * frequency, 0.5 / dt)
    plate = float(np.mean(signal.plate_force)) if signal.plate_force.size else math.nan

    # whole-record spectrum (independent of any pick)
    post = t >= 0
    freq, whole_amp, nfft = amplitude_spectrum(s[post] if post.any() else s, dt,
                                               settings.tukey_alpha, settings.frequency_resolution)
    f_whole, whole_edge = dominant_frequency(freq, whole_amp, fmin, fmax)
    keep = freq <= fmax

    fw = first_wave(t, s, noise, settings)
    if fw is None:
        flags["no_arrival"] = ("no wave arrival in the record: nothing after t = 0 rises above"
                               f" {settings.threshold_k:g} x noise (noise {noise:.3g} N)")
        nan_pick = {n: Pick(n, math.nan, math.nan, False) for n in PICKERS}
        return Indices(
            velocity=math.nan, dominant_frequency=math.nan, arrival_time=math.nan,
            picker=settings.picker, pickers=nan_pick, flags=tuple(flags), flag_details=flags,
            whole_record_frequency=f_whole, snr=0.0 if noise > 0 else math.nan, noise=noise,
            picker_spread=math.nan, picker_spread_all=math.nan, first_peak_time=math.nan, first_peak_amplitude=math.nan,
            first_wave_margin=math.nan, gate=None, spectrum_frequency=_ro(freq[keep]),
            spectrum_amplitude=_ro(np.zeros(int(keep.sum()))),
            whole_spectrum_amplitude=_ro(whole_amp[keep]), path_length=float(path_length),
            drive_frequency=float(frequency), plate_force=plate, settings=settings)

    level = threshold_level(noise, fw, settings)
    arrivals: dict[str, float] = {}
    arrivals["threshold"] = pick_threshold(t, s, level, fw)
    arrivals["peak_fraction"] = pick_peak_fraction(t, s, fw, settings.peak_fraction)
    arrivals["aic"] = pick_aic(t, s, fw, arrivals["threshold"], settings.aic_window / frequency)
    arrivals["first_extremum"] = fw.peak_time

    def velocity_of(a: float) -> float:
        return path_length / a if a > 0 else math.inf

    picks = {}
    for name in PICKERS:
        v = velocity_of(arrivals[name])
        picks[name] = Pick(name, arrivals[name], v, bool(0 < v <= settings.max_velocity))
    arrival = arrivals[settings.picker]
    velocity = picks[settings.picker].velocity
    if not picks[settings.picker].plausible:
        flags["implausible_velocity"] = (
            f"velocity {velocity:.4g} m/s from arrival {arrival:.4g} s exceeds max_velocity"
            f" {settings.max_velocity:g} m/s (or the arrival is not after the excitation start)")
    onsets = {n: arrivals[n] for n in ONSET_PICKERS}
    spread = picker_spread(onsets)
    spread_all = picker_spread(arrivals)
    if spread > settings.max_picker_spread:
        lo, hi = min(onsets, key=onsets.get), max(onsets, key=onsets.get)
        flags["pickers_disagree"] = (
            f"onset picker spread {spread:.1%} > {settings.max_picker_spread:.0%} of the median arrival"
            f" ({lo} earliest, {hi} latest): more than a precursor and the main lobe explain;"
            " look at the record")
    if fw.margin < settings.min_first_wave_margin:
        flags["first_wave_marginal"] = _marginal_detail(fw, settings.min_first_wave_margin)
    snr = fw.amplitude / noise if noise > 0 else math.inf
    if snr < settings.min_snr:
        flags["low_snr"] = f"signal-to-noise ratio {snr:.3g} < {settings.min_snr:g}"

    gate_start = arrivals["peak_fraction"] if settings.picker == "first_extremum" else arrival
    # a swing shallower than the hysteresis is not a half cycle: it must pass the threshold
    # level and cycle_hysteresis x A_max (10 %, as high as a first wave must be), so that
    # a notch in a lobe (a dip that does not reach it) does not end the gate a cycle early
    # (docs/indices.md)
    hysteresis = max(level, settings.cycle_hysteresis * fw.record_max)
    windows = first_wave_gates(t, s, fw, gate_start, hysteresis, frequency, settings.gate_periods)
    gates: dict[str, tuple[float, float, float]] = {}
    for name, (g0, g1, _) in windows.items():
        _, amp, _ = amplitude_spectrum(s[g0 : g1 + 1], dt, settings.tukey_alpha, settings.frequency_resolution, nfft)
        if name == settings.gate:
            gate_amp = amp
        gates[name] = (float(t[g0]), float(t[g1]), dominant_frequency(freq, amp, fmin, fmax)[0])
    i0, i1, complete = windows[settings.gate]
    gated = s[i0 : i1 + 1]
    f_dom, dom_edge = dominant_frequency(freq, gate_amp, fmin, fmax)
    gate = Gate(start=float(t[i0]), end=float(t[i1]), start_index=int(i0), end_index=int(i1),
                samples=int(gated.size), complete=bool(complete), tukey_alpha=settings.tukey_alpha,
                nfft=int(nfft))
    if not complete or gate.samples < settings.min_gate_samples:
        flags["gate_short"] = (
            f"first-wave gate ({settings.gate}) {gate.samples} samples ({gate.end - gate.start:.3g} s)"
            + (f" has fewer than {settings.min_gate_samples} samples" if complete else
               ": the record ends before the gate does") + "; dominant_frequency is unreliable")
    if dom_edge or whole_edge:
        which = ", ".join(n for n, e in (("dominant_frequency", dom_edge),
                                         ("whole_record_frequency", whole_edge)) if e)
        flags["frequency_at_search_edge"] = (
            f"{which}: spectrum maximum at the edge of the search band [{fmin:g}, {fmax:g}] Hz")

    return Indices(
        velocity=velocity, dominant_frequency=f_dom, arrival_time=arrival,
        picker=settings.picker, pickers=picks, flags=tuple(flags), flag_details=flags,
        whole_record_frequency=f_whole, snr=snr, noise=noise, picker_spread=spread,
        picker_spread_all=spread_all,
        first_peak_time=fw.peak_time, first_peak_amplitude=fw.polarity * fw.amplitude,
        first_wave_margin=fw.margin, gate=gate, spectrum_frequency=_ro(freq[keep]),
        spectrum_amplitude=_ro(gate_amp[keep]),
        whole_spectrum_amplitude=_ro(whole_amp[keep]), path_length=float(path_length),
        drive_frequency=float(frequency), plate_force=plate, settings=settings, gates=gates)


def _marginal_detail(fw: FirstWave, bound: float) -> str:
    def pct(x: float) -> str:
        return f"{x / fw.record_max:.1%} of A_max"

    by_precursor = fw.precursor > 0 and fw.level / fw.precursor < fw.amplitude / fw.level
    near = (f"a lobe before the first wave reaches {pct(fw.precursor)}" if by_precursor
            else f"the first wave's peak is {pct(fw.amplitude)}")
    return (f"{near}, within x{fw.margin:.2f} (< x{bound:g}) of the detection level ({pct(fw.level)}):"
            " on another packing the first wave may be another lobe, and dominant_frequency"
            " another feature's; look at the record (docs/indices.md)")


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a
