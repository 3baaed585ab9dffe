"""Benchmark analysis: the literal protocol's cost over the whole design, by phase.

    python bench/literalcost.py WORKDIR [--fresh-wall SECONDS]

WORKDIR is a kept `bench/protocol.py` working directory that ran ``literal`` and ``fresh``
in one sitting (``WORKDIR/literal`` and ``WORKDIR/fresh``, each a campaign store and its
case directories). Nothing is run: this reads the LIGGGHTS logs.

Why. bench/protocol.py times only a few literal cases in full (40-50 min each here), and
their cost depends on the soil: the stroke to the plate stress, and the cost of a step.
asdem's own run of the design (``fresh``: a packing per case, auto steps) has every case,
with the same soil and seed. Each LIGGGHTS ``run`` logs its loop time and steps, so each
case's cost splits into phases (fill, stroke to the stress, hold, the two waves) with
their steps and seconds per step. The literal deck runs each phase at 1e-8 s:

- fill, hold and waves: the literal deck's own steps, the same for every case;
- the stroke: the fresh run's plate travel at 1e-8 s (both check the plate per ~27.5 um
  and stop at the same stress; the fresh run is another realisation, so the stroke is an
  estimate for the literal case, not its value).

Two estimates of the design's literal cost, each with the ratio to the fresh
configuration's wall time (the protocol JSON's ``wall_s.fresh``, or ``--fresh-wall``):

- ``scaled``: a literal step costs ``k`` times a fresh step of the same case and phase
  (fewer neighbour rebuilds at a smaller step, the pool's contention on the fresh runs),
  ``k`` per phase from the literal cases that ran in full; each design case's cost is
  the sum over phases of k * (fresh seconds per step) * (literal steps). Checked by
  leaving one literal case out: calibrated on the others, how far off is it?
- ``stroke``: the literal cases' own fill, hold and wave seconds (their mean), plus the
  design's mean stroke (its fresh runs' plate checks) at the literal cases' mean seconds
  per check. It corrects the two-case mean for the stroke only, the one phase whose
  steps depend on the soil, and keeps the measured literal costs of a step.
"""

from __future__ import annotations

import json
import re
import sqlite3
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import arg_parser, emit  # noqa: E402

LOOP = re.compile(r"^Loop time of (\S+) on \d+ procs for (\d+) steps", re.M)
RUN = re.compile(r"^run\s+(\d+)", re.M)
TIMESTEP = re.compile(r"^timestep\s+(\S+)", re.M)
PHASES = ("fill", "stroke", "hold", "wave")


def loops(log: Path) -> list[tuple[float, int]]:
    """Every ``run``'s (seconds, steps) in a LIGGGHTS log, in order."""
    return [(float(t), int(n)) for t, n in LOOP.findall(log.read_text(errors="replace"))]


def case_phases(case_dir: Path) -> dict:
    """One case's phases: steps and seconds, from its packing and wave logs. The packing
    deck runs its fill as one ``run``, then plate chunks (approach and compression) of one
    size, then the hold; a deck built otherwise (a settled fill's chunks) is refused."""
    deck = (case_dir / "in.packing").read_text()
    runs = [int(n) for n in RUN.findall(deck)]
    if len(runs) < 4:
        raise SystemExit(f"{case_dir}/in.packing: expected fill, approach, compression and hold runs, "
                         f"found {len(runs)}")
    fill_steps, chunk, hold_steps = runs[0], runs[1], runs[-1]
    if runs[2] != chunk:
        raise SystemExit(f"{case_dir}/in.packing: approach and compression chunks differ ({chunk}, {runs[2]})")
    packing = [lp for lp in loops(case_dir / "log.packing") if lp[1] > 0]
    if not packing or packing[0][1] != fill_steps or packing[-1][1] != hold_steps:
        raise SystemExit(f"{case_dir}/log.packing: not a finished fixed fill, stroke and hold")
    stroke = packing[1:-1]
    if any(n != chunk for _, n in stroke):
        raise SystemExit(f"{case_dir}/log.packing: a plate chunk of other than {chunk} steps")
    wave = [lp for name in ("reference", "excited") for lp in loops(case_dir / f"log.wave_{name}")]
    dt = float(TIMESTEP.search(deck).group(1))
    return {
        "dt": dt,
        "fill": {"s": packing[0][0], "steps": fill_steps},
        "stroke": {"s": sum(t for t, _ in stroke), "steps": chunk * len(stroke), "checks": len(stroke)},
        "hold": {"s": packing[-1][0], "steps": hold_steps},
        "wave": {"s": sum(t for t, _ in wave), "steps": sum(n for _, n in wave)},
    }


def design_cases(config_dir: Path) -> dict[tuple[int, int], Path]:
    """(run, replicate) -> case directory of a protocol configuration's screening."""
    store = config_dir / "campaign.sqlite"
    if not store.is_file():
        raise SystemExit(f"{store}: no such campaign store (WORKDIR must be a kept bench/protocol.py "
                         f"working directory that ran literal and fresh)")
    with sqlite3.connect(store) as db:
        rows = db.execute("SELECT run, replicate, case_id FROM design_points WHERE stage = 'screening'").fetchall()
    runs = next(config_dir.glob("*.runs"))
    return {(r, rep): runs / "cases" / cid for r, rep, cid in rows if (runs / "cases" / cid / "log.packing").exists()}


def literal_steps(fresh: dict, literal: dict) -> dict[str, float]:
    """The steps a literal deck takes in each phase for a case whose fresh run is ``fresh``:
    its own fixed steps, but the stroke's plate travel from the fresh run."""
    return {"fill": literal["fill"]["steps"], "hold": literal["hold"]["steps"], "wave": literal["wave"]["steps"],
            "stroke": fresh["stroke"]["steps"] * fresh["dt"] / literal["dt"]}


def per_step(phase: dict) -> float:
    return phase["s"] / phase["steps"]


def total_s(case: dict) -> float:
    """A case's seconds over every phase."""
    return sum(case[p]["s"] for p in PHASES)


def factors(pairs: list[tuple[dict, dict]]) -> dict[str, float]:
    """k per phase: literal seconds over the fresh seconds per step times the literal
    steps, pooled over the (fresh, literal) pairs."""
    out = {}
    for p in PHASES:
        measured = sum(lit[p]["s"] for _, lit in pairs)
        modelled = sum(per_step(fr[p]) * literal_steps(fr, lit)[p] for fr, lit in pairs)
        out[p] = measured / modelled
    return out


def predict(fresh: dict, literal_deck: dict, k: dict[str, float]) -> dict[str, float]:
    steps = literal_steps(fresh, literal_deck)
    return {p: k[p] * per_step(fresh[p]) * steps[p] for p in PHASES}


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("workdir", type=Path)
    ap.add_argument("--protocol-json", type=Path, default=None,
                    help="the protocol run's JSON, for the fresh configuration's wall time")
    ap.add_argument("--fresh-wall", type=float, default=None, help="s; the fresh configuration's wall time")
    args = ap.parse_args()
    fresh_dirs, literal_dirs = design_cases(args.workdir / "fresh"), design_cases(args.workdir / "literal")
    if not literal_dirs or not fresh_dirs:
        raise SystemExit(f"{args.workdir}: needs both literal/ and fresh/ with finished cases")
    missing = sorted(set(literal_dirs) - set(fresh_dirs))
    if missing:
        raise SystemExit(f"{args.workdir}: literal cases {missing} have no fresh run")
    fresh = {key: case_phases(d) for key, d in fresh_dirs.items()}
    literal = {key: case_phases(d) for key, d in literal_dirs.items()}
    deck = next(iter(literal.values()))  # the literal steps are the same for every case
    for key, lit in literal.items():
        if any(lit[p]["steps"] != deck[p]["steps"] for p in ("fill", "hold", "wave")):
            raise SystemExit(f"literal case {key}: other fill, hold or wave steps than {sorted(literal)[0]}")

    k_all = factors([(fresh[key], literal[key]) for key in literal])
    checks = []
    for left in literal:  # leave one out: calibrate on the others, predict it
        others = [(fresh[key], literal[key]) for key in literal if key != left]
        if not others:
            continue
        predicted = sum(predict(fresh[left], deck, factors(others)).values())
        measured = total_s(literal[left])
        checks.append({"case": list(left), "predicted_s": predicted, "measured_s": measured,
                       "error": predicted / measured - 1})
    for key, lit in literal.items():  # each literal case's own k, to show how far they agree
        lit["k"] = factors([(fresh[key], lit)])

    cases = []
    for key in sorted(fresh):
        pred = predict(fresh[key], deck, k_all)
        cases.append({"run": key[0], "replicate": key[1], "fresh_s": total_s(fresh[key]),
                      "stroke_checks": fresh[key]["stroke"]["checks"], "predicted_s": pred,
                      "predicted_total_s": sum(pred.values()),
                      "measured_total_s": total_s(literal[key]) if key in literal else None})
    # the stroke-corrected mean: measured literal costs, the design's mean stroke
    fixed_s = statistics.fmean(sum(lit[p]["s"] for p in ("fill", "hold", "wave")) for lit in literal.values())
    per_check = (sum(lit["stroke"]["s"] for lit in literal.values())
                 / sum(lit["stroke"]["checks"] for lit in literal.values()))
    design_checks = statistics.fmean(fr["stroke"]["checks"] for fr in fresh.values())
    stroke_case_s = fixed_s + design_checks * per_check
    totals = [c["predicted_total_s"] for c in cases]
    design_s = sum(totals)
    fresh_wall = args.fresh_wall
    if fresh_wall is None and args.protocol_json:
        fresh_wall = json.loads(args.protocol_json.read_text())["wall_s"]["fresh"]
    measured = [total_s(lit) for lit in literal.values()]
    ratio = (lambda s: s / fresh_wall if fresh_wall else None)
    emit({"benchmark": "literalcost", "workdir": str(args.workdir), "design_runs": len(cases),
          "fresh_wall_s": fresh_wall,
          "literal_cases": {f"{k[0]}/{k[1]}": {"measured_s": total_s(literal[k]),
                                               "phases_s": {p: literal[k][p]["s"] for p in PHASES},
                                               # the same deck's cost per step in each phase:
                                               # its ratio between cases shows the machine's drift
                                               "s_per_step": {p: per_step(literal[k][p]) for p in PHASES},
                                               "stroke_checks": literal[k]["stroke"]["checks"],
                                               "fresh_stroke_checks": fresh[k]["stroke"]["checks"],
                                               "k": literal[k]["k"]} for k in sorted(literal)},
          "measured_mean": {"case_s": statistics.fmean(measured),
                            "speedup_vs_literal": ratio(statistics.fmean(measured) * len(cases))},
          "scaled": {"k": k_all, "leave_one_out": checks,
                     "case_s": {"mean": statistics.fmean(totals), "min": min(totals), "max": max(totals),
                                "sd": statistics.stdev(totals) if len(totals) > 1 else None},
                     "design_s": design_s, "speedup_vs_literal": ratio(design_s)},
          "stroke": {"fill_hold_wave_s": fixed_s, "s_per_check": per_check,
                     "design_checks": {"mean": design_checks,
                                       "min": min(c["stroke_checks"] for c in cases),
                                       "max": max(c["stroke_checks"] for c in cases)},
                     "literal_checks_mean": statistics.fmean(lit["stroke"]["checks"] for lit in literal.values()),
                     "case_s": stroke_case_s, "design_s": stroke_case_s * len(cases),
                     "speedup_vs_literal": ratio(stroke_case_s * len(cases))},
          "cases": cases})


if __name__ == "__main__":
    main()
