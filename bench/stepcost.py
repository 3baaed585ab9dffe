"""What one time step costs, and whether a LIGGGHTS setting that keeps the physics makes it
cheaper: a finished case's compressed packing stepped N steps at its fill step under each
setting, the settings in turn, round after round, side by side in one sitting.

    python bench/stepcost.py CASE_DIR [--steps 1470] [--rounds 2] [--np N] [--workdir DIR]

CASE_DIR is a finished case directory (`asdem run CASE --workdir CASE_DIR`, or one of an
`asdem noise` study's cases): its reference wave deck up to the wave (restart, materials,
meshes, walls, integrator) is the shipped setting; the packing deck gives the time step. One
untimed run of it comes first (the first start reads the restart cold). Each
other setting changes one thing that leaves every contact force the same:

- skin/2: the neighbour skin halved (fewer pairs listed, more list builds);
- no-sort: no spatial sort of the atoms (LIGGGHTS sorts them every 1000 steps);
- check-5: the neighbour lists checked for a rebuild every 5 steps, not every step;
- plain-meshes: the plate, exciter and receiver without their force-summing stress module;
- split-x: the ranks split along x (the thickness), not as LIGGGHTS chooses (y);
- bind-none: MPI ranks not bound to cores.

The last two need 2 ranks or more. A setting with a rounding-level effect still changes the
realisation over a long fill (another summation order), so one that pays would then need the
ensemble test on the fill (docs/noise.md). Nothing else should run on the machine: the load
average before and after is printed with the times. JSON on stdout: each setting's LIGGGHTS
loop times, their median, the median's ratio to the shipped setting's, and where the time
went (pair, neighbour lists, communication, the rest: fixes such as the mesh walls).
"""

from __future__ import annotations

import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import arg_parser, emit  # noqa: E402
from ensemble import ranks_of  # noqa: E402
from literalcost import LOOP, TIMESTEP  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from orchestrator import launch  # noqa: E402
from orchestrator.casedir import MESH_DIR, read_case_json  # noqa: E402
from orchestrator.deckcheck import deck_problems  # noqa: E402
from orchestrator.errors import OutputError  # noqa: E402
from orchestrator.render import PACKING_DECK, WAVE_DECKS  # noqa: E402

#: where the reference wave deck's set-up ends: the first run, of 0 steps
SETUP_END = re.compile(r"^run\s+0[ \t]*$", re.M)
RESTART = re.compile(r"^read_restart\s+(\S+)[ \t]*$", re.M)
SKIN = re.compile(r"^(neighbor\s+)(\S+)(\s+bin)[ \t]*$", re.M)
THERMO_STYLE = re.compile(r"^thermo_style\s.*$", re.M)
THERMO_EVERY = re.compile(r"^thermo\s+\d+[ \t]*$", re.M)
STRESS_MESH = re.compile(r"^(fix\s+(?:plate|exciter|receiver)\s+all\s+)mesh/surface/stress(\s)", re.M)
GRID = re.compile(r"^\s*(\d+ by \d+ by \d+) MPI processor grid", re.M)
BREAKDOWN = re.compile(r"^(Pair|Neigh|Comm|Outpt|Other)\s+time \(%\) = (\S+)", re.M)


def sub_once(deck: str, pattern: re.Pattern, repl, count: int = 1) -> str:
    """``deck`` with ``pattern`` replaced; it must match exactly ``count`` times (a deck the
    bench does not know is refused, not timed under a setting it did not get)."""
    new, n = pattern.subn(repl, deck)
    if n != count:
        raise SystemExit(f"the deck has {n} lines matching {pattern.pattern!r}, {count} expected: "
                         "not a deck this bench knows")
    return new


def halve_skin(deck: str) -> str:
    """The deck with its neighbour skin halved (pure)."""
    return sub_once(deck, SKIN, lambda m: f"{m.group(1)}{float(m.group(2)) / 2:g}{m.group(3)}")


#: name -> (what it changes, the deck edit); a setting's launcher flags are in LAUNCHER
SETTINGS = {
    "shipped": ("the case's own deck", lambda d: d),
    "skin/2": ("the neighbour skin halved", halve_skin),
    "no-sort": ("no spatial sort of the atoms",
                lambda d: sub_once(d, re.compile(r"^atom_modify\s+map array[ \t]*$", re.M),
                                   "atom_modify     map array sort 0 0.0")),
    "check-5": ("neighbour lists checked every 5 steps",
                lambda d: sub_once(d, re.compile(r"^neigh_modify\s+delay 0[ \t]*$", re.M),
                                   "neigh_modify    delay 0 every 5 check yes")),
    "plain-meshes": ("plate, exciter and receiver without the stress module",
                     lambda d: sub_once(d, STRESS_MESH, r"\1mesh/surface\2", count=3)),
    "split-x": ("ranks split along x",
                lambda d: sub_once(d, re.compile(r"^processors\s+\* \* 1[ \t]*$", re.M), "processors      * 1 1")),
    "bind-none": ("MPI ranks not bound to cores", lambda d: d),
}
LAUNCHER = {"bind-none": ["--bind-to", "none"]}
#: a timed run's limit (s): 1,470 steps of the study's bench take ~12 s
RUN_TIMEOUT = 3600
#: settings that mean something only on several ranks
MULTI_RANK = ("split-x", "bind-none")


def stepping_deck(reference_deck: str, time_step: str, steps: int) -> str:
    """The reference wave deck's set-up (restart, materials, meshes, walls, integrator),
    stepped ``steps`` steps of ``time_step`` with a thermo line at both ends (pure)."""
    match = SETUP_END.search(reference_deck)
    if match is None:
        raise SystemExit("the reference wave deck has no `run 0` ending its set-up: not a deck this bench knows")
    setup = reference_deck[:match.start()]
    setup = sub_once(setup, re.compile(r"^timestep\s+\S+[ \t]*$", re.M), f"timestep        {time_step}")
    # the same cheap thermo for every setting (the deck's own names the stress modules' forces)
    setup = sub_once(setup, THERMO_STYLE, "thermo_style    custom step atoms ke cpu")
    setup = sub_once(setup, THERMO_EVERY, f"thermo          {steps}")
    # a case directory may be someone else's: a deck that can run a program is refused, as
    # asdem refuses one it renders (the settings then change only known lines to fixed text)
    if problems := deck_problems(WAVE_DECKS["reference"], setup):
        raise SystemExit("refusing a deck that can run programs on this machine:\n  " + "\n  ".join(problems))
    return f"{setup}run             {steps}\n"


def setting_decks(deck: str, ranks: int) -> dict[str, str]:
    """Every setting's deck (pure); the multi-rank ones only on several ranks."""
    return {name: edit(deck) for name, (_, edit) in SETTINGS.items() if ranks > 1 or name not in MULTI_RANK}


def breakdown(log_text: str) -> dict[str, float]:
    """Where a run's loop time went, in seconds, from a LIGGGHTS log (pure)."""
    return {name.lower(): float(seconds) for name, seconds in BREAKDOWN.findall(log_text)}


def argv_for(name: str, deck: str, log: str, ranks: int) -> list[str]:
    argv = launch.build_argv(deck, log, ranks=ranks)
    if ranks > 1 and name in LAUNCHER:
        at = len(launch.mpirun_command())
        argv[at:at] = LAUNCHER[name]
    return argv


def time_setting(work: Path, name: str, deck: str, ranks: int, index: int) -> dict:
    """One run of one setting's deck in ``work``; its loop time and breakdown from its log."""
    stem = f"{name.replace('/', '-')}.{index if index >= 0 else 'warm-up'}"
    (work / f"in.{stem}").write_text(deck)
    try:
        done = subprocess.run(argv_for(name, f"in.{stem}", f"log.{stem}", ranks), cwd=work, capture_output=True,
                              text=True, env=launch.run_environment(), stdin=subprocess.DEVNULL, timeout=RUN_TIMEOUT)
    except subprocess.TimeoutExpired:
        raise SystemExit(f"setting {name!r} ran past {RUN_TIMEOUT} s in {work}: stopped") from None
    log = work / f"log.{stem}"
    text = log.read_text(errors="replace") if log.exists() else ""
    error = launch.first_error_line(done.stdout + text)
    timed = LOOP.findall(text)  # every run's (seconds, steps): the last is the timed one
    if done.returncode != 0 or error or not timed:
        raise SystemExit(f"setting {name!r} failed in {work} (exit {done.returncode}): "
                         f"{error or launch.log_tail(done.stdout + done.stderr)}")
    seconds, steps = float(timed[-1][0]), int(timed[-1][1])
    grid = GRID.search(text)
    return {"loop_s": seconds, "steps": steps, "grid": grid.group(1) if grid else None, **breakdown(text)}


def case_inputs(case_dir: Path, ranks: int | None) -> tuple[str, str, int, str]:
    """The reference wave deck, the fill's time step, the ranks and the restart file of a
    finished case directory, or a refusal naming what is missing."""
    reference, packing = case_dir / WAVE_DECKS["reference"], case_dir / PACKING_DECK
    for path in (reference, packing, case_dir / MESH_DIR):
        if not path.exists():
            raise SystemExit(f"{case_dir} is not a finished case directory: no {path.name}")
    deck = reference.read_text()
    restart = RESTART.search(deck)
    if restart is not None and Path(restart.group(1)).name != restart.group(1):
        raise SystemExit(f"{reference}: read_restart {restart.group(1)!r} is not a file of the case directory")
    if restart is None or not (case_dir / restart.group(1)).is_file():
        raise SystemExit(f"{case_dir}: no compressed packing to step from "
                         f"({restart.group(1) if restart else 'no read_restart in its wave deck'})")
    step = TIMESTEP.search(packing.read_text())
    if step is None:
        raise SystemExit(f"{packing}: no timestep line")
    if ranks is None:
        try:
            ranks = ranks_of(read_case_json(case_dir), case_dir / "case.json")
        except OutputError as exc:
            raise SystemExit(str(exc)) from None
    return deck, step.group(1), ranks, restart.group(1)


def time_settings(work: Path, decks: dict[str, str], ranks: int, rounds: int, steps: int) -> dict:
    """Every setting run ``rounds`` times in turn in ``work`` (which holds the restart and
    the meshes), after one untimed run: their loop times, medians and parts."""
    # one untimed run first: the first LIGGGHTS start of a sitting reads the restart cold
    time_setting(work, "shipped", decks["shipped"], ranks, -1)
    runs: dict[str, list[dict]] = {name: [] for name in decks}
    for index in range(rounds):
        for name, text in decks.items():
            runs[name].append(time_setting(work, name, text, ranks, index))
            print(f"round {index + 1}/{rounds} {name}: {runs[name][-1]['loop_s']:.2f} s", file=sys.stderr)
    shipped = statistics.median(r["loop_s"] for r in runs["shipped"])
    settings = {}
    for name, rs in runs.items():
        median = statistics.median(r["loop_s"] for r in rs)
        parts = {k: statistics.median(r[k] for r in rs) for k in ("pair", "neigh", "comm", "other") if k in rs[0]}
        settings[name] = {"what": SETTINGS[name][0], "grid": rs[0]["grid"], "loop_s": [r["loop_s"] for r in rs],
                          "median_s": median, "ms_per_step": 1e3 * median / steps,
                          "ratio_to_shipped": median / shipped, "median_parts_s": parts}
    return settings


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("case_dir", type=Path, help="a finished case directory")
    ap.add_argument("--steps", type=int, default=1470, help="steps per timed run (default 1470)")
    ap.add_argument("--rounds", type=int, default=2, help="runs of every setting, in turn (default 2)")
    ap.add_argument("--np", type=int, default=None, help="MPI ranks (default: the ranks the case ran on)")
    ap.add_argument("--workdir", type=Path, default=None,
                    help="where the decks and logs go, kept (default: a temporary directory, removed)")
    args = ap.parse_args()
    if args.steps < 1 or args.rounds < 1 or (args.np is not None and args.np < 1):
        raise SystemExit("--steps, --rounds and --np must be at least 1")
    case_dir = args.case_dir.resolve()
    deck, time_step, ranks, restart = case_inputs(case_dir, args.np)
    decks = setting_decks(stepping_deck(deck, time_step, args.steps), ranks)
    work = (args.workdir or Path(tempfile.mkdtemp(prefix="stepcost-"))).resolve()
    try:
        work.mkdir(parents=True, exist_ok=True)
        for name in (restart, MESH_DIR):  # the deck reads them by these relative names
            if not (work / name).exists():
                os.symlink(case_dir / name, work / name)
        load_before = os.getloadavg()
        settings = time_settings(work, decks, ranks, args.rounds, args.steps)
    finally:
        if args.workdir is None:
            shutil.rmtree(work, ignore_errors=True)
    emit({"bench": "stepcost", "case_dir": str(case_dir), "steps": args.steps, "time_step": float(time_step),
          "ranks": ranks, "rounds": args.rounds, "load_average_before": load_before,
          "load_average_after": os.getloadavg(), "settings": settings,
          "note": "LIGGGHTS loop times (no start-up), every setting in turn each round; ratios are of medians"})


if __name__ == "__main__":
    main()
