"""Shared fills judged as an ensemble: one design point over packing seeds, each seed's fill
shared (made once with the base case's soil and compressed by the point's own soil: the
demo calibration's common random numbers, ``reuse_packings = "fill"``, ``packing_soil =
[]``) vs a fill of its own (``reuse_packings = "none"``).

    python bench/sharing.py [CAMPAIGN] [--point NAME=VALUE ...] [--seeds 16]
        [--first-seed 400001] [--workdir runs/sharing] [--packing-soil FIELD ...]

A shared fill is another realisation of the point's soil (settled with the base soil's
friction, restitution and density), so it cannot be judged run by run: it passes
bench/ensemble.py's test when, over >= 8 seeds, each index's mean is within 2 SE and 3 %
of the own fills' and its SD within 1.25x. The default point is the design's corner
farthest from the base soil in every field that settles a fill (the worst case for a fill
made with the base soil). Both variants run through the campaign's own planner and
executor (a store per variant in WORKDIR; finished seeds are reused). JSON on stdout.

``--packing-soil FIELD`` (repeatable) makes the shared fills with the point's own FIELD
(the campaign's ``packing_soil``; "none" for the empty list): which settling field makes
the shared fill's offset, and what sharing across the others costs.
"""

from __future__ import annotations

import hashlib
import json
import sys
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _common import CASES, REPO, arg_parser, emit  # noqa: E402
from ensemble import compare  # noqa: E402
from recovery import campaign_copy  # noqa: E402
from rich.console import Console  # noqa: E402

from orchestrator import calibrate as pipeline  # noqa: E402
from orchestrator.campaign import load_campaign, point_cases  # noqa: E402
from orchestrator.noise import summarize  # noqa: E402
from orchestrator.store import Store  # noqa: E402

INDICES = ("velocity", "dominant_frequency", "plate_stress")
#: the corner: these soil fields settle the fill; each at the end farther from the base soil
SETTLING = ("soil.density", "soil.restitution", "soil.friction", "soil.rolling_friction")
STAGE = "sharing"


def far_corner(loaded) -> dict[str, float]:
    """Every factor at its mid level, but the settling ones at the level farther from the
    base case's value."""
    point = {}
    for f in loaded.campaign.factors:
        section, name = f.name.split(".", 1)
        base = getattr(getattr(loaded.base_case, section), name)
        point[f.name] = (f.high if abs(f.high - base) >= abs(f.low - base) else f.low) \
            if f.name in SETTLING else 0.5 * (f.low + f.high)
    return point


def variant(campaign: Path, workdir: Path, level: str, packing_soil: list[str] | None = None) -> Path:
    """The campaign at ``reuse_packings = level`` (and ``packing_soil`` when given), in a
    file and store named after them."""
    fields = "-".join(sorted(packing_soil)) if packing_soil is not None else ""
    if len(fields) > 40:  # a campaign name has at most 64 characters
        fields = f"{len(packing_soil)}-fields-{hashlib.sha256(fields.encode()).hexdigest()[:8]}"
    name = f"sharing-{level}" + (f"-{fields or 'none'}" if packing_soil is not None else "")
    updates = {"name": name, "reuse_packings": level} | ({"packing_soil": packing_soil} if packing_soil is not None else {})
    return campaign_copy(campaign, workdir / f"{name}.toml", updates,
                         drop=("packing_soil",) if level == "none" else ())

def study(campaign: Path, point: dict[str, float], seeds: list[int]) -> dict:
    """The point at every seed through the campaign's planner and executor, as an `asdem
    noise`-like result (runs with their values, a summary per index)."""
    loaded = load_campaign(campaign)
    planned = point_cases(loaded, STAGE, [point], seeds=seeds)
    with Store(loaded.store_path) as store:
        pipeline.run_stage_cases(loaded, store, STAGE, planned, pipeline.RunOptions(live_progress=False),
                                 Console(stderr=True))
        table = store.results_table(STAGE)
    runs = [{"seed": int(r.seed), "status": r.status,
             "values": {k: (None if getattr(r, k) != getattr(r, k) else float(getattr(r, k))) for k in INDICES}}
            for r in table.itertuples()]
    ok = [r for r in runs if r["status"] == "ok"]
    return {"campaign": str(campaign), "seeds": seeds, "runs": runs,
            "summary": {k: summarize([r["values"][k] if r["values"][k] is not None else float("nan") for r in ok])
                        for k in INDICES}}


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("campaign", type=Path, nargs="?", default=CASES / "demo-calibration.toml")
    ap.add_argument("--point", action="append", default=[], metavar="NAME=VALUE",
                    help="a factor's value at the point (others: the far corner's)")
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--first-seed", type=int, default=400_001)
    ap.add_argument("--workdir", type=Path, default=REPO / "runs" / "sharing")
    ap.add_argument("--packing-soil", action="append", default=None, metavar="FIELD",
                    help="a soil field the shared fills take from the point (repeatable; 'none': no field; "
                         "default: the campaign's packing_soil)")
    args = ap.parse_args()
    args.workdir.mkdir(parents=True, exist_ok=True)
    packing_soil = None if args.packing_soil is None else [f for f in args.packing_soil if f != "none"]
    shared_campaign = variant(args.campaign, args.workdir, tomllib.loads(args.campaign.read_text())
                              .get("reuse_packings", "fill") or "fill", packing_soil)
    point = far_corner(load_campaign(shared_campaign))
    for item in args.point:
        name, _, value = item.partition("=")
        if name not in point:
            ap.error(f"--point {item}: {name!r} is not a factor of the campaign ({', '.join(point)})")
        point[name] = float(json.loads(value))
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    own = study(variant(args.campaign, args.workdir, "none"), point, seeds)
    shared = study(shared_campaign, point, seeds)
    emit({"benchmark": "sharing", "point": point, "seeds": seeds,
          "packing_soil": load_campaign(shared_campaign).campaign.packing_soil,
          "own": own["summary"], "shared": shared["summary"], **compare(own, shared, list(INDICES)),
          "runs": {"own": own["runs"], "shared": shared["runs"]}})


if __name__ == "__main__":
    main()
