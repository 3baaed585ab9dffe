"""Shared pieces of the benchmarks (run on demand, never in CI; each prints JSON)."""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
CASES = REPO / "cases"


def arg_parser(doc: str | None) -> argparse.ArgumentParser:
    """A bench's command line. Its --help opens with the bench's whole docstring (what it
    measures, how to run it, what its test is), not a first line cut mid-sentence."""
    return argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)


def cpu_model() -> str | None:
    """The processor's model and clock as Linux reports them: timings from two sittings
    compare only on the same machine (the same decks ran 1.65-1.95x slower on one
    machine here than on another)."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    fields = dict(line.split(":", 1) for line in info.splitlines() if ":" in line)
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    model = fields.get("model name")
    return f"{model}, {fields['cpu MHz']} MHz, bogomips {fields.get('bogomips')}" if model and "cpu MHz" in fields else model


def machine() -> dict:
    return {"cpus": os.cpu_count(), "cpu": cpu_model(), "python": platform.python_version(),
            "platform": platform.platform()}


def timed(argv: list[str], cwd: Path | None = None, env: dict | None = None) -> float:
    """Wall time (s) of one command, which must succeed."""
    start = time.perf_counter()
    subprocess.run(argv, cwd=cwd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   env={**os.environ, **(env or {})})
    return time.perf_counter() - start


def summary(values: list[float]) -> dict:
    return {"min": min(values), "median": statistics.median(values), "max": max(values), "runs": values}


def emit(result: dict) -> None:
    result["machine"] = machine()
    json.dump(result, sys.stdout, indent=2)
    sys.stdout.write("\n")
