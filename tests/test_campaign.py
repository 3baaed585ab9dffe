"""The campaign file, the planner and the whole pipeline with a fake launcher (no LIGGGHTS).

The fake launcher gives each case indices from a known function of its parameters, so the
pipeline's decisions can be checked against the truth: the screening must keep the
factors that matter, the optimum must hit the targets.
"""

from __future__ import annotations

import dataclasses
import json
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from orchestrator import calibrate as pipeline, launch
from orchestrator import casedir
from orchestrator.campaign import SEED_OFFSET_PER_REPEAT, design_cases, load_campaign
from orchestrator.design import Factor, box_behnken, plackett_burman
from orchestrator.errors import ConfigError
from orchestrator.executors.base import Executor
from orchestrator.executors.fake import FakeExecutor
from orchestrator.store import Store

REPO = Path(__file__).resolve().parent.parent
SMOKE = REPO / "cases" / "smoke.toml"

FACTORS = {
    "soil.poisson_ratio": (0.05, 0.45),
    "soil.shear_modulus": (5e8, 2.5e9),
    "soil.density": (1650, 3650),
    "soil.restitution": (0.3, 0.7),
    "soil.friction": (0.3, 0.7),
    "soil.rolling_friction": (0.15, 0.35),
}


def write_campaign(tmp_path: Path, extra: str = "", factors: dict | None = None) -> Path:
    if "reuse_packings" not in extra:
        extra = 'reuse_packings = "fill"\n' + extra
    lines = [f'name = "fake"', f'base_case = "{SMOKE}"',
             "responses = { velocity = 470.0, dominant_frequency = 10500.0 }", extra]
    for name, (lo, hi) in (factors or FACTORS).items():
        lines += ["[[factors]]", f'name = "{name}"', f"low = {lo}", f"high = {hi}"]
    path = tmp_path / "fake.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def coded(params: dict, name: str) -> float:
    lo, hi = FACTORS[name]
    section, key = name.split(".")
    return (params[section][key] - (lo + hi) / 2) / ((hi - lo) / 2)


def truth(params: dict) -> dict[str, float]:
    """Velocity rises with G and nu (as in METHOD.md), frequency with G, falls with restitution."""
    g, nu, e = (coded(params, n) for n in ("soil.shear_modulus", "soil.poisson_ratio", "soil.restitution"))
    seed = params["particles"]["seed"]
    wobble = 0.5 * np.sin(seed)  # a small, deterministic packing effect per seed
    return {"velocity": 420 + 80 * g + 30 * nu - 12 * g * g + wobble,
            "dominant_frequency": 10000 + 1500 * g - 600 * e + 200 * e * e + 10 * wobble}


def test_every_executor_implements_the_base_and_the_pipeline_does_not_dispatch_on_type():
    import inspect

    from orchestrator.executors.local import LocalExecutor
    from orchestrator.executors.slurm_adapter import SlurmCampaignExecutor

    for cls in (LocalExecutor, SlurmCampaignExecutor, FakeExecutor):
        assert issubclass(cls, Executor) and not cls.__abstractmethods__, cls
    with pytest.raises(TypeError):
        Executor()  # run() is abstract
    # a packing is one process: the local pool fills every core with them
    pool = LocalExecutor(jobs=None, processes_per_case=2)
    assert pool.for_single_process().processes_per_case == 1 and pool.processes_per_case == 2
    fake = FakeExecutor(truth)
    assert fake.for_single_process() is fake
    assert "isinstance(executor" not in inspect.getsource(pipeline)


@pytest.fixture
def fake(monkeypatch):
    ex = FakeExecutor(truth)
    monkeypatch.setattr(pipeline, "make_executor", lambda *a, **k: ex)
    return ex


def test_pipeline_finds_the_factors_that_matter_and_hits_the_targets(tmp_path, fake):
    path = write_campaign(tmp_path)
    loaded = load_campaign(path)
    out = pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False))
    assert set(out["screening"]["kept"]) == {"soil.poisson_ratio", "soil.shear_modulus", "soil.restitution"}
    assert out["screening"]["fixed"] == {"soil.density": 2650.0, "soil.friction": 0.5, "soil.rolling_friction": 0.25}
    # 12 screening + 17 surface (3 factors, 5 centre points: each its own seed) + 3 optima
    # verified on 3 fresh seeds each
    assert len(fake.ran) == 12 + 17 + 3 * 3
    # shared packings: each made once, one per distinct (seed, friction, rolling friction,
    # restitution) of the designs: the soil fields the packing is made with
    # (campaign.packing_soil); the verification runs make their own ([verify] packings)
    with Store(loaded.store_path) as store:
        params = [json.loads(store.conn.execute("SELECT parameters FROM cases WHERE case_id = ?",
                                                (p["case_id"],)).fetchone()[0])
                  for stage in ("screening", "surface") for p in store.design_points(stage)]
        verify_ids = [p["case_id"] for p in store.design_points("verify")]
    distinct = {(p["particles"]["seed"], p["soil"]["friction"], p["soil"]["rolling_friction"], p["soil"]["restitution"])
                for p in params}
    assert len(fake.packings) == len(set(fake.packings)) == len(distinct)
    assert len(verify_ids) == 9 and not any(casedir.read_case_json(loaded.workdir / "cases" / i).get("shared_packing")
                                            for i in verify_ids)
    both = {r["response"]: r for r in out["verify"]["table"] if r["optimum"] == "all"}
    assert both["velocity"]["error_pct"] < 1.0
    assert both["dominant_frequency"]["error_pct"] < 1.0
    assert both["velocity"]["runs"] == 3 and both["velocity"]["verdict"] == "pass"
    # the verdict's criterion was in the store before the verification ran, and is reported
    with Store(loaded.store_path) as store:
        assert store.meta("verification_criterion")["tolerance_pct"] == {"velocity": 5.0, "dominant_frequency": 5.0}
    assert out["verify"]["criterion"]["seeds"] == loaded.campaign.verify_seeds
    # the fits recover the true quadratic coefficient of G in the velocity
    coeffs = out["surface"]["fits"]["velocity"]["full"]["coefficients"]
    assert coeffs["soil.shear_modulus"] == pytest.approx(80, abs=1.0)


def test_a_corrupt_shared_packing_is_rebuilt(tmp_path, fake):
    loaded = load_campaign(write_campaign(tmp_path))
    pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False, until="screening"))
    # 12 PB points over 2 x 2 x 2 levels of the packing's soil fields: 8 packings
    assert len(fake.packings) == len(set(fake.packings)) == 8
    restart = next((loaded.workdir / "packings").glob("*/filled.restart"))
    restart.write_bytes(b"cut short")
    assert not casedir.packing_ready(restart.parent)
    changed = write_campaign(tmp_path, factors=dict(FACTORS, **{"soil.density": (1700, 3650)}))
    pipeline.calibrate(load_campaign(changed), pipeline.RunOptions(live_progress=False, until="screening"))
    # the changed density made new cases, but their packing (base soil) is the same key
    assert fake.packings.count(restart.parent.name) == 2 and casedir.packing_ready(restart.parent)


@pytest.mark.parametrize("level, deck", [("fill", "in.compress"), ("compressed", "in.relax")])
def test_shared_packing_levels(tmp_path, fake, level, deck):
    loaded = load_campaign(write_campaign(tmp_path, extra=f'reuse_packings = "{level}"'))
    pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False, until="screening"))
    case_dirs = list((loaded.workdir / "cases").iterdir())
    assert len(case_dirs) == 12 and all((d / deck).is_file() and not (d / "in.packing").exists() for d in case_dirs)


def test_packing_soil_decides_which_cases_share_a_packing(tmp_path, fake):
    loaded = load_campaign(write_campaign(tmp_path, extra="packing_soil = []"))
    pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False, until="screening"))
    assert len(fake.packings) == 1  # every soil field re-assigned: one packing for all 12


def test_without_reuse_every_case_packs_its_own(tmp_path, fake):
    loaded = load_campaign(write_campaign(tmp_path, extra="reuse_packings = false"))
    fake_ids = pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False, until="screening"))
    assert fake.packings == [] and len(fake.ran) == 12
    del fake_ids


def test_rerun_skips_finished_cases_and_stages(tmp_path, fake):
    loaded = load_campaign(write_campaign(tmp_path))
    first = pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False))
    n = len(fake.ran)
    second = pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False))
    assert len(fake.ran) == n  # nothing ran again
    assert second["verify"]["table"] == first["verify"]["table"]


def test_changed_campaign_makes_new_cases_never_reuses_stale_results(tmp_path, fake):
    loaded = load_campaign(write_campaign(tmp_path))
    pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False, until="screening"))
    before = set(fake.ran)
    changed = dict(FACTORS, **{"soil.shear_modulus": (6e8, 2.5e9)})
    loaded2 = load_campaign(write_campaign(tmp_path, factors=changed))
    pipeline.calibrate(loaded2, pipeline.RunOptions(live_progress=False, until="screening"))
    new = fake.ran[len(before):]
    # only the runs at the low shear modulus changed; the others are the very same cases
    assert len(new) == 6 and not set(new) & before
    with Store(loaded2.store_path) as store:
        table = store.results_table("screening")
    assert sorted(table["soil.shear_modulus"].unique()) == [6e8, 2.5e9]


def export_templates(directory: Path) -> Path:
    """What ``asdem templates export DIR`` does: a copy of the packaged templates."""
    import shutil

    from orchestrator.render import packaged_template_dir

    shutil.copytree(packaged_template_dir(), directory, ignore=shutil.ignore_patterns("__pycache__"))
    return directory


def test_an_edited_template_reruns_its_cases_instead_of_reusing_them(tmp_path, fake, capsys):
    tpl = export_templates(tmp_path / "tpl")
    path = write_campaign(tmp_path, 'reuse_packings = "none"')
    run = pipeline.RunOptions(live_progress=False, until="screening")
    loaded = load_campaign(path, [f'templates="{tpl}"'])
    pipeline.calibrate(loaded, run)
    assert len(fake.ran) == 12
    with Store(loaded.store_path) as store:
        keys = {cid: row.run_key for cid, row in store.results().items()}
    # an unchanged copy of the templates renders the same decks: nothing reruns
    pipeline.calibrate(load_campaign(path, [f'templates="{tpl}"']), run)
    assert len(fake.ran) == 12
    # one deck line changed (the wave runs' thermo interval): same parameters, same case
    # ids, but another run key, so every case runs again on the edited decks
    wave = tpl / "wave.liggghts.j2"
    text = wave.read_text()
    assert "(wave.free_steps // 10)" in text
    wave.write_text(text.replace("(wave.free_steps // 10)", "(wave.free_steps // 5)"))
    capsys.readouterr()
    loaded = load_campaign(path, [f'templates="{tpl}"'])
    pipeline.calibrate(loaded, run)
    assert len(fake.ran) == 24 and set(fake.ran[12:]) == set(fake.ran[:12]) == set(keys)
    assert "12 had a result from other decks" in " ".join(capsys.readouterr().err.split())
    with Store(loaded.store_path) as store:
        rerun = {cid: row.run_key for cid, row in store.results().items()}
        attempts = store.attempts()
    assert set(rerun) == set(keys) and not set(rerun.values()) & set(keys.values())
    assert len(attempts) == 24
    from orchestrator.render import render_case

    def thermo(deck_text: str) -> int:
        return next(int(line.split()[1]) for line in deck_text.splitlines() if line.startswith("thermo "))

    c = loaded.campaign
    design = plackett_burman([f.factor for f in c.factors], seed=c.screening.seed, randomize=c.screening.randomize)
    planned = design_cases(dataclasses.replace(loaded, liggghts_build=launch.liggghts_version()), "screening", design)
    assert {p.case_id for p in planned} == set(rerun)
    for p in planned:
        case_dir = loaded.workdir / "cases" / p.case_id
        assert p.run_key == rerun[p.case_id]
        meta = json.loads((case_dir / "case.json").read_text())
        assert meta["run_key"] == rerun[p.case_id]
        # the decks that ran hold the edited line: free_steps // 5 against the packaged // 10
        packaged = render_case(p.case.model_copy(update={"templates": None})).files["in.wave_excited"]
        assert thermo((case_dir / "in.wave_excited").read_text()) in (2 * thermo(packaged), 2 * thermo(packaged) + 1)
    # the MPI rank count is part of the key too: a campaign on 2 ranks per case reruns
    two = write_campaign(tmp_path, 'reuse_packings = "none"\n[executor]\nranks_per_case = 2')
    pipeline.calibrate(load_campaign(two, [f'templates="{tpl}"']), run)
    assert len(fake.ran) == 36


def test_missing_runs_are_refused_unless_dropped(tmp_path, monkeypatch):
    ex = FakeExecutor(truth, fail={3})
    monkeypatch.setattr(pipeline, "make_executor", lambda *a, **k: ex)
    loaded = load_campaign(write_campaign(tmp_path))
    with pytest.raises(ConfigError, match=r"(?s)1 run\(s\) have no result.*failed.*--drop-failed"):
        pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False, until="screening"))
    out = pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False, until="screening", drop_failed=True))
    assert len(out["screening"]["dropped"]) == 1
    # the failed case is not rerun unless asked
    assert len(ex.ran) == 12
    ex.fail = set()
    pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False, until="screening", retry_failed=True))
    assert len(ex.ran) == 13


def test_dry_run_runs_nothing(tmp_path, fake, capsys):
    loaded = load_campaign(write_campaign(tmp_path))
    assert pipeline.calibrate(loaded, pipeline.RunOptions(dry_run=True, live_progress=False)) == {"dry_run": True}
    assert fake.ran == []
    assert not (loaded.workdir / "cases").exists()


def test_plan_cases_sorts_by_stored_result():
    from orchestrator.store import ResultRow

    now, before = {"picker": "threshold"}, {"picker": "aic"}
    planned = [type("P", (), {"case_id": cid, "index_settings": now, "run_key": "k"})()
               for cid in ("a", "b", "c", "a", "d", "e", "f")]
    results = {"a": ResultRow("a", "ok", "", 1, {"settings": now}, {}, "k"),
               "b": ResultRow("b", "timeout", "", 1, None, {}, "k"),
               # finished runs read with other index settings: read again, whatever they gave
               "d": ResultRow("d", "ok", "", 1, {"settings": before}, {}, "k"),
               "e": ResultRow("e", "flagged", "", 1, {"settings": before}, {}, "k"),
               # a result made from other decks / ranks / LIGGGHTS build: run again
               "f": ResultRow("f", "ok", "", 1, {"settings": now}, {}, "other")}
    plan = pipeline.plan_cases(planned, results, retry_failed=False)
    assert [p.case_id for p in plan.skip] == ["a"]
    assert [p.case_id for p in plan.failed] == ["b"]
    assert [p.case_id for p in plan.run] == ["c", "f"] and [p.case_id for p in plan.stale] == ["f"]
    assert [p.case_id for p in plan.reevaluate] == ["d", "e"]
    plan = pipeline.plan_cases(planned, results, retry_failed=True)
    assert [p.case_id for p in plan.retry] == ["b"]


def test_centre_points_get_distinct_seeds(tmp_path):
    loaded = load_campaign(write_campaign(tmp_path))
    factors = [Factor("soil.poisson_ratio", 0.05, 0.45), Factor("soil.shear_modulus", 5e8, 2.5e9),
               Factor("soil.restitution", 0.3, 0.7)]
    cases = design_cases(loaded, "surface", box_behnken(factors, center=5))
    centre = [c for c in cases if all(v == 0 for v in c.coded.values())]
    assert len(centre) == 5
    assert sorted(c.seed for c in centre) == [1 + SEED_OFFSET_PER_REPEAT * k for k in range(5)]
    assert len({c.case_id for c in cases}) == 17


def test_replicates_run_every_point_over_each_seed(tmp_path):
    loaded = load_campaign(write_campaign(tmp_path, extra="replicates = 2\nseeds = [7, 8]"))
    cases = design_cases(loaded, "screening", plackett_burman([f for f in (Factor(n, *FACTORS[n]) for n in FACTORS)]))
    assert len(cases) == 24
    assert {c.seed % SEED_OFFSET_PER_REPEAT for c in cases} == {7, 8}


def test_keep_factors_tops_up_and_trims():
    class S:
        def __init__(self, sig, contrib):
            self._sig, self.contribution_pct = sig, contrib

        def significant(self):
            return self._sig

    names = ["a", "b", "c", "d"]
    screens = {"v": S(["a"], {"a": 50, "b": 30, "c": 5, "d": 1}), "f": S([], {"a": 10, "b": 1, "c": 20, "d": 0})}
    kept, reasons = pipeline.keep_factors(screens, names, "any", 3, 3)
    assert kept == ["a", "b", "c"]
    assert "significant for v" in reasons["a"] and "kept to reach" in reasons["b"]
    kept, _ = pipeline.keep_factors({"v": S(names, {"a": 4, "b": 3, "c": 2, "d": 1})}, names, "any", 2, 2)
    assert kept == ["a", "b"]


def test_verification_table_relative_errors():
    rows = pipeline.verification_table({"all": {"predicted": {"velocity": 500.0}}},
                                       {"all": {"velocity": [520.0]}}, {"velocity": 507.0})
    assert rows[0]["error_pct"] == pytest.approx(abs(520 - 507) / 507 * 100)
    assert rows[0]["predicted_error_pct"] == pytest.approx(7 / 507 * 100)
    assert rows[0]["verdict"] is None and rows[0]["target_in_ci"] is None  # one run: no interval


def test_verification_verdict_and_interval_of_the_mean_of_fresh_seeds():
    # runs 500, 510, 520: mean 510, SD 10, 95 % CI 510 -+ 4.303 x 10 / sqrt(3) = [485.2, 534.8]
    optima = {"all": {"predicted": {"velocity": 505.0, "dominant_frequency": 9000.0}}}
    runs = {"all": {"velocity": [500.0, 510.0, 520.0], "dominant_frequency": [8000.0, 8200.0, 8400.0]}}
    rows = pipeline.verification_table(optima, runs, {"velocity": 507.0, "dominant_frequency": 10000.0},
                                       {"velocity": 3.0, "dominant_frequency": 5.0})
    v, f = rows
    assert v["simulated"] == pytest.approx(510.0) and v["runs"] == 3
    assert (v["ci_low"], v["ci_high"]) == pytest.approx((510 - 24.84, 510 + 24.84), abs=0.01)
    assert v["error_pct"] == pytest.approx(3 / 507 * 100) and v["verdict"] == "pass"
    assert v["target_in_ci"] is True
    # frequency: mean 8200, 18 % below 10 kHz: fails its 5 %; the target is outside its CI
    assert f["error_pct"] == pytest.approx(18.0) and f["verdict"] == "fail"
    assert f["target_in_ci"] is False
    # just inside the tolerance passes, just outside fails; no runs says so
    inside, outside = (pipeline.verification_table(optima, {"all": {"velocity": [507.0 * x]}}, {"velocity": 507.0},
                                                   {"velocity": 3.0})[0]["verdict"] for x in (1.0299, 0.9699))
    assert (inside, outside) == ("pass", "fail")
    none = pipeline.verification_table(optima, {}, {"velocity": 507.0}, {"velocity": 3.0})
    assert none[0]["verdict"] == "no runs" and none[0]["simulated"] is None


def test_verification_seeds_are_fresh_and_the_tolerance_names_responses(tmp_path):
    loaded = load_campaign(write_campaign(tmp_path, extra="replicates = 2"))
    seeds = loaded.campaign.verify_seeds
    assert len(seeds) == 3 and not set(seeds) & {1, 2, 1001, 1002, 2001, 2002}
    with pytest.raises(ConfigError, match="verify.seeds"):
        load_campaign(write_campaign(tmp_path, extra="[verify]\nruns = 2\nseeds = [1, 7]"))
    with pytest.raises(ConfigError, match="verify.tolerance_pct"):
        load_campaign(write_campaign(tmp_path, extra='[verify]\ntolerance_pct = { arrival = 3.0 }'))


@pytest.mark.parametrize("extra, message", [
    ("replicates = 0", "replicates"),
    ('[executor]\nkind = "cloud"', "executor.kind"),
    ("bogus = 1", "bogus"),
])
def test_bad_campaign_is_refused_naming_the_field(tmp_path, extra, message):
    with pytest.raises(ConfigError, match=message):
        load_campaign(write_campaign(tmp_path, extra=extra))


def test_factor_that_is_not_a_case_field_is_refused(tmp_path):
    path = write_campaign(tmp_path, factors={"soil.stiffness": (1, 2), "soil.density": (1650, 3650)})
    with pytest.raises(ConfigError, match="soil.stiffness"):
        load_campaign(path)


def test_factor_level_that_breaks_the_case_is_refused(tmp_path):
    path = write_campaign(tmp_path, factors={"soil.poisson_ratio": (0.1, 0.6), "soil.density": (1650, 3650)})
    with pytest.raises(ConfigError, match=r"soil.poisson_ratio = 0.6"):
        load_campaign(path)


def test_unknown_response_is_refused(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(textwrap.dedent(f"""
        base_case = "{SMOKE}"
        responses = {{ loudness = 3 }}
        [[factors]]
        name = "soil.density"
        low = 1650
        high = 3650
        [[factors]]
        name = "soil.friction"
        low = 0.3
        high = 0.7
    """))
    with pytest.raises(ConfigError, match="loudness"):
        load_campaign(path)


def test_steepest_ascent_moves_the_surface_design_towards_the_target(tmp_path, fake):
    # a velocity target above the screening mean: the climb goes up in G and nu
    extra = "[steepest_ascent]\nenabled = true\nstep = 0.25\nsteps = 3"
    path = write_campaign(tmp_path, extra=extra)
    text = path.read_text().replace("velocity = 470.0", "velocity = 480.0")
    path.write_text(text)
    out = pipeline.calibrate(load_campaign(path), pipeline.RunOptions(live_progress=False, until="surface"))
    climb = out["steepest_ascent"]
    assert len(climb["path"]) == 3
    g = [p["soil.shear_modulus"] for p in climb["path"]]
    assert g == sorted(g) and g[0] > 1.5e9  # uphill in G from the centre
    surface = {f["name"]: f for f in out["surface"]["factors"]}
    for name in ("soil.shear_modulus", "soil.poisson_ratio"):
        low, high = surface[name]["low"], surface[name]["high"]
        assert (low + high) / 2 == pytest.approx(climb["centre"][name])
    # the Poisson's ratio range was narrowed to stay below 0.5
    assert surface["soil.poisson_ratio"]["high"] < 0.5


@pytest.mark.parametrize("name", ["demo-calibration.toml", "paper-calibration.toml"])
def test_shipped_campaigns_validate_with_every_design_case(name):
    from orchestrator.design import plackett_burman

    loaded = load_campaign(REPO / "cases" / name)
    cases = design_cases(loaded, "screening", plackett_burman([f.factor for f in loaded.campaign.factors]))
    n = 12 * loaded.campaign.replicates  # every run at each replicate seed
    assert len(cases) == n and len({c.case_id for c in cases}) == n


def test_packings_are_not_shared_unless_asked(tmp_path):
    path = write_campaign(tmp_path)
    path.write_text(path.read_text().replace('reuse_packings = "fill"\n', ""))
    loaded = load_campaign(path)
    assert loaded.campaign.reuse_packings == "none"


def test_the_documented_campaign_defaults_are_the_schema_defaults():
    """docs/campaign.md's table of top-level fields gives each default as the schema has it."""
    from doc_tables import documented_defaults

    from orchestrator.campaign import Campaign

    checked = {name: value for name, value in documented_defaults("campaign.md").items()
               if name in Campaign.model_fields and not Campaign.model_fields[name].is_required()}
    for name, documented in checked.items():
        default = Campaign.model_fields[name].default
        assert documented == default, f"docs/campaign.md says {name} = {documented!r}, the schema {default!r}"
    assert {"reuse_packings", "packing_soil", "alpha", "replicates"} <= set(checked)


@pytest.mark.parametrize("packings, verify_fills", [("own", 0), ("shared", 3)])
def test_verification_runs_make_their_own_packings_unless_told_to_share(tmp_path, fake, packings, verify_fills):
    """With common random numbers the design shares its fills; the verdict's fresh seeds
    fill and compress their own packings at the optimum's soil unless [verify] packings
    = "shared" (then one shared fill per fresh seed, as the design)."""
    extra = f'replicates = 2\npacking_soil = []\n[verify]\npackings = "{packings}"\n[refine]\nmax_rounds = 0'
    loaded = load_campaign(write_campaign(tmp_path, extra=extra))
    pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False, until="surface"))
    design_fills, design_runs = len(fake.packings), len(fake.ran)
    out = pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False, until="verify"))
    assert design_fills >= 2  # shared: one per design seed (and per repeated centre point)
    assert len(fake.packings) - design_fills == verify_fills
    verify_ids = fake.ran[design_runs:]
    assert len(verify_ids) == 3 * len(loaded.campaign.verify_seeds)  # 3 optima x 3 fresh seeds
    for case_id in verify_ids:
        meta = casedir.read_case_json(loaded.workdir / "cases" / case_id)
        assert bool(meta.get("shared_packing")) == (packings == "shared")
    assert out["verify"]["criterion"]["packings"] == packings
    # the surface is fitted to means over the shared seeds: the model's intervals for the
    # fresh seeds hold the seed's variance (truth's 0.5 sin(seed) wobble), estimated from the runs
    seeds = out["optimize"]["seed_variance"]
    assert set(seeds) == set(loaded.campaign.responses) and seeds["velocity"]["variance"] > 0
    for row in out["verify"]["table"]:
        assert row["pi_seed_sd"] == pytest.approx(seeds[row["response"]]["sd"])


def test_seeds_are_blocks_only_when_every_point_of_a_seed_shares_one_packing(tmp_path):
    from orchestrator.campaign import design_cases
    from orchestrator.design import plackett_burman

    def planned(extra: str) -> list:
        loaded = load_campaign(write_campaign(tmp_path, extra=extra))
        return design_cases(loaded, "screening", plackett_burman([f.factor for f in loaded.campaign.factors], seed=1))

    # shared fills made with the reference soil, two seeds: common random numbers
    assert pipeline.seeds_are_blocks(planned('replicates = 2\npacking_soil = []'))
    # restitution is a factor and a packing-soil field: each point fills its own soil
    assert not pipeline.seeds_are_blocks(planned('replicates = 2\npacking_soil = ["restitution"]'))
    # own packings, or one seed only: no blocks
    assert not pipeline.seeds_are_blocks(planned('replicates = 2\nreuse_packings = "none"'))
    assert not pipeline.seeds_are_blocks(planned('packing_soil = []'))


def test_packings_shared_per_level_of_a_factor_are_named_as_a_split_plot(tmp_path):
    from orchestrator.campaign import design_cases
    from orchestrator.design import plackett_burman

    def planned(extra: str) -> list:
        loaded = load_campaign(write_campaign(tmp_path, extra=extra))
        return design_cases(loaded, "screening", plackett_burman([f.factor for f in loaded.campaign.factors], seed=1))

    # a fill per seed and restitution level: restitution's effect rests on 2 x 2 fills
    per_level = planned('replicates = 2\npacking_soil = ["restitution"]')
    assert pipeline.whole_plot_factors(per_level) == {"soil.restitution": 4}
    warning = pipeline.split_plot_warning(per_level, "screening")
    assert "soil.restitution" in warning and f"4 packings for {len(per_level)} runs" in warning
    # one fill per seed (the seed a block), own packings, or no packing shared by two points
    assert pipeline.whole_plot_factors(planned('replicates = 2\npacking_soil = []')) == {}
    assert pipeline.whole_plot_factors(planned('replicates = 2\nreuse_packings = "none"')) == {}
    assert pipeline.split_plot_warning(planned('replicates = 2\nreuse_packings = "none"'), "screening") is None


def test_point_means_average_each_point_over_its_seeds():
    table = pd.DataFrame({"run": [1, 1, 2, 2], "replicate": [1, 2, 1, 2], "seed": [1, 2, 1, 2],
                          "soil.density": [1650.0, 1650.0, 3650.0, 3650.0],
                          "soil.density_coded": [-1.0, -1.0, 1.0, 1.0],
                          "velocity": [400.0, 420.0, 300.0, 310.0], "plate_stress": [1.0, 3.0, 2.0, 2.0],
                          "status": ["ok"] * 4, "case_id": list("abcd")})
    m = pipeline.point_means(table, ["velocity"])
    assert list(m["run"]) == [1, 2] and list(m["n"]) == [2, 2]
    assert list(m["velocity"]) == [410.0, 305.0] and list(m["plate_stress"]) == [2.0, 2.0]
    assert list(m["soil.density_coded"]) == [-1.0, 1.0]
    assert "seed" not in m and "case_id" not in m


def cubic_truth(params: dict) -> dict[str, float]:
    """A truth a quadratic over the whole range misses (cubic in G) but fits on half of it."""
    g, nu, e = (coded(params, n) for n in ("soil.shear_modulus", "soil.poisson_ratio", "soil.restitution"))
    return {"velocity": 420 + 60 * g + 30 * nu + 40 * g ** 3,
            "dominant_frequency": 10000 + 1500 * g - 600 * e + 900 * g ** 3}


def test_a_failed_verdict_starts_a_refinement_round_that_fits_the_truth_better(tmp_path, monkeypatch):
    """The whole-range quadratic cannot follow the cubic in G, so the all-targets optimum
    misses the targets by more than the 0.3 % tolerance; the round's local design on half
    the range follows it better: smaller errors, and every round is stored and reported."""
    ex = FakeExecutor(cubic_truth)
    monkeypatch.setattr(pipeline, "make_executor", lambda *a, **k: ex)
    # targets at a soil off the centre, where the cubic bends: G coded 0.6, nu 0.2, e -0.3
    point = {"velocity": 420 + 60 * 0.6 + 30 * 0.2 + 40 * 0.6 ** 3,
             "dominant_frequency": 10000 + 1500 * 0.6 + 600 * 0.3 + 900 * 0.6 ** 3}
    path = write_campaign(tmp_path, "[verify]\nruns = 2\ntolerance_pct = 0.3\n[refine]\nmax_rounds = 2\n")
    path.write_text(path.read_text().replace(
        "responses = { velocity = 470.0, dominant_frequency = 10500.0 }",
        f"responses = {{ velocity = {point['velocity']}, dominant_frequency = {point['dominant_frequency']} }}"))
    loaded = load_campaign(path)
    out = pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False))

    def errors(table, label):
        return {r["response"]: r["error_pct"] for r in table if r["optimum"] == label}

    first = errors(out["verify"]["table"], "all")
    assert max(first.values()) > 0.3, first  # the whole-range quadratic misses
    assert 1 <= len(out["rounds"]) <= 2
    r1 = out["rounds"][0]
    refined = errors(r1["verify"]["table"], "all, round 1")
    assert max(refined.values()) < max(first.values()), (first, refined)
    # the round narrowed every kept factor to half its range, on the campaign's seeds
    for f in r1["factors"]:
        lo, hi = FACTORS[f["name"]]
        assert f["high"] - f["low"] == pytest.approx((hi - lo) / 2)
    assert out["verdict"]["round"] == len(out["rounds"])
    # a round that fails is followed by the next, up to max_rounds; one that passes ends them
    round1_passed = all(r["verdict"] == "pass" for r in r1["verify"]["table"])
    assert len(out["rounds"]) == (1 if round1_passed else 2)
    if out["verdict"]["passed"]:
        assert all(r["verdict"] == "pass" for r in out["verdict"]["rows"])
    # each round's verification on its own fresh seeds, stored with its criterion
    with Store(loaded.store_path) as store:
        for k in range(1, len(out["rounds"]) + 1):
            seeds = store.meta(f"verification_criterion_verify{k}")["seeds"]
            assert seeds == [s + 1000 * k for s in loaded.campaign.verify_seeds]
            assert set(store.results_table(f"verify{k}")["seed"]) == set(seeds)
        stored = store.stage("verdict")["result"]
    assert stored["verdict"] == out["verdict"]
    # a rerun computes nothing again
    ran = len(ex.ran)
    again = pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False))
    assert len(ex.ran) == ran and again["verdict"] == out["verdict"]


def test_no_refinement_round_when_the_verdict_passes_or_rounds_are_off(tmp_path, fake):
    path = write_campaign(tmp_path, "[refine]\nmax_rounds = 0\n[verify]\ntolerance_pct = 0.0001\n")
    out = pipeline.calibrate(load_campaign(path), pipeline.RunOptions(live_progress=False))
    assert out["rounds"] == [] and out["verdict"]["round"] == 0 and out["verdict"]["passed"] is False


def test_the_noise_stage_runs_the_base_case_over_fresh_seeds_first(tmp_path, fake):
    path = write_campaign(tmp_path, "[noise]\nseeds = 3\n")
    loaded = load_campaign(path)
    out = pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False, until="noise"))
    assert set(out) == {"noise"} and out["noise"]["seeds"] == [300001, 300002, 300003]
    assert len(fake.ran) == 3 and not fake.packings  # each seed its own fill
    # the base case's frequency by hand: the smoke case's soil coded, plus the seed wobble
    base = loaded.base_case.model_dump(mode="json")
    expected = [truth({**base, "particles": {**base["particles"], "seed": s}})["dominant_frequency"]
                for s in (300001, 300002, 300003)]
    st = out["noise"]["summary"]["dominant_frequency"]
    assert st["n"] == 3 and st["mean"] == pytest.approx(np.mean(expected))
    assert st["sd"] == pytest.approx(np.std(expected, ddof=1))
    with Store(loaded.store_path) as store:
        assert set(store.results_table("noise")["seed"]) == {300001, 300002, 300003}
    # then the design goes on; the noise stage is not run again
    pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False, until="screening"))
    assert len(fake.ran) == 3 + 12
    # the report shows it beside the bench, its frequency row holding the mean
    from orchestrator.report import write_report
    from orchestrator.report_sections import fmt

    md = write_report(loaded.store_path, tmp_path / "report")["markdown"].read_text()
    table = md[md.index("**Packing noise at the base case (3 of 3 seeds usable)**"):]
    row = next(line for line in table.splitlines() if line.startswith("| first-wave dominant frequency"))
    assert f"| {fmt(np.mean(expected), 4)} |" in row and "| 3 |" in row


def test_noise_seeds_that_a_design_uses_are_refused(tmp_path):
    path = write_campaign(tmp_path, "seeds = [7]\n[noise]\nseeds = 2\nfirst_seed = 6\n")
    with pytest.raises(ConfigError, match="noise.seeds"):
        load_campaign(path)


def test_rounds_go_on_while_the_verdict_fails_narrowing_each_time(tmp_path, fake):
    path = write_campaign(tmp_path, "[refine]\nmax_rounds = 2\ncenter = 1\n[verify]\nruns = 1\ntolerance_pct = 0.0001\n")
    loaded = load_campaign(path)
    out = pipeline.calibrate(loaded, pipeline.RunOptions(live_progress=False))
    assert [r["round"] for r in out["rounds"]] == [1, 2]
    assert [r["label"] for r in out["rounds"]] == ["all, round 1", "all, round 2"]
    for r, width in zip(out["rounds"], (0.5, 0.25)):  # half_width ** k of the coded range
        for f in r["factors"]:
            lo, hi = FACTORS[f["name"]]
            assert f["high"] - f["low"] == pytest.approx(width * (hi - lo))
    # round 2 is centred on round 1's optimum (moved inwards only at a bound)
    opt1 = out["rounds"][0]["optimum"]["optimum"]["natural"]
    for f in out["rounds"][1]["factors"]:
        lo, hi = FACTORS[f["name"]]
        expected = min(max(opt1[f["name"]], lo + (hi - lo) / 8), hi - (hi - lo) / 8)
        assert (f["low"] + f["high"]) / 2 == pytest.approx(expected)
    assert out["verdict"]["round"] == 2 and out["verdict"]["passed"] is False
