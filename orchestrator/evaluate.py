"""From a finished case directory to its result: the receiver signal, the indices, the status.

The one stage that composes ``casedir`` (reading ``case.json`` and the records),
``signals`` (parsing, the receiver signal) and ``indices`` (the acoustic indices). Every
executor (the local pool, a Slurm task's outcome, the test fake) and ``asdem indices``
read a case through here, whoever ran LIGGGHTS. A run that finished but whose record
cannot give the indices gets its own status (``bad-output``, ``no-arrival``) and reason.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from orchestrator import casedir
from orchestrator.errors import OutputError
from orchestrator.indices import Indices, IndexSettings, compute_indices
from orchestrator.models import RunRecord
from orchestrator.signals import ReceiverSignal, receiver_signal

#: Flags that make a result unusable for the analysis (status "flagged"; the indices are
#: still stored and reported). Softer flags (pickers_disagree, low_snr, ...) only warn.
SEVERE_FLAGS = ("implausible_velocity", "frequency_at_search_edge")

#: samples of the received signal kept in the store, so reports need no case directory
PREVIEW_POINTS = 800


def read_case_signal(case_dir: str | Path, settings: dict[str, Any] | None = None
                     ) -> tuple[ReceiverSignal, dict[str, Any], dict[str, Any]]:
    """Read a finished case directory: ``(signal, wave_meta, index_settings)``.

    ``wave_meta`` is the ``"wave"`` object of ``case.json`` (``dt``, ``path_length``,
    ``frequency``, ...); ``index_settings`` is its ``"indices"`` object ({} if absent), or
    ``settings`` when given: another reading of the same records, whose ``baseline`` then
    sets how the signal is read too.
    ``recv_reference.txt`` is optional: without it the raw excited force is used (and
    :func:`orchestrator.indices.compute_indices` flags ``no_reference``).
    """
    case_dir = Path(case_dir)
    case = casedir.read_case_json(case_dir)
    wave = case.get("wave")
    if not isinstance(wave, dict):
        raise OutputError('no "wave" object', path=case_dir / casedir.CASE_JSON)
    if settings is None:
        settings = case.get("indices") or {}
        if not isinstance(settings, dict):
            raise OutputError('"indices" is not an object', path=case_dir / casedir.CASE_JSON)
    excited, reference = casedir.read_records(case_dir)
    dt = wave.get("dt")
    sig = receiver_signal(excited, reference, dt=float(dt) if dt is not None else None,
                          baseline=str(settings.get("baseline", "mean")))
    return sig, dict(wave), dict(settings)


def case_indices(case_dir: str | Path, picker: str | None = None) -> Indices:
    """Indices of a finished case directory, without rerunning LIGGGHTS.

    Reads ``case.json`` and the receiver records (see :func:`read_case_signal`), applies
    the case file's ``"indices"`` settings (``picker`` overrides the case file's picker
    when given) and returns :func:`orchestrator.indices.compute_indices`.

    Raises:
        OutputError: missing/unreadable case file or records, or a ``"wave"`` object
            without a positive ``path_length`` and ``frequency``.
        ConfigError: invalid index settings or picker name.
    """
    return case_signal_and_indices(case_dir, picker)[1]


def case_signal_and_indices(case_dir: str | Path, picker: str | None = None,
                            settings: dict[str, Any] | None = None) -> tuple[ReceiverSignal, Indices]:
    """Like :func:`case_indices`, also returning the signal (for plots); ``settings``: index
    settings to read the records with instead of the case's own (see :func:`read_case_signal`)."""
    sig, wave, settings = read_case_signal(case_dir, settings)
    where = Path(case_dir) / casedir.CASE_JSON
    values = {}
    for key in ("path_length", "frequency"):
        try:
            values[key] = float(wave[key])
        except (KeyError, TypeError, ValueError):
            raise OutputError(f'"wave" has no numeric {key!r}', path=where) from None
        if not values[key] > 0:
            raise OutputError(f'"wave".{key} must be > 0', path=where)
    opts = IndexSettings.from_mapping(settings, picker=picker)
    return sig, compute_indices(sig, values["path_length"], values["frequency"], opts)


def signal_preview(time, force) -> dict[str, list[float]]:
    """Every k-th sample of the received signal (time s, force N), at most PREVIEW_POINTS."""
    step = max(1, math.ceil(len(time) / PREVIEW_POINTS))
    return {"time": [float(f"{t:.6g}") for t in time[::step]],
            "force": [float(f"{f:.6g}") for f in force[::step]], "units": {"time": "s", "force": "N"}}


def evaluate(case_dir: Path, record: RunRecord, settings: dict[str, Any] | None = None
             ) -> tuple[RunRecord, dict[str, Any] | None]:
    """The indices of a finished run (or None), and the record with its final status;
    ``settings``: index settings to read it with instead of the case's own."""
    if not record.ok or casedir.is_packing(case_dir):
        return record, None
    try:
        signal, ind = case_signal_and_indices(case_dir, settings=settings)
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
