"""Parameter bands (orchestrator.bands), the refinement rounds' pure parts and targets
with an uncertainty: hand-worked values and a second method (statsmodels) beside them."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest
import statsmodels.api as sm

from orchestrator import analysis, bands
from orchestrator.calibrate import failed_verdicts, final_verdict, local_box
from orchestrator.campaign import Campaign
from orchestrator.design import Factor

F1, F2 = Factor("x1", 0.0, 10.0), Factor("x2", -5.0, 5.0)


def exact_plane() -> dict[str, analysis.SurfaceFit]:
    """y = 100 + 10 x1c (coded), no noise; x2 does nothing: a 3 x 3 grid."""
    pts = list(itertools.product([0.0, 5.0, 10.0], [-5.0, 0.0, 5.0]))
    table = pd.DataFrame(pts, columns=["x1", "x2"])
    table["y"] = 100 + 10 * (table["x1"] - 5) / 5 + 1e-9 * np.arange(len(table))  # ~exact
    return {"y": analysis.fit_surface(table, [F1, F2], "y", model="linear")}


def test_band_of_an_exact_plane_is_the_measured_sd_worked_by_hand():
    # |100 + 10 c - 105| <= 2  <=>  c in [0.3, 0.7]  <=>  x1 in [6.5, 8.5]; x2 free
    out = bands.parameter_bands(exact_plane(), [F1, F2], [(-1, 1), (-1, 1)], {"y": 105.0}, {"y": 2.0})
    b1, b2 = out["factors"]
    step1 = out["step_coded"]["x1"] * F1.half_range
    assert b1["band_low"] == pytest.approx(6.5, abs=step1) and b1["band_high"] == pytest.approx(8.5, abs=step1)
    assert not b1["unidentified"]
    assert (b2["band_low"], b2["band_high"]) == (-5.0, 5.0) and b2["unidentified"]
    assert out["sd"] == {"y": 2.0} and out["consistent_points"] > 0
    lines = bands.band_summary(out)
    assert "not identified" in lines[1] and "not identified" not in lines[0]


def test_a_band_at_an_end_of_the_range_is_one_sided():
    # |100 + 10 c - 109| <= 2  <=>  c in [0.7, 1.1], cut at 1.0: reaches the high end
    out = bands.parameter_bands(exact_plane(), [F1, F2], [(-1, 1), (-1, 1)], {"y": 109.0}, {"y": 2.0})
    assert bands.band_kinds(out) == {"x1": "one-sided", "x2": "not identified"}
    assert out["factors"][0]["band_high"] == pytest.approx(10.0)
    assert "one side only" in bands.band_summary(out)[0]
    inside = bands.parameter_bands(exact_plane(), [F1, F2], [(-1, 1), (-1, 1)], {"y": 105.0}, {"y": 2.0})
    assert bands.band_kinds(inside)["x1"] == "identified"


def test_a_target_out_of_reach_has_no_band():
    out = bands.parameter_bands(exact_plane(), [F1, F2], [(-1, 1), (-1, 1)], {"y": 200.0}, {"y": 2.0})
    assert out["consistent_points"] == 0
    assert all(b["band_low"] is None and not b["unidentified"] for b in out["factors"])
    assert "no parameter set" in bands.band_summary(out)[0]


def test_two_targets_pin_down_what_one_leaves_free():
    # y1 = 10 + x1c + x2c, y2 = 10 + x1c - x2c (exact): y1 = 10.5, y2 = 9.5 -> x1c = 0, x2c = 0.5
    pts = list(itertools.product([0.0, 5.0, 10.0], [-5.0, 0.0, 5.0]))
    table = pd.DataFrame(pts, columns=["x1", "x2"])
    c1, c2 = (table["x1"] - 5) / 5, table["x2"] / 5
    table["y1"] = 10 + c1 + c2 + 1e-9 * np.arange(9)
    table["y2"] = 10 + c1 - c2 - 1e-9 * np.arange(9)
    models = {r: analysis.fit_surface(table, [F1, F2], r, model="linear") for r in ("y1", "y2")}
    # y1 alone = 10: the diagonal c1 + c2 = 0 crosses the whole square
    one = bands.parameter_bands(models, [F1, F2], [(-1, 1), (-1, 1)], {"y1": 10.0}, {"y1": 0.1})
    assert all(b["unidentified"] for b in one["factors"])
    both = bands.parameter_bands(models, [F1, F2], [(-1, 1), (-1, 1)], {"y1": 10.5, "y2": 9.5},
                                 {"y1": 0.1, "y2": 0.1})
    b1, b2 = both["factors"]
    # |c1 + c2 - 0.5| <= 0.1 and |c1 - c2 + 0.5| <= 0.1: a square of half-diagonal 0.1
    assert -0.1 - 0.01 <= F1.to_coded(b1["band_low"]) <= -0.09 and 0.09 <= F1.to_coded(b1["band_high"]) <= 0.11
    assert 0.39 <= F2.to_coded(b2["band_low"]) <= 0.41 and 0.59 <= F2.to_coded(b2["band_high"]) <= 0.61


def test_prediction_se_is_statsmodels_se_of_a_new_observation():
    rng = np.random.default_rng(3)
    pts = np.array(list(itertools.product([-1, 0, 1], repeat=2)) * 2, dtype=float)
    table = pd.DataFrame({"x1": F1.to_natural(pts[:, 0]), "x2": F2.to_natural(pts[:, 1])})
    table["y"] = 5 + 2 * pts[:, 0] - pts[:, 1] + 0.5 * pts[:, 0] * pts[:, 1] + rng.normal(0, 0.3, len(pts))
    fit = analysis.fit_surface(table, [F1, F2], "y", model="interaction")
    new = np.array([[0.3, -0.7], [1.0, 1.0], [0.0, 0.0]])
    X = sm.add_constant(np.column_stack([pts, pts[:, 0] * pts[:, 1]]))
    ols = sm.OLS(table["y"].to_numpy(), X).fit()
    Xn = sm.add_constant(np.column_stack([new, new[:, 0] * new[:, 1]]), has_constant="add")
    pred = ols.get_prediction(Xn)
    expected = np.sqrt(pred.se_mean ** 2 + ols.scale)  # SE of one new observation
    assert bands.prediction_se(fit, new) == pytest.approx(expected, rel=1e-9)
    # a fit to means of 2 runs: the run variance is twice the point mean's
    expected2 = np.sqrt(pred.se_mean ** 2 + 2 * ols.scale)
    assert bands.prediction_se(fit, new, per_point=2) == pytest.approx(expected2, rel=1e-9)


def test_the_band_widens_to_the_model_error_when_that_is_larger():
    rng = np.random.default_rng(4)
    pts = np.array(list(itertools.product([-1, 0, 1], repeat=2)) * 2, dtype=float)
    table = pd.DataFrame({"x1": F1.to_natural(pts[:, 0]), "x2": F2.to_natural(pts[:, 1])})
    table["y"] = 100 + 10 * pts[:, 0] + rng.normal(0, 1.0, len(pts))
    fits = {"y": analysis.fit_surface(table, [F1, F2], "y", model="linear")}
    narrow = bands.parameter_bands(fits, [F1, F2], [(-1, 1), (-1, 1)], {"y": 100.0}, {"y": 0.0})
    wide = bands.parameter_bands(fits, [F1, F2], [(-1, 1), (-1, 1)], {"y": 100.0}, {"y": 5.0})
    lo, hi = narrow["half_width"]["y"]
    assert 0 < lo <= hi < 5.0  # the model's own error (about the residual SD)
    assert wide["half_width"]["y"] == [5.0, 5.0]
    n1, w1 = narrow["factors"][0], wide["factors"][0]
    assert w1["band_low"] < n1["band_low"] < n1["band_high"] < w1["band_high"]


def test_local_box_stays_inside_the_region():
    # centre 0.9 coded with half width 0.5 inside [-1, 1]: moved to 0.5; a narrow widened
    # bound (-1, -0.6) caps the half width at 0.2
    centre, half = local_box([F1, F2], [(-1, 1), (-1.0, -0.6)], {"x1": F1.to_natural(0.9), "x2": -5.0}, 0.5)
    assert centre == pytest.approx([0.5, -0.8]) and half == pytest.approx([0.5, 0.2])
    centre, _ = local_box([F1], [(-1, 1)], {"x1": F1.to_natural(-0.1)}, 0.25)
    assert centre == pytest.approx([-0.1])


def _row(label, response, verdict, error=1.0, tol=3.0):
    return {"optimum": label, "response": response, "verdict": verdict, "error_pct": error, "tolerance_pct": tol}


def test_failed_verdicts_and_the_final_answer():
    table = [_row("all", "velocity", "pass"), _row("all", "dominant_frequency", "fail", 7.0, 5.0),
             _row("velocity alone", "velocity", "fail")]
    assert failed_verdicts(table, "all") == ["dominant_frequency"]
    assert failed_verdicts(table, "velocity alone") == ["velocity"]
    assert failed_verdicts([_row("all", "velocity", "no runs")], "all") == ["velocity"]
    assert failed_verdicts([_row("all", "velocity", None)], "all") == []  # no tolerance: no verdict
    opt = {"optimum": {"natural": {"x1": 1.0}}}
    out = {"optimize": {"optima": {"all": opt}}, "verify": {"table": table}, "rounds": []}
    v = final_verdict(out)
    assert v["round"] == 0 and v["passed"] is False and len(v["rows"]) == 2
    round1 = {"label": "all, round 1", "optimum": {"optimum": {"natural": {"x1": 2.0}}},
              "verify": {"table": [_row("all, round 1", "velocity", "pass"),
                                   _row("all, round 1", "dominant_frequency", "pass")]}}
    v = final_verdict({**out, "rounds": [round1]})
    assert v["round"] == 1 and v["passed"] is True and v["parameters"] == {"x1": 2.0}


CAMPAIGN = {"base_case": "demo.toml", "factors": [{"name": "soil.density", "low": 1, "high": 2},
                                                  {"name": "soil.friction", "low": 0.3, "high": 0.7}]}


def test_targets_with_an_sd_and_plain_numbers_side_by_side():
    c = Campaign.model_validate({**CAMPAIGN, "responses": {"velocity": {"value": 507.0, "sd": 10.0},
                                                           "dominant_frequency": 18000.0}})
    assert c.responses == {"velocity": 507.0, "dominant_frequency": 18000.0}
    assert c.response_sd == {"velocity": 10.0}
    # the stored form reads back the same
    again = Campaign.model_validate(c.model_dump(mode="json"))
    assert again.responses == c.responses and again.response_sd == c.response_sd


@pytest.mark.parametrize("target, words", [
    ({"value": 507.0, "sdd": 1.0}, ["responses.velocity", "sdd"]),
    ({"value": "507"}, ["responses.velocity", "value"]),
    ({"sd": 1.0}, ["responses.velocity", "value"]),
    ({"value": 507.0, "sd": -1.0}, ["responses.velocity", "sd"]),
])
def test_a_bad_target_names_its_field(target, words):
    with pytest.raises(ValueError) as e:
        Campaign.model_validate({**CAMPAIGN, "responses": {"velocity": target}})
    assert all(w in str(e.value) for w in words), str(e.value)


def test_refinement_seeds_stay_fresh_and_in_range():
    c = Campaign.model_validate({**CAMPAIGN, "responses": {"velocity": 500.0}})
    assert c.round_verify_seeds(0) == c.verify_seeds and c.round_verify_seeds(2) == [s + 2000 for s in c.verify_seeds]
    with pytest.raises(ValueError, match="refinement round 1.*largest seed"):
        Campaign.model_validate({**CAMPAIGN, "responses": {"velocity": 500.0},
                                 "verify": {"runs": 1, "seeds": [1_999_999]}})
