"""Benchmark: the same decks run by `asdem run` vs bare `liggghts -in`, side by side.

`asdem run` validates, renders, runs the three decks (packing, reference, excited) one
after another, parses the logs and computes the indices; the bare runs are the same three
decks by hand. Runs alternate (bare, asdem, bare, asdem, ...). Target: ratio <= 1.03.

Run: python bench/overhead.py [--case cases/demo.toml] [--repeats 3]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from _common import CASES, arg_parser, emit, summary, timed

from orchestrator.casedir import write_case_dir
from orchestrator.config import load_case
from orchestrator.render import render_case

# early stop runs the wave decks side by side, which bare liggghts -in would not do
SETTINGS = ["protocol.early_stop=false"]


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("--case", type=Path, default=CASES / "demo.toml")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="asdem-overhead-"))
    deck = render_case(load_case(args.case, SETTINGS))
    bare_dir = write_case_dir(deck, work / "bare")
    sets = [a for s in SETTINGS for a in ("--set", s)]
    bare, asdem = [], []
    for _ in range(args.repeats):
        t = 0.0
        for stage in deck.stages:
            t += timed(["liggghts", "-in", stage, "-log", f"log.{stage}"], cwd=bare_dir)
        bare.append(t)
        asdem.append(timed([sys.executable, "-m", "orchestrator.cli", "run", str(args.case), *sets,
                            "--workdir", str(work / "asdem")]))
    b, a = summary(bare), summary(asdem)
    emit({"benchmark": "overhead", "case": str(args.case), "bare_liggghts_s": b, "asdem_run_s": a,
          "ratio_median": a["median"] / b["median"], "target": "<= 1.03"})


if __name__ == "__main__":
    main()
