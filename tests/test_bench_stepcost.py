"""bench/stepcost.py's decks: the shipped setting is the case's own reference wave deck up
to the wave, stepped at the fill's time step, and every other setting changes exactly the
lines it names (on a deck rendered from cases/study-bench.toml); a deck it does not know is
refused, not timed under a setting it did not get. Its run on real LIGGGHTS is in
tests/test_liggghts_smoke.py."""

from __future__ import annotations

import difflib
import sys
from pathlib import Path

import pytest

from orchestrator import config as cfg
from orchestrator import render

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "bench"))

import stepcost  # noqa: E402

STUDY_BENCH = REPO / "cases" / "study-bench.toml"


@pytest.fixture(scope="module")
def decks():
    files = render.render_case(cfg.load_case(STUDY_BENCH), ranks=2).files
    return files[render.WAVE_DECKS["reference"]], files[render.PACKING_DECK]


def changed_lines(a: str, b: str) -> list[tuple[str, str]]:
    """(removed, added) line pairs between two decks."""
    diff = [d for d in difflib.ndiff(a.splitlines(), b.splitlines()) if d[:2] in ("- ", "+ ")]
    return list(zip([d[2:] for d in diff if d[0] == "-"], [d[2:] for d in diff if d[0] == "+"]))


def test_the_shipped_setting_is_the_reference_deck_up_to_the_wave_at_the_fill_step(decks):
    reference, packing = decks
    fill_step = stepcost.TIMESTEP.search(packing).group(1)
    stepping = stepcost.stepping_deck(reference, fill_step, 735)
    assert stepping.endswith("run             735\n") and stepping.count("\nrun ") == 1
    setup = reference[:reference.index("\nrun             0")]
    changed = changed_lines(setup, stepping.rsplit("run ", 1)[0])
    assert [old.split()[0] for old, _ in changed] == ["thermo_style", "timestep", "thermo"]
    assert f"timestep        {fill_step}" in stepping and float(fill_step) != 5e-7  # not the wave's step
    assert "read_restart    packing.restart" in stepping and "f_receiver" not in stepping


def test_each_setting_changes_only_what_it_names(decks):
    reference, packing = decks
    stepping = stepcost.stepping_deck(reference, "6.8e-07", 100)
    on_two = stepcost.setting_decks(stepping, ranks=2)
    assert list(on_two) == list(stepcost.SETTINGS) and on_two["shipped"] == stepping
    assert on_two["bind-none"] == stepping  # a launcher flag, not a deck line
    assert changed_lines(stepping, on_two["skin/2"]) == [("neighbor        0.0002 bin", "neighbor        0.0001 bin")]
    assert changed_lines(stepping, on_two["no-sort"]) == [("atom_modify     map array",
                                                           "atom_modify     map array sort 0 0.0")]
    assert changed_lines(stepping, on_two["split-x"]) == [("processors      * * 1", "processors      * 1 1")]
    meshes = changed_lines(stepping, on_two["plain-meshes"])
    assert [new.split()[1] for _, new in meshes] == ["plate", "exciter", "receiver"]
    assert all("mesh/surface/stress" in old and "mesh/surface " in new for old, new in meshes)
    # on one rank there is no split and no binding to compare
    assert "split-x" not in stepcost.setting_decks(stepping, ranks=1)
    assert "bind-none" not in stepcost.setting_decks(stepping, ranks=1)
    argv = stepcost.argv_for("bind-none", "in.x", "log.x", ranks=2)
    assert argv[argv.index("--bind-to") + 1] == "none" and argv.index("--bind-to") < argv.index("-np")


def test_a_deck_it_does_not_know_is_refused(decks):
    reference, _ = decks
    stepping = stepcost.stepping_deck(reference, "6.8e-07", 100)
    with pytest.raises(SystemExit, match="not a deck this bench knows"):
        stepcost.setting_decks(stepping.replace("atom_modify     map array", "atom_modify     map hash"), ranks=2)
    with pytest.raises(SystemExit, match="no `run 0`"):
        stepcost.stepping_deck(reference.replace("run             0", "run 10"), "6.8e-07", 100)


def test_a_deck_that_can_run_a_program_is_refused(decks):
    # a case directory may be someone else's: its deck is checked as asdem checks its own
    reference, _ = decks
    hostile = reference.replace("run             0", "shell           touch /tmp/owned\nrun             0", 1)
    with pytest.raises(SystemExit, match="can run programs on this machine:\n.*line [0-9]+: `shell  "):
        stepcost.stepping_deck(hostile, "6.8e-07", 100)


def test_a_directory_that_is_no_finished_case_is_refused_by_name(tmp_path):
    with pytest.raises(SystemExit, match="no in.wave_reference"):
        stepcost.case_inputs(tmp_path, None)
    for name in ("in.wave_reference", "in.packing"):
        (tmp_path / name).write_text("read_restart    packing.restart\ntimestep 1e-6\n")
    (tmp_path / "meshes").mkdir()
    with pytest.raises(SystemExit, match=r"no compressed packing to step from \(packing.restart\)"):
        stepcost.case_inputs(tmp_path, None)
    (tmp_path / "in.wave_reference").write_text("read_restart    ../elsewhere.restart\n")
    with pytest.raises(SystemExit, match="is not a file of the case directory"):
        stepcost.case_inputs(tmp_path, None)
