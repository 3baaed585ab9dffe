"""Protocol levers on the real LIGGGHTS (micro bench, seconds each): a fill that ends when
the soil is settled (protocol.settled_speed) and a seated plate (protocol.seating_stress),
each against the same case without it."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from test_stress_control import asdem_run, packing_report

pytestmark = pytest.mark.liggghts


def stroke_steps(case_dir: Path) -> int:
    """Steps run from the plate's start to the end of the stroke (the hold excluded)."""
    text = (case_dir / "log.packing").read_text()
    phase2 = text[text.index("phase 2"):text.index("phase 3")]
    return sum(int(n) for n in re.findall(r"Loop time of \S+ on \d+ procs for (\d+) steps", phase2))


@pytest.mark.parametrize("protocol", [("protocol.plate_stress=8e5",), ("protocol.compression_ratio=0.12",)])
def test_seating_moves_fast_then_compresses_at_the_plate_speed(tmp_path, protocol):
    """Seating runs the plate's first, loose part of the stroke at the seating speed: the
    stroke takes fewer steps and ends where the unseated one ends (the target stress, or
    the ratio)."""
    plain, seated = tmp_path / "plain", tmp_path / "seated"
    plain.mkdir(), seated.mkdir()
    r0, _ = asdem_run(plain, *protocol)
    r1, result = asdem_run(seated, *protocol, "protocol.seating_stress=2e4", "protocol.seating_speed=2.0")
    assert r0.returncode == 0 and r1.returncode == 0, r0.stderr + r1.stderr
    rep0, rep1 = packing_report(plain / "case"), packing_report(seated / "case")
    assert "seated_plate_stress" not in rep0
    # the seating ended on the first chunk at or above the seating stress, well below the end
    assert 2e4 <= rep1["seated_plate_stress"] < 8e5, rep1
    assert 0 < rep1["seated_ratio"] < rep1["compression_ratio"]
    assert stroke_steps(seated / "case") < 0.9 * stroke_steps(plain / "case")
    if "protocol.plate_stress=8e5" in protocol:
        assert 8e5 <= rep1["stroke_plate_stress"] <= 1.3 * 8e5, rep1
    else:
        # the rest of the travel is run to the ratio, at the plate speed
        assert rep1["seated_ratio"] < 0.12
        assert rep1["compression_ratio"] == pytest.approx(0.12, abs=1e-3), rep1
        assert rep0["compression_ratio"] == pytest.approx(0.12, abs=1e-3), rep0
    assert result["velocity"] > 0


def test_seating_above_the_target_is_refused_naming_both_fields(tmp_path):
    r, _ = asdem_run(tmp_path, "protocol.plate_stress=1e5", "protocol.seating_stress=2e5")
    assert r.returncode == 2, r.stderr + r.stdout
    out = r.stderr + r.stdout
    assert "protocol.seating_stress = 200000 Pa" in out and "protocol.plate_stress = 100000 Pa" in out
    assert "Traceback" not in out and not (tmp_path / "case").exists()


def fill_report(case_dir: Path) -> dict:
    from orchestrator.launch import asdem_reports

    return asdem_reports((case_dir / "log.packing").read_text())["fill"]


def test_a_settled_fill_ends_early_and_a_fixed_one_runs_its_duration(tmp_path):
    """The micro bench's fill is 0.05 s (55,556 steps at 9e-7 s). With settled_speed it ends
    at the first check (every 5e-4 s: 556 steps) where the RMS speed is below the threshold;
    a threshold never reached runs the whole duration (rounded up to a whole check)."""
    settled, never = tmp_path / "settled", tmp_path / "never"
    settled.mkdir(), never.mkdir()
    r1, result = asdem_run(settled, "protocol.settled_speed=0.05")
    r2, _ = asdem_run(never, "protocol.settled_speed=1e-9")
    assert r1.returncode == 0 and r2.returncode == 0, r1.stderr + r2.stderr
    early, full = fill_report(settled / "case"), fill_report(never / "case")
    assert early["rms_speed"] < 0.05 and early["steps"] % 556 == 0
    assert early["steps"] < 0.9 * 55556, early
    assert full["steps"] == 100 * 556 and full["rms_speed"] > 1e-9
    assert packing_report(settled / "case")["fill_steps"] == early["steps"]
    assert result["velocity"] > 0


def test_a_settled_speed_above_the_insertion_speed_is_refused(tmp_path):
    r, _ = asdem_run(tmp_path, "protocol.settled_speed=0.5")
    out = r.stderr + r.stdout
    assert r.returncode == 2, out
    assert "protocol.settled_speed = 0.5 m/s" in out and "insertion speed" in out
    assert "Traceback" not in out and not (tmp_path / "case").exists()
