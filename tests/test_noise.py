"""The seed-to-seed statistics (hand-worked and t-table values) and ``asdem noise`` on a
micro bench with the real ``liggghts`` (stored, resumable, one figure, JSON)."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator.noise import NOISE_INDICES, index_values, noise_summary, seeds_needed, summarize
from orchestrator.store import Store

REPO = Path(__file__).resolve().parent.parent
MICRO = REPO / "tests" / "data" / "cases" / "micro.toml"
ASDEM = [sys.executable, "-m", "orchestrator.cli"]


def test_summary_against_hand_worked_values():
    # 10, 12, 14: mean 12, SD 2 (sum of squares 8 / 2), t(0.975, 2) = 4.303 (t table)
    s = summarize([10.0, 12.0, 14.0])
    assert s["n"] == 3 and s["missing"] == 0
    assert s["mean"] == pytest.approx(12.0)
    assert s["sd"] == pytest.approx(2.0)
    assert s["cv_pct"] == pytest.approx(100 * 2 / 12)
    half = 4.303 * 2 / math.sqrt(3)
    assert s["ci"] == pytest.approx([12 - half, 12 + half], rel=1e-4)
    assert s["half_width_pct"] == pytest.approx(100 * half / 12, rel=1e-4)


def test_missing_values_are_counted_not_averaged():
    s = summarize([1.0, float("nan"), 3.0])
    assert (s["n"], s["missing"], s["mean"]) == (2, 1, 2.0)
    one = summarize([5.0])
    assert one["mean"] == 5.0 and one["sd"] is None and one["ci"] is None  # one run: no interval


def test_seeds_needed_against_the_t_table():
    # SD 10 on a mean of 100, half-width 5 %: n = 18 (t(0.975, 17) = 2.110: 2.110 x 10 / sqrt(18)
    # = 4.97 <= 5) while n = 17 (t(0.975, 16) = 2.120: 5.14) is not enough
    assert seeds_needed(10.0, 100.0, 5.0) == 18
    assert seeds_needed(0.0, 100.0, 5.0) == 2
    assert seeds_needed(10.0, 0.0, 5.0) is None
    assert seeds_needed(1e6, 1.0, 0.01) is None  # beyond MAX_SEEDS


def test_index_values_read_every_picker_and_the_plate_stress():
    indices = {"pickers": {"threshold": {"velocity": 400.0}, "aic": {"velocity": 300.0}},
               "arrival_time": 1e-4, "dominant_frequency": 8e3, "whole_record_frequency": None}
    v = index_values(indices, {"plate_stress": 2e6})
    assert v["velocity_threshold"] == 400.0 and v["velocity_aic"] == 300.0
    assert math.isnan(v["velocity_peak_fraction"]) and math.isnan(v["whole_record_frequency"])
    assert v["plate_stress"] == 2e6
    assert set(v) == set(NOISE_INDICES)
    table = noise_summary([v, {**v, "plate_stress": 4e6}])
    assert table["plate_stress"]["mean"] == pytest.approx(3e6)
    assert table["velocity_peak_fraction"]["n"] == 0


@pytest.mark.liggghts
def test_noise_study_on_the_micro_bench_is_stored_and_resumes(tmp_path):
    if shutil.which("liggghts") is None:
        pytest.skip("liggghts not installed")
    work, out = tmp_path / "study", tmp_path / "noise.json"
    # seeds 4-6: the micro bench's 0.3 ms record is short, and some seeds' spectra peak at
    # the search band's low edge (flagged, not usable: seeds 2 and 3 since the plate's
    # check per travel); this test is about storing and resuming, so it needs usable ones
    argv = [*ASDEM, "noise", str(MICRO), "--seeds", "2", "--first-seed", "4", "--workdir", str(work),
            "--json", str(out), "--half-width", "5"]
    first = subprocess.run(argv, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    result = json.loads(out.read_text())
    assert result["seeds"] == [4, 5] and result["usable"] == 2
    v = [r["values"]["velocity_threshold"] for r in result["runs"]]
    assert v[0] != v[1]  # two packings, two realisations
    s = result["summary"]["velocity_threshold"]
    assert s["mean"] == pytest.approx(sum(v) / 2)
    assert s["sd"] == pytest.approx(abs(v[0] - v[1]) / math.sqrt(2))
    assert (work / "signals.png").stat().st_size > 10_000
    with Store(work / "noise.sqlite") as store:
        assert len(store.attempts()) == 2
    # a third seed runs only the new one; the two finished ones come from the store
    argv[argv.index("--seeds") + 1] = "3"
    second = subprocess.run(argv, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert second.returncode == 0, second.stderr
    assert "2 done, 1 to run" in second.stderr
    with Store(work / "noise.sqlite") as store:
        assert len(store.attempts()) == 3
    again = json.loads(out.read_text())
    assert [r["values"] for r in again["runs"][:2]] == [r["values"] for r in result["runs"]]


@pytest.mark.parametrize("particles", [
    {"size_distribution": [{"radius": 0.0008, "fraction": 0.5}, {"radius": 0.001, "fraction": 0.5}]},
    {"radius": 0.001, "count": 800},
])
def test_a_noise_study_takes_a_size_distribution_or_a_count(particles):
    """Each seed's case is the given one at another seed (a full dump of the case would
    hold both of a pair of alternatives, which a case refuses)."""
    from orchestrator import config as cfg
    from orchestrator.calibrate import noise_cases

    case = cfg.case_from_dict({"particles": particles}, "mix")
    planned = noise_cases(case, [7, 8])
    assert [p.case.particles.seed for p in planned] == [7, 8]
    assert all(p.case.particles.classes == case.particles.classes for p in planned)
    assert all(p.case.particles.count == case.particles.count for p in planned)
    assert planned[0].case_id != planned[1].case_id

