"""Analysis checked against independent computations: hand arithmetic, statsmodels'
anova_lm and formula OLS, leave-one-out refits, and synthetic data with known truth."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pandas as pd
import pytest
import statsmodels.formula.api as smf
from statsmodels.stats.anova import anova_lm

from orchestrator.analysis import fit_surface, reduce_terms, screening_anova
from orchestrator.design import Factor, box_behnken, plackett_burman
from orchestrator.errors import ConfigError


def rows(fit):
    return {r.source: r for r in fit.anova}


# ---------------------------------------------------------------- hand-computed 2^2


@pytest.fixture
def two_by_two():
    # 2^2 factorial, two replicates per corner (values chosen for hand arithmetic)
    a = [-1, -1, 1, 1, -1, -1, 1, 1]
    b = [-1, -1, -1, -1, 1, 1, 1, 1]
    y = [20, 22, 30, 32, 25, 27, 40, 38]
    return pd.DataFrame({"A": a, "B": b, "y": y})


def test_hand_computed_2x2_interaction_model(two_by_two):
    fit = fit_surface(two_by_two, ["A", "B"], "y", model="interaction")
    r = rows(fit)
    # contrasts: A = 140 - 94 = 46, B = 130 - 104 = 26, AB = 120 - 114 = 6; SS = c^2 / 8
    assert r["A"].ss == pytest.approx(264.5)
    assert r["B"].ss == pytest.approx(84.5)
    assert r["A*B"].ss == pytest.approx(4.5)
    assert r["Model"].ss == pytest.approx(353.5) and r["Model"].df == 3
    # each replicate pair differs by 2: SS 2 each, 4 pairs
    assert r["Residual"].ss == pytest.approx(8.0) and r["Residual"].df == 4
    assert r["Pure Error"].ss == pytest.approx(8.0) and r["Pure Error"].df == 4
    assert "Lack of Fit" not in r  # no df left for it
    assert r["Cor Total"].ss == pytest.approx(361.5) and r["Cor Total"].df == 7
    assert r["A"].f == pytest.approx(264.5 / 2.0)
    c = fit.coded_coefficients()
    assert c == pytest.approx({"Intercept": 29.25, "A": 5.75, "B": 3.25, "A*B": 0.75})
    assert fit.r2 == pytest.approx(353.5 / 361.5)
    assert fit.adj_r2 == pytest.approx(1 - 2.0 / (361.5 / 7))
    assert fit.contribution_pct()["A"] == pytest.approx(100 * 264.5 / 361.5)
    assert fit.cv_pct == pytest.approx(100 * np.sqrt(2.0) / 29.25)


def test_hand_computed_2x2_linear_model_lack_of_fit(two_by_two):
    fit = fit_surface(two_by_two, ["A", "B"], "y", model="linear")
    r = rows(fit)
    assert r["Residual"].ss == pytest.approx(12.5) and r["Residual"].df == 5
    assert r["Lack of Fit"].ss == pytest.approx(4.5) and r["Lack of Fit"].df == 1
    assert r["Lack of Fit"].f == pytest.approx(4.5 / 2.0)
    assert r["Pure Error"].ss == pytest.approx(8.0)
    assert r["A"].f == pytest.approx(264.5 / 2.5)


def test_natural_units_columns(two_by_two):
    nat = two_by_two.assign(A=two_by_two.A * 0.2 + 0.5, B=two_by_two.B * 1e9 + 1.5e9)
    fit = fit_surface(nat, ["A", "B"], "y", model="interaction", levels={"A": (0.3, 0.7), "B": (5e8, 2.5e9)})
    assert fit.coded_coefficients()["A"] == pytest.approx(5.75)
    # natural-unit coefficients equal the least-squares fit on the natural columns. The
    # interaction model is saturated on the 2x2 cell means, so that fit passes through
    # them and is solved exactly here in rationals. (A direct OLS on columns of 0.5 and
    # 1e9 is conditioned ~1e10: statsmodels' own intercept is off by 1.2e-6 relative on
    # one machine here, and within 1e-6 on others.)
    cell = {(Fraction(a), Fraction(b)): Fraction(int(g.y.sum()), len(g)) for (a, b), g in nat.groupby(["A", "B"])}
    (a1, a2), (b1, b2) = sorted({a for a, _ in cell}), sorted({b for _, b in cell})
    ab = (cell[a2, b2] - cell[a2, b1] - cell[a1, b2] + cell[a1, b1]) / ((a2 - a1) * (b2 - b1))
    a = (cell[a2, b1] - cell[a1, b1]) / (a2 - a1) - ab * b1
    b = (cell[a1, b2] - cell[a1, b1]) / (b2 - b1) - ab * a1
    exact = {"Intercept": cell[a1, b1] - a * a1 - b * b1 - ab * a1 * b1, "A": a, "B": b, "A*B": ab}
    n = fit.natural_coefficients()
    for name, value in exact.items():
        assert n[name] == pytest.approx(float(value), rel=1e-9), name


# ---------------------------------------------------------------- BBD vs statsmodels


def bbd_table(seed=0, center=5, noise=1.0, coefs=None, reps=1):
    fs = [Factor("A", 0.05, 0.45), Factor("B", 5e8, 2.5e9), Factor("C", 0.3, 0.7)]
    d = box_behnken(fs, center=center)
    x = np.vstack([d.coded] * reps)
    b = coefs or dict(b0=450, A=40, B=30, C=-10, AB=5, AC=0, BC=0, AA=-8, BB=0, CC=0)
    y = (
        b["b0"] + b["A"] * x[:, 0] + b["B"] * x[:, 1] + b["C"] * x[:, 2]
        + b["AB"] * x[:, 0] * x[:, 1] + b["AC"] * x[:, 0] * x[:, 2] + b["BC"] * x[:, 1] * x[:, 2]
        + b["AA"] * x[:, 0] ** 2 + b["BB"] * x[:, 1] ** 2 + b["CC"] * x[:, 2] ** 2
    )
    y = y + np.random.default_rng(seed).normal(0, noise, len(y))
    return pd.DataFrame({"A": x[:, 0], "B": x[:, 1], "C": x[:, 2], "y": y}), fs


QUAD = "y ~ A + B + C + A:B + A:C + B:C + I(A**2) + I(B**2) + I(C**2)"
SM_NAMES = {"A*B": "A:B", "A*C": "A:C", "B*C": "B:C", "A^2": "I(A ** 2)", "B^2": "I(B ** 2)", "C^2": "I(C ** 2)"}


def test_quadratic_anova_matches_statsmodels_type3():
    df, _ = bbd_table(seed=3)
    fit = fit_surface(df, ["A", "B", "C"], "y", model="quadratic")
    ols = smf.ols(QUAD, df).fit()
    ref = anova_lm(ols, typ=3)
    r = rows(fit)
    for t in fit.terms:
        key = SM_NAMES.get(t.name, t.name)
        assert r[t.name].ss == pytest.approx(ref.loc[key, "sum_sq"], rel=1e-9)
        assert r[t.name].f == pytest.approx(ref.loc[key, "F"], rel=1e-9)
        assert r[t.name].p == pytest.approx(ref.loc[key, "PR(>F)"], rel=1e-7)
    assert r["Residual"].ss == pytest.approx(ols.ssr)
    assert r["Model"].ss == pytest.approx(ols.ess)
    assert r["Model"].f == pytest.approx(ols.fvalue) and r["Model"].p == pytest.approx(ols.f_pvalue)
    assert fit.r2 == pytest.approx(ols.rsquared) and fit.adj_r2 == pytest.approx(ols.rsquared_adj)
    coded = fit.coded_coefficients()
    for t in fit.terms:
        assert coded[t.name] == pytest.approx(ols.params[SM_NAMES.get(t.name, t.name)])


def test_press_and_pred_r2_from_leave_one_out_refits():
    df, _ = bbd_table(seed=4)
    fit = fit_surface(df, ["A", "B", "C"], "y")
    press = 0.0
    for i in range(len(df)):
        m = smf.ols(QUAD, df.drop(index=i)).fit()
        press += (df.y[i] - m.predict(df.iloc[[i]]).iloc[0]) ** 2
    assert fit.press == pytest.approx(press, rel=1e-8)
    sst = ((df.y - df.y.mean()) ** 2).sum()
    assert fit.pred_r2 == pytest.approx(1 - press / sst)


def test_adequate_precision_definition():
    df, _ = bbd_table(seed=5)
    fit = fit_surface(df, ["A", "B", "C"], "y")
    ols = smf.ols(QUAD, df).fit()
    yhat = ols.fittedvalues
    expected = (yhat.max() - yhat.min()) / np.sqrt(10 * ols.mse_resid / len(df))
    assert fit.adeq_precision == pytest.approx(expected)


def test_pure_error_is_centre_point_scatter():
    df, _ = bbd_table(seed=6)
    fit = fit_surface(df, ["A", "B", "C"], "y")
    centre = df.y[(df.A == 0) & (df.B == 0) & (df.C == 0)]
    r = rows(fit)
    assert r["Pure Error"].ss == pytest.approx(((centre - centre.mean()) ** 2).sum())
    assert r["Pure Error"].df == 4 and r["Lack of Fit"].df == 3
    assert r["Lack of Fit"].ss + r["Pure Error"].ss == pytest.approx(r["Residual"].ss)


def test_recovers_known_coefficients():
    truth = dict(b0=450, A=40, B=30, C=-10, AB=5, AC=2, BC=-3, AA=-8, BB=4, CC=1.5)
    df, _ = bbd_table(seed=7, noise=0.5, coefs=truth, reps=2)
    fit = fit_surface(df, ["A", "B", "C"], "y")
    c = fit.coded_coefficients()
    name = {"b0": "Intercept", "AB": "A*B", "AC": "A*C", "BC": "B*C", "AA": "A^2", "BB": "B^2", "CC": "C^2"}
    se = dict(zip(["Intercept", *[t.name for t in fit.terms]], fit.bse))
    for k, v in truth.items():
        n = name.get(k, k)
        assert abs(c[n] - v) < 4 * se[n], (n, c[n], v)


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_lack_of_fit_insignificant_when_model_is_right(seed):
    df, _ = bbd_table(seed=seed, noise=1.0, reps=2)
    fit = fit_surface(df, ["A", "B", "C"], "y")
    assert rows(fit)["Lack of Fit"].p > 0.01


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_lack_of_fit_significant_when_square_left_out(seed):
    df, _ = bbd_table(seed=seed, noise=1.0, reps=2)  # truth has A^2 = -8
    fit = fit_surface(df, ["A", "B", "C"], "y", model="interaction")
    assert rows(fit)["Lack of Fit"].p < 0.001


def test_reduction_removes_null_terms_and_refits():
    df, _ = bbd_table(seed=8, noise=0.5, reps=2)  # truth: AC = BC = BB = CC = 0
    full = fit_surface(df, ["A", "B", "C"], "y")
    red = reduce_terms(full, alpha=0.05)
    kept = {t.name for t in red.terms}
    assert {"A", "B", "C", "A*B", "A^2"} <= kept
    assert all(p <= 0.05 for p in red.pvalues[1:])
    assert [t for t, _ in red.removed] and all(p > 0.05 for _, p in red.removed)
    # the reduced model is exactly an OLS with the kept terms
    sm_terms = [SM_NAMES.get(t.name, t.name) for t in red.terms]
    ols = smf.ols("y ~ " + " + ".join(sm_terms).replace("I(A ** 2)", "I(A**2)")
                  .replace("I(B ** 2)", "I(B**2)").replace("I(C ** 2)", "I(C**2)"), df).fit()
    assert rows(red)["Residual"].ss == pytest.approx(ols.ssr)
    assert red.r2 == pytest.approx(ols.rsquared)
    assert red.to_json()["removed"]


def test_hierarchical_reduction_keeps_parents():
    df, _ = bbd_table(seed=9, noise=0.5, reps=2, coefs=dict(b0=1, A=0, B=3, C=0, AB=0, AC=0, BC=0, AA=5, BB=0, CC=0))
    red = reduce_terms(fit_surface(df, ["A", "B", "C"], "y"), hierarchical=True)
    names = {t.name for t in red.terms}
    assert "A^2" in names and "A" in names
    flat = reduce_terms(fit_surface(df, ["A", "B", "C"], "y"))
    assert "A^2" in {t.name for t in flat.terms}


def test_predict_and_natural_prediction_agree():
    df, fs = bbd_table(seed=10)
    nat = df.assign(A=fs[0].to_natural(df.A), B=fs[1].to_natural(df.B), C=fs[2].to_natural(df.C))
    fit = fit_surface(nat, fs, "y")
    np.testing.assert_allclose(fit.predict(df[["A", "B", "C"]].to_numpy()), fit.fitted)
    # the natural-unit polynomial evaluated by hand
    nc = fit.natural_coefficients()
    A, B, C = nat.A.to_numpy(), nat.B.to_numpy(), nat.C.to_numpy()
    val = {"Intercept": 1, "A": A, "B": B, "C": C, "A*B": A * B, "A*C": A * C, "B*C": B * C,
           "A^2": A**2, "B^2": B**2, "C^2": C**2}
    manual = sum(nc[k] * val[k] for k in nc)
    np.testing.assert_allclose(manual, fit.fitted, rtol=1e-7)
    assert fit.equation("natural").startswith("y = ")


def test_json_shape():
    df, _ = bbd_table(seed=1)
    j = fit_surface(df, ["A", "B", "C"], "y").to_json()
    for k in ("anova", "coefficients", "r2", "adj_r2", "pred_r2", "contribution_pct"):
        assert k in j
    srcs = [r["source"] for r in j["anova"]]
    assert srcs[0] == "Model" and srcs[-1] == "Cor Total"
    assert {"A*B", "A^2", "Residual", "Lack of Fit", "Pure Error"} <= set(srcs)
    assert set(j["anova"][0]) == {"source", "ss", "df", "ms", "f", "p"}


# ---------------------------------------------------------------- screening


def pb_table(seed=0):
    names = ["soil.poisson", "soil.shear_modulus", "soil.density", "soil.restitution", "soil.friction", "soil.rolling"]
    d = plackett_burman([Factor(n, -1, 1) for n in names])
    x = d.coded
    y = 500 + 60 * x[:, 0] + 90 * x[:, 1] - 5 * x[:, 2] + 40 * x[:, 3] + 2 * x[:, 4] + np.random.default_rng(seed).normal(0, 5, 12)
    df = pd.DataFrame(x, columns=names)
    df["velocity"] = y
    return df, d, names


def test_screening_residual_is_dummy_ss_and_matches_anova_lm():
    df, d, names = pb_table()
    res = screening_anova(df, names, "velocity")
    r = rows(res.fit)
    y = df.velocity.to_numpy()
    dummy_ss = sum((d.dummy_coded[:, j] @ y) ** 2 / 12 for j in range(5))
    assert r["Residual"].ss == pytest.approx(dummy_ss) and r["Residual"].df == 5
    safe = df.rename(columns={n: f"x{i}" for i, n in enumerate(names)})
    ols = smf.ols("velocity ~ " + " + ".join(f"x{i}" for i in range(6)), safe).fit()
    ref = anova_lm(ols, typ=1)  # orthogonal design: type I == type III
    for i, n in enumerate(names):
        assert r[n].ss == pytest.approx(ref.loc[f"x{i}", "sum_sq"])
        assert r[n].p == pytest.approx(ref.loc[f"x{i}", "PR(>F)"])
        assert res.standardized_effects[n] == pytest.approx(ols.tvalues[f"x{i}"])
        assert res.effects[n] == pytest.approx(y[df[n] > 0].mean() - y[df[n] < 0].mean())
    tot = ((y - y.mean()) ** 2).sum()
    assert res.contribution_pct["soil.shear_modulus"] == pytest.approx(100 * r["soil.shear_modulus"].ss / tot)
    assert res.ranking[:3] == ["soil.shear_modulus", "soil.poisson", "soil.restitution"]
    assert set(res.significant()) >= {"soil.shear_modulus", "soil.poisson", "soil.restitution"}
    assert res.to_json()["ranking"] == res.ranking


def test_saturated_screening_uses_lenth():
    d = plackett_burman([Factor(f"f{i}", -1, 1) for i in range(11)])
    y = 10 + 5 * d.coded[:, 0] + np.random.default_rng(0).normal(0, 0.1, 12)
    df = pd.DataFrame(d.coded, columns=[f"f{i}" for i in range(11)]).assign(y=y)
    res = screening_anova(df, [f"f{i}" for i in range(11)], "y")
    assert res.method == "lenth" and rows(res.fit)["f0"].f is None
    assert res.significant() == ["f0"]


# ---------------------------------------------------------------- refusals


def test_missing_column_named():
    df, _ = bbd_table()
    with pytest.raises(ConfigError, match="'D'"):
        fit_surface(df, ["A", "B", "D"], "y")
    with pytest.raises(ConfigError, match="'v'"):
        fit_surface(df, ["A", "B", "C"], "v")


def test_non_numeric_cell_named():
    df, _ = bbd_table()
    df = df.astype({"B": object})
    df.loc[3, "B"] = "abc"
    with pytest.raises(ConfigError, match=r"'B', data row 4: value 'abc'"):
        fit_surface(df, ["A", "B", "C"], "y")
    df2, _ = bbd_table()
    df2.loc[2, "y"] = np.nan
    with pytest.raises(ConfigError, match="'y', data row 3: is empty"):
        fit_surface(df2, ["A", "B", "C"], "y")


def test_too_few_runs_for_model():
    df, _, names = pb_table()
    with pytest.raises(ConfigError, match="too few"):
        fit_surface(df, names, "velocity", model="quadratic")


def test_single_level_factor():
    df, _ = bbd_table()
    df["D"] = 0.5
    with pytest.raises(ConfigError, match="'D' has a single level"):
        fit_surface(df, ["A", "B", "D"], "y")


def test_aliased_model_refused(two_by_two):
    with pytest.raises(ConfigError, match="cannot be estimated"):
        fit_surface(pd.concat([two_by_two] * 3, ignore_index=True), ["A", "B"], "y", model="quadratic")


def test_auto_model_choice(two_by_two):
    assert fit_surface(two_by_two, ["A", "B"], "y", model="auto").model == "interaction"
    df, _ = bbd_table()
    assert fit_surface(df, ["A", "B", "C"], "y", model="auto").model == "quadratic"


# ---------------------------------------------------------------- reduction modes


def test_oneshot_drops_exactly_the_full_models_insignificant_terms():
    df, _ = bbd_table(seed=8, noise=0.5, reps=2)
    full = fit_surface(df, ["A", "B", "C"], "y")
    p_full = {t.name: full.pvalues[i + 1] for i, t in enumerate(full.terms)}
    red = reduce_terms(full, alpha=0.05, mode="oneshot")
    assert {t for t, _ in red.removed} == {n for n, p in p_full.items() if p > 0.05}
    assert dict(red.removed) == pytest.approx({n: p_full[n] for n, _ in red.removed})  # full-model p
    assert {t.name for t in red.terms} == {n for n, p in p_full.items() if p <= 0.05}
    # one refit: exactly the OLS with the kept terms
    ols = smf.ols("y ~ " + " + ".join(SM_NAMES.get(t.name, t.name).replace(" ** ", "**") for t in red.terms), df).fit()
    assert rows(red)["Residual"].ss == pytest.approx(ols.ssr)
    j = red.to_json()
    assert j["reduction"]["mode"] == "oneshot" and j["reduction"]["alpha"] == 0.05
    assert [r["term"] for r in j["reduction"]["removed"]] == [t for t, _ in red.removed]


def test_oneshot_keeps_a_full_model_significant_term_whose_p_rises_after_the_refit():
    # Find (deterministically, over seeds) data where a term is significant in the full
    # model but not after the one-shot refit: one-shot keeps it, backward does not.
    for seed in range(200):
        df, _ = bbd_table(seed=seed, noise=3.0, coefs=dict(b0=10, A=4, B=0, C=0, AB=0, AC=0, BC=0, AA=2.2, BB=0, CC=0))
        full = fit_surface(df, ["A", "B", "C"], "y")
        one = reduce_terms(full, alpha=0.05, mode="oneshot")
        p_full = {t.name: full.pvalues[i + 1] for i, t in enumerate(full.terms)}
        crept = [t.name for i, t in enumerate(one.terms) if one.pvalues[i + 1] > 0.05 and p_full[t.name] <= 0.05]
        if crept:
            break
    else:
        pytest.fail("no seed gave a term whose p rises above alpha after the one-shot refit")
    assert {t.name for t in one.terms} == {n for n, p in p_full.items() if p <= 0.05}
    back = reduce_terms(full, alpha=0.05, mode="backward")
    assert all(p <= 0.05 for p in back.pvalues[1:])
    # backward ends with every p <= alpha, so it cannot have stopped at the one-shot model
    assert {t.name for t in one.terms} != {t.name for t in back.terms}


def test_backward_alpha_out_and_forward_alpha_in():
    df, _ = bbd_table(seed=8, noise=0.5, reps=2)
    full = fit_surface(df, ["A", "B", "C"], "y")
    for a in (0.05, 0.10):
        back = reduce_terms(full, alpha=a, mode="backward")
        assert all(p <= a for p in back.pvalues[1:])
        assert all(p > a for _, p in back.removed)
        assert back.reduction == {**back.reduction, "mode": "backward", "alpha": a}
    fwd = reduce_terms(full, alpha=0.05, mode="forward")
    added = fwd.reduction["added"]
    assert [a["term"] for a in added] and all(a["p"] <= 0.05 for a in added)
    assert {a["term"] for a in added} == {t.name for t in fwd.terms}
    # the next candidate would not enter: every left-out term has p > alpha when added alone
    for t in full.terms:
        if t in fwd.terms:
            continue
        trial = fit_surface(df, ["A", "B", "C"], "y")  # same data
        from orchestrator.analysis import _refit

        f = _refit(trial, [u for u in full.terms if u in fwd.terms or u == t])
        i = [u.name for u in f.terms].index(t.name)
        assert f.pvalues[i + 1] > 0.05


def test_forward_hierarchical_adds_parents_first():
    df, _ = bbd_table(seed=9, noise=0.5, reps=2, coefs=dict(b0=1, A=0, B=3, C=0, AB=4, AC=0, BC=0, AA=5, BB=0, CC=0))
    fwd = reduce_terms(fit_surface(df, ["A", "B", "C"], "y"), alpha=0.05, mode="forward", hierarchical=True)
    order = [a["term"] for a in fwd.reduction["added"]]
    # A itself has no effect, yet comes in (first) with A^2 and A*B
    assert {"A^2", "A*B", "A", "B"} <= set(order)
    assert order.index("A") < order.index("A^2") and order.index("A") < order.index("A*B")
    assert order.index("B") < order.index("A*B")
    flat = reduce_terms(fit_surface(df, ["A", "B", "C"], "y"), alpha=0.05, mode="forward")
    assert "A" not in {t.name for t in flat.terms} and "A^2" in {t.name for t in flat.terms}
    one = reduce_terms(fit_surface(df, ["A", "B", "C"], "y"), alpha=0.05, mode="oneshot", hierarchical=True)
    assert "A" in {t.name for t in one.terms}


def test_bad_reduction_mode_refused():
    df, _ = bbd_table()
    with pytest.raises(ConfigError, match="reduction mode"):
        reduce_terms(fit_surface(df, ["A", "B", "C"], "y"), mode="stepwise")


# ---------------------------------------------------------------- blocks


def two_block_ccd(seed=0):
    """A 2^3 factorial block (with 2 centres) and an axial block (with 2 centres), the
    second block shifted by +5: the CCD augmentation the calibration uses."""
    from orchestrator.design import augment_axial, full_factorial

    fs = [Factor("A", 0, 1), Factor("B", 0, 1), Factor("C", 0, 1)]
    d = augment_axial(full_factorial(fs, center=2), alpha="rotatable", center=2, seed=4)
    x = d.coded
    rng = np.random.default_rng(seed)
    y = 20 + 3 * x[:, 0] - 2 * x[:, 1] + x[:, 0] * x[:, 2] - 1.5 * x[:, 0] ** 2 + rng.normal(0, 0.3, len(x))
    y = y + 5 * (np.asarray(d.blocks) == 2)
    return pd.DataFrame({"A": x[:, 0], "B": x[:, 1], "C": x[:, 2], "blk": d.blocks, "y": y})


# statsmodels' formulas read "C" as their categorical function: lower-case names there
QUAD_BLK = "y ~ C(blk, Sum) + a + b + c + a:b + a:c + b:c + I(a**2) + I(b**2) + I(c**2)"


def lower(df):
    return df.rename(columns={"A": "a", "B": "b", "C": "c"})


def sm_lower(name):
    return SM_NAMES.get(name, name).replace("A", "a").replace("B", "b").replace("C", "c")


def test_blocked_fit_matches_statsmodels():
    df = two_block_ccd()
    fit = fit_surface(df, ["A", "B", "C"], "y", block="blk")
    ols = smf.ols(QUAD_BLK, lower(df)).fit()
    r = rows(fit)
    t3 = anova_lm(ols, typ=3)
    for t in fit.terms:
        key = sm_lower(t.name)
        assert r[t.name].ss == pytest.approx(t3.loc[key, "sum_sq"], rel=1e-9)
        assert r[t.name].p == pytest.approx(t3.loc[key, "PR(>F)"], rel=1e-7)
    t1 = anova_lm(ols, typ=1)  # blocks entered first: the sequential block SS
    assert r["Block"].ss == pytest.approx(t1.loc["C(blk, Sum)", "sum_sq"]) and r["Block"].df == 1
    assert r["Residual"].ss == pytest.approx(ols.ssr) and r["Residual"].df == int(ols.df_resid)
    assert r["Block"].ss + r["Model"].ss + r["Residual"].ss == pytest.approx(r["Cor Total"].ss)
    # coefficients and their standard errors
    for t in fit.terms:
        key = sm_lower(t.name)
        assert fit.coded_coefficients()[t.name] == pytest.approx(ols.params[key])
        assert fit.std_errors()[t.name] == pytest.approx(ols.bse[key])
    # R2 without the block SS (Design-Expert)
    assert fit.r2 == pytest.approx(r["Model"].ss / (r["Model"].ss + r["Residual"].ss))
    # pure error: blocks plus one mean per distinct point
    pe = smf.ols("y ~ C(blk) + C(cell)", lower(df).assign(cell=df.A.round(6).astype(str) + df.B.round(6).astype(str)
                                                     + df.C.round(6).astype(str))).fit()
    assert r["Pure Error"].ss == pytest.approx(pe.ssr) and r["Pure Error"].df == int(pe.df_resid)
    assert r["Lack of Fit"].ss + r["Pure Error"].ss == pytest.approx(r["Residual"].ss)
    # the block shift (+5 on block 2) is estimated: effects -2.5, +2.5
    eff = fit.block_effects()
    assert eff[2] - eff[1] == pytest.approx(5, abs=0.6) and eff[1] + eff[2] == pytest.approx(0)


def test_blocked_prediction_is_the_mean_over_blocks():
    df = two_block_ccd(seed=1)
    fit = fit_surface(df, ["A", "B", "C"], "y", block="blk")
    ols = smf.ols(QUAD_BLK, lower(df)).fit()
    pts = pd.DataFrame({"A": [0.3, -1.0], "B": [0.2, 0.5], "C": [-0.4, 1.2]})
    mean_over = np.mean([ols.predict(lower(pts).assign(blk=b)) for b in (1, 2)], axis=0)
    np.testing.assert_allclose(fit.predict(pts.to_numpy()), mean_over)
    np.testing.assert_allclose(fit.fitted, ols.fittedvalues)
    j = fit.to_json()
    assert j["block"]["column"] == "blk" and j["block"]["levels"] == [1, 2]
    assert j["anova"][0]["source"] == "Block"


def test_no_block_column_results_unchanged():
    df = two_block_ccd(seed=2).drop(columns="blk")
    a = fit_surface(df, ["A", "B", "C"], "y").to_json()
    b = fit_surface(df.assign(extra=1), ["A", "B", "C"], "y", block=None).to_json()
    assert a == b and "block" not in a and a["anova"][0]["source"] == "Model"
    ols = smf.ols(QUAD, df).fit()
    assert a["r2"] == pytest.approx(ols.rsquared) and a["adj_r2"] == pytest.approx(ols.rsquared_adj)


def test_blocked_screening_standard_errors():
    df, _, names = pb_table(seed=3)
    df["seed"] = np.repeat([11, 12, 13], 4)
    res = screening_anova(df, names, "velocity", block="seed")
    safe = df.rename(columns={n: f"x{i}" for i, n in enumerate(names)})
    ols = smf.ols("velocity ~ C(seed, Sum) + " + " + ".join(f"x{i}" for i in range(6)), safe).fit()
    j = res.to_json()
    for i, n in enumerate(names):
        assert j["effect_std_errors"][n] == pytest.approx(2 * ols.bse[f"x{i}"])
        assert j["std_errors"][n] == pytest.approx(ols.bse[f"x{i}"])
        assert res.fit.pvalues[i + 1] == pytest.approx(ols.pvalues[f"x{i}"])
    assert rows(res.fit)["Block"].df == 2 and j["df_resid"] == int(ols.df_resid)


@pytest.mark.parametrize(
    "mutate,needle",
    [
        (lambda d: d.drop(columns="blk"), "no block column 'blk'"),
        (lambda d: d.assign(blk=7), "single level"),
        (lambda d: d.assign(blk=[None] + list(d.blk[1:])), "'blk', data row 1: is empty"),
    ],
)
def test_block_column_refusals(mutate, needle):
    df = mutate(two_block_ccd())
    with pytest.raises(ConfigError, match=needle):
        fit_surface(df, ["A", "B", "C"], "y", block="blk")


def test_block_as_factor_refused():
    df = two_block_ccd()
    with pytest.raises(ConfigError, match="also given as a factor"):
        fit_surface(df, ["A", "B", "C"], "y", block="A")
