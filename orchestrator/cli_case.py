"""``asdem render``, ``run``, ``doctor`` and ``templates export``: one case at a time."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table

from orchestrator import __version__
from orchestrator import config as cfg
from orchestrator import launch, render
from orchestrator.casedir import write_case_dir, write_json_atomic
from orchestrator.errors import ConfigError, SimulationError
from orchestrator.paths import output_case_dir, output_file
from orchestrator.evaluate import case_indices

console = Console()
err_console = Console(stderr=True)

SetOption = typer.Option(
    None, "--set", metavar="NAME=VALUE",
    help="Override a case-file field by its dotted name, e.g. --set soil.shear_modulus=1.4e9 (repeatable).")
AllowShellOption = typer.Option(
    False, "--allow-shell",
    help="Accept decks with commands that run programs (shell, dump movie, ...): only for templates you trust.")
AllowLargeOption = typer.Option(
    False, "--allow-large",
    help="Accept a case above the size limits (steps, particles, core-hours): same as execution.allow_large = true.")


def load_and_render(case_file: Path, overrides: list[str] | None, allow_shell: bool = False,
                    allow_large: bool = False, ranks: int | None = None) -> tuple[cfg.Case, render.Deck]:
    """Validate (nothing is written if this fails) and render a case; print warnings. The
    run key in case.json covers ``ranks`` (default execution.np) and this LIGGGHTS build."""
    case = cfg.load_case(case_file, [*(overrides or []), *(["execution.allow_large=true"] if allow_large else [])])
    for warning in cfg.time_step_warnings(case):
        err_console.print(f"[yellow]warning:[/] {warning}")
    return case, render.render_case(case, allow_shell=allow_shell, ranks=ranks, build=launch.liggghts_version())


def default_case_dir(case: cfg.Case, deck: render.Deck) -> Path:
    return Path("runs") / f"{case.name}-{deck.case_id}"


def render_cmd(
    case_file: Path = typer.Argument(..., help="Case file (TOML)."),
    out: Optional[Path] = typer.Option(None, "-o", "--out", help="Directory to write (default runs/NAME-CASEID)."),
    overrides: Optional[list[str]] = SetOption,
    allow_shell: bool = AllowShellOption,
    allow_large: bool = AllowLargeOption,
) -> None:
    """Render a case to a directory (decks, STL meshes, case.json); print the directory.

    case.json holds the canonical parameters (every default filled in), the case id (a
    hash of them) and the run key (a hash of the decks, meshes, rank count and LIGGGHTS
    version line). Nothing is written if the case is invalid.
    """
    output_case_dir(out, "-o")
    case, deck = load_and_render(case_file, overrides, allow_shell, allow_large)
    directory = write_case_dir(deck, out or default_case_dir(case, deck))
    typer.echo(str(directory))


def _print_packing(packing: dict[str, float]) -> None:
    if not packing:
        return
    table = Table(title="Packing after compression", show_header=False)
    labels = {"atoms": ("particles", "{:.0f}"), "soil_height": ("soil height h", "{:.4g} m"),
              "compression_ratio": ("compression ratio reached", "{:.4f}"),
              "plate_force": ("plate force", "{:.4g} N"), "plate_stress": ("plate stress", "{:.4g} Pa")}
    for key, (label, fmt) in labels.items():
        if key in packing:
            table.add_row(label, fmt.format(packing[key]))
    console.print(table)


def run_cmd(
    case_file: Path = typer.Argument(..., help="Case file (TOML)."),
    overrides: Optional[list[str]] = SetOption,
    workdir: Optional[Path] = typer.Option(None, "--workdir", help="Case directory (default runs/NAME-CASEID)."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Write the run record and indices as JSON here."),
    ranks: Optional[int] = typer.Option(None, "--np", min=1, max=1024, help="MPI ranks (mpirun -np N); default execution.np."),
    timeout: Optional[float] = typer.Option(None, "--timeout", min=1, max=2.6e6, help="Seconds for the whole case; default execution.timeout."),
    allow_shell: bool = AllowShellOption,
    allow_large: bool = AllowLargeOption,
) -> None:
    """Render a case and run it on LIGGGHTS; print the packing report and the indices.

    Stages: packing (fill, settle, plate compression, hold, restart), then the reference
    (amplitude 0) and the excited wave runs from the same restart; the received signal
    is their difference. A LIGGGHTS failure exits non-zero with the first ERROR: line.
    """
    output_case_dir(workdir, "--workdir")
    output_file(json_out, "--json")
    case, deck = load_and_render(case_file, overrides, allow_shell, allow_large, ranks)
    directory = write_case_dir(deck, workdir or default_case_dir(case, deck))
    err_console.print(f"running {case.name} ({deck.case_id}) in {directory} ...")
    with err_console.status("LIGGGHTS running"):
        record = launch.run_case(directory, timeout=timeout, ranks=ranks)
    result: dict = {"case_dir": str(directory), "run": record.to_json()}
    _print_packing(record.packing)
    if not record.ok:
        if json_out:
            write_json_atomic(json_out, result)
        raise SimulationError(
            f"case {deck.case_id} {record.status}: {record.reason}"
            + (f"\n  first error line: {record.error_line}" if record.error_line else "")
            + f"\n  case directory: {directory}\n  last log lines:\n{record.log_tail}",
            case_dir=directory, returncode=record.returncode, error_line=record.error_line, reason=record.status)
    indices = case_indices(directory)
    result.update(indices.to_json())
    _print_indices(result)
    console.print(f"wall time {record.wall_time:.1f} s; outputs in {directory}")
    if json_out:
        write_json_atomic(json_out, result)


def _print_indices(result: dict) -> None:
    def fmt(value: float | None, spec: str, unit: str, scale: float = 1.0) -> str:
        return "n/a" if value is None else f"{value * scale:{spec}} {unit}"

    table = Table(title="Acoustic indices", show_header=False)
    table.add_row("velocity", fmt(result["velocity"], ".4g", "m/s"))
    table.add_row("dominant frequency (first wave)", fmt(result["dominant_frequency"], ".4g", "Hz"))
    table.add_row("arrival time", fmt(result["arrival_time"], ".2f", "us", 1e6))
    table.add_row("picker", str(result.get("picker")))
    flags = result.get("flags") or []
    table.add_row("flags", ", ".join(map(str, flags)) if flags else "none")
    console.print(table)


def _version_of(argv: list[str]) -> str:
    try:
        out = subprocess.run(argv, capture_output=True, text=True, timeout=20, stdin=subprocess.DEVNULL,
                             env=launch.run_environment())
    except (FileNotFoundError, subprocess.TimeoutExpired) as exc:
        return f"not usable: {exc}"
    text = out.stdout + out.stderr
    for line in text.splitlines():
        if "LIGGGHTS" in line and "Version" in line or "Open MPI" in line or "mpirun" in line.lower():
            return line.strip()
    return (text.strip().splitlines() or ["?"])[0]


def doctor_cmd() -> None:
    """Show which liggghts and mpirun asdem will use, their versions, the template path.

    Set ASDEM_LIGGGHTS / ASDEM_MPIRUN to use other commands.
    """
    table = Table(title=f"asdem {__version__}", show_header=False)
    lig = launch.liggghts_command()
    mpi = launch.mpirun_command()
    lig_path = shutil.which(lig[0])
    mpi_path = shutil.which(mpi[0])
    table.add_row("liggghts", f"{' '.join(lig)} -> {lig_path or 'NOT FOUND (apt-get install liggghts)'}")
    if lig_path:
        table.add_row("liggghts version", _version_of(lig + ["-h"]))
    table.add_row("mpirun", f"{' '.join(mpi)} -> {mpi_path or 'not found (only needed for --np > 1)'}")
    if mpi_path:
        table.add_row("mpirun version", _version_of(mpi + ["--version"]))
    table.add_row("template path", " ; ".join(str(p) for p in render.template_search_path()))
    console.print(table)
    if not lig_path:
        raise typer.Exit(1)


templates_app = typer.Typer(help="Work with the LIGGGHTS deck templates.", no_args_is_help=True)


@templates_app.command("export")
def templates_export(directory: Path = typer.Argument(..., help="Where to copy the templates (must not exist or be empty).")) -> None:
    """Copy the packaged deck templates to DIRECTORY, to edit them.

    Point a case at them with templates = "DIR" in the case file, or ASDEM_TEMPLATES=DIR;
    both are searched before the packaged templates, so a partial copy works too.
    """
    if directory.exists() and any(directory.iterdir()):
        raise ConfigError(f"{directory}: exists and is not empty; choose a new directory")
    shutil.copytree(render.packaged_template_dir(), directory, dirs_exist_ok=True,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    typer.echo(str(directory))


def register(app: typer.Typer) -> None:
    app.command("render")(render_cmd)
    app.command("run")(run_cmd)
    app.command("doctor")(doctor_cmd)
    app.add_typer(templates_app, name="templates")
