"""Integration with the real LIGGGHTS (3.8.0, Debian). Never skipped: CI installs it.

One full run of cases/smoke.toml per session (~20 s on one core); the smooth-excitation and
VTK checks rerun only a wave deck from that run's restart (a few seconds each), the
failure and timeout cases stop within seconds.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orchestrator import config as cfg
from orchestrator import casedir, launch, render
from orchestrator.casedir import write_case_dir

pytestmark = pytest.mark.liggghts

ROOT = Path(__file__).resolve().parent.parent
SMOKE = ROOT / "cases" / "smoke.toml"
COLUMNS = list(render.RECORD_COLUMNS)


def require_liggghts() -> None:
    cmd = launch.liggghts_command()
    assert shutil.which(cmd[0]), (
        f"LIGGGHTS not found: {cmd[0]!r} is not on PATH (apt-get install liggghts, or set "
        "ASDEM_LIGGGHTS). These tests are never skipped.")


def asdem(*args: str, cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600, env={**os.environ, **(env or {})})


def load(path: Path) -> np.ndarray:
    header = path.read_text().splitlines()[0]
    assert header.split() == ["#", *COLUMNS], header
    return np.loadtxt(path)


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory):
    require_liggghts()
    base = tmp_path_factory.mktemp("smoke")
    case_dir, out = base / "case", base / "result.json"
    r = asdem("run", str(SMOKE), "--workdir", str(case_dir), "--json", str(out), cwd=base)
    assert r.returncode == 0, f"asdem run cases/smoke.toml failed ({r.returncode}):\n{r.stderr}\n{r.stdout}"
    return case_dir, json.loads(out.read_text())


def wave_only(smoke_run, tmp_path: Path, overrides: list[str], deck: str, np_: int = 1):
    """Render smoke with ``overrides`` (which must not change the packing deck), reuse the
    session run's restart and run one wave deck."""
    src, _ = smoke_run
    case = cfg.load_case(SMOKE, overrides)
    d = render.render_case(case)
    def physics(deck: str) -> list[str]:  # the packing deck without its output lines
        return [ln for ln in deck.splitlines() if not ln.startswith(("dump", "shell"))]

    assert physics(d.files[render.PACKING_DECK]) == physics((src / render.PACKING_DECK).read_text())
    directory = write_case_dir(d, tmp_path / "case")
    shutil.copy(src / casedir.RESTART_FILE, directory / casedir.RESTART_FILE)
    result, text = launch.run_stage(directory, deck, timeout=300, ranks=np_, mpi_launcher="mpirun")
    assert result.returncode == 0 and result.error_line is None, f"{deck}: {result}\n{launch.log_tail(text, 30)}"
    return case, directory, text


# --- the full smoke run -----------------------------------------------------------------


def test_run_record(smoke_run):
    case_dir, result = smoke_run
    run = json.loads((case_dir / "run.json").read_text())
    assert run["status"] == "ok" and run["returncode"] == 0 and run["error_line"] is None
    assert [s["deck"] for s in run["stages"]] == ["in.packing", "in.wave_reference", "in.wave_excited"]
    assert all(s["wall_time"] > 0 for s in run["stages"])
    assert run["wall_time"] >= sum(s["wall_time"] for s in run["stages"])
    p = run["packing"]
    assert p["atoms"] > 1000
    assert p["compression_ratio"] == pytest.approx(0.12, abs=2e-3)
    assert 0.01 < p["soil_height"] < 0.05
    assert p["plate_force"] > 0 and p["plate_stress"] == pytest.approx(p["plate_force"] / (0.016 * 0.05))
    assert result["run"] == run
    # the indices came with the run
    assert 100 < result["velocity"] < 3000 and 1000 < result["dominant_frequency"] < 40000


def test_records_have_the_columns_and_the_time_axis(smoke_run):
    case_dir, _ = smoke_run
    ref, exc = load(case_dir / "recv_reference.txt"), load(case_dir / "recv_excited.txt")
    assert ref.shape == exc.shape and ref.shape[1] == len(COLUMNS)
    t = exc[:, 1]
    np.testing.assert_array_equal(ref[:, 1], t)
    np.testing.assert_allclose(np.diff(t), 1e-7, rtol=1e-6)
    assert t[0] == pytest.approx(-2e-5 + 1e-7, abs=1e-12)  # baseline of 20 us
    assert t[-1] == pytest.approx(4e-4, rel=1e-3)


def test_static_baseline_then_wave(smoke_run):
    case_dir, _ = smoke_run
    ref, exc = load(case_dir / "recv_reference.txt"), load(case_dir / "recv_excited.txt")
    t = exc[:, 1]
    fy = COLUMNS.index("receiver_fy")
    # the compressed soil pushes on the receiver (positive y force, tens of N or more)
    assert np.all(np.abs(ref[t < 0, fy]) > 1.0)
    diff = exc[:, fy] - ref[:, fy]
    # same restart, same steps: identical to the last bit until the excitation starts
    assert np.all(diff[t <= 0] == 0.0)
    # the wave needs time to cross 50 mm: nothing for the first 20 us (< 2500 m/s)
    assert np.all(np.abs(diff[t < 2e-5]) < 1e-9)
    amp = np.max(np.abs(diff))
    assert amp > 0.01, f"no received wave: max |excited - reference| = {amp:g} N"
    # the plate force stays put while the wave passes
    pz = COLUMNS.index("plate_fz")
    assert np.all(ref[:, pz] > 0)


def test_sine_exciter_motion(smoke_run):
    case_dir, _ = smoke_run
    exc, ref = load(case_dir / "recv_excited.txt"), load(case_dir / "recv_reference.txt")
    t, y = exc[:, 1], exc[:, COLUMNS.index("exciter_y")]
    A, f = 1e-5, 40000.0
    during = (t >= 0) & (t <= 1 / f)
    step = 2 * math.pi * f * A * 1e-7  # the most the wall moves in one time step
    np.testing.assert_allclose(y[during], A * np.sin(2 * np.pi * f * t[during]), atol=2 * step)
    assert np.all(y[t < 0] == 0)
    assert np.max(np.abs(y[t > 1 / f + 1e-7])) < 1e-12  # back home after one period
    assert np.all(ref[:, COLUMNS.index("exciter_y")] == 0)


# --- wave decks rerun from the session's restart ----------------------------------------


def test_smooth_excitation_follows_the_hann_envelope(smoke_run, tmp_path):
    case, directory, _ = wave_only(smoke_run, tmp_path, ["excitation.shape=smooth"], "in.wave_excited")
    exc = load(directory / "recv_excited.txt")
    t, y = exc[:, 1], exc[:, COLUMNS.index("exciter_y")]
    A, f, n = 1e-5, 40000.0, 1
    T = n / f
    during = (t >= 0) & (t <= T)
    expect = A * np.sin(2 * np.pi * f * t[during]) * np.sin(np.pi * t[during] / T) ** 2
    step = 2 * math.pi * f * A * 1e-7
    np.testing.assert_allclose(y[during], expect, atol=2 * step)
    assert np.max(np.abs(y)) > 0.5 * A
    assert np.all(y[t < 0] == 0)
    assert np.max(np.abs(y[t > T + 1e-7])) < 1e-3 * A  # returns to ~0
    # smooth start: after 1 us a sine has moved 0.25 A, the Hann-enveloped sine ~ 1e-3 A
    early = (t > 0) & (t <= 1e-6)
    assert np.max(np.abs(y[early])) < 0.01 * A
    # and the soil still receives a wave
    ref_src, _ = smoke_run
    ref = load(ref_src / "recv_reference.txt")
    diff = exc[:, COLUMNS.index("receiver_fy")] - ref[:, COLUMNS.index("receiver_fy")]
    assert np.all(diff[t <= 0] == 0.0) and np.max(np.abs(diff)) > 0.01


def test_vtk_output_on_two_ranks(smoke_run, tmp_path):
    # also runs under mpirun -np 2 (as root in CI: launch sets OMPI_ALLOW_RUN_AS_ROOT):
    # the log names a two-rank processor grid
    _, directory, text = wave_only(smoke_run, tmp_path, ["output.vtk=true"], "in.wave_reference", np_=2)
    assert "2 by 1 by 1 MPI processor grid" in text or "1 by 2 by 1 MPI processor grid" in text
    post = directory / "post"
    parts = sorted(post.glob("wave_reference_particles_[0-9]*.vtk"))
    meshes = sorted(post.glob("wave_reference_mesh_*.vtk"))
    assert len(parts) >= 40 and len(meshes) == len(parts)
    head = parts[-1].read_text().splitlines()[:5]
    assert head[0].startswith("# vtk DataFile") and head[3] == "DATASET POLYDATA"
    atoms = launch.asdem_reports(text)["wave_end_reference"]["atoms"]
    assert head[4].split()[:2] == ["POINTS", str(int(atoms))]
    body = parts[-1].read_text()
    assert "radius" in body and "POINT_DATA" in body
    mesh_head = meshes[-1].read_text().splitlines()[:4]
    assert mesh_head[3] == "DATASET POLYDATA"
    # the record is still written, and the reference run is the same as the session's
    # one-rank run at t <= 0 (same restart, same steps): the same time axis, and forces equal
    # up to the summation order, which differs between one and two ranks (1e-13 relative here)
    ref = load(directory / "recv_reference.txt")
    one = load(smoke_run[0] / "recv_reference.txt")
    assert ref.shape == one.shape and ref.shape[1] == len(COLUMNS)
    np.testing.assert_array_equal(ref[:, 1], one[:, 1])
    before = ref[:, 1] <= 0
    assert before.sum() > 100
    for col in ("receiver_fx", "receiver_fy", "receiver_fz", "exciter_fy", "plate_fz"):
        i = COLUMNS.index(col)
        scale = np.max(np.abs(one[before, i]))
        assert scale > 1.0, col  # the compressed soil pushes on every wall
        np.testing.assert_allclose(ref[before, i], one[before, i], rtol=0, atol=1e-9 * scale, err_msg=col)


# --- failures ---------------------------------------------------------------------------


def test_liggghts_error_is_reported(tmp_path):
    require_liggghts()
    tpl = tmp_path / "tpl"
    tpl.mkdir()
    (tpl / "packing.liggghts.j2").write_text(
        '{% include "partials/setup.j2" %}\nfix_bogus_command {{ fill.dt }}\n')
    out = tmp_path / "r.json"
    r = asdem("run", str(SMOKE), "--workdir", str(tmp_path / "case"), "--json", str(out),
              "--set", f'templates="{tpl}"', cwd=tmp_path)
    assert r.returncode == 3, r.stderr
    assert "failed" in r.stderr and "ERROR: Unknown command: fix_bogus_command" in r.stderr
    run = json.loads(out.read_text())["run"]
    assert run["status"] == "failed" and run["returncode"] != 0
    assert run["error_line"].startswith("ERROR: Unknown command: fix_bogus_command")
    assert len(run["stages"]) == 1  # stopped at the first failing stage


def test_timeout(tmp_path):
    require_liggghts()
    out = tmp_path / "r.json"
    r = asdem("run", str(SMOKE), "--workdir", str(tmp_path / "case"), "--json", str(out), "--timeout", "2",
              cwd=tmp_path)
    assert r.returncode == 3
    assert "timeout" in r.stderr
    run = json.loads(out.read_text())["run"]
    assert run["status"] == "timeout" and run["stages"][0]["timed_out"] is True
    assert run["wall_time"] < 10


def test_missing_binary(tmp_path):
    out = tmp_path / "r.json"
    r = asdem("run", str(SMOKE), "--workdir", str(tmp_path / "case"), "--json", str(out), cwd=tmp_path,
              env={"ASDEM_LIGGGHTS": str(tmp_path / "no-liggghts")})
    assert r.returncode == 3
    run = json.loads(out.read_text())["run"]
    assert run["status"] == "missing-binary" and "no-liggghts" in run["reason"]


def test_stepcost_bench_steps_a_kept_packing_under_each_setting(smoke_run, tmp_path):
    # bench/stepcost.py on the session run's case directory: every one-rank setting runs the
    # kept packing for the steps asked and reports where the time went
    case_dir, _ = smoke_run
    done = subprocess.run([sys.executable, str(ROOT / "bench" / "stepcost.py"), str(case_dir), "--steps", "30",
                           "--rounds", "1", "--np", "1", "--workdir", str(tmp_path / "work")],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    settings = result["settings"]
    assert list(settings) == ["shipped", "skin/2", "no-sort", "check-5", "plain-meshes"]
    assert settings["shipped"]["ratio_to_shipped"] == 1.0
    for name, setting in settings.items():
        assert setting["grid"] == "1 by 1 by 1" and setting["loop_s"][0] > 0, name
        assert {"pair", "neigh", "comm", "other"} <= set(setting["median_parts_s"]), name
        log = (tmp_path / "work" / f"log.{name.replace('/', '-')}.0").read_text()
        assert "Loop time of" in log and "for 30 steps" in log, name
    # the deck read the case's own restart: as many atoms as the case's packing
    atoms = int(json.loads((case_dir / "run.json").read_text())["packing"]["atoms"])
    assert f"with {atoms} atoms" in (tmp_path / "work" / "log.shipped.0").read_text()
    # a case directory without its packing is refused by name, with nothing timed
    bare = tmp_path / "bare"
    shutil.copytree(case_dir, bare, ignore=shutil.ignore_patterns(casedir.RESTART_FILE))
    refused = subprocess.run([sys.executable, str(ROOT / "bench" / "stepcost.py"), str(bare)], capture_output=True,
                             text=True, timeout=120, cwd=tmp_path)
    assert refused.returncode != 0 and "no compressed packing to step from (packing.restart)" in refused.stderr
    assert "Traceback" not in refused.stderr


def test_rewave_bench_reruns_the_excited_wave_on_the_kept_packing(smoke_run, tmp_path):
    # bench/rewave.py on the session run as a one-case noise study: a wave-side override
    # reruns only the excited wave from the kept packing, keeps the reference record, and
    # the new case's identity names the LIGGGHTS build and ranks, as any run's does
    case_dir, _ = smoke_run
    source = tmp_path / "study"
    shutil.copytree(case_dir, source / "cases" / case_dir.name)
    bench = [sys.executable, str(ROOT / "bench" / "rewave.py"), str(source), "--workdir", str(tmp_path / "out")]
    args = [*bench, "--set", "excitation.amplitude=5e-6", "--jobs", "1"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    (new,) = result["runs"]["new"]
    assert new["status"] == "ok"
    new_dir = tmp_path / "out" / "cases" / new["case_id"]
    meta = json.loads((new_dir / "case.json").read_text())
    source_meta = json.loads((case_dir / "case.json").read_text())
    assert meta["identity"] == {"liggghts": launch.liggghts_version(), "ranks": source_meta["identity"]["ranks"]}
    assert meta["identity"]["liggghts"] and meta["parameters"]["excitation"]["amplitude"] == 5e-6
    run = json.loads((new_dir / "run.json").read_text())
    assert [s["deck"] for s in run["stages"]] == ["in.wave_excited"]  # the reference deck is unchanged
    assert (new_dir / "recv_reference.txt").read_bytes() == (case_dir / "recv_reference.txt").read_bytes()
    assert (new_dir / "recv_excited.txt").read_bytes() != (case_dir / "recv_excited.txt").read_bytes()
    # judged seed by seed against the source: the one seed is paired with itself
    assert result["paired"]["velocity_threshold"]["seeds"] == 1
    assert result["runs"]["source"][0]["case_id"] == case_dir.name
    # the same call again reuses the finished rerun; a rerun made under another run key
    # (another template or LIGGGHTS build) is run again
    kept = (new_dir / "run.json").read_bytes()
    again = subprocess.run(args, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert (new_dir / "run.json").read_bytes() == kept
    (new_dir / "case.json").write_text(json.dumps({**meta, "run_key": "0000000000000000"}))
    rerun = subprocess.run(args, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert rerun.returncode == 0, rerun.stderr
    assert json.loads((new_dir / "case.json").read_text())["run_key"] == meta["run_key"]
    assert (new_dir / "run.json").read_bytes() != kept
    assert json.loads(rerun.stdout)["runs"]["new"][0]["values"] == new["values"]  # same packing, same decks
    # an override that changes the packing deck is another realisation: refused by name
    refused = subprocess.run([*bench, "--set", "particles.seed=7"], capture_output=True, text=True, timeout=120,
                             cwd=tmp_path)
    assert refused.returncode != 0 and "changes the packing deck" in refused.stderr
    assert "Traceback" not in refused.stderr
