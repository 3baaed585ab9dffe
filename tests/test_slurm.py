"""Slurm executor: pure parsers on real captured output, rendering, rate limiting, and
(``@pytest.mark.slurm``) end to end on a real one-node Slurm started by ``.ci/slurm.sh``."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from orchestrator.errors import ConfigError
from orchestrator.executors import slurm as S
from orchestrator.executors.slurm import (
    MISSING, SlurmExecutor, SlurmSettings, SlurmTaskState, StatusPoller, Submission,
    classify, load_submissions, parse_sacct, parse_squeue, render_array_script, submit_array,
)
from slurm_fixture import SessionLock  # the session fixture slurm_cluster comes from conftest.py

DATA = Path(__file__).parent / "data" / "slurm"


def read(name: str) -> str:
    return (DATA / name).read_text()


# ----------------------------------------------------------------- parsers, real output

def test_squeue_pending_range_is_expanded():
    st = parse_squeue(read("squeue_array_running.txt"))
    assert sorted(st) == [("7", i) for i in range(6)]
    assert {k[1]: v.category for k, v in st.items()} == {
        0: "running", 1: "running", 2: "pending", 3: "pending", 4: "pending", 5: "pending"}
    assert st[("7", 0)].elapsed_s == 1.0


def test_squeue_r_form_equals_range_form():
    a = parse_squeue(read("squeue_array_running.txt"))
    b = parse_squeue(read("squeue_array_running_r.txt"))
    assert {k: v.state for k, v in a.items()} == {k: v.state for k, v in b.items()}


def test_squeue_after_cancel_pending_task_vanishes():
    # 7_4 was cancelled while pending: Slurm 22.05 drops it from the range, no record left.
    st = parse_squeue(read("squeue_array_after_cancel.txt"))
    assert sorted(i for _, i in st) == [0, 2, 3, 5]


def test_squeue_finished_states():
    st = parse_squeue(read("squeue_array_finished.txt"))
    assert {i: v.category for (_, i), v in st.items()} == {
        0: "done", 1: "cancelled", 2: "failed", 3: "done", 5: "done"}
    single = parse_squeue(read("squeue_single_finished.txt"))
    assert single[("8", None)].category == "timeout"
    assert single[("8", None)].elapsed_s == 65.0
    assert single[("13", None)].category == "cancelled"
    assert single[("14", None)].category == "done"


def test_sacct_jobcomp_real_output():
    st = parse_sacct(read("sacct_jobcomp_single.txt"))
    assert st[("8", None)] == SlurmTaskState("8", None, "TIMEOUT", "TIMEOUT", 0, 0, 65.0)
    assert st[("13", None)].category == "cancelled"
    assert st[("14", None)].category == "done"


def test_sacct_disabled_gives_no_states():
    assert parse_sacct(read("sacct_disabled.stdout")) == {}
    assert "accounting storage is disabled" in read("sacct_disabled.stderr")


def test_sacct_array_format():
    # Hand-written in sacct's documented -P -X format (see data/slurm/README.md): no
    # slurmdbd here to capture it from.
    st = parse_sacct(read("sacct_array_handwritten.txt"))
    assert st[("123", 0)].category == "done"
    assert st[("123", 1)].raw == "CANCELLED by 0" and st[("123", 1)].category == "cancelled"
    assert st[("123", 2)].exit_code == 3 and st[("123", 2)].category == "failed"
    assert st[("123", 3)].category == "timeout"
    assert st[("123", 4)].category == "failed"  # NODE_FAIL
    assert st[("123", 5)].category == "failed"  # OUT_OF_MEMORY
    assert st[("123", 6)].signal == 9
    assert [st[("123", i)].category for i in (7, 8, 9)] == ["pending"] * 3
    assert ("123", 10) not in st


def test_sacct_skips_steps_and_junk():
    text = "55|COMPLETED|0:0|00:00:01\n55.batch|COMPLETED|0:0|00:00:01\n" \
           "55.extern|COMPLETED|0:0|00:00:01\nno pipes here\n\n"
    assert list(parse_sacct(text)) == [("55", None)]


@pytest.mark.parametrize("state,cat", [
    ("PENDING", "pending"), ("RUNNING", "running"), ("COMPLETING", "running"),
    ("COMPLETED", "done"), ("FAILED", "failed"), ("CANCELLED by 1000", "cancelled"),
    ("TIMEOUT", "timeout"), ("NODE_FAIL", "failed"), ("OUT_OF_MEMORY", "failed"),
    ("PREEMPTED", "cancelled"), ("REQUEUED", "pending"), ("CA", "cancelled"),
    ("TO", "timeout"), (MISSING, "cancelled"), ("SOMETHING_NEW", "failed"),
])
def test_classify(state, cat):
    assert classify(state) == cat


def test_parse_sbatch():
    assert S.parse_sbatch("42\n") == "42"
    assert S.parse_sbatch("42;cluster1\n") == "42"
    with pytest.raises(ValueError):
        S.parse_sbatch("Submitted batch job 42")


# ----------------------------------------------------------------- settings, rendering

@pytest.mark.parametrize("field,value", [
    ("time_limit", "90"), ("time_limit", "1:60:00"), ("time_limit", "00:00:00"),
    ("nodes", 0), ("ranks_per_case", 0), ("max_concurrent", 0),
    ("extra_sbatch", ["--mem=1G"]), ("extra_sbatch", ["#SBATCH --mem=1G\nrm -rf /"]),
    ("poll_interval_s", 0.5), ("partition", "a b"), ("account", "x;y"),
    ("mpi_launcher", "aprun"), ("status", "scontrol"), ("sbatch", ""),
    ("setup", ["module load x\nrm -rf /"]),
])
def test_bad_settings_name_field_and_value(field, value):
    with pytest.raises(ConfigError) as e:
        SlurmSettings(**{field: value})
    assert f"slurm.{field}" in str(e.value)


def test_settings_from_mapping_rejects_unknown_keys():
    assert SlurmSettings.from_mapping({"partition": "debug"}).partition == "debug"
    with pytest.raises(ConfigError, match="partiton"):
        SlurmSettings.from_mapping({"partiton": "debug"})


def test_commands_are_read_at_call_time():
    s = SlurmSettings(sbatch="ssh login sbatch")
    assert s.command("sbatch") == ["ssh", "login", "sbatch"]


def test_render_script(tmp_path):
    s = SlurmSettings(partition="debug", account="proj1", time_limit="1-00:30:00", nodes=1,
                      ranks_per_case=2, max_concurrent=3,
                      extra_sbatch=["#SBATCH --mem=2G", "#SBATCH --qos=short"],
                      setup=["module load liggghts"])
    text = render_array_script([tmp_path / "a", tmp_path / "b"], s,
                               ["python", "-m", "orchestrator.launch", "{case_dir}", "--x", "a b"],
                               tmp_path / "batch")
    lines = text.splitlines()
    assert lines[0] == "#!/bin/bash"
    for want in ["#SBATCH --partition=debug", "#SBATCH --account=proj1",
                 "#SBATCH --time=1-00:30:00", "#SBATCH --ntasks=2", "#SBATCH --array=0-1%3",
                 "#SBATCH --mem=2G", "#SBATCH --qos=short", "module load liggghts",
                 f"#SBATCH --output={tmp_path}/batch/logs/%A_%a.out",
                 f"CASES_FILE={tmp_path}/batch/cases.txt",
                 "python -m orchestrator.launch \"$CASE_DIR\" --x 'a b'"]:
        assert want in lines, want
    # every #SBATCH line comes before the first command (sbatch stops reading there)
    first_cmd = next(i for i, ln in enumerate(lines) if ln and not ln.startswith("#"))
    assert all(i < first_cmd for i, ln in enumerate(lines) if ln.startswith("#SBATCH"))
    no_part = render_array_script([tmp_path / "a"], SlurmSettings(), ["true"], tmp_path / "b")
    assert "--partition" not in no_part and "--account" not in no_part
    assert "#SBATCH --array=0-0\n" in no_part


def test_render_rejects_bad_task_command(tmp_path):
    with pytest.raises(ConfigError):
        render_array_script([tmp_path], SlurmSettings(), "python -m x", tmp_path)
    with pytest.raises(ConfigError):
        render_array_script([tmp_path], SlurmSettings(), ["echo", "a\nb"], tmp_path)


def test_user_template_dir_wins(tmp_path):
    (tmp_path / "slurm").mkdir()
    (tmp_path / "slurm" / "array.sbatch.j2").write_text("#!/bin/sh\n# {{ array_spec }} {{ task_command }}\n")
    text = render_array_script([tmp_path], SlurmSettings(template_dir=str(tmp_path)),
                               ["true"], tmp_path)
    assert text == "#!/bin/sh\n# 0-0 true\n"
    (tmp_path / "slurm" / "array.sbatch.j2").write_text("{{ no_such_var }}\n")
    with pytest.raises(ConfigError, match="no_such_var"):
        render_array_script([tmp_path], SlurmSettings(template_dir=str(tmp_path)), ["true"], tmp_path)


def test_a_hostile_slurm_template_is_refused_by_the_sandbox(tmp_path):
    marker = tmp_path / "pwned"
    (tmp_path / "slurm").mkdir()
    (tmp_path / "slurm" / "array.sbatch.j2").write_text(
        f'{{{{ cycler.__init__.__globals__.os.system("touch {marker}") }}}}\n')
    with pytest.raises(ConfigError, match=r"array\.sbatch\.j2: refused by the template sandbox"):
        render_array_script([tmp_path], SlurmSettings(template_dir=str(tmp_path)), ["true"], tmp_path)
    assert not marker.exists()


def test_launch_command_default():
    s = SlurmSettings(time_limit="00:10:00", ranks_per_case=2, mpi_launcher="srun")
    assert SlurmSettings().mpi_launcher == "mpirun"
    argv = S.launch_command(s, python="py")
    assert argv == ["py", "-m", "orchestrator.launch", "{case_dir}", "--timeout", "540",
                    "--np", "2", "--mpi-launcher", "srun"]
    assert S.launch_command(SlurmSettings(), python="py")[-1] == "none"


def test_submission_json_roundtrip(tmp_path):
    sub = Submission("12", {0: tmp_path / "a", 1: tmp_path / "b"}, 1.5, tmp_path)
    assert Submission.from_json(json.loads(json.dumps(sub.to_json()))) == sub


def test_load_submissions_recovers_lost_record(tmp_path):
    b = tmp_path / "slurm" / "batch-0001"
    (b / "logs").mkdir(parents=True)
    (b / "array.sbatch").write_text("#!/bin/bash\n")
    (b / "cases.txt").write_text("/x/a\n/x/b\n")
    assert load_submissions(tmp_path) == []  # nothing started yet: not recoverable
    (b / "logs" / "77_1.out").write_text("")
    [sub] = load_submissions(tmp_path)
    assert sub.job_id == "77" and sub.task_map == {0: Path("/x/a"), 1: Path("/x/b")}


# ----------------------------------------------------------------- polling (fake Slurm)

class FakeSlurm:
    """Stands in for subprocess.run of squeue/sacct: canned outputs, counts calls."""

    def __init__(self, squeue: str, sacct: str | None, sacct_rc: int = 0):
        self.squeue, self.sacct, self.sacct_rc = squeue, sacct, sacct_rc
        self.calls: list[list[str]] = []

    def __call__(self, argv, what):
        self.calls.append(argv)
        if what == "squeue":
            return subprocess.CompletedProcess(argv, 0, self.squeue, "")
        if self.sacct is None:
            return subprocess.CompletedProcess(argv, 1, "", "Slurm accounting storage is disabled\n")
        return subprocess.CompletedProcess(argv, self.sacct_rc, self.sacct, "")


def _fake_clock():
    now = [0.0]
    slept: list[float] = []

    def clock():
        return now[0]

    def sleep(s):
        slept.append(s)
        now[0] += s
    return clock, sleep, slept


def test_poll_rate_limited_and_falls_back(monkeypatch, tmp_path):
    fake = FakeSlurm(read("squeue_array_after_cancel.txt"), None)
    monkeypatch.setattr(S, "run_command", fake)
    clock, sleep, slept = _fake_clock()
    p = StatusPoller(SlurmSettings(poll_interval_s=5), clock=clock, sleep=sleep)
    sub = Submission("7", {i: tmp_path / f"c{i}" for i in range(6)}, 0.0)
    st = p.poll([sub])
    assert st[tmp_path / "c4"].state == MISSING and st[tmp_path / "c4"].category == "cancelled"
    assert st[tmp_path / "c0"].category == "running"
    assert [a[0] for a in fake.calls] == ["squeue", "sacct"]  # sacct tried for the missing
    p.poll([sub])
    p.poll([sub])
    assert slept == [5, 5]
    # sacct said "disabled" once: never asked again
    assert [a[0] for a in fake.calls] == ["squeue", "sacct", "squeue", "squeue"]


def test_poll_uses_sacct_for_tasks_squeue_forgot(monkeypatch, tmp_path):
    sacct = "9_0|COMPLETED|0:0|00:00:03\n9_1|CANCELLED by 0|0:15|00:00:01\n"
    fake = FakeSlurm("", sacct)
    monkeypatch.setattr(S, "run_command", fake)
    p = StatusPoller(SlurmSettings(poll_interval_s=1))
    st = p.poll([Submission("9", {0: tmp_path / "a", 1: tmp_path / "b"}, 0.0)])
    assert st[tmp_path / "a"].category == "done"
    assert st[tmp_path / "b"].category == "cancelled" and st[tmp_path / "b"].signal == 15


def test_task_forgotten_by_slurm_is_judged_by_run_json(monkeypatch, tmp_path):
    monkeypatch.setattr(S, "run_command", FakeSlurm("", None))
    for name in ("fresh", "stale", "none"):
        (tmp_path / name).mkdir()
    (tmp_path / "fresh" / "run.json").write_text("{}")
    (tmp_path / "stale" / "run.json").write_text("{}")
    now = time.time()
    import os
    os.utime(tmp_path / "stale" / "run.json", (now - 3600, now - 3600))
    sub = Submission("5", {0: tmp_path / "fresh", 1: tmp_path / "stale", 2: tmp_path / "none"},
                     now - 60)
    st = StatusPoller(SlurmSettings(poll_interval_s=1)).poll([sub])
    assert st[tmp_path / "fresh"].category == "done"
    assert st[tmp_path / "stale"].state == MISSING
    assert st[tmp_path / "none"].state == MISSING


def test_poll_latest_submission_wins(monkeypatch, tmp_path):
    fake = FakeSlurm("1_0|CANCELLED|0:01\n2_0|RUNNING|0:01\n", None)
    monkeypatch.setattr(S, "run_command", fake)
    p = StatusPoller(SlurmSettings(poll_interval_s=1))
    st = p.poll([Submission("2", {0: tmp_path / "a"}, 2.0), Submission("1", {0: tmp_path / "a"}, 1.0)])
    assert st[tmp_path / "a"].job_id == "2"


def test_executor_retries_failed_status_queries(tmp_path):
    err = S.SlurmError("slurm_load_jobs error: Socket timed out on send/recv operation")
    answers = iter([err, {tmp_path: SlurmTaskState("3", 0, "RUNNING", "RUNNING")}, err, err,
                    {tmp_path: SlurmTaskState("3", 0, "COMPLETED", "COMPLETED")}])

    class Poller:
        def poll(self, subs):
            a = next(answers)
            if isinstance(a, Exception):
                raise a
            return a

    got = []
    ex = SlurmExecutor(SlurmSettings(), tmp_path, ["true"], poller=Poller())
    ex.run([tmp_path], lambda c, st: got.append(st.category), None,
           [Submission("3", {0: tmp_path}, 1.0)])
    assert got == ["done"] and ex.submissions == []
    ex2 = SlurmExecutor(SlurmSettings(), tmp_path, ["true"], poller=Poller(),
                        max_poll_failures=2)
    answers = iter([err, err])
    with pytest.raises(S.SlurmError):
        ex2.run([tmp_path], lambda c, st: None, None, [Submission("3", {0: tmp_path}, 1.0)])


# ----------------------------------------------------------------- real Slurm

def stand_in(tmp_path: Path, n: int, sleeps: list[float]) -> list[Path]:
    """Case dirs whose stand-in command sleeps ``sleeps[i]`` s then writes run.json."""
    dirs = []
    for i in range(n):
        d = tmp_path / "cases" / f"case{i}"
        d.mkdir(parents=True)
        (d / "sleep_s").write_text(f"{sleeps[i]}\n")
        dirs.append(d)
    return dirs


STAND_IN_CMD = ["sh", "-c",
                'sleep "$(cat sleep_s)"; '
                'printf \'{"case_id": "%s", "status": "ok", "returncode": 0}\\n\' '
                '"$(basename "$PWD")" > run.json.tmp && mv run.json.tmp run.json', "stand-in"]

FAST = dict(poll_interval_s=1, time_limit="00:05:00", partition="debug")


@pytest.mark.slurm
def test_trivial_task_latency(slurm_cluster, tmp_path):
    [case] = stand_in(tmp_path, 1, [0])
    t0 = time.monotonic()
    got = []
    SlurmExecutor(SlurmSettings(**FAST), tmp_path / "work", STAND_IN_CMD).run(
        [case], lambda c, st: got.append((c, st)))
    latency = time.monotonic() - t0
    print(f"\nslurm daemon start {slurm_cluster.start_seconds:.2f} s; "
          f"trivial task submit-to-finish {latency:.2f} s")
    assert [(c, st.category) for c, st in got] == [(case, "done")]
    assert json.loads((case / "run.json").read_text())["status"] == "ok"


@pytest.mark.slurm
def test_array_with_cancelled_task_then_resume(slurm_cluster, tmp_path):
    cases = stand_in(tmp_path, 3, [1, 60, 1])
    settings = SlurmSettings(**FAST, max_concurrent=2)
    work = tmp_path / "work"
    stored: list[Submission] = []
    finished: dict[Path, SlurmTaskState] = {}

    def on_finished(case, st):
        finished[case] = st
        if case == cases[0]:
            # case1 (60 s) runs next to case0 (max 2 at a time): cancel it while running
            S.cancel(st.job_id, settings, array_index=1)

    SlurmExecutor(settings, work, STAND_IN_CMD).run(cases, on_finished, stored.append, [])
    assert len(stored) == 1 and sorted(stored[0].task_map) == [0, 1, 2]
    assert {c.name: st.category for c, st in finished.items()} == {
        "case0": "done", "case1": "cancelled", "case2": "done"}
    assert finished[cases[1]].state == "CANCELLED"
    assert not (cases[1] / "run.json").exists()
    (cases[1] / "sleep_s").write_text("0\n")

    # Resume in a "new process": only the records on disk. The runner passes the cases it
    # still lacks a result for; the cancelled one is reported again and resubmitted alone.
    again: list[tuple[Path, SlurmTaskState]] = []
    stored2: list[Submission] = []
    known = load_submissions(work)
    assert known == stored
    SlurmExecutor(settings, work, STAND_IN_CMD).run(
        [cases[1]], lambda c, st: again.append((c, st)), stored2.append, known)
    assert [(c.name, st.category, st.job_id) for c, st in again] == [
        ("case1", "cancelled", stored[0].job_id), ("case1", "done", stored2[0].job_id)]
    assert list(stored2[0].task_map.values()) == [cases[1]]
    assert json.loads((cases[1] / "run.json").read_text())["status"] == "ok"


@pytest.mark.slurm
def test_submit_host_goes_away_and_comes_back(slurm_cluster, tmp_path):
    cases = stand_in(tmp_path, 2, [0, 3])
    settings = SlurmSettings(**FAST)
    work = tmp_path / "work"
    sub = submit_array(cases, settings, work, STAND_IN_CMD)  # ...and the submitter exits
    time.sleep(1.5)
    got: list[tuple[Path, SlurmTaskState]] = []
    ex = SlurmExecutor(settings, work, STAND_IN_CMD)
    ex.run(cases, lambda c, st: got.append((c, st)), None, load_submissions(work))
    assert ex.submissions == []  # nothing resubmitted: both adopted
    assert sorted((c.name, st.category, st.job_id) for c, st in got) == [
        ("case0", "done", sub.job_id), ("case1", "done", sub.job_id)]
    assert len(list((work / "slurm").glob("batch-*"))) == 1


@pytest.mark.slurm
def test_task_that_dies_without_run_json_is_failed(slurm_cluster, tmp_path):
    [case] = stand_in(tmp_path, 1, [0])
    got = []
    SlurmExecutor(SlurmSettings(**FAST), tmp_path / "work", ["sh", "-c", "exit 7"]).run(
        [case], lambda c, st: got.append(st))
    assert [st.category for st in got] == ["failed"]
    log_text = next((tmp_path / "work" / "slurm").glob("batch-*/logs/*.out")).read_text()
    assert "exited 7 without writing" in log_text


HOLD_SHARED = """
import fcntl, sys
f = open(sys.argv[1], "a")
fcntl.flock(f, fcntl.LOCK_SH)
print("held", flush=True)
sys.stdin.read()
"""

PROBE_SHARED = """
import fcntl, sys
f = open(sys.argv[1], "a")
try:
    fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)
except BlockingIOError:
    sys.exit(1)
"""


def test_a_restart_waits_for_the_other_test_sessions(tmp_path):
    """Two test sessions share the machine's one cluster: one may restart it only when the
    other has let go (a restart once killed the other's running smoke case)."""
    path = tmp_path / "sessions.lock"
    ours = SessionLock(path)
    ours.shared()
    other = subprocess.Popen([sys.executable, "-c", HOLD_SHARED, str(path)],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert other.stdout.readline().strip() == "held"
        assert not ours.try_exclusive()
        with pytest.raises(TimeoutError, match="another test session"):
            with ours.exclusive(wait_s=0.3, poll_s=0.05):
                pass
    finally:
        other.stdin.close()
        other.wait(timeout=10)
    with ours.exclusive(wait_s=5):
        # while we restart, a new session cannot start using the cluster
        assert subprocess.run([sys.executable, "-c", PROBE_SHARED, str(path)]).returncode == 1
    assert subprocess.run([sys.executable, "-c", PROBE_SHARED, str(path)]).returncode == 0
    ours.close()


def test_two_sessions_that_both_restart_take_turns(tmp_path):
    """Both hold the lock shared, then both ask for it alone: each waits holding nothing,
    so one restarts, then the other once the first session has ended, none overlapping."""
    import threading
    path = tmp_path / "sessions.lock"
    both_shared = threading.Barrier(2)
    spans, errors = [], []

    def session(name: str) -> None:
        lock = SessionLock(path)  # its own open file: flock tells the two apart
        try:
            lock.shared()
            both_shared.wait(timeout=5)
            with lock.exclusive(wait_s=10, poll_s=0.01):
                start = time.monotonic()
                time.sleep(0.2)
                spans.append((start, time.monotonic()))
        except Exception as exc:  # noqa: BLE001 (reported below)
            errors.append(f"{name}: {exc!r}")
        finally:
            lock.close()  # the session ends

    threads = [threading.Thread(target=session, args=(n,)) for n in "ab"]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert errors == []
    (s1, e1), (s2, e2) = sorted(spans)
    assert e1 <= s2


@pytest.mark.slurm
@pytest.mark.liggghts
def test_smoke_case_on_slurm(slurm_cluster, tmp_path):
    """The real smoke case, rendered by `asdem render`, run by the default task command."""
    import shutil
    assert shutil.which("liggghts"), "liggghts is not installed: apt-get install liggghts (CI installs it)"
    repo = Path(__file__).resolve().parents[1]
    case = tmp_path / "smoke"
    subprocess.run([sys.executable, "-m", "orchestrator.cli", "render",
                    str(repo / "cases" / "smoke.toml"), "-o", str(case)],
                   check=True, capture_output=True, cwd=tmp_path)
    got = []
    SlurmExecutor(SlurmSettings(**{**FAST, "time_limit": "00:10:00"}), tmp_path / "work").run(
        [case], lambda c, st: got.append(st))
    assert [st.category for st in got] == ["done"]
    run = json.loads((case / "run.json").read_text())
    assert run["status"] == "ok", run.get("reason")


@pytest.mark.slurm
def test_slurm_sh_start_stop_twice(slurm_cluster):
    """Runs last in this file: restarts the shared cluster (start is idempotent)."""
    script = Path(__file__).resolve().parents[1] / ".ci" / "slurm.sh"
    with slurm_cluster.lock.exclusive():  # not under another test session's running jobs
        for _ in range(2):
            subprocess.run([str(script), "stop"], check=True, capture_output=True)
            assert subprocess.run([str(script), "status"], capture_output=True).returncode != 0
            subprocess.run([str(script), "start"], check=True, capture_output=True)
            assert subprocess.run([str(script), "status"], capture_output=True).returncode == 0
    out = subprocess.run(["sinfo", "-h", "-o", "%t"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() in ("idle", "mix")
