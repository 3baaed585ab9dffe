"""Campaigns on the real LIGGGHTS (the micro bench, a few seconds per case): a resume loop
under SIGKILL, the whole pipeline killed in each stage and resumed, and injected failures
recorded with their reasons while the others finish."""

from __future__ import annotations

import os
import random
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from contextlib import closing
from pathlib import Path

import pandas as pd
import pytest

from orchestrator.casedir import read_case_json
from orchestrator.store import Store

pytestmark = pytest.mark.liggghts

REPO = Path(__file__).resolve().parent.parent
MICRO = REPO / "tests" / "data" / "cases" / "micro.toml"
ASDEM = [sys.executable, "-m", "orchestrator.cli"]


@pytest.fixture(scope="module", autouse=True)
def liggghts_present():
    assert shutil.which("liggghts"), "liggghts is not installed: apt-get install liggghts (CI installs it)"


def campaign(tmp: Path, factors: dict[str, tuple[float, float]], extra: str = "", base: Path = MICRO) -> Path:
    tmp.mkdir(parents=True, exist_ok=True)
    # top-level keys of ``extra`` (before its first [table]) go before the tables
    head, _, tables = extra.partition("[")
    tables = "[" + tables if tables else ""
    lines = ['name = "t"', f'base_case = "{base}"', "responses = { velocity = 500.0, dominant_frequency = 10000.0 }",
             head, '[screening]', 'design = "factorial"', 'randomize = false', tables]
    for name, (lo, hi) in factors.items():
        lines += ["[[factors]]", f'name = "{name}"', f"low = {lo}", f"high = {hi}"]
    path = tmp / "t.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def calibrate(path: Path, *args: str, env: dict | None = None, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([*ASDEM, "calibrate", str(path), "--until", "screening", "--no-report", *args],
                          cwd=REPO, capture_output=True, text=True, env={**os.environ, **(env or {})}, **kw)


def table(path: Path) -> pd.DataFrame:
    with Store(path.with_suffix(".sqlite")) as store:
        t = store.results_table("screening")
    return t[["run", "replicate", "case_id", "status", "velocity", "dominant_frequency", "plate_stress"]]


FACTORS = {"soil.shear_modulus": (1e9, 2e9), "soil.density": (2000, 3000)}
EXECUTOR = "[executor]\njobs = 2\ntimeout = 300"


def test_sigkill_at_random_moments_then_resume_gives_the_uninterrupted_table(tmp_path):
    reference = campaign(tmp_path / "a", FACTORS, EXECUTOR)
    done = calibrate(reference, timeout=600)
    assert done.returncode == 0, done.stderr
    expected = table(reference)
    assert list(expected["status"]) == ["ok"] * 4

    interrupted = campaign(tmp_path / "b", FACTORS, EXECUTOR)
    rng = random.Random(20261214)
    kills = 0
    for _ in range(10):
        proc = subprocess.Popen([*ASDEM, "calibrate", str(interrupted), "--until", "screening", "--no-report"],
                                cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(0.3, 6.0))
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            kills += 1
        proc.wait()
    final = calibrate(interrupted, timeout=600)
    assert final.returncode == 0, final.stderr
    assert kills >= 5, "the campaign finished before it could be killed often enough"
    got = table(interrupted)
    # same cases, same numbers: nothing lost, doubled or mixed
    pd.testing.assert_frame_equal(got.reset_index(drop=True), expected.reset_index(drop=True))
    with Store(interrupted.with_suffix(".sqlite")) as store:
        assert len(store.results()) == 4


def _liggghts_under(root: Path) -> list[int]:
    """PIDs of processes whose working directory is under ``root`` (LIGGGHTS runs in its case
    directory)."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and Path(os.readlink(proc / "cwd")).is_relative_to(root):
                found.append(int(proc.name))
        except OSError:  # gone, or not ours
            pass
    return found


def test_ctrl_c_stops_at_once_leaves_no_liggghts_and_starts_no_retry(tmp_path):
    """Ctrl-C, as a terminal sends it (SIGINT to the foreground process group), while two
    long fills run, with a retry allowed and early stop's core sharing on (no ``jobs``):
    asdem exits with 130 within seconds and says so, no LIGGGHTS is left running, and
    nothing is stored as failed. Before the fix the killed fills counted as failures
    worth a retry, and the retries started new fills that asdem then waited for."""
    base = tmp_path / "long.toml"
    # a fill of ~1.1M steps: tens of seconds, so a retried fill outlasts the wait below
    base.write_text(MICRO.read_text().replace("fill_duration = 0.05", "fill_duration = 1.0")
                    .replace("[protocol]", "[protocol]\nearly_stop = true"))
    path = campaign(tmp_path / "c", FACTORS, "[executor]\nretries = 1\ntimeout = 600", base=base)
    proc = subprocess.Popen([*ASDEM, "calibrate", str(path), "--until", "screening", "--no-report"],
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True,
                            # a shell that starts a job in the background ignores SIGINT for it,
                            # and Python keeps an inherited SIG_IGN: a terminal's job has SIG_DFL
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while len(list((tmp_path / "c").rglob(".running.pid*"))) < 2:
            assert proc.poll() is None and time.monotonic() < deadline, "the two fills did not start"
            time.sleep(0.2)
        time.sleep(1.0)
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr
    assert "Traceback" not in stderr
    time.sleep(0.5)  # a SIGKILLed group is reaped by init, not at once
    assert _liggghts_under(tmp_path) == []
    with Store(path.with_suffix(".sqlite")) as store:
        assert [r for r in store.results().values() if r.status != "ok"] == []


def test_failures_are_recorded_with_their_reasons_while_the_others_finish(tmp_path):
    # a user template that makes LIGGGHTS fail for the dense soil (a parameter-dependent error)
    templates = tmp_path / "templates"
    shutil.copytree(REPO / "templates", templates)
    deck = templates / "packing.liggghts.j2"
    deck.write_text(deck.read_text().replace(
        "# ---- phase 1: fill + settle ----",
        "{% if fill.density > 2500 %}\nbogus_command_injected_by_test\n{% endif %}\n# ---- phase 1: fill + settle ----"))
    base = tmp_path / "base.toml"
    base.write_text(MICRO.read_text().replace('name = "micro"', f'name = "micro"\ntemplates = "{templates}"'))
    factors = {"soil.density": (2000, 3000), "protocol.fill_duration": (0.05, 0.6)}
    # every case packs its own soil (the default), so each failure is its own
    path = campaign(tmp_path / "c", factors, "[executor]\njobs = 2\ntimeout = 20", base=base)
    run = calibrate(path, timeout=600)
    # the design is incomplete: the analysis refuses it and says which runs are missing
    assert run.returncode == 2
    assert "3 run(s) have no result" in run.stderr
    rows = table(path).set_index("run")
    with Store(path.with_suffix(".sqlite")) as store:
        attempts = {a["case_id"]: a for a in store.attempts()}
    statuses = sorted(rows["status"])
    assert statuses == ["failed", "failed", "ok", "timeout"]
    for _, r in rows[rows["status"] == "failed"].iterrows():
        assert "bogus_command_injected_by_test" in attempts[r["case_id"]]["error_line"]
    status = subprocess.run([*ASDEM, "status", str(path)], cwd=REPO, capture_output=True, text=True)
    assert "timeout" in status.stdout and "exceeded the case timeout" in status.stdout


def test_missing_binary_is_recorded_as_such(tmp_path):
    path = campaign(tmp_path / "m", FACTORS, 'reuse_packings = "fill"\n' + EXECUTOR)
    run = calibrate(path, env={"ASDEM_LIGGGHTS": str(tmp_path / "no-such-liggghts")}, timeout=120)
    assert run.returncode == 2
    with Store(path.with_suffix(".sqlite")) as store:
        attempts = store.attempts()
    # the shared packing cannot be made: every case says so, with the packing's reason
    assert len(attempts) == 4
    assert {a["status"] for a in attempts} == {"missing-binary"}
    assert all("no-such-liggghts" in a["reason"] and "shared packing" in a["reason"] for a in attempts)


def test_a_failing_shared_packing_fails_its_cases_with_its_reason(tmp_path):
    path = campaign(tmp_path / "p", {"soil.density": (2000, 3000), "protocol.fill_duration": (0.05, 0.6)},
                    'reuse_packings = "fill"\n[executor]\njobs = 2\ntimeout = 15')
    run = calibrate(path, timeout=600)
    assert run.returncode == 2
    rows = table(path)
    # fill_duration decides the packing: the long fill's packing times out, its two cases
    # are recorded as such; the short fill's two cases finish
    assert sorted(rows["status"]) == ["ok", "ok", "timeout", "timeout"]
    with Store(path.with_suffix(".sqlite")) as store:
        reasons = [a["reason"] for a in store.attempts() if a["status"] == "timeout"]
    assert all("shared packing" in r and "timeout" in r for r in reasons)


def test_changed_index_settings_reread_the_records_without_rerunning_liggghts(tmp_path):
    path = campaign(tmp_path, FACTORS, EXECUTOR)
    first = calibrate(path, timeout=600)
    assert first.returncode == 0, first.stderr
    before = table(path)
    with Store(path.with_suffix(".sqlite")) as store:
        attempts = len(store.attempts())
        screening_before = store.stage("screening")["result"]
    # the same campaign, its base case now asking for the AIC picker
    base = tmp_path / "micro_aic.toml"
    base.write_text(MICRO.read_text() + '\n[indices]\npicker = "aic"\n')
    path = campaign(tmp_path, FACTORS, EXECUTOR, base=base)
    second = calibrate(path, timeout=600)
    assert second.returncode == 0, second.stderr
    assert "4 to re-evaluate" in second.stdout + second.stderr
    after = table(path)
    with Store(path.with_suffix(".sqlite")) as store:
        assert len(store.attempts()) == attempts, "LIGGGHTS ran again"
        results = store.results()
        screening_after = store.stage("screening")["result"]
    assert list(after["case_id"]) == list(before["case_id"])
    from orchestrator.evaluate import case_indices

    for cid, row in results.items():
        assert row.indices["settings"]["picker"] == "aic"
        aic = case_indices(path.parent / "t.runs" / "cases" / cid, picker="aic")
        assert row.indices["velocity"] == pytest.approx(aic.velocity, rel=1e-12)
    # the picker moved the velocities, and the screening was recomputed from the new ones
    assert not (after["velocity"].to_numpy() == before["velocity"].to_numpy()).all()
    assert screening_after["anova"]["velocity"] != screening_before["anova"]["velocity"]

    # the templates copied out (asdem templates export): the same decks, nothing reruns
    tpl = tmp_path / "tpl"
    assert subprocess.run([*ASDEM, "templates", "export", str(tpl)], cwd=REPO, capture_output=True).returncode == 0
    base.write_text(f'templates = "{tpl}"\n' + base.read_text())
    third = calibrate(path, timeout=600)
    assert third.returncode == 0, third.stderr
    with Store(path.with_suffix(".sqlite")) as store:
        assert len(store.attempts()) == attempts, "an unchanged template copy reran LIGGGHTS"
    # one deck line edited: same parameters and case ids, but LIGGGHTS runs every case again
    wave = tpl / "wave.liggghts.j2"
    wave.write_text(wave.read_text().replace("(wave.free_steps // 10)", "(wave.free_steps // 5)"))
    fourth = calibrate(path, timeout=600)
    assert fourth.returncode == 0, fourth.stderr
    assert "4 had a result from other decks" in " ".join((fourth.stdout + fourth.stderr).split())
    with Store(path.with_suffix(".sqlite")) as store:
        assert len(store.attempts()) == attempts + 4, "a stale result was reused after a template edit"
    rerun = table(path)
    assert list(rerun["case_id"]) == list(before["case_id"]) and set(rerun["status"]) == {"ok"}

def test_whole_pipeline_with_shared_seeds_on_real_liggghts(tmp_path):
    """Screening -> surface -> optimise -> verify with common random numbers: 2 packing
    seeds shared by every design point (one fill each), seeds as blocks in the screening,
    surfaces on point means, each optimum verified on 2 fresh seeds with a verdict; a
    velocity tolerance no DEM run meets, so one refinement round runs (local design,
    refit, re-optimised, verified on its own fresh seeds) and the verdict says fail."""
    factors = {"soil.shear_modulus": (1e9, 2e9), "soil.poisson_ratio": (0.2, 0.4)}
    extra = ('[surface]\ncenter = 2\nmin_factors = 2\nmax_factors = 2\n'
             '[verify]\nruns = 2\ntolerance_pct = { velocity = 0.001, dominant_frequency = 50.0 }\n'
             '[refine]\nmax_rounds = 1\ncenter = 1\n' + EXECUTOR)
    tolerance = {"velocity": 0.001, "dominant_frequency": 50.0}
    # the micro bench compressed to a stress: at a fixed ratio some seeds land near jamming
    base = tmp_path / "micro-stress.toml"
    # (and a longer record, so that the two-cycle first-wave gate fits in it)
    base.write_text(MICRO.read_text().replace("[protocol]\n", "[protocol]\nplate_stress = 8e5\n")
                    .replace("record_length = 3e-4", "record_length = 6e-4"))
    path = campaign(tmp_path, factors, extra, base=base)
    # top-level keys whose values hold brackets go first (campaign() splits on the first one)
    path.write_text('replicates = 2\nreuse_packings = "fill"\npacking_soil = []\n' + path.read_text())
    # the micro bench's short record flags a run now and then (spectrum at the band edge):
    # the analysis goes on without it and says which (a point mean then has one seed)
    run = subprocess.run([*ASDEM, "calibrate", str(path), "--no-report", "--drop-failed"], cwd=REPO,
                         capture_output=True, text=True, timeout=1500)
    assert run.returncode == 0, run.stderr
    with Store(path.with_suffix(".sqlite")) as store:
        stages = {s["name"]: store.stage(s["name"])["result"] for s in store.stages()}
        criterion = store.meta("verification_criterion")
        verify = store.results_table("verify")
    # the screening separated the seed blocks from the error
    anova = stages["screening"]["anova"]["velocity"]["anova"]
    assert stages["screening"]["block"] == "seed"
    assert any(row["source"] == "Block" for row in anova), anova
    # surfaces on the means of each point's 2 seeds
    assert stages["surface"]["per_point"] == 2
    # one shared fill per design seed: the 2 design seeds and the 2 of the second centre
    # point (the refinement round's local design reuses 1, 2); the verification runs fill
    # their own packings with their optimum's soil ([verify] packings = "own")
    packings = [d for d in (path.parent / "t.runs" / "packings").iterdir() if d.is_dir()]
    assert len(packings) == 4
    for case_id in verify["case_id"]:
        meta = read_case_json(path.parent / "t.runs" / "cases" / case_id)
        assert not meta.get("shared_packing") and (path.parent / "t.runs" / "cases" / case_id / "log.packing").is_file()
    # verification: fresh seeds (none of the design's), verdicts fixed beforehand
    assert criterion["seeds"] == stages["verify"]["criterion"]["seeds"]
    assert set(verify["seed"]) == set(criterion["seeds"]) and not set(criterion["seeds"]) & {1, 2, 1001, 1002}
    rows = stages["verify"]["table"]
    labels = list(stages["verify"]["points"])
    for r in rows:
        usable = verify[(verify["run"] == labels.index(r["optimum"]) + 1) & (verify["status"] == "ok")]
        assert r["runs"] == len(usable)
        if r["runs"]:
            assert r["simulated"] == pytest.approx(usable[r["response"]].mean())
            assert r["verdict"] == ("pass" if r["error_pct"] <= tolerance[r["response"]] else "fail")
        if r["runs"] >= 2:
            assert r["ci_low"] <= r["simulated"] <= r["ci_high"]
    assert sum(r["runs"] for r in rows) > 0
    assert "verdict" in run.stdout

    # the all-targets optimum failed (velocity within 0.001 %): one refinement round
    with Store(path.with_suffix(".sqlite")) as store:
        refine = store.stage("refine1")["result"]
        verify1 = store.stage("verify1")["result"]
        answer = store.stage("verdict")["result"]
        refine_runs = store.results_table("refine1")
        round_seeds = store.meta("verification_criterion_verify1")["seeds"]
    first = stages["optimize"]["optima"]["all"]["optimum"]["natural"]
    for f in refine["factors"]:
        lo, hi = factors[f["name"]]
        # narrowed to half the coded range (half the natural one), inside the region,
        # centred on the first optimum unless that is nearer a bound than a quarter range
        assert f["high"] - f["low"] == pytest.approx((hi - lo) / 2, rel=1e-9)
        expected = min(max(first[f["name"]], lo + (hi - lo) / 4), hi - (hi - lo) / 4)
        assert (f["low"] + f["high"]) / 2 == pytest.approx(expected, rel=1e-9)
        # the new optimum lies in the narrowed ranges
        assert f["low"] - 1e-9 <= refine["optimum"]["optimum"]["natural"][f["name"]] <= f["high"] + 1e-9
    # the local design ran on the design's shared seeds (faced CCD, 2 factors: 4 + 4 + 1)
    assert set(refine_runs["seed"]) == {1, 2} and refine_runs["run"].nunique() == 9
    # at least the local design's points were fitted (earlier points inside the ranges too)
    assert refine["points_fitted"] >= 9
    # its verification: its own fresh seeds (the first ones + 1000), the criterion stored
    assert round_seeds == [s + 1000 for s in criterion["seeds"]]
    assert list(verify1["points"]) == ["all, round 1"]
    assert answer["verdict"]["round"] == 1 and answer["verdict"]["label"] == "all, round 1"
    assert answer["verdict"]["passed"] is False and [r["key"] for r in answer["rounds"]] == [refine["key"]]
    # the rounds and the answer are in status and at the end of the command's output
    status = subprocess.run([*ASDEM, "status", str(path)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert "refine1" in status.stdout and "verify1" in status.stdout and "fail (round 1)" in status.stdout
    assert "Refinement round 1" in run.stdout and "calibration verdict" in run.stdout
    assert "parameter bands" in run.stdout


# --- the whole pipeline killed in each stage ---------------------------------------------------

PIPELINE_FACTORS = {"soil.shear_modulus": (1e9, 2e9), "soil.poisson_ratio": (0.2, 0.4)}
PIPELINE_EXTRA = ('[surface]\ncenter = 2\nmin_factors = 2\nmax_factors = 2\n'
                  # a velocity tolerance no run meets: one refinement round follows
                  '[verify]\nruns = 1\ntolerance_pct = { velocity = 0.001, dominant_frequency = 50.0 }\n'
                  '[refine]\nmax_rounds = 1\ncenter = 1\n' + EXECUTOR)


def pipeline_campaign(tmp: Path) -> Path:
    path = campaign(tmp, PIPELINE_FACTORS, PIPELINE_EXTRA)
    # one shared fill for the design seed; the verification runs fill their own
    path.write_text('reuse_packings = "fill"\npacking_soil = []\n' + path.read_text())
    return path


def _ro(path: Path) -> sqlite3.Connection:
    """The store read-only (the pipeline writing beside it is never disturbed)."""
    return sqlite3.connect(f"file:{path.with_suffix('.sqlite')}?mode=ro", uri=True, timeout=10)


def _finished(path: Path, stage: str) -> set[str]:
    """Case ids of ``stage``'s design points that have a result."""
    if not path.with_suffix(".sqlite").exists():
        return set()
    with closing(_ro(path)) as c:
        try:
            rows = c.execute("SELECT d.case_id FROM design_points d JOIN results r ON r.case_id = d.case_id "
                             "WHERE d.stage = ?", (stage,)).fetchall()
        except sqlite3.OperationalError:  # the schema is not written yet
            return set()
    return {r[0] for r in rows}


def _stage_status(path: Path, stage: str) -> str | None:
    with closing(_ro(path)) as c:
        row = c.execute("SELECT status FROM stages WHERE name = ?", (stage,)).fetchone()
    return row[0] if row else None


def _results(path: Path) -> dict[str, tuple]:
    """case id -> (finished_at, attempts, status): what a rerun of the case would change."""
    with closing(_ro(path)) as c:
        return {r[0]: tuple(r[1:]) for r in c.execute("SELECT case_id, finished_at, attempts, status FROM results")}


def _done_stages(path: Path) -> dict[str, float]:
    """name -> finished_at of the stages done."""
    with closing(_ro(path)) as c:
        return dict(c.execute("SELECT name, finished_at FROM stages WHERE status = 'done'").fetchall())


def _tables_and_stages(path: Path) -> tuple[pd.DataFrame, dict]:
    with Store(path.with_suffix(".sqlite")) as store:
        t = store.results_table()
        stages = {s["name"]: store.stage(s["name"])["result"] for s in store.stages()}
    cols = ["stage", "run", "replicate", "case_id", "status", "velocity", "dominant_frequency", "plate_stress"]
    return t[cols].sort_values(["stage", "run", "replicate"]).reset_index(drop=True), stages


def test_whole_pipeline_killed_in_each_stage_resumes_to_the_uninterrupted_result(tmp_path):
    """SIGKILL ``asdem calibrate`` once in the screening, once in the surface, once in the
    verification and once in the refinement round's local design (each time after a first case of that stage finished, with the next
    one in flight), resume each time: no finished case or stage is run again, and the final
    tables and stage results equal those of an uninterrupted run."""
    argv = ["calibrate", "--no-report", "--drop-failed"]
    reference = pipeline_campaign(tmp_path / "a")
    done = subprocess.run([*ASDEM, argv[0], str(reference), *argv[1:]], cwd=REPO, capture_output=True,
                          text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    expected_table, expected_stages = _tables_and_stages(reference)
    assert set(expected_stages) == {"screening", "surface", "optimize", "verify", "refine1", "verify1", "verdict"}

    path = pipeline_campaign(tmp_path / "b")
    before_kill: list[dict[str, tuple]] = []
    stages_before_kill: list[dict[str, float]] = []
    for stage in ("screening", "surface", "verify", "refine1"):
        # the surface design reuses the screening's points: wait for a result of its own
        already = _finished(path, stage)
        proc = subprocess.Popen([*ASDEM, argv[0], str(path), *argv[1:]], cwd=REPO,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 600
        while not (_finished(path, stage) - already):
            assert proc.poll() is None, f"calibrate ended before a {stage} case finished: {proc.stderr.read()}"
            assert time.monotonic() < deadline, f"no {stage} case finished in time"
            time.sleep(0.1)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        proc.stderr.close()
        assert proc.returncode == -signal.SIGKILL
        assert _stage_status(path, stage) != "done", f"the {stage} stage finished before the kill"
        before_kill.append(_results(path))
        stages_before_kill.append(_done_stages(path))

    final = subprocess.run([*ASDEM, argv[0], str(path), *argv[1:]], cwd=REPO, capture_output=True,
                           text=True, timeout=900)
    assert final.returncode == 0, final.stderr
    after = _results(path)
    # nothing finished before a kill ran again: same finish time, one attempt each
    for snapshot in before_kill:
        assert snapshot, "no case had finished at a kill"
        assert {cid: after[cid] for cid in snapshot} == snapshot
    with closing(_ro(path)) as c:
        per_case = dict(c.execute("SELECT case_id, COUNT(*) FROM attempts GROUP BY case_id").fetchall())
    assert set(per_case.values()) == {1}, per_case
    assert set(per_case) == set(after) == set(expected_table["case_id"])
    # a stage done before a kill was not computed again
    assert [set(d) for d in stages_before_kill] == [set(), {"screening"}, {"screening", "surface", "optimize"},
                                                    {"screening", "surface", "optimize", "verify"}]
    done_after = _done_stages(path)
    for snapshot in stages_before_kill:
        assert {name: done_after[name] for name in snapshot} == snapshot
    got_table, got_stages = _tables_and_stages(path)
    pd.testing.assert_frame_equal(got_table, expected_table)
    assert got_stages == expected_stages
