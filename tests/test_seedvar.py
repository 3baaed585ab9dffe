"""The packing seed's variance component (orchestrator.seedvar) and the fresh-seed
intervals built on it (orchestrator.intervals, bands): on the demo calibration's real
surface runs (tests/data/surface) and on simulated designs with a known truth."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from orchestrator import analysis, bands, design as doe, intervals, seedvar
from orchestrator.calibrate import point_means

DATA = Path(__file__).parent / "data" / "surface" / "demo-surface-shared-seeds.csv"
DEMO_FACTORS = [doe.Factor("soil.shear_modulus", 5e8, 2.5e9), doe.Factor("soil.density", 1650, 3650),
                doe.Factor("soil.friction", 0.3, 0.7)]
RESPONSES = ["velocity", "dominant_frequency"]


def demo_runs() -> pd.DataFrame:
    return pd.read_csv(DATA)


def fit_means(runs: pd.DataFrame, factors, response: str) -> analysis.SurfaceFit:
    """The surface as the calibration fits it when the seeds are shared: to point means."""
    return analysis.fit_surface(point_means(runs, RESPONSES if response in RESPONSES else [response]),
                                factors, response, model="quadratic")


def test_the_demo_design_has_a_seed_component_the_point_means_cannot_see():
    runs = demo_runs()
    fit = fit_means(runs, DEMO_FACTORS, "velocity")
    base = seedvar.seed_variance(fit, runs)
    assert base is not None and (base.seeds, base.runs, base.df) == (6, 30, 5)
    # one seed's packing 40 m/s faster at every point, centre repeats' seeds alike, so that
    # every point mean moves by the same 20 m/s: the mean fit's residual does not change ...
    shifted = runs.copy()
    shifted.loc[shifted.seed.isin([1, 1001, 2001]), "velocity"] += 40.0
    moved = fit_means(shifted, DEMO_FACTORS, "velocity")
    assert moved.std_dev == pytest.approx(fit.std_dev, rel=1e-9)
    # ... but the seed's variance does, and the scatter within a seed does not
    after = seedvar.seed_variance(moved, shifted)
    assert after.variance > base.variance + 100.0
    assert after.within == pytest.approx(base.within, rel=1e-9)


def test_one_seed_or_a_seed_per_run_gives_nothing_to_separate():
    runs = demo_runs()
    fit = fit_means(runs, DEMO_FACTORS, "velocity")
    assert seedvar.seed_variance(fit, runs.assign(seed=1)) is None
    assert seedvar.seed_variance(fit, runs.assign(seed=np.arange(len(runs)))) is None
    assert seedvar.seed_variance(fit, runs.drop(columns="seed")) is None


# ------------------------------------------------------------------- simulated designs

FACTORS = [doe.Factor(n, -1, 1) for n in "abc"]
X0 = np.array([0.3, -0.2, 0.1])


def truth(x: np.ndarray) -> np.ndarray:
    return 400 + 60 * x[..., 0] - 80 * x[..., 1] + 20 * x[..., 2] + 15 * x[..., 0] ** 2 - 10 * x[..., 0] * x[..., 1]


def simulated_runs(rng: np.random.Generator, seeds: int, sd_seed: float, sd_within: float) -> pd.DataFrame:
    """A Box-Behnken design (3 centre points) at ``seeds`` shared seeds, the repeated centre
    points at seeds of their own (+1000 per repeat, as calibrate.design_cases plans them)."""
    coded = doe.box_behnken(FACTORS, center=3, seed=1, randomize=False).coded
    shift: dict[int, float] = {}
    repeats: dict[tuple, int] = {}
    rows = []
    for i, x in enumerate(coded):
        k = repeats.get(tuple(x), 0)
        repeats[tuple(x)] = k + 1
        for r in range(1, seeds + 1):
            seed = r + 1000 * k
            shift.setdefault(seed, rng.normal(0, sd_seed))
            rows.append({"run": i + 1, "seed": seed, "a": x[0], "b": x[1], "c": x[2],
                         "y": float(truth(x)) + shift[seed] + rng.normal(0, sd_within)})
    return pd.DataFrame(rows)


def test_the_estimate_finds_a_known_seed_variance():
    runs = simulated_runs(np.random.default_rng(3), seeds=20, sd_seed=8.0, sd_within=5.0)
    est = seedvar.seed_variance(fit_means(runs, FACTORS, "y"), runs)
    assert est.seeds == 20 + 2 * 20  # the shared seeds and the two centre repeats' own
    assert est.sd == pytest.approx(8.0, rel=0.35)
    assert math.sqrt(est.within) == pytest.approx(5.0, rel=0.15)


def test_fresh_seed_intervals_add_the_seed_variance_to_each_term():
    runs = demo_runs()
    fit = fit_means(runs, DEMO_FACTORS, "velocity")
    seed = seedvar.seed_variance(fit, runs)
    point = {"soil.shear_modulus": 0.2, "soil.density": -0.4, "soil.friction": 0.1}
    m, b = 3, 2
    old = intervals.confirmation_intervals(fit, point, m=m, per_point=b)
    new = intervals.confirmation_intervals(fit, point, m=m, per_point=b, seed=seed)
    s2, vb = fit.std_dev ** 2, seed.variance
    h = (old.se_mean / fit.std_dev) ** 2
    assert old.se_prediction == pytest.approx(math.sqrt(s2 * (b / m + h)))
    assert old.seed is None and old.df_prediction == old.df
    assert new.se_prediction == pytest.approx(math.sqrt(s2 * (b / m + h) + vb * (1 / m + 1 / b)))
    assert new.se_mean == pytest.approx(math.sqrt(s2 * h + vb / b))
    # Satterthwaite: between the smaller part's df and the sum of both
    assert min(old.df, seed.df) <= new.df_prediction <= old.df + seed.df
    assert new.prediction_interval[0] < old.prediction_interval[0] < old.prediction_interval[1] \
        < new.prediction_interval[1]
    assert new.tolerance_interval[1] - new.tolerance_interval[0] > old.tolerance_interval[1] - old.tolerance_interval[0]
    # a fit to single runs (per_point 1) has each run's seed in its residual already
    single = intervals.confirmation_intervals(fit, point, m=m, per_point=1, seed=seed)
    assert single.seed is None and single.se_prediction == pytest.approx(math.sqrt(s2 * (1 / m + h)))
    # the parameter bands' run SE alike
    coded = np.array([[0.2, -0.4, 0.1]])
    assert bands.prediction_se(fit, coded, b, vb)[0] == pytest.approx(math.sqrt(s2 * (b + h) + vb * (1 + 1 / b)))
    assert bands.prediction_se(fit, coded, 1, vb)[0] == pytest.approx(math.sqrt(s2 * (1 + h)))


def coverage(sd_seed: float, reps: int = 300, m: int = 3, b: int = 2) -> tuple[float, float]:
    """How often the 95 % prediction interval for the mean of m fresh-seed runs at X0 holds
    that mean: without and with the seed's variance, over ``reps`` simulated designs."""
    rng = np.random.default_rng(7)
    hits_without = hits_with = 0
    for _ in range(reps):
        runs = simulated_runs(rng, seeds=b, sd_seed=sd_seed, sd_within=6.0)
        fit = fit_means(runs, FACTORS, "y")
        seed = seedvar.seed_variance(fit, runs)
        future = float(truth(X0)) + float(np.mean(rng.normal(0, sd_seed, m) + rng.normal(0, 6.0, m)))
        lo, hi = intervals.confirmation_intervals(fit, X0, m=m, per_point=b).prediction_interval
        hits_without += lo <= future <= hi
        lo, hi = intervals.confirmation_intervals(fit, X0, m=m, per_point=b, seed=seed).prediction_interval
        hits_with += lo <= future <= hi
    return hits_without / reps, hits_with / reps


def test_fresh_seed_prediction_intervals_cover_when_the_seed_varies():
    """The demo's design (2 shared seeds, 3 centre points, 3 verification runs) with a seed
    SD twice the within-seed one: the interval without the seed's variance falls short of
    95 %, the one with it holds (300 designs: a binomial SE of ~1.3 %)."""
    without, with_seed = coverage(sd_seed=12.0)
    assert without <= 0.90
    assert with_seed >= 0.93


def test_fresh_seed_prediction_intervals_stay_at_95_percent_without_a_seed_effect():
    without, with_seed = coverage(sd_seed=0.0)
    assert 0.92 <= without <= 0.98
    assert 0.92 <= with_seed <= 0.98
