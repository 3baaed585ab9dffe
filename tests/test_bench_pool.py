"""bench/pool.py: the ensemble test of a lever run in parts on disjoint seeds, joined from
each part's n, mean and SD. Checked on a real `asdem noise` result (8 demo seeds, kept in
bench/results): split into parts, each part summarised as asdem does, then pooled, must
give what the eight seeds' values give."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import pytest

from orchestrator import noise
from orchestrator.indices import IndexSettings

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "bench"))

import ensemble  # noqa: E402
import pool  # noqa: E402

NOISE_RESULT = REPO / "bench" / "results" / "noise-known-soil-2026-12-16.json"
INDICES = ("velocity_threshold", "dominant_frequency", "plate_stress")


def seed_values() -> list[dict]:
    runs = json.loads(NOISE_RESULT.read_text())["runs"]
    assert len(runs) == 8 and all(r["values"] for r in runs)
    return [r["values"] for r in runs]


@pytest.mark.parametrize("cuts", [[4], [3], [2, 5], [1, 2, 3, 4, 5, 6, 7]])
def test_pooled_summaries_are_the_summary_of_all_the_values(cuts):
    values = seed_values()
    bounds = [0, *cuts, len(values)]
    for index in INDICES:
        every = [v[index] for v in values]
        parts = [noise.summarize(every[a:b]) for a, b in zip(bounds, bounds[1:])]
        pooled = ensemble.pool_summaries(parts)
        whole = noise.summarize(every)
        assert pooled["n"] == whole["n"] == 8
        assert pooled["mean"] == pytest.approx(whole["mean"], rel=1e-12)
        assert pooled["sd"] == pytest.approx(whole["sd"], rel=1e-9)


def part(first_seed: int, base: list[dict], lever: list[dict], parameters: dict | None = None) -> dict:
    """A bench/fillend.py result of a lever on len(base) seeds from ``first_seed``."""
    def study(values):
        return {"summary": noise.noise_summary(values),
                "runs": [{"seed": first_seed + i, "status": "ok", "values": v} for i, v in enumerate(values)],
                "core_seconds_per_run": 100.0}
    return {"benchmark": "fillend", "case": "cases/demo.toml", "set": [], "lever": ["protocol.settled_speed=0.05"],
            "first_seed": first_seed, "seeds": len(base), "baseline_parameters": parameters,
            "fill_steps": {"fixed": {"mean": 1000.0, "min": 1000, "max": 1000, "n": len(base)},
                           "settled": {"mean": 500.0, "min": 400, "max": 600, "n": len(lever)}},
            **ensemble.compare(study(base), study(lever), list(INDICES)),
            "runs": {"fixed": study(base)["runs"], "settled": study(lever)["runs"]}}


def scaled(values: list[dict], factor: float) -> list[dict]:
    return [{k: x * factor for k, x in v.items()} for v in values]


def test_two_parts_pool_to_the_test_of_the_whole_study():
    values = seed_values()
    # the lever: the same seeds' values, all 4 % lower, and the last seed's 10 % lower
    lever = scaled(values, 0.96)
    lever[-1] = scaled([values[-1]], 0.90)[0]
    whole = part(200_001, values, lever)
    parts = {"a.json": part(200_001, values[:4], lever[:4]), "b.json": part(200_005, values[4:], lever[4:])}
    pool.check_parts(parts)
    pooled = pool.pool(parts)
    for index in INDICES:
        got, want = pooled["tests"][index], whole["tests"][index]
        assert got["n"] == want["n"] == [8, 8]
        for key in ("difference", "se_difference", "difference_pct", "sd_ratio"):
            assert got[key] == pytest.approx(want[key], rel=1e-9), (index, key)
        assert got["verdict"] == want["verdict"]
        assert pooled["run_by_run"][index]["seeds"] == 8
        assert pooled["run_by_run"][index]["largest_pct"] == pytest.approx(whole["run_by_run"][index]["largest_pct"])
    # 4 % off the baseline's mean fails the 3 % rule, in the whole study and pooled alike
    assert whole["verdict"] == pooled["verdict"] == "fail"
    assert not pooled["tests"]["velocity_threshold"]["within_3_pct"]


def test_parts_that_share_a_seed_or_differ_in_the_lever_are_refused(tmp_path):
    values = seed_values()
    a, b = part(200_001, values[:4], values[:4]), part(200_004, values[4:], values[4:])
    with pytest.raises(SystemExit, match="seed 200004 is also in a.json"):
        pool.check_parts({"a.json": a, "b.json": b})
    c = {**part(200_005, values[4:], values[4:]), "lever": ["protocol.settled_speed=0.01"]}
    with pytest.raises(SystemExit, match="lever = .*0.01"):
        pool.check_parts({"a.json": a, "c.json": c})
    # from the command line: a message naming the file, no traceback, nothing written
    (tmp_path / "a.json").write_text(json.dumps(a))
    (tmp_path / "c.json").write_text(json.dumps(c))
    done = subprocess.run([sys.executable, str(REPO / "bench" / "pool.py"), str(tmp_path / "a.json"),
                           str(tmp_path / "c.json")], capture_output=True, text=True)
    assert done.returncode != 0 and "c.json: lever" in done.stderr and "Traceback" not in done.stderr
    assert done.stdout == ""


def test_a_recorded_baseline_is_the_pooled_fixed_side_and_judges_a_new_lever_as_its_runs_would():
    values = seed_values()
    params = {"name": "demo", "protocol": {"fill_duration": 0.15}}
    parts = {"a.json": part(200_001, values[:4], values[:4], params),
             "b.json": part(200_005, values[4:], values[4:], params)}
    base = pool.recorded_baseline(parts, "cases/demo.toml", [], range(200_001, 200_009), params)
    assert len(base["runs"]) == 8 and base["fill_steps"]["n"] == 8
    # a new lever (every value 1 % higher) against it, and against the baseline's own runs
    lever = {"summary": noise.noise_summary(scaled(values, 1.01)),
             "runs": [{"seed": 200_001 + i, "status": "ok", "values": v} for i, v in enumerate(scaled(values, 1.01))]}
    against_runs = ensemble.compare({"summary": noise.noise_summary(values), "runs": base["runs"]}, lever)
    against_record = ensemble.compare(base, lever)
    for index in INDICES:
        for key in ("difference", "se_difference", "sd_ratio"):
            assert against_record["tests"][index][key] == pytest.approx(against_runs["tests"][index][key], rel=1e-9)
    assert against_record["verdict"] == against_runs["verdict"] == "pass"


def test_a_recorded_baseline_of_other_seeds_or_another_case_is_refused():
    values = seed_values()
    params = {"name": "demo", "protocol": {"fill_duration": 0.15}}
    parts = {"a.json": part(200_001, values[:4], values[:4], params)}
    with pytest.raises(SystemExit, match="covers seeds 200001-200004 .4., this study seeds 200001-200008 .8."):
        pool.recorded_baseline(parts, "cases/demo.toml", [], range(200_001, 200_009), params)
    # a part that did not record its baseline's parameters is judged by its overrides
    legacy = {"a.json": part(200_001, values[:4], values[:4], None)}
    with pytest.raises(SystemExit, match="a.json: set = \\[\\], but this study's is \\['soil.friction=0.5'\\]"):
        pool.recorded_baseline(legacy, "cases/demo.toml", ["soil.friction=0.5"], range(200_001, 200_005), params)
    # one that did, by those parameters: a --set that puts back the recorded case (the case
    # file changed since) is the same case, whatever overrides led to it
    base = pool.recorded_baseline(parts, "cases/demo.toml", ["protocol.fill_duration=0.15"],
                                  range(200_001, 200_005), params)
    assert len(base["runs"]) == 4
    other = {"name": "demo", "protocol": {"fill_duration": 0.1}}
    with pytest.raises(SystemExit, match="another case than cases/demo.toml today .it differs in protocol"):
        pool.recorded_baseline(parts, "cases/demo.toml", [], range(200_001, 200_005), other)


# today's reading and the one before 2026-12-17, spelled out so that a later change of a
# default does not change what these tests check
READ_NOW = asdict(IndexSettings(detect_fraction=0.1, cycle_hysteresis=0.1))
READ_BEFORE = asdict(IndexSettings(detect_fraction=0.05, cycle_hysteresis=0.0))


def test_a_recorded_baseline_read_with_other_index_settings_is_refused_naming_the_lever_that_reads_alike():
    values = seed_values()
    params = {"name": "demo", "protocol": {"fill_duration": 0.15}, "indices": {"picker": None}}
    # written before 2026-12-17: no index_settings; read with the defaults of the time
    old = {"a.json": part(200_001, values[:4], values[:4], params)}
    assert pool.read_with(old["a.json"], "fixed", "a.json") == READ_BEFORE
    with pytest.raises(SystemExit, match=r"a.json: its baseline was read with indices.cycle_hysteresis = 0.0, "
                                         r"indices.detect_fraction = 0.05, this study with 0.1, 0.1.*"
                                         r"--lever indices.cycle_hysteresis=0.0 --lever indices.detect_fraction=0.05"):
        pool.recorded_baseline(old, "cases/demo.toml", [], range(200_001, 200_005), params, READ_NOW)
    assert pool.recorded_baseline(old, "cases/demo.toml", [], range(200_001, 200_005), params,
                                  READ_BEFORE)["index_settings"] == READ_BEFORE
    # a part that records its reading is judged by it; pooled with an old one, refused
    new = {**part(200_005, values[4:], values[4:], params), "index_settings": {"fixed": READ_NOW, "settled": READ_NOW}}
    assert pool.recorded_baseline({"b.json": new}, "cases/demo.toml", [], range(200_005, 200_009), params,
                                  READ_NOW)["index_settings"] == READ_NOW
    with pytest.raises(SystemExit, match="b.json: its baseline was read with indices.cycle_hysteresis = 0.1, "
                                         "indices.detect_fraction = 0.1, a.json with 0.0, 0.05"):
        pool.recorded_baseline({**old, "b.json": new}, "cases/demo.toml", [], range(200_001, 200_009), params)
    with pytest.raises(SystemExit, match="b.json: its fixed side was read with indices.cycle_hysteresis = 0.1, "
                                         "indices.detect_fraction = 0.1, a.json's with 0.0, 0.05"):
        pool.check_parts({**old, "b.json": new})
    # a later part that reads its lever like the old one (`--lever indices...`, `--set
    # indices...`) is the same study: index overrides are checked as the reading
    alike = {**part(200_005, values[4:], values[4:], {**params, "indices": {"detect_fraction": 0.05}}),
             "lever": ["protocol.settled_speed=0.05", "indices.detect_fraction=0.05", "indices.cycle_hysteresis=0"],
             "index_settings": {"fixed": READ_BEFORE, "settled": READ_BEFORE}}
    pool.check_parts({**old, "b.json": alike})
    base = pool.recorded_baseline({**old, "b.json": alike}, "cases/demo.toml", [], range(200_001, 200_009),
                                  {**params, "indices": {"cycle_hysteresis": 0.0}}, READ_BEFORE)
    assert base["index_settings"] == READ_BEFORE and len(base["runs"]) == 8


def test_fillend_refuses_the_recorded_study_bench_baseline_for_a_lever_read_otherwise_before_any_run(tmp_path):
    # the recorded parts of the study's bench were read at 5 % detection, no hysteresis. The
    # two that record their case's parameters (seeds 200005-200008), at the wave step they
    # ran ("auto"; the case file's is 5e-7 s since): the same case, so the reading is what
    # is refused
    parts = [REPO / "bench" / "results" / f"fillend-study-bench-{p}-2026-12-17{s}.json"
             for p, s in (("seeds-5-6", "b"), ("seeds-7-8", ""))]
    argv = [sys.executable, str(REPO / "bench" / "fillend.py"), "--case", "cases/study-bench.toml",
            "--settled-speed", "0.01", "--first-seed", "200005", "--seeds", "4", "--workdir", str(tmp_path / "w"),
            "--set", "protocol.wave_time_step=auto",
            *[a for p in parts for a in ("--baseline-json", str(p))],
            "--lever", "indices.detect_fraction=0.1", "--lever", "indices.cycle_hysteresis=0.1"]
    done = subprocess.run(argv, capture_output=True, text=True, cwd=REPO, timeout=300)
    assert done.returncode != 0 and "Traceback" not in done.stderr, done.stderr
    assert "its baseline was read with indices.cycle_hysteresis = 0.0, indices.detect_fraction = 0.05" in done.stderr
    assert not (tmp_path / "w").exists()
    # without the --set, the case file's 5e-7 s wave makes them another case
    done = subprocess.run([a for a in argv if a not in ("--set", "protocol.wave_time_step=auto")],
                          capture_output=True, text=True, cwd=REPO, timeout=300)
    assert done.returncode != 0 and "Traceback" not in done.stderr, done.stderr
    assert "its baseline is another case than cases/study-bench.toml today (it differs in protocol)" in done.stderr


@pytest.mark.parametrize("argv, message", [(["--seeds", "1"], "--seeds must be >= 2"),
                                           (["--seeds", "4", "--interleave", "1"], "--interleave must be >= 2"),
                                           (["--seeds", "2", "--lever", "indices.detect_fraction=2"],
                                            "indices.detect_fraction must be in (0, 1); got 2.0"),
                                           (["--seeds", "2", "--set", "soil.density=abc"],
                                            "soil.density = 'abc': must be a number")])
def test_fillend_refuses_bad_arguments_before_any_run(tmp_path, argv, message):
    # `asdem noise` refuses --seeds 1; each interleaved step is a noise study of K seeds,
    # so K = 1 used to start the bench and end it at its first step. A bad override ended
    # in a traceback.
    done = subprocess.run([sys.executable, str(REPO / "bench" / "fillend.py"), *argv,
                           "--workdir", str(tmp_path / "w")], capture_output=True, text=True)
    assert done.returncode == 2 and message in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "w").exists()


def test_a_part_recorded_before_an_index_setting_was_added_reads_it_at_its_default():
    # fillend results written before min_first_wave_margin existed do not record it; the
    # flag bound changes no index, so they pool with parts that record its default
    values = seed_values()
    before = {k: v for k, v in READ_NOW.items() if k != "min_first_wave_margin"}
    assert before != READ_NOW
    older = {**part(200_001, values[:4], values[:4]), "index_settings": {"fixed": before, "settled": before}}
    newer = {**part(200_005, values[4:], values[4:]), "index_settings": {"fixed": READ_NOW, "settled": READ_NOW}}
    assert pool.read_with(older, "fixed", "a.json") == READ_NOW
    pool.check_parts({"a.json": older, "b.json": newer})
    # recorded with another bound, it is compared like any setting
    other = {**READ_NOW, "min_first_wave_margin": 2.0}
    odd = {**newer, "index_settings": {"fixed": other, "settled": other}}
    with pytest.raises(SystemExit, match="b.json: its fixed side was read with indices.min_first_wave_margin = 2.0"):
        pool.check_parts({"a.json": older, "b.json": odd})
    # a recorded setting asdem no longer knows is named, not a traceback
    gone = {**newer, "index_settings": {"fixed": {**READ_NOW, "old_knob": 1.0}, "settled": READ_NOW}}
    with pytest.raises(SystemExit, match="b.json: its fixed side's index settings: unknown indices setting.*old_knob"):
        pool.check_parts({"a.json": older, "b.json": gone})
