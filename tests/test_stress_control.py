"""Stress-controlled compression on the real LIGGGHTS (micro bench, a few seconds each):
the plate stops where its stress reaches protocol.plate_stress, and a target out of reach
within protocol.max_compression_ratio fails with asdem's own ERROR line, naming the field."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.liggghts

MICRO = Path(__file__).resolve().parent / "data" / "cases" / "micro.toml"


def asdem_run(tmp_path: Path, *sets: str) -> tuple[subprocess.CompletedProcess, dict | None]:
    out = tmp_path / "result.json"
    argv = [sys.executable, "-m", "orchestrator.cli", "run", str(MICRO), "--workdir", str(tmp_path / "case"),
            "--json", str(out)]
    for s in sets:
        argv += ["--set", s]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    return r, (json.loads(out.read_text()) if out.exists() else None)


def packing_report(case_dir: Path) -> dict:
    from orchestrator.launch import asdem_reports, packing_report as report

    return report(asdem_reports((case_dir / "log.packing").read_text()))


@pytest.mark.parametrize("target", [2e5, 8e5])
def test_plate_stops_at_the_target_stress(tmp_path, target):
    r, result = asdem_run(tmp_path, f"protocol.plate_stress={target}")
    assert r.returncode == 0, r.stderr + r.stdout
    rep = packing_report(tmp_path / "case")
    # the plate force (averaged over each 27.5 um of travel, 61 steps here) is judged after
    # each chunk: the stroke ends on the first chunk at or above the target
    assert target <= rep["stroke_plate_stress"] <= 1.3 * target, rep
    # the hold keeps the plate still and the held stress is what is reported with the
    # result (the tiny micro bench relaxes a lot during its hold; the demo bench kept
    # 2.51 MPa of 2.5 over 10 seeds: docs/noise.md)
    assert rep["plate_stress"] > 0
    assert 0 < rep["compression_ratio"] < 0.3
    assert result["velocity"] > 0


def test_target_out_of_reach_fails_naming_the_limit(tmp_path):
    r, _ = asdem_run(tmp_path, "protocol.plate_stress=5e8", "protocol.max_compression_ratio=0.02")
    assert r.returncode == 3, r.stderr + r.stdout
    assert "protocol.max_compression_ratio" in r.stderr + r.stdout
    assert "Traceback" not in r.stderr
