"""A small campaign through the Slurm executor, end to end, on the real local Slurm and
the real LIGGGHTS (micro bench): one array task is cancelled with scancel while it runs,
the campaign records it, and the rerun resubmits only that case."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from orchestrator.store import Store

pytestmark = [pytest.mark.slurm, pytest.mark.liggghts]

REPO = Path(__file__).resolve().parent.parent
MICRO = REPO / "tests" / "data" / "cases" / "micro.toml"
ASDEM = [sys.executable, "-m", "orchestrator.cli"]


def write_campaign(tmp: Path) -> Path:
    text = f'''
name = "slurmy"
base_case = "{MICRO}"
responses = {{ velocity = 500.0, dominant_frequency = 10000.0 }}
[screening]
design = "factorial"
randomize = false
[[factors]]
name = "soil.shear_modulus"
low = 1e9
high = 2e9
[[factors]]
name = "soil.density"
low = 2000
high = 3000
[executor]
kind = "slurm"
timeout = 300
[executor.slurm]
time_limit = "00:10:00"
poll_interval_s = 1
max_concurrent = 2
'''
    path = tmp / "slurmy.toml"
    path.write_text(text)
    return path


def squeue_running(conf: Path) -> list[str]:
    out = subprocess.run(["squeue", "-h", "-r", "-t", "RUNNING", "-o", "%i|%j"], capture_output=True, text=True,
                         env={**os.environ, "SLURM_CONF": str(conf)})
    return [line.split("|")[0] for line in out.stdout.split() if line]


def test_campaign_on_slurm_with_a_cancelled_task_resubmitted_on_resume(slurm_cluster, tmp_path):
    path = write_campaign(tmp_path)
    argv = [*ASDEM, "calibrate", str(path), "--until", "screening", "--no-report"]
    proc = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    # wait for the screening array (after the shared packing's own job) and cancel a task
    cancelled = None
    deadline = time.monotonic() + 300
    while cancelled is None and time.monotonic() < deadline and proc.poll() is None:
        with Store(path.with_suffix(".sqlite")) as store:
            tasks = [t for t in store.slurm_tasks(open_only=False) if t["case_id"] in
                     {p["case_id"] for p in store.design_points("screening")}]
        running = set(squeue_running(slurm_cluster.conf))
        target = next((f"{t['job_id']}_{t['array_index']}" for t in tasks
                       if f"{t['job_id']}_{t['array_index']}" in running), None)
        if target:
            subprocess.run(["scancel", target], check=True, env={**os.environ, "SLURM_CONF": str(slurm_cluster.conf)})
            cancelled = next(t for t in tasks if f"{t['job_id']}_{t['array_index']}" == target)
        time.sleep(0.5)
    out, _ = proc.communicate(timeout=600)
    assert cancelled is not None, f"no screening task seen running:\n{out}"
    # the design misses the cancelled run: the first pass stops at the analysis and says so
    assert proc.returncode == 2, out
    assert "cancelled" in out
    with Store(path.with_suffix(".sqlite")) as store:
        assert store.results()[cancelled["case_id"]].status == "cancelled"
        first_jobs = {t["job_id"] for t in store.slurm_tasks(open_only=False)}

    again = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stdout + again.stderr
    with Store(path.with_suffix(".sqlite")) as store:
        table = store.results_table("screening")
        assert list(table["status"]) == ["ok"] * 4
        attempts = store.attempts(cancelled["case_id"])
        assert [a["status"] for a in attempts] == ["cancelled", "ok"]
        assert all(a["executor"] == "slurm" for a in attempts)
        jobs = store.slurm_tasks(open_only=False)
    # only the cancelled case went out again, in a new array of one task
    new = [t for t in jobs if t["job_id"] not in first_jobs]
    assert [t["case_id"] for t in new] == [cancelled["case_id"]]
