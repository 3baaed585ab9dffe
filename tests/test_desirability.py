"""Desirability: hand-computed d values, geometric means, and optimisation on fits
whose optimum is known analytically."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from orchestrator.analysis import fit_surface
from orchestrator.design import Factor, box_behnken
from orchestrator.desirability import Goal, optimize, overall_desirability
from orchestrator.errors import ConfigError


def g(kind, **kw):
    return Goal("y", kind, **kw)


def test_maximize_minimize_hand_values():
    mx = g("maximize", low=0, high=10)
    np.testing.assert_allclose(mx.d([-1, 0, 5, 10, 12]), [0, 0, 0.5, 1, 1])
    np.testing.assert_allclose(g("maximize", low=0, high=10, weight=2).d([5]), [0.25])
    mn = g("minimize", low=0, high=10, weight=0.5)
    np.testing.assert_allclose(mn.d([-1, 0, 7.5, 10, 11]), [1, 1, 0.5, 0, 0])


def test_target_and_range_hand_values():
    t = g("target", target=5, low=0, high=10)
    np.testing.assert_allclose(t.d([-1, 0, 2.5, 5, 7.5, 10, 11]), [0, 0, 0.5, 1, 0.5, 0, 0])
    t2 = g("target", target=4, low=0, high=10, weight=2, weight_upper=1)
    np.testing.assert_allclose(t2.d([2, 7]), [0.25, 0.5])
    r = g("range", low=1, high=2)
    np.testing.assert_allclose(r.d([0.5, 1, 1.5, 2, 3]), [0, 1, 1, 1, 0])


def linear_fits():
    """Two exact planes on a 3-factor BBD (tiny noise so the ANOVA is defined)."""
    fs = [Factor("A", 0.05, 0.45), Factor("B", 5e8, 2.5e9), Factor("soil.restitution", 0.3, 0.7)]
    d = box_behnken(fs, center=5)
    x = d.coded
    noise = np.random.default_rng(0).normal(0, 1e-6, (17, 2))
    df = pd.DataFrame(d.natural, columns=[f.name for f in fs])
    df["y1"] = 10 + 2 * x[:, 0] + 1 * x[:, 1] + noise[:, 0]
    df["y2"] = 5 - 1 * x[:, 0] + 3 * x[:, 2] + noise[:, 1]
    return {r: fit_surface(df, fs, r, model="linear") for r in ("y1", "y2")}, fs


def test_default_limits_are_observed_extremes_and_geometric_mean():
    fits, _ = linear_fits()
    goals = [Goal("y1", "maximize"), Goal("y2", "minimize", importance=2)]
    x = np.array([[0.0, 0.0, 0.0]])
    # y1 = 10 in [7, 13] -> d1 = 0.5 ; y2 = 5 in [1, 9] -> d2 = 0.5 ; D = 0.5
    assert overall_desirability(fits, goals, x)[0] == pytest.approx(0.5, abs=1e-5)
    x2 = np.array([[1.0, 1.0, -1.0]])  # y1 = 13 -> 1 ; y2 = 1 -> 1
    assert overall_desirability(fits, goals, x2)[0] == pytest.approx(1.0, abs=1e-5)
    x3 = np.array([[0.5, 0.0, 0.0]])  # y1 = 11 -> 4/6 ; y2 = 4.5 -> 4.5/8
    want = ((4 / 6) * (4.5 / 8) ** 2) ** (1 / 3)
    assert overall_desirability(fits, goals, x3)[0] == pytest.approx(want, abs=1e-5)


def test_range_goal_is_a_constraint_not_in_mean():
    fits, _ = linear_fits()
    goals = [Goal("y1", "maximize"), Goal("y2", "range", low=4, high=6)]
    D = overall_desirability(fits, goals, np.array([[0.5, 0, 0], [0.5, 0, 1]]))
    np.testing.assert_allclose(D, [4 / 6, 0], atol=1e-5)


def test_maximize_reaches_the_corner():
    fits, fs = linear_fits()
    o = optimize(fits, [Goal("y1", "maximize")], seed=1)
    assert o.coded["A"] == pytest.approx(1, abs=1e-3) and o.coded["B"] == pytest.approx(1, abs=1e-3)
    assert o.natural["B"] == pytest.approx(2.5e9, rel=1e-3)
    assert o.desirability == pytest.approx(1, abs=1e-3)


def test_target_has_many_solutions_and_alternatives_are_distinct():
    fits, fs = linear_fits()
    o = optimize(fits, [Goal("y1", "target", target=11)], seed=2, n_alternatives=4)
    assert o.desirability > 0.999 and o.predicted["y1"] == pytest.approx(11, abs=1e-2)
    assert len(o.alternatives) >= 2
    pts = [np.array(list(o.coded.values()))] + [np.array(list(a.coded.values())) for a in o.alternatives]
    for i in range(len(pts)):
        for j in range(i):
            assert np.linalg.norm(pts[i] - pts[j]) > 0.2
    for a in o.alternatives:
        assert a.desirability >= o.desirability - 0.05
        assert a.predicted["y1"] == pytest.approx(fits["y1"].predict(np.array(list(a.coded.values())))[0])


def test_widening_a_range_beyond_the_design_reaches_the_target():
    fits, fs = linear_fits()
    # y2 = 5 - A + 3 R; with A = -1, R = 1 the maximum in the design is 9 (limits 1..9):
    # a target of 10 is out of reach, but with R up to 1.5 coded (0.3..0.8) it is met
    # at A = -1, R = 4/3 (natural 0.5 + 4/3 * 0.2).
    goal = Goal("y2", "target", target=10.0)
    inside = optimize(fits, [goal], seed=3)
    assert inside.desirability < 0.95
    wide = optimize(fits, [goal], bounds_coded={"soil.restitution": (-1, 1.5)}, seed=3)
    assert wide.desirability > 0.999
    assert wide.predicted["y2"] == pytest.approx(10, abs=1e-2)
    assert wide.natural["soil.restitution"] <= 0.8 + 1e-9
    assert wide.bounds_natural["soil.restitution"] == pytest.approx((0.3, 0.8))
    j = wide.to_json()
    assert set(j) >= {"optimum", "desirability", "individual", "predicted", "alternatives"}
    assert set(j["optimum"]) == {"coded", "natural"}


def test_two_targets_on_quadratic_surfaces():
    fs = [Factor("A", 0, 1), Factor("B", 0, 1), Factor("C", 0, 1)]
    d = box_behnken(fs, center=5)
    x = d.coded
    e = np.random.default_rng(4).normal(0, 1e-4, (17, 2))
    df = pd.DataFrame(x, columns=["A", "B", "C"])
    df["v"] = 500 + 20 * x[:, 0] + 10 * x[:, 1] - 5 * x[:, 0] ** 2 + e[:, 0]
    df["f"] = 18 + 1 * x[:, 1] - 1 * x[:, 2] + e[:, 1]
    fits = {r: fit_surface(df, ["A", "B", "C"], r) for r in ("v", "f")}
    o = optimize(fits, [Goal("v", "target", target=507), Goal("f", "target", target=18.2)], seed=5)
    assert o.desirability > 0.999
    x0 = np.array([[o.coded[n] for n in "ABC"]])
    assert fits["v"].predict(x0)[0] == pytest.approx(507, abs=0.05)
    assert fits["f"].predict(x0)[0] == pytest.approx(18.2, abs=0.01)


def test_bad_goals_refused():
    fits, _ = linear_fits()
    with pytest.raises(ConfigError, match="'nope'"):
        optimize(fits, [Goal("nope", "maximize")])
    with pytest.raises(ConfigError, match="kind"):
        Goal("y1", "biggest")
    with pytest.raises(ConfigError, match="target"):
        Goal("y1", "target")
    with pytest.raises(ConfigError, match="outside"):
        optimize(fits, [Goal("y1", "target", target=100, low=0, high=20)])
    with pytest.raises(ConfigError, match="'Z'"):
        optimize(fits, [Goal("y1", "maximize")], bounds_coded={"Z": (-1, 1)})
