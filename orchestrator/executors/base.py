"""What every executor shares: turning a finished case directory into a result.

``evaluate`` reads the case's outputs after LIGGGHTS (whoever ran it: the local pool or a
Slurm task) and computes the indices; a run that finished but whose record cannot give
the indices gets its own status (``bad-output``, ``no-arrival``) and reason.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

from orchestrator.errors import OutputError
from orchestrator.launch import RUN_JSON
from orchestrator.models import RunRecord

#: on_finished(case_dir, record, indices_json_or_None), called in the caller's thread
OnCaseFinished = Callable[[Path, RunRecord, "dict[str, Any] | None"], None]


def read_run_record(case_dir: Path) -> RunRecord | None:
    try:
        return RunRecord.from_json(json.loads((Path(case_dir) / RUN_JSON).read_text()))
    except (FileNotFoundError, json.JSONDecodeError, TypeError, KeyError):
        return None


#: Flags that make a result unusable for the analysis (status "flagged"; the indices are
#: still stored and reported). Softer flags (pickers_disagree, low_snr, ...) only warn.
SEVERE_FLAGS = ("implausible_velocity", "frequency_at_search_edge")

#: samples of the received signal kept in the store, so reports need no case directory
PREVIEW_POINTS = 800


def signal_preview(time, force) -> dict[str, list[float]]:
    """Every k-th sample of the received signal (time s, force N), at most PREVIEW_POINTS."""
    step = max(1, math.ceil(len(time) / PREVIEW_POINTS))
    return {"time": [float(f"{t:.6g}") for t in time[::step]],
            "force": [float(f"{f:.6g}") for f in force[::step]], "units": {"time": "s", "force": "N"}}


def _is_packing(case_dir: Path) -> bool:
    try:
        return json.loads((Path(case_dir) / "case.json").read_text()).get("kind") == "packing"
    except (FileNotFoundError, json.JSONDecodeError):
        return False


def evaluate(case_dir: Path, record: RunRecord) -> tuple[RunRecord, dict[str, Any] | None]:
    """The indices of a finished run (or None), and the record with its final status."""
    if not record.ok or _is_packing(case_dir):
        return record, None
    from orchestrator.signals import case_signal_and_indices

    try:
        signal, ind = case_signal_and_indices(case_dir)
    except OutputError as exc:
        return replace(record, status="bad-output", reason=str(exc)), None
    indices = ind.to_json()
    indices["signal_preview"] = signal_preview(signal.time, signal.force)
    severe = [f for f in indices.get("flags", []) if f in SEVERE_FLAGS]
    if severe:
        details = "; ".join(indices.get("flag_details", {}).get(f, f) for f in severe)
        return replace(record, status="flagged", reason=f"indices not usable: {details}"), indices
    for key in ("velocity", "dominant_frequency"):
        value = indices.get(key)
        if value is None or not math.isfinite(value):
            flags = ", ".join(indices.get("flags", [])) or "none"
            status = "no-arrival" if "no_arrival" in indices.get("flags", []) else "bad-output"
            return replace(record, status=status, reason=f"{key} is not a number (flags: {flags})"), indices
    return record, indices
