"""The calibration's verdict from the stage results (pure): which responses of an
optimum failed, and the answer of a whole run (the all-targets optimum of the last
refinement round, or of the first verification when no round ran)."""

from __future__ import annotations

from typing import Any


def failed_verdicts(table: list[dict[str, Any]], label: str) -> list[str]:
    """The responses of optimum ``label`` whose verdict is not a pass (pure)."""
    return [row["response"] for row in table if row["optimum"] == label and row.get("verdict") not in (None, "pass")]


def final_verdict(out: dict[str, Any]) -> dict[str, Any]:
    """The calibration's answer (pure): the all-targets optimum of the last round, its
    verification rows and whether every response passed."""
    if out.get("rounds"):
        last = out["rounds"][-1]
        label, optimum, verify = last["label"], last["optimum"], last["verify"]
    else:
        label, optimum, verify = "all", out["optimize"]["optima"]["all"], out["verify"]
    rows = [row for row in verify["table"] if row["optimum"] == label]
    return {"round": len(out.get("rounds") or []), "label": label, "parameters": optimum["optimum"]["natural"],
            # the factors the screening fixed, at the values every run used
            "fixed": dict((out.get("screening") or {}).get("fixed") or {}),
            "rows": rows, "passed": bool(rows) and all(row.get("verdict") == "pass" for row in rows)}
