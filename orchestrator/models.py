"""Typed values passed between stages (frozen dataclasses, JSON-ready)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

#: The calibration pipeline's stages, in order.
STAGES = ("noise", "screening", "steepest_ascent", "surface", "optimize", "verify", "refine")


@dataclass(frozen=True)
class StageResult:
    """One LIGGGHTS invocation (one deck) of a case."""

    deck: str
    argv: list[str]
    returncode: int | None
    wall_time: float
    error_line: str | None
    timed_out: bool = False


@dataclass(frozen=True)
class RunRecord:
    """What happened when a case ran: the stages, the outcome, and the packing report
    (atoms, soil height m, compression ratio reached, plate force N and stress Pa)."""

    case_id: str
    status: str
    reason: str
    wall_time: float
    returncode: int | None = None
    error_line: str | None = None
    log_tail: str = ""
    stages: list[StageResult] = field(default_factory=list)
    packing: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "RunRecord":
        data = dict(data)
        data["stages"] = [StageResult(**s) for s in data.get("stages", [])]
        return cls(**data)
