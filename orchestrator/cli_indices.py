"""``asdem indices``: recompute the acoustic indices of a finished case (no LIGGGHTS)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import typer
from rich.console import Console
from rich.table import Table

from orchestrator.indices import PICKERS

if TYPE_CHECKING:  # pragma: no cover
    from orchestrator.indices import Indices


def _f(x: float | None, fmt: str, scale: float = 1.0) -> str:
    return format(x * scale, fmt) if x is not None and math.isfinite(x) else "n/a"


def summary_table(ind: Indices, title: str = "") -> Table:
    """A rich table: headline indices, every picker, flags."""
    t = Table(title=title or "acoustic indices", show_header=True, header_style="bold")
    t.add_column("picker")
    t.add_column("arrival (us)", justify="right")
    t.add_column("velocity (m/s)", justify="right")
    t.add_column("plausible", justify="center")
    for name, p in ind.pickers.items():
        mark = " [bold](selected)[/bold]" if name == ind.picker else ""
        t.add_row(name + mark, _f(p.arrival_time, ".2f", 1e6), _f(p.velocity, ".1f"),
                  "yes" if p.plausible else "[red]no[/red]")
    return t


def print_summary(ind: Indices, console: Console | None = None, title: str = "") -> None:
    """Print the indices readably (used by ``asdem indices`` and ``asdem run``)."""
    c = console or Console()
    c.print(f"[bold]velocity[/bold]            {_f(ind.velocity, '.1f')} m/s"
            f"  (picker {ind.picker}, arrival {_f(ind.arrival_time, '.2f', 1e6)} us,"
            f" path {ind.path_length * 1e3:g} mm)")
    c.print(f"[bold]dominant frequency[/bold]  {_f(ind.dominant_frequency, '.2f', 1e-3)} kHz"
            f"  (first wave; whole record {_f(ind.whole_record_frequency, '.2f', 1e-3)} kHz)")
    if ind.gate is not None:
        g = ind.gate
        c.print(f"gate                {g.start * 1e6:.2f} .. {g.end * 1e6:.2f} us ({g.samples}"
                f" samples, Tukey {g.tukey_alpha:g}, nfft {g.nfft})")
    snr = "inf (noise-free pre-trigger)" if ind.snr == math.inf else _f(ind.snr, ".3g")
    c.print(f"SNR {snr}; picker spread {_f(ind.picker_spread, '.1%')};"
            f" first-wave margin x{_f(ind.first_wave_margin, '.2f')};"
            f" mean plate force {_f(ind.plate_force, '.4g')} N")
    c.print(summary_table(ind, title))
    if ind.flags:
        for code in ind.flags:
            c.print(f"[red]flag {code}[/red]: {ind.flag_details.get(code, '')}")
    else:
        c.print("[green]no quality flags[/green]")


def register(app: typer.Typer) -> None:
    """Add the ``indices`` command to ``app``."""

    @app.command("indices")
    def indices_cmd(
        case_dir: Path = typer.Argument(
            ..., help="A finished case directory (case.json, recv_excited.txt, recv_reference.txt).",
            exists=True, file_okay=False, dir_okay=True),
        picker: Optional[str] = typer.Option(
            None, "--picker", "-p",
            help=f"Arrival picker for velocity and gate: {', '.join(PICKERS)}."
                 " Default: the case file's indices.picker, else 'threshold'."),
        json_out: Optional[Path] = typer.Option(
            None, "--json", help="Write all indices (every picker, flags, gate, spectrum) as JSON here."),
        plot: Optional[Path] = typer.Option(
            None, "--plot", help="Write a PNG: received signal with picks and gate, and its spectrum."),
    ) -> None:
        """Recompute the acoustic indices of a finished case without rerunning LIGGGHTS.

        Velocity = path length / arrival time (0 = excitation start).
        Dominant frequency = spectrum maximum of the first received cycle.
        Every picker is reported; quality problems are printed as flags
        (the values are still given). See docs/indices.md.
        """
        from orchestrator.casedir import write_json_atomic
        from orchestrator.evaluate import case_signal_and_indices

        sig, ind = case_signal_and_indices(case_dir, picker=picker)
        print_summary(ind, title=str(case_dir))
        if json_out is not None:
            write_json_atomic(json_out, ind.to_json())
            typer.echo(f"wrote {json_out}")
        if plot is not None:
            from orchestrator.plots_signal import save_indices_plot

            save_indices_plot(sig, ind, plot, title=f"asdem indices: {case_dir}")
            typer.echo(f"wrote {plot}")
