"""Pure parts of the launcher, on real LIGGGHTS 3.8.0 outputs saved under tests/data/logs/:

- log.packing: ``asdem run cases/smoke.toml`` (one core), approach chunks 2-8 trimmed;
- log.wave_excited: the excited wave run of the same case, whole;
- screen.unknown_command(_mpirun_np2): ``liggghts -in in.unknown_command`` plain and under
  ``mpirun -np 2`` (screen output, including Open MPI's own lines).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from orchestrator import launch

LOGS = Path(__file__).resolve().parent / "data" / "logs"


def read(name: str) -> str:
    return (LOGS / name).read_text()


# --- first_error_line -------------------------------------------------------------------


def test_no_error_in_a_good_log():
    assert launch.first_error_line(read("log.packing")) is None
    assert launch.first_error_line(read("log.wave_excited")) is None


def test_error_line_of_an_unknown_command():
    assert launch.first_error_line(read("screen.unknown_command")) == \
        "ERROR: Unknown command: fix_bogus 1 2 (./src/input.cpp:259)"


def test_error_line_under_mpirun_ignores_open_mpi_chatter():
    text = read("screen.unknown_command_mpirun_np2")
    assert "mpirun detected" in text
    assert launch.first_error_line(text) == "ERROR: Unknown command: fix_bogus 1 2 (./src/input.cpp:259)"


def test_error_on_one_rank_and_first_of_several():
    # the form LIGGGHTS uses when only one rank fails (Error::one)
    text = "Step Atoms\nERROR on proc 1: Lost atoms: original 10 current 9 (./src/thermo.cpp:402)\nERROR: later\n"
    assert launch.first_error_line(text) == "ERROR on proc 1: Lost atoms: original 10 current 9 (./src/thermo.cpp:402)"


def test_echoed_deck_lines_and_warnings_are_not_errors():
    # LIGGGHTS echoes each command; the deck's own 'print "ERROR: ..."' must only count
    # once executed (its output line starts with ERROR:)
    text = ('print "ERROR: asdem: the plate reached the bottom"\nWARNING: Particle insertion: Less '
            'insertions than requested (./src/fix_insert.cpp:814)\n  ERROR: indented is not a message\n')
    assert launch.first_error_line(text) is None
    assert launch.first_error_line(text + "ERROR: asdem: the plate reached the bottom\n") == \
        "ERROR: asdem: the plate reached the bottom"


# --- ASDEM report lines -----------------------------------------------------------------


def test_packing_reports_from_a_real_log():
    reports = launch.asdem_reports(read("log.packing"))
    assert set(reports) == {"fill", "contact", "compressed"}
    assert reports["fill"]["atoms"] == 2181
    assert reports["fill"]["top"] == pytest.approx(0.02491355359945)
    assert reports["contact"]["soil_height"] == pytest.approx(0.02475355359945)
    c = reports["compressed"]
    assert c["ratio"] == pytest.approx(0.12, abs=1e-5)
    assert c["plate_force"] == pytest.approx(2321.9859522136416672)
    # stress = force / (16 mm x 50 mm)
    assert c["plate_stress"] == pytest.approx(c["plate_force"] / 0.0008)
    packing = launch.packing_report(reports)
    assert packing == {"atoms": 2181.0, "soil_height": pytest.approx(0.02475355359945),
                       "compression_ratio": pytest.approx(0.12000095210837397),
                       "plate_force": pytest.approx(2321.9859522136417),
                       "plate_stress": pytest.approx(2902482.440267052)}
    # by hand from the log's own heights and force: the stroke over the soil height, and the
    # force over the plate (16 mm x 50 mm)
    assert packing["compression_ratio"] == pytest.approx((0.02475355359945 - 0.021783103599450335) / 0.02475355359945,
                                                         rel=1e-12)
    assert packing["plate_stress"] == pytest.approx(2321.9859522136417 / (0.016 * 0.05), rel=1e-12)


def test_wave_reports_keep_runs_apart():
    reports = launch.asdem_reports(read("log.wave_excited"))
    assert set(reports) == {"wave_start_excited", "wave_end_excited"}
    assert reports["wave_start_excited"] == {"step": 55178.0, "atoms": 2181.0}
    assert reports["wave_end_excited"]["atoms"] == 2181
    both = launch.asdem_reports(read("log.wave_excited") + read("log.wave_excited").replace("run=excited", "run=reference"))
    assert {"wave_start_reference", "wave_end_reference", "wave_start_excited"} <= set(both)


def test_echoed_print_commands_are_not_reports():
    # the echo 'print "ASDEM fill atoms=$(atoms) ..."' precedes the real line in the log
    text = 'print           "ASDEM fill atoms=$(atoms) top=${h0}"\n'
    assert launch.asdem_reports(text) == {}


def test_non_numeric_values_are_dropped():
    assert launch.asdem_reports("ASDEM fill atoms=12 top=${h0}\n") == {"fill": {"atoms": 12.0}}


# --- lost particles ---------------------------------------------------------------------


def test_no_loss_in_a_real_case():
    reports = launch.asdem_reports(read("log.packing") + "\n" + read("log.wave_excited"))
    assert launch.lost_particles(reports) is None


def test_lost_particles_named_with_the_stage():
    # the real logs, with the wave run ending on fewer atoms (hand edit)
    wave = read("log.wave_excited").replace("ASDEM wave_end run=excited step=59378 atoms=2181",
                                            "ASDEM wave_end run=excited step=59378 atoms=2170")
    assert "atoms=2170" in wave
    reports = launch.asdem_reports(read("log.packing") + "\n" + wave)
    reason = launch.lost_particles(reports)
    assert reason is not None
    assert "11 of 2181" in reason and "wave_end_excited" in reason


def test_lost_particles_without_reports():
    assert launch.lost_particles({}) is None
    assert launch.lost_particles({"contact": {"soil_height": 0.02}}) is None


# --- argv -------------------------------------------------------------------------------


def test_argv_serial(monkeypatch):
    monkeypatch.delenv("ASDEM_LIGGGHTS", raising=False)
    monkeypatch.delenv("ASDEM_MPIRUN", raising=False)
    assert launch.build_argv("in.packing", "log.packing") == \
        ["liggghts", "-in", "in.packing", "-log", "log.packing"]
    # np = 1 never goes through mpirun
    assert launch.build_argv("in.packing", "log.packing", ranks=1, mpi_launcher="mpirun")[0] == "liggghts"


def test_argv_mpirun(monkeypatch):
    monkeypatch.delenv("ASDEM_LIGGGHTS", raising=False)
    monkeypatch.delenv("ASDEM_MPIRUN", raising=False)
    assert launch.build_argv("in.wave_excited", "log.wave_excited", ranks=2) == \
        ["mpirun", "-np", "2", "liggghts", "-in", "in.wave_excited", "-log", "log.wave_excited"]
    # 'none' runs the binary directly (e.g. inside an allocation that already started ranks)
    assert launch.build_argv("in.x", "log.x", ranks=4, mpi_launcher="none")[0] == "liggghts"


def test_argv_srun(monkeypatch):
    monkeypatch.delenv("ASDEM_SRUN", raising=False)
    monkeypatch.delenv("ASDEM_LIGGGHTS", raising=False)
    assert launch.build_argv("in.x", "log.x", ranks=3, mpi_launcher="srun")[:3] == ["srun", "-n", "3"]


def test_commands_read_at_call_time(monkeypatch):
    monkeypatch.setenv("ASDEM_LIGGGHTS", "/opt/lig/bin/lmp_auto -echo screen")
    monkeypatch.setenv("ASDEM_MPIRUN", "mpiexec --oversubscribe")
    assert launch.build_argv("in.a", "log.a", ranks=2) == [
        "mpiexec", "--oversubscribe", "-np", "2", "/opt/lig/bin/lmp_auto", "-echo", "screen",
        "-in", "in.a", "-log", "log.a"]
    monkeypatch.setenv("ASDEM_LIGGGHTS", "liggghts-other")
    assert launch.build_argv("in.a", "log.a")[0] == "liggghts-other"


def test_run_environment_as_root(monkeypatch):
    monkeypatch.delenv("OMPI_ALLOW_RUN_AS_ROOT", raising=False)
    monkeypatch.setattr(launch.os, "geteuid", lambda: 0)
    env = launch.run_environment()
    assert env["OMPI_ALLOW_RUN_AS_ROOT"] == "1" and env["OMPI_ALLOW_RUN_AS_ROOT_CONFIRM"] == "1"
    assert env["OMP_NUM_THREADS"] == "1"
    monkeypatch.setattr(launch.os, "geteuid", lambda: 1000)
    assert "OMPI_ALLOW_RUN_AS_ROOT" not in launch.run_environment()


def test_log_tail():
    assert launch.log_tail("a\nb\nc\n", lines=2) == "b\nc"


def test_core_slots_share_cores_without_oversubscription():
    import threading
    import time

    slots = launch.CoreSlots(2)
    log, lock = [], threading.Lock()

    def stage(name, n, hold_s):
        with slots.hold(n):
            with lock:
                log.append((name, "start", 2 - slots.free))
            time.sleep(hold_s)
            with lock:
                log.append((name, "end", None))

    a = threading.Thread(target=stage, args=("a", 1, 0.3))
    b = threading.Thread(target=stage, args=("b", 1, 0.3))
    a.start(); b.start()  # noqa: E702
    time.sleep(0.05)
    pair = threading.Thread(target=stage, args=("pair", 2, 0.05))
    pair.start()
    for t in (a, b, pair):
        t.join()
    names = [(n, e) for n, e, _ in log]
    # the two single stages ran together; the pair started only after both ended
    assert names.index(("pair", "start")) > max(names.index(("a", "end")), names.index(("b", "end")))
    assert max(u for _, e, u in log if e == "start") <= 2
    # asking for more cores than exist takes them all rather than waiting for ever
    with slots.hold(5):
        assert slots.free == 0


def test_a_single_rank_wave_pair_starts_on_one_free_core_mpi_ranks_wait_for_all():
    slots = launch.CoreSlots(2)
    with slots.hold(1):  # another case's packing
        # np = 1: the pair takes the one free core at once
        want, enough = launch.stage_cores(["in.wave_reference", "in.wave_excited"], 1)
        with slots.hold(want, at_least=enough) as held:
            assert held == 1 and slots.free == 0
    with slots.hold(*launch.stage_cores(["a", "b"], 1)) as held:
        assert held == 2  # both free: it takes both
    assert launch.stage_cores(["a", "b"], 2) == (4, 4)
    assert launch.stage_cores("in.packing", 2) == (2, 2)


def test_where_early_stop_cuts_does_not_depend_on_when_asdem_looks():
    """The rule judges fixed prefixes (one drive period of samples more each time), so the
    cut, and the indices read from it, are the same however the records grew between looks."""
    import json
    import random

    case = Path(__file__).resolve().parent / "data" / "smoke_case"
    meta = json.loads((case / "case.json").read_text())
    # the one-cycle gate: the short smoke record holds it and half a gate more, so the rule
    # can fire (with the default two-cycle gate it would need a longer record)
    meta["indices"] = {**(meta.get("indices") or {}), "gate": "one_cycle"}
    rule = launch.early_stop_rule(meta, 0.5)
    ref = (case / "recv_reference.txt").read_text().splitlines(keepends=True)
    exc = (case / "recv_excited.txt").read_text().splitlines(keepends=True)
    chunk = round(1 / (meta["wave"]["frequency"] * meta["wave"]["sample_interval"]))
    stops = []
    for seed in range(4):
        rng, seen, judged, stop = random.Random(seed), 0, 0, None
        while stop is None and seen < len(ref):
            seen = min(len(ref), seen + rng.randint(1, 700))  # what one look finds written
            # the excited run may be ahead of the reference: only common lines count
            stop, judged = launch.judge_prefixes(ref[:seen], exc[:seen + rng.randint(0, 50)], judged, chunk, rule)
        stops.append(stop)
    assert stops[0] is not None and len(set(stops)) == 1
    lines = stops[0][0]
    assert lines % chunk == 0 and lines < len(ref)
    # the first prefix the rule accepts, not a later one
    assert rule("".join(ref[:lines]), "".join(exc[:lines])) is not None
    assert rule("".join(ref[:lines - chunk]), "".join(exc[:lines - chunk])) is None
