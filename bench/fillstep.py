"""Benchmark: the fill time step. A packing is chaotic: any change of the fill step gives
another realisation of the same protocol, so the comparison is an ensemble one. Two `asdem
noise` studies of the same case on the same packing seeds, the "auto" fill step (15 % of
the Rayleigh time step) and another (``--fraction``, default 3 %), every seed running every
stage (the compression and the hold run at the fill step too), compared by
bench/ensemble.py's test: means within 2 SE and 3 %, the SD not inflated by more than 25 %,
over >= 8 seeds.

A finer step is how the study's literal protocol (1e-8 s everywhere, bench/protocol.py) is
shown ensemble-equivalent to asdem's auto fill step: a step at <= 3 % of the Rayleigh time
is converged, and 1e-8 s is finer still. A coarser one is a speed lever, judged the same way
(``--against-workdir`` compares it with a converged study already run, e.g. the 3 % one).

Run: python bench/fillstep.py [--case cases/demo.toml] [--seeds 8] [--first-seed 200001]
     [--fraction 0.03] [--set NAME=VALUE ...] [--baseline-workdir DIR]
     [--against-workdir DIR] [--workdir runs/fillstep]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _common import CASES, REPO, arg_parser, emit  # noqa: E402
from ensemble import compare, noise_study  # noqa: E402

from orchestrator import config as cfg  # noqa: E402
from orchestrator.config import load_case  # noqa: E402


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("--case", type=Path, default=CASES / "demo.toml")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--first-seed", type=int, default=200_001)
    ap.add_argument("--fraction", "--fine-fraction", type=float, default=0.03,
                    help="the other fill step, as a fraction of the Rayleigh time step (finer or coarser than auto)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
                    help="case override for both studies")
    ap.add_argument("--baseline-workdir", type=Path, default=None,
                    help="an auto-step study of the same case and seeds already run (reused)")
    ap.add_argument("--against-workdir", type=Path, default=None,
                    help="also compare the step with this finished study (its noise.json) of the same case and "
                         "seeds at another fill step (e.g. the 3 %% one)")
    ap.add_argument("--workdir", type=Path, default=REPO / "runs" / "fillstep")
    ap.add_argument("--jobs", type=int, default=None, help="concurrent cases (default: one per core)")
    args = ap.parse_args()
    base_case = load_case(args.case, args.sets)
    rayleigh = cfg.critical_time_step(base_case)
    # the 3 % study keeps its old store name ("fine"), so that its runs are found again
    label = "fine" if args.fraction == 0.03 else f"fraction-{args.fraction:g}"
    steps = {"auto": cfg.fill_time_step(base_case), label: float(f"{args.fraction * rayleigh:.2g}")}
    auto = noise_study(args.case, args.seeds, args.first_seed, args.sets,
                       args.baseline_workdir or args.workdir / "auto", args.jobs)
    other = noise_study(args.case, args.seeds, args.first_seed,
                        [*args.sets, f"protocol.fill_time_step={steps[label]!r}"], args.workdir / label, args.jobs)
    out = {"benchmark": "fillstep", "case": str(args.case), "seeds": args.seeds, "first_seed": args.first_seed,
           "set": args.sets, "rayleigh_time_step": rayleigh, "fill_time_step": steps,
           "fill_step_fraction_of_rayleigh": {k: v / rayleigh for k, v in steps.items()},
           **compare(auto, other)}
    if args.against_workdir:
        # read back as it was run (its own fill step), not re-planned
        against = json.loads((args.against_workdir / "noise.json").read_text())
        if against["seeds"] != other["seeds"]:
            ap.error(f"--against-workdir {args.against_workdir}: seeds {against['seeds']} are not {other['seeds']}")
        out["against"] = {"workdir": str(args.against_workdir), **compare(against, other)}
    emit(out)


if __name__ == "__main__":
    main()
