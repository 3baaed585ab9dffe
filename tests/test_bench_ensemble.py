"""bench/ensemble.py on kept case directories: a work directory of finished cases is read
again from its records (today's index settings) into the shape of an `asdem noise --json`
result, so a lever can be judged against runs kept by another bench without rerunning them.
Checked on the two real, trimmed study-bench records of tests/data/study_bench_settled."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator.casedir import read_run_record
from orchestrator.evaluate import evaluate
from orchestrator.noise import index_values

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "bench"))

import ensemble  # noqa: E402

RECORDS = Path(__file__).parent / "data" / "study_bench_settled"
SEEDS = {"seed200005": 200005, "seed200006": 200006}


def workdir_of(tmp_path: Path, names=("seed200005", "seed200006")) -> Path:
    for name in names:
        shutil.copytree(RECORDS / name, tmp_path / "cases" / name)
    return tmp_path


def test_kept_cases_read_again_are_a_noise_study_of_their_seeds(tmp_path):
    study = ensemble.study_of_case_dirs(workdir_of(tmp_path))
    assert study["seeds"] == [200005, 200006] and study["usable"] == 2 and study["case"] == "study-bench"
    for run in study["runs"]:
        case_dir = tmp_path / "cases" / run["case_id"]
        assert run["seed"] == SEEDS[run["case_id"]] and run["status"] == "ok"
        record, indices = evaluate(case_dir, read_run_record(case_dir), settings={})
        assert run["values"] == index_values(indices, record.packing)
        # the plate stress is the packing report's, as recorded by the run
        recorded = json.loads((case_dir / "run.json").read_text())["packing"]["plate_stress"]
        assert run["values"]["plate_stress"] == pytest.approx(recorded, rel=1e-12)
    velocities = [r["values"]["velocity_threshold"] for r in study["runs"]]
    assert study["summary"]["velocity_threshold"]["mean"] == pytest.approx(sum(velocities) / 2)
    wall = [json.loads((tmp_path / "cases" / n / "run.json").read_text())["wall_time"] for n in SEEDS]
    assert study["core_seconds_per_run"] == pytest.approx(2 * sum(wall) / 2)  # 2 ranks a case


def test_a_directory_of_wave_reruns_has_no_cost_per_run(tmp_path):
    # bench/rewave.py's records time the two wave runs only: no whole run's core seconds
    workdir = workdir_of(tmp_path)
    run_json = workdir / "cases" / "seed200006" / "run.json"
    record = json.loads(run_json.read_text())
    run_json.write_text(json.dumps({**record, "reason": ensemble.WAVES_RERUN}))
    study = ensemble.study_of_case_dirs(workdir)
    assert study["usable"] == 2 and study["core_seconds_per_run"] is None
    assert ensemble.compare(study, study)["cost_ratio"] is None


def test_every_case_is_read_alike_whatever_reading_its_case_json_recorded(tmp_path):
    # a bench's `--lever indices...` records its reading in case.json; 200006's precursor
    # lobe (5.3 % of the largest swing) is the first wave at 5 % detection, not at 10 %
    plain = ensemble.study_of_case_dirs(workdir_of(tmp_path / "plain"))
    marked = workdir_of(tmp_path / "marked")
    for name in SEEDS:
        meta = json.loads((marked / "cases" / name / "case.json").read_text())
        meta["indices"] = meta["parameters"]["indices"] = {"detect_fraction": 0.05, "cycle_hysteresis": 0.0}
        (marked / "cases" / name / "case.json").write_text(json.dumps(meta))
    today = ensemble.study_of_case_dirs(marked)
    assert [r["values"] for r in today["runs"]] == [r["values"] for r in plain["runs"]]
    assert today["index_settings"]["detect_fraction"] == plain["index_settings"]["detect_fraction"] == 0.1

    at_5 = ensemble.study_of_case_dirs(marked, ensemble.reading_of(["indices.detect_fraction=0.05",
                                                                   "indices.cycle_hysteresis=0"]))
    assert at_5["index_settings"]["detect_fraction"] == 0.05
    moved = {r["case_id"]: r["values"]["dominant_frequency"] for r in at_5["runs"]}
    before = {r["case_id"]: r["values"]["dominant_frequency"] for r in plain["runs"]}
    assert abs(moved["seed200006"] / before["seed200006"] - 1) > 0.2


def test_a_study_against_its_own_records_passes_run_by_run_with_no_difference(tmp_path):
    study = ensemble.load_study(workdir_of(tmp_path))
    result = ensemble.compare(study, study, ["velocity_threshold", "dominant_frequency", "plate_stress"])
    assert all(t["seeds"] == 2 and t["largest_pct"] == 0.0 for t in result["run_by_run"].values())
    assert "run by run" in result["passed"]


def test_kept_cases_of_two_different_cases_of_one_seed_twice_or_without_parameters_are_refused(tmp_path):
    other = workdir_of(tmp_path / "a")
    meta = json.loads((other / "cases" / "seed200006" / "case.json").read_text())
    meta["parameters"]["soil"]["friction"] = 0.3
    (other / "cases" / "seed200006" / "case.json").write_text(json.dumps(meta))
    with pytest.raises(SystemExit, match=r"seed200005 and seed200006 are different cases.*differ in soil\)"):
        ensemble.study_of_case_dirs(other)

    ranks = workdir_of(tmp_path / "r")
    meta = json.loads((ranks / "cases" / "seed200006" / "case.json").read_text())
    meta["identity"]["ranks"] = 1   # run with --np 1; execution.np, the case's default, unchanged
    (ranks / "cases" / "seed200006" / "case.json").write_text(json.dumps(meta))
    with pytest.raises(SystemExit, match=r"seed200005 and seed200006 are different cases.*differ in ranks\)"):
        ensemble.study_of_case_dirs(ranks)

    broken = workdir_of(tmp_path / "c", names=("seed200005",))
    (broken / "cases" / "seed200005" / "case.json").write_text("{}")
    with pytest.raises(SystemExit, match='seed200005.*no "parameters" object'):
        ensemble.study_of_case_dirs(broken)
    meta = json.loads((RECORDS / "seed200005" / "case.json").read_text())
    del meta["identity"]
    meta["execution"] = "two"
    (broken / "cases" / "seed200005" / "case.json").write_text(json.dumps(meta))
    with pytest.raises(SystemExit, match="seed200005.*no rank count"):
        ensemble.study_of_case_dirs(broken)

    twice = workdir_of(tmp_path / "b", names=("seed200005",))
    shutil.copytree(RECORDS / "seed200005", twice / "cases" / "again")
    with pytest.raises(SystemExit, match="more than one finished case of seed 200005"):
        ensemble.study_of_case_dirs(twice)


def test_a_path_that_is_neither_a_result_nor_a_work_directory_is_refused_by_name(tmp_path):
    (tmp_path / "empty" / "cases").mkdir(parents=True)
    (tmp_path / "flat").mkdir()
    (tmp_path / "bad.json").write_text("{not json")
    for path, message in ((tmp_path / "nowhere", "no such file or work directory"),
                          (tmp_path / "flat", "no cases/ here: not a work directory of finished cases"),
                          (tmp_path / "empty", "no finished case under cases/"),
                          (tmp_path / "bad.json", "not an `asdem noise --json` result")):
        argv = [sys.executable, str(REPO / "bench" / "ensemble.py"), str(path), str(path)]
        done = subprocess.run(argv, capture_output=True, text=True, cwd=REPO)
        assert done.returncode != 0 and message in done.stderr and "Traceback" not in done.stderr, done.stderr
    workdir = workdir_of(tmp_path / "w")
    for extra, message in ((["--read-with", "soil.friction=0.3"], "--read-with takes index settings"),
                           (["--read-with", "indices.detect_fraction=2"], "detect_fraction must be in (0, 1)"),
                           (["--read-with", "indices.nonsense=1"], "nonsense"),
                           (["--index", "velocity"], "--index velocity: not an index both studies report")):
        done = subprocess.run([sys.executable, str(REPO / "bench" / "ensemble.py"), str(workdir), str(workdir),
                               *extra], capture_output=True, text=True, cwd=REPO)
        assert done.returncode != 0 and message in done.stderr and "Traceback" not in done.stderr, done.stderr


# the study's fixed 0.15 s fill on the study's bench: its runs are gone, its summaries kept
POOLED = REPO / "bench" / "results" / "fillend-study-bench-1cm-8seeds-pooled-2026-12-17.json"


def test_a_side_of_a_recorded_result_is_a_study_whose_test_is_the_recorded_one():
    recorded = json.loads(POOLED.read_text())
    fixed, settled = (ensemble.load_study(Path(f"{POOLED}:{w}")) for w in ("fixed", "settled"))
    assert fixed["seeds"] == settled["seeds"] == list(range(200001, 200009))
    assert fixed["summary"]["plate_stress"]["mean"] == recorded["tests"]["plate_stress"]["mean"][0]
    assert settled["summary"]["plate_stress"]["sd"] == recorded["tests"]["plate_stress"]["sd"][1]
    # read with the old estimator's 5 % detection, as the pool recorded
    assert fixed["index_settings"]["detect_fraction"] == 0.05 and fixed["core_seconds_per_run"] is None
    result = ensemble.compare(fixed, settled, list(recorded["tests"]))
    assert result["tests"] == recorded["tests"] and result["verdict"] == recorded["verdict"] == "fail"
    assert result["cost_ratio"] is None


def test_a_work_directory_against_a_recorded_side_must_be_read_alike(tmp_path):
    workdir = workdir_of(tmp_path)
    argv = [sys.executable, str(REPO / "bench" / "ensemble.py"), f"{POOLED}:fixed", str(workdir)]
    done = subprocess.run(argv, capture_output=True, text=True, cwd=REPO)
    assert done.returncode != 0 and "Traceback" not in done.stderr, done.stderr
    assert "indices.detect_fraction = 0.05" in done.stderr and "their indices are not the same numbers" in done.stderr
    assert "--read-with indices.cycle_hysteresis=0.0 --read-with indices.detect_fraction=0.05" in done.stderr

    alike = ["--read-with", "indices.detect_fraction=0.05", "--read-with", "indices.cycle_hysteresis=0.0",
             "--index", "velocity_threshold", "--index", "plate_stress"]
    done = subprocess.run([*argv, *alike], capture_output=True, text=True, cwd=REPO)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    recorded = json.loads(POOLED.read_text())["tests"]["plate_stress"]
    plate = result["tests"]["plate_stress"]
    assert plate["mean"][0] == recorded["mean"][0] and plate["n"] == [8, 2] and not plate["enough_seeds"]
    study = ensemble.study_of_case_dirs(workdir)
    assert plate["mean"][1] == pytest.approx(study["summary"]["plate_stress"]["mean"])
    assert result["cost_ratio"] is None and "different seeds" in done.stderr


def test_a_recorded_result_without_a_side_or_of_another_kind_is_refused_by_name(tmp_path):
    noise = tmp_path / "noise.json"
    noise.write_text(json.dumps({"seeds": [1, 2], "summary": {}, "runs": []}))
    legacy_pool = REPO / "bench" / "results" / "fillend-study-bench-8seeds-pooled-2026-12-17.json"
    for path, message in ((POOLED, "holds two studies: name one"),
                          (Path(f"{POOLED}:lever"), "no side 'lever'; its sides are fixed and settled"),
                          (Path(f"{noise}:fixed"), "not a bench/fillend.py or bench/pool.py result"),
                          (Path(f"{tmp_path}/none.json:fixed"), "none.json: no such file"),
                          (Path(f"{legacy_pool}:fixed"), "does not record the index settings its parts")):
        argv = [sys.executable, str(REPO / "bench" / "ensemble.py"), str(path), str(path)]
        done = subprocess.run(argv, capture_output=True, text=True, cwd=REPO)
        assert done.returncode != 0 and message in done.stderr and "Traceback" not in done.stderr, done.stderr
