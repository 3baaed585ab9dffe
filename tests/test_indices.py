"""Acoustic indices: synthetic signals with a known onset and carrier, flags, properties,
and a real (trimmed) LIGGGHTS smoke-case record.

Tolerances (stated once, used below):

- ONSET_TOL: onset pickers (threshold, peak_fraction, aic) within 0.15 carrier periods of
  the true onset on tapered, noisy bursts (amplitude pickers are late by construction on a
  gradual onset; 0.15 T = 8.3 us at 18 kHz, 1.7 % of a 500 m/s arrival over 50 mm), and
  not earlier than the onset by more than 1 us. On an untapered, noise-free onset: 1 us.
- PEAK_TOL: first_extremum within 0.5 us of the first peak on noise-free signals; 2 us
  with 1 % noise (a flat top: noise sigma/A = 1 % moves the sample maximum by about
  sqrt(2 sigma/A) / (2 pi f) = 1.25 us at 18 kHz).
- FREQ_REL: first-wave dominant frequency within 1 % of an independent reference (a direct,
  dense DTFT of the same tapered single cycle, no FFT/padding/interpolation), and within
  20 % of the carrier (a single gated cycle has a broad spectrum whose peak sits below the
  carrier). Whole-record frequency of a long burst within 2 % of the carrier.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings as hsettings, strategies as st
from scipy.signal import windows

from orchestrator.errors import ConfigError
from orchestrator.indices import (
    PICKERS,
    IndexSettings,
    aic_curve,
    amplitude_spectrum,
    compute_indices,
    dominant_frequency,
)
from orchestrator.evaluate import case_signal_and_indices
from orchestrator.signals import ReceiverSignal

DT = 1e-7
F = 18e3  # carrier (Hz)
T = 1 / F
L = 0.05  # path length (m)
DRIVE = 40e3
ONSET_TOL = 0.15 * T
PEAK_TOL = 0.5e-6
PEAK_TOL_NOISY = 2e-6
FREQ_REL = 0.01
SMOKE = Path(__file__).parent / "data" / "smoke_case"


def make_signal(force: np.ndarray, npre: int = 200, dt: float = DT) -> ReceiverSignal:
    """A ReceiverSignal from a force array (time 0 at sample ``npre``), baseline removed."""
    t = (np.arange(force.size) - npre) * dt
    pre = t < 0
    base = float(force[pre].mean()) if pre.any() else 0.0
    s = force - base
    noise = float(np.sqrt(np.mean(s[pre] ** 2))) if pre.any() else 0.0
    z = np.zeros_like(t)
    return ReceiverSignal(time=t, force=s, exciter_force=z, exciter_displacement=z,
                          plate_force=z + 100.0, baseline=base, noise=noise,
                          pretrigger_samples=int(pre.sum()), sample_interval=dt, referenced=True)


def burst(onset: float = 1e-4, f: float = F, cycles: float = 2.0, alpha: float = 0.5,
          amp: float = 0.04, noise: float = 0.0, seed: int = 0, coda: float = 0.5,
          coda_delay: float = 1.5e-4, n: int = 3200, npre: int = 200, polarity: int = 1) -> np.ndarray:
    """Tukey(alpha)-enveloped sine burst starting at ``onset`` s, a later coda, noise."""
    tt = (np.arange(n) - npre) * DT
    out = np.zeros(n)
    dur = cycles / f

    def add(t0: float, a: float, phase: float) -> None:
        tau = tt - t0
        on = (tau >= 0) & (tau < dur)
        env = windows.tukey(10001, alpha)[np.clip((tau[on] / dur * 10000).astype(int), 0, 10000)]
        out[on] += a * env * np.sin(2 * np.pi * f * tau[on] + phase)

    add(onset, polarity * amp, 0.0)
    if coda:
        add(onset + coda_delay, coda * amp, 1.0)
    out += noise * amp * np.random.default_rng(seed).standard_normal(n)
    return out


def first_peak_time(force: np.ndarray, npre: int = 200) -> float:
    """Time of the extremum of the first lobe of a noise-free signal (sample + parabola)."""
    nz = np.flatnonzero(force != 0)[0]
    sign = np.sign(force[nz])
    end = nz + np.flatnonzero(sign * force[nz:] <= 0)[0]
    k = nz + int(np.argmax(sign * force[nz:end]))
    y0, y1, y2 = force[k - 1:k + 2] * sign
    d = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
    return (k - npre + d) * DT


# ------------------------------------------------------------------ synthetic onsets


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("alpha", [0.3, 0.6])
def test_onset_pickers_on_tapered_noisy_bursts(seed, alpha):
    onset = 1e-4 + seed * 1.37e-6
    clean = burst(onset=onset, alpha=alpha)
    noisy = clean + 0.01 * 0.04 * np.random.default_rng(seed).standard_normal(clean.size)
    ind = compute_indices(make_signal(noisy), L, DRIVE)
    for name in ("threshold", "peak_fraction", "aic"):
        err = ind.pickers[name].arrival_time - onset
        assert -1e-6 <= err <= ONSET_TOL, (name, err)
    assert abs(ind.pickers["first_extremum"].arrival_time - first_peak_time(clean)) < PEAK_TOL_NOISY
    assert ind.picker == "threshold"
    assert ind.velocity == pytest.approx(L / ind.pickers["threshold"].arrival_time)
    assert ind.velocity == pytest.approx(L / onset, rel=ONSET_TOL / onset)
    assert ind.flags == ()


@pytest.mark.parametrize("polarity", [1, -1])
def test_untapered_noise_free_onset_is_sharp(polarity):
    onset = 1.234e-4
    ind = compute_indices(make_signal(burst(onset=onset, alpha=0.0, polarity=polarity)), L, DRIVE)
    for name in ("threshold", "aic", "peak_fraction"):
        assert abs(ind.pickers[name].arrival_time - onset) < 1e-6, name
    clean = burst(onset=onset, alpha=0.0, polarity=polarity)
    assert abs(ind.pickers["first_extremum"].arrival_time - first_peak_time(clean)) < PEAK_TOL
    assert math.copysign(1, ind.first_peak_amplitude) == polarity
    assert ind.snr == math.inf and ind.noise == 0.0


def test_first_wave_smaller_than_later_arrivals():
    """As in the real smoke record: the first lobe is ~12 % of the record maximum."""
    s = burst(onset=1e-4, alpha=0.0, cycles=0.5, coda=8.0, coda_delay=0.6e-4)
    ind = compute_indices(make_signal(s), L, DRIVE)
    assert abs(ind.pickers["threshold"].arrival_time - 1e-4) < 1e-6
    assert ind.first_peak_time == pytest.approx(1e-4 + T / 4, abs=PEAK_TOL)


# -------------------------------------------------------------- synthetic frequency


def dense_dtft_peak(x: np.ndarray, dt: float, f_lo: float, f_hi: float) -> float:
    """Reference: the maximum of |sum x_n exp(-2 pi i f n dt)| on a 5 Hz grid (brute force)."""
    f = np.arange(f_lo, f_hi, 5.0)
    n = np.arange(x.size)
    mag = np.abs(np.exp(-2j * np.pi * np.outer(f, n) * dt) @ x)
    return float(f[np.argmax(mag)])


@pytest.mark.parametrize("gate, cycles", [("one_cycle", 1), ("two_cycles", 2)])
@pytest.mark.parametrize("f", [12e3, 18e3, 25e3])
def test_first_wave_frequency_matches_independent_dtft(f, gate, cycles):
    onset = 1e-4
    s = burst(onset=onset, f=f, alpha=0.0, cycles=3.0, coda=0.0, n=6000)
    ind = compute_indices(make_signal(s), L, DRIVE, {"gate": gate})
    g = ind.gate
    assert g.complete and abs(g.start - onset) <= DT and abs(g.end - (onset + cycles / f)) <= 2 * DT
    gated = make_signal(s).force[g.start_index:g.end_index + 1] * windows.tukey(g.samples, 0.25)
    ref = dense_dtft_peak(gated, DT, 0.3 * f, 2 * f)
    assert ind.dominant_frequency == pytest.approx(ref, rel=FREQ_REL)
    # a gated single cycle has a broad spectrum peaking below its carrier; two cycles less so
    assert ind.dominant_frequency == pytest.approx(f, rel=0.20 / cycles)
    assert ind.whole_record_frequency == pytest.approx(f, rel=0.05)


def test_whole_record_frequency_of_a_long_burst():
    s = burst(onset=5e-5, f=F, alpha=1.0, cycles=8.0, coda=0.0, n=5200)
    ind = compute_indices(make_signal(s), L, DRIVE)
    assert ind.whole_record_frequency == pytest.approx(F, rel=0.02)


def test_spectrum_helpers():
    dt = 1e-6
    x = np.sin(2 * np.pi * 10e3 * np.arange(4000) * dt)  # 40 cycles: negligible leakage bias
    freq, amp, nfft = amplitude_spectrum(x, dt, 0.25, 20.0)
    assert freq[1] - freq[0] <= 20.0 and nfft >= 1 / (dt * 20.0)
    f, edge = dominant_frequency(freq, amp, 1e3, 100e3)
    assert not edge and f == pytest.approx(10e3, rel=1e-3)
    pulse = np.exp(-0.5 * ((np.arange(400) - 200) / 10.0) ** 2)  # unipolar: spectrum max at DC
    freq, amp, _ = amplitude_spectrum(pulse, dt, 0.25, 20.0)
    f, edge = dominant_frequency(freq, amp, 2e3, 100e3)
    assert edge and f == pytest.approx(2e3, abs=20.0)


def test_aic_curve_minimum_at_variance_change():
    rng = np.random.default_rng(3)
    x = np.concatenate([0.01 * rng.standard_normal(300), rng.standard_normal(200)])
    curve = aic_curve(x, 1e-12)
    assert curve.size == x.size - 1 and curve[0] == curve[-1] == np.inf
    assert abs(int(np.argmin(curve)) + 1 - 300) <= 3


# ------------------------------------------------------------------------- flags


def test_no_arrival_is_flagged_and_nan():
    s = 1e-3 * np.random.default_rng(0).standard_normal(3000)
    ind = compute_indices(make_signal(s), L, DRIVE)
    assert "no_arrival" in ind.flags and math.isnan(ind.velocity) and math.isnan(ind.dominant_frequency)
    d = ind.to_json()
    json.dumps(d, allow_nan=False)
    assert d["velocity"] is None and d["flags"] == ["no_arrival"]
    zero = compute_indices(make_signal(np.zeros(3000)), L, DRIVE)
    assert "no_arrival" in zero.flags


def test_implausibly_fast_arrival_is_flagged_but_reported():
    s = burst(onset=5e-6, alpha=0.0)  # 50 mm in 5 us = 10 km/s
    ind = compute_indices(make_signal(s), L, DRIVE)
    assert "implausible_velocity" in ind.flags
    assert ind.velocity == pytest.approx(1e4, rel=0.05)
    assert not ind.pickers["threshold"].plausible


def test_gate_cut_by_record_end_is_flagged():
    s = burst(onset=3.0e-4 - 0.6 * T, alpha=0.0, coda=0.0)  # record ends mid-cycle
    ind = compute_indices(make_signal(s), L, DRIVE)
    assert "gate_short" in ind.flags and not ind.gate.complete
    assert math.isfinite(ind.dominant_frequency)  # still reported


def test_low_snr_and_disagreement_are_flagged():
    s = burst(onset=1e-4, alpha=1.0, noise=0.2, seed=4)
    ind = compute_indices(make_signal(s), L, DRIVE)
    assert "low_snr" in ind.flags and ind.snr < 10
    strict = compute_indices(make_signal(burst(alpha=0.6)), L, DRIVE, {"max_picker_spread": 0.001})
    assert "pickers_disagree" in strict.flags and strict.picker_spread > 0.001
    assert strict.picker_spread_all >= strict.picker_spread


def test_settings_defaults_and_validation():
    assert IndexSettings.from_mapping(None) == IndexSettings() == IndexSettings.from_mapping({})
    assert IndexSettings.from_mapping({"picker": "aic"}, picker=None).picker == "aic"
    assert IndexSettings.from_mapping({"picker": "aic"}, picker="first_extremum").picker == "first_extremum"
    for bad in ({"picker": "nope"}, {"threshold_k": -1}, {"peak_fraction": 1.5}, {"min_gate_samples": 2.5},
                {"unknown": 1}, {"threshold_k": "5"}):
        with pytest.raises(ConfigError):
            IndexSettings.from_mapping(bad)
        with pytest.raises(ConfigError):
            IndexSettings.filled(bad)
    # every setting, the given ones as given and the rest at their defaults
    filled = IndexSettings.filled({"detect_fraction": 0.05})
    assert set(filled) == {f.name for f in fields(IndexSettings)}
    assert filled["detect_fraction"] == 0.05 and filled["picker"] == IndexSettings().picker
    assert IndexSettings.filled(None) == IndexSettings.filled({}) == asdict(IndexSettings())


@pytest.mark.parametrize("picker", PICKERS)
def test_every_picker_selectable_and_gate_starts_at_an_onset(picker):
    sig = make_signal(burst(alpha=0.5, noise=0.005))
    ind = compute_indices(sig, L, DRIVE, {"picker": picker})
    assert ind.picker == picker and ind.arrival_time == ind.pickers[picker].arrival_time
    assert ind.gate.start <= ind.first_peak_time  # first_extremum gates from peak_fraction
    assert ind.to_json()["picker"] == picker


# ---------------------------------------------------------------------- properties

burst_params = dict(
    f=st.floats(8e3, 30e3),
    # a box envelope, or a taper wide enough to be one: scipy's tukey overflows (and warns)
    # on 2 / alpha for a subnormal alpha, whose envelope is the box anyway
    alpha=st.one_of(st.just(0.0), st.floats(1e-3, 1.0)),
    onset=st.floats(6e-5, 1.2e-4),
    polarity=st.sampled_from([1, -1]),
)


@hsettings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shift=st.integers(-300, 300), **burst_params)
def test_shift_in_time_shifts_every_arrival(shift, f, alpha, onset, polarity):
    base = burst(onset=onset, f=f, alpha=alpha, polarity=polarity, coda=0.3, n=6000)
    moved = np.zeros_like(base)  # shift with zero fill; nothing non-zero may fall off
    if shift >= 0:
        moved[shift:] = base[:base.size - shift]
        assert not base[base.size - shift:].any()
    else:
        moved[:shift] = base[-shift:]
        assert not base[:-shift].any()
    a = compute_indices(make_signal(base), L, DRIVE)
    b = compute_indices(make_signal(moved), L, DRIVE)
    for name in PICKERS:
        da = b.pickers[name].arrival_time - a.pickers[name].arrival_time
        assert da == pytest.approx(shift * DT, abs=1e-6 * DT), name
    assert b.dominant_frequency == pytest.approx(a.dominant_frequency, rel=1e-9)
    assert b.gate.samples == a.gate.samples


@hsettings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scale=st.floats(1e-6, 1e6), noise=st.floats(0.0, 0.02), **burst_params)
def test_amplitude_scale_changes_no_index(scale, noise, f, alpha, onset, polarity):
    s = burst(onset=onset, f=f, alpha=alpha, polarity=polarity, noise=noise, seed=7)
    a = compute_indices(make_signal(s), L, DRIVE)
    b = compute_indices(make_signal(s * scale), L, DRIVE)
    assert b.velocity == pytest.approx(a.velocity, rel=1e-9)
    assert b.dominant_frequency == pytest.approx(a.dominant_frequency, rel=1e-9)
    assert b.whole_record_frequency == pytest.approx(a.whole_record_frequency, rel=1e-9)
    for name in PICKERS:
        assert b.pickers[name].arrival_time == pytest.approx(a.pickers[name].arrival_time, rel=1e-9)
    assert b.flags == a.flags


# ------------------------------------------------------------------- real fixture

# Recorded when the fixture was made (asdem indices tests/data/smoke_case, default
# settings: picker threshold). REAL_REL is the tolerance: these are deterministic
# functions of a fixed file, so only floating-point noise is allowed.
REAL_REL = 1e-6
REAL_EXPECTED = {
    "velocity": 439.4313018768045,
    "dominant_frequency": 8954.492223244106,
    "whole_record_frequency": 10748.351271205707,
    "arrival_time": 0.00011378342823201431,
    "threshold": 0.00011378342823201431,
    "peak_fraction": 0.00012823994000140662,
    "aic": 0.0001167,
    "first_extremum": 0.00016090989629357285,
}


@pytest.mark.skipif(not (SMOKE / "READY").exists(), reason="real smoke-case fixture not generated yet")
def test_real_smoke_record_reproduces_recorded_indices(tmp_path):
    sig, default = case_signal_and_indices(SMOKE)
    assert sig.referenced and sig.noise == 0.0  # excited - reference is exactly 0 before arrival
    assert sig.sample_interval == pytest.approx(2e-7)
    # the recorded values are those of the earlier defaults (threshold at 1 % of the first
    # wave's peak, one-cycle gate), before the seed study chose others (docs/noise.md)
    before = {"threshold_basis": "first_wave", "threshold_floor": 0.01, "gate": "one_cycle"}
    ind = compute_indices(sig, default.path_length, default.drive_frequency, before)
    for key in ("velocity", "dominant_frequency", "whole_record_frequency", "arrival_time"):
        assert getattr(ind, key) == pytest.approx(REAL_EXPECTED[key], rel=REAL_REL), key
    for name in PICKERS:
        assert ind.pickers[name].arrival_time == pytest.approx(REAL_EXPECTED[name], rel=REAL_REL), name
    # today's defaults, computed independently: the threshold arrival is where |force| first
    # reaches 0.2 % of the record's largest |force| (linearly interpolated); the frequency is
    # the two-cycle gate's
    a = np.abs(sig.force)
    post = sig.time >= 0
    level = 0.002 * a[post].max()
    i = np.flatnonzero(post & (a >= level))[0]
    t_cross = sig.time[i - 1] + (level - a[i - 1]) / (a[i] - a[i - 1]) * (sig.time[i] - sig.time[i - 1])
    assert default.arrival_time == pytest.approx(t_cross, abs=1e-12)
    # velocity = path (the smoke box's 50 mm) / that arrival
    assert default.path_length == 0.05
    assert default.velocity == pytest.approx(0.05 / t_cross, rel=1e-8)
    assert default.dominant_frequency == default.gates["two_cycles"][2]
    ind = default
    # its first lobe, 11.5 % of A_max with no lobe before it (docs/indices.md), is x1.15 of
    # the 10 % detection level: a slightly weaker one and the first wave is the next lobe
    assert ind.flags == ("first_wave_marginal",)
    assert ind.first_wave_margin == pytest.approx(abs(ind.first_peak_amplitude) / (0.1 * a[post].max()), rel=1e-12)
    assert ind.first_wave_margin < 1.2
    assert ind.gate.complete and ind.gate.start < ind.first_peak_time < ind.gate.end
    # physical sanity: the packing filters the 40 kHz drive down
    assert ind.dominant_frequency < DRIVE and ind.whole_record_frequency < DRIVE
    from orchestrator.plots_signal import save_indices_plot

    png = save_indices_plot(sig, ind, tmp_path / "smoke.png")
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize("n", [2, 3, 8, 21, 544, 1215])
@pytest.mark.parametrize("alpha", [0.0, 0.1, 0.25, 0.5, 0.99, 1.0])
def test_tukey_window_equals_scipy(n, alpha):
    from scipy.signal import windows

    from orchestrator.indices import tukey_window

    np.testing.assert_allclose(tukey_window(n, alpha), windows.tukey(n, alpha), rtol=0, atol=1e-12)


# ------------------------------------------------------------------ gate definitions


def test_gate_definitions_end_where_they_say_on_a_plain_burst():
    # a 4-cycle untapered sine burst: one cycle ends one period after the onset, two cycles
    # two periods after, the envelope gate at the burst's end (where its envelope halves),
    # the drive-period gate gate_periods / drive frequency after the onset
    onset = 1e-4
    s = burst(onset=onset, cycles=4.0, alpha=0.0, coda=0.0, n=6000)
    ind = compute_indices(make_signal(s), L, DRIVE, {"gate_periods": 3.0})
    start = ind.gates["one_cycle"][0]
    assert start == pytest.approx(onset, abs=2 * DT)
    assert ind.gates["one_cycle"][1] - onset == pytest.approx(T, abs=3 * DT)
    assert ind.gates["two_cycles"][1] - onset == pytest.approx(2 * T, abs=3 * DT)
    assert ind.gates["drive_periods"][1] - start == pytest.approx(3.0 / DRIVE, abs=DT)
    # Hilbert envelope of a box-gated sine halves at the box edge (Gibbs: within ~T/10)
    assert ind.gates["envelope"][1] - onset == pytest.approx(4 * T, abs=0.1 * T)
    # each gate's frequency is its own spectrum's peak; the longer gates sit closer to the carrier
    f1, f2 = ind.gates["one_cycle"][2], ind.gates["two_cycles"][2]
    assert abs(f2 - F) < abs(f1 - F) and abs(f2 - F) / F < 0.05
    assert ind.dominant_frequency == ind.gates["two_cycles"][2]  # the default gate


@pytest.mark.parametrize("gate", ["one_cycle", "two_cycles", "envelope", "drive_periods"])
def test_selected_gate_gives_the_dominant_frequency_and_the_gate_json(gate):
    ind = compute_indices(make_signal(burst(cycles=4.0)), L, DRIVE, {"gate": gate})
    start, end, f = ind.gates[gate]
    assert ind.dominant_frequency == f
    assert (ind.gate.start, ind.gate.end) == (start, end)
    js = ind.to_json()
    assert js["gates"][gate]["dominant_frequency"] == pytest.approx(f)
    assert set(js["gates"]) == {"one_cycle", "two_cycles", "envelope", "drive_periods"}


def test_envelope_equals_scipy_hilbert():
    from scipy.signal import hilbert

    from orchestrator.indices import envelope

    for n in (255, 256):
        x = np.random.default_rng(n).standard_normal(n)
        np.testing.assert_allclose(envelope(x), np.abs(hilbert(x)), rtol=0, atol=1e-12)


def test_unknown_gate_is_refused():
    with pytest.raises(ConfigError, match="indices.gate"):
        IndexSettings.from_mapping({"gate": "three_cycles"})


def test_every_index_setting_is_documented_with_its_default():
    from dataclasses import fields

    from doc_tables import documented_defaults

    rows = documented_defaults("indices.md")
    for f in fields(IndexSettings):
        assert f.name in rows, f"docs/indices.md does not document indices.{f.name}"
        assert rows[f.name] == f.default, f"indices.{f.name}: docs {rows[f.name]!r}, code {f.default!r}"


def test_a_notch_in_a_lobe_counts_as_a_cycle_unless_cycle_hysteresis_skips_it():
    # three sine cycles; the second positive lobe has a shallow dip through zero to -6 %
    n, npre, t0, amp = 4000, 200, 1e-4, 0.04
    t = (np.arange(n) - npre) * DT
    x = (t - t0) / T
    force = np.where((x >= 0) & (x <= 3), amp * np.sin(2 * np.pi * x), 0.0)
    force[(x > 1.2) & (x < 1.3)] = -0.06 * amp
    sig = make_signal(force, npre=npre)
    ends = {h: compute_indices(sig, L, DRIVE, {"cycle_hysteresis": h}).gates["two_cycles"][1] - t0
            for h in (0.0, 0.05, 0.1)}
    # no hysteresis beyond the threshold level (0.2 % of A_max) takes the dip for a half
    # cycle, and so does 5 %; at 10 % (the default) the dip is part of the lobe and the
    # gate ends two whole cycles after the onset
    assert ends[0.0] == pytest.approx(1.3 * T, abs=3 * DT)
    assert ends[0.05] == pytest.approx(1.3 * T, abs=3 * DT)
    assert ends[0.1] == pytest.approx(2.0 * T, abs=3 * DT)
    assert compute_indices(sig, L, DRIVE).gates["two_cycles"][1] - t0 == ends[0.1]
    for bad in (1.0, -0.1):
        with pytest.raises(ConfigError, match="indices.cycle_hysteresis"):
            IndexSettings.from_mapping({"cycle_hysteresis": bad})


STUDY_BENCH = Path(__file__).parent / "data" / "study_bench_settled"


def study_bench_indices(seed: int, **changes):
    from orchestrator.evaluate import read_case_signal

    sig, wave, settings = read_case_signal(STUDY_BENCH / f"seed{seed}")
    return compute_indices(sig, wave["path_length"], wave["frequency"], {**settings, **changes})


def test_study_bench_first_wave_read_alike_on_two_packings_once_precursor_and_notch_are_skipped():
    # Two real records of the study's bench (seeds 200005 and 200006). Both have a precursor
    # lobe before the main arrival, at 2.8 % and 5.3 % of A_max, and 200006 a notch after it.
    # At 5 % detection with no cycle hysteresis (the defaults until 2026-12-17) the second
    # seed's first wave is its precursor, so its two-cycle gate spans other lobes and its
    # frequency is another feature's.
    before = {s: study_bench_indices(s, detect_fraction=0.05, cycle_hysteresis=0.0) for s in (200005, 200006)}
    a, b = before[200005], before[200006]
    assert b.first_peak_time < a.first_peak_time - 50e-6  # a lobe earlier
    assert abs(b.first_peak_amplitude) < 0.1 * abs(a.first_peak_amplitude)
    assert b.dominant_frequency > 1.4 * a.dominant_frequency
    # first wave = the first lobe past 10 % of A_max; a cycle = swings past 10 %: the defaults
    robust = {s: study_bench_indices(s, detect_fraction=0.1, cycle_hysteresis=0.1)
              for s in (200005, 200006)}
    assert all(study_bench_indices(s).dominant_frequency == robust[s].dominant_frequency for s in robust)
    a, b = robust[200005], robust[200006]
    assert a.first_peak_amplitude < 0 and b.first_peak_amplitude < 0  # the main lobe, both
    assert abs(a.first_peak_time - b.first_peak_time) < 10e-6
    assert abs(a.gate.end - b.gate.end) < 30e-6  # the same four lobes
    assert abs(a.dominant_frequency / b.dominant_frequency - 1) < 0.15
    # velocity: the threshold pick does not depend on which lobe is the first wave
    assert a.velocity == before[200005].velocity and b.velocity == before[200006].velocity


def three_cycles_after(precursor: float, first_lobe: float = 1.0, n: int = 4000, npre: int = 200):
    """Three sine cycles of amplitude 0.04 at t0 = 100 us (their first lobe scaled by
    ``first_lobe``), after a half-sine precursor of ``precursor`` x 0.04 centred 30 us
    before: a record whose first wave is the precursor or the main arrival by amplitude."""
    amp, t0 = 0.04, 1e-4
    t = (np.arange(n) - npre) * DT
    x = (t - t0) / T
    force = np.where((x >= 0) & (x <= 3), amp * np.sin(2 * np.pi * x), 0.0)
    force[(x >= 0) & (x <= 0.5)] *= first_lobe
    width = 10e-6
    on = np.abs(t - (t0 - 30e-6)) < width / 2
    force[on] = -precursor * amp * np.cos(np.pi * (t[on] - (t0 - 30e-6)) / width)
    return make_signal(force, npre=npre)


def test_a_precursor_near_the_detection_level_flags_the_first_wave_as_marginal():
    # at 8 % of A_max, within x1.5 of the 10 % level: another packing's precursor may
    # pass it and become the first wave
    near = compute_indices(three_cycles_after(0.08), L, DRIVE)
    assert near.first_wave_margin == pytest.approx(0.10 / 0.08, rel=0.01)
    assert "first_wave_marginal" in near.flags
    assert "a lobe before the first wave reaches 8.0% of A_max" in near.flag_details["first_wave_marginal"]
    assert "detection level (10.0% of A_max)" in near.flag_details["first_wave_marginal"]
    # at 3 %, x3.3 below it: not marginal; the first wave is the main arrival either way
    far = compute_indices(three_cycles_after(0.03), L, DRIVE)
    assert far.first_wave_margin == pytest.approx(0.10 / 0.03, rel=0.01)
    assert "first_wave_marginal" not in far.flags
    assert far.first_peak_time == pytest.approx(near.first_peak_time, abs=DT)
    # at 12 % the precursor is the first wave, at x1.2 of the level: marginal on its own peak
    over = compute_indices(three_cycles_after(0.12), L, DRIVE)
    assert over.first_peak_time < near.first_peak_time - 20e-6
    assert over.first_wave_margin == pytest.approx(1.2, rel=0.01)
    assert "the first wave's peak is 12.0% of A_max" in over.flag_details["first_wave_marginal"]


def test_a_first_lobe_just_over_the_level_is_marginal_and_the_bound_changes_only_the_flag():
    # no precursor; the main arrival's first lobe at 13 % of A_max (x1.3 of the level):
    # a little weaker and the first wave is the next lobe
    sig = three_cycles_after(0.0, first_lobe=0.13)
    ind = compute_indices(sig, L, DRIVE)
    assert ind.first_wave_margin == pytest.approx(1.3, rel=0.01)
    assert "the first wave's peak is 13.0% of A_max" in ind.flag_details["first_wave_marginal"]
    off = compute_indices(sig, L, DRIVE, {"min_first_wave_margin": 1})
    assert "first_wave_marginal" not in off.flags
    assert (off.velocity, off.dominant_frequency, off.first_wave_margin) == (
        ind.velocity, ind.dominant_frequency, ind.first_wave_margin)
    assert "first_wave_marginal" in compute_indices(sig, L, DRIVE, {"min_first_wave_margin": 1.31}).flags
    assert "first_wave_marginal" not in compute_indices(sig, L, DRIVE, {"min_first_wave_margin": 1.29}).flags
    assert compute_indices(sig, L, DRIVE).to_json()["first_wave_margin"] == pytest.approx(1.3, rel=0.01)
    for bad in (0.99, 0, -1):
        with pytest.raises(ConfigError, match="indices.min_first_wave_margin"):
            IndexSettings.from_mapping({"min_first_wave_margin": bad})


def test_study_bench_the_record_whose_first_wave_moved_a_lobe_was_flagged_as_marginal():
    # the study's bench under the 5 % detection of before 2026-12-17: seed 200006's first
    # wave was its precursor (5.3 % of A_max, x1.06 of the level), a lobe before 200005's
    old = {s: study_bench_indices(s, detect_fraction=0.05, cycle_hysteresis=0.0) for s in (200005, 200006)}
    assert "first_wave_marginal" in old[200006].flags and old[200006].first_wave_margin < 1.1
    assert "the first wave's peak is 5.3% of A_max" in old[200006].flag_details["first_wave_marginal"]
    # 200005's precursor (2.8 %) sits x1.8 below the level, its first wave is the main lobe
    assert "first_wave_marginal" not in old[200005].flags and old[200005].first_wave_margin > 1.5
    # at today's 10 % both first waves are main lobes, far from the level: no flag
    for s in (200005, 200006):
        ind = study_bench_indices(s)
        assert "first_wave_marginal" not in ind.flags and ind.first_wave_margin > 1.5
