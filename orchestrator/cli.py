"""The ``asdem`` command: a thin Typer layer. Parse, load, call one function, map errors.

Every error asdem expects (``AsdemError``: bad input, a failed run, unreadable output, a
failed Slurm command; an OS error on a path the user gave) becomes one line on stderr and
its exit code (2 bad input, 3 a run or the scheduler failed, 4 unreadable output). Anything
else is a bug: a short message and exit 1; ``asdem --debug ...`` shows the traceback.
"""

from __future__ import annotations

import re
import subprocess
import sys
import traceback

import typer

from orchestrator import __version__
from orchestrator.errors import AsdemError

app = typer.Typer(
    help="asdem: calibrate DEM soil models against acoustic measurements, on LIGGGHTS.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

#: set by the global --debug option (read by main when an error reaches it)
_debug = False


def _show_version(value: bool) -> None:
    if value:
        typer.echo(f"asdem {__version__}")
        raise typer.Exit()


@app.callback()
def _global_options(
    debug: bool = typer.Option(False, "--debug", help="Show the traceback of an unexpected error."),
    version: bool = typer.Option(False, "--version", callback=_show_version, is_eager=True,
                                 help="Print the asdem version and exit."),
) -> None:
    """asdem: calibrate DEM soil models against acoustic measurements, on LIGGGHTS."""
    global _debug
    _debug = debug


# --- command groups, one module each (keep this block: each line registers one area) ---
from orchestrator import cli_case; cli_case.register(app)  # noqa: E702,I001,E402
from orchestrator import cli_indices; cli_indices.register(app)  # noqa: E702,I001,E402
from orchestrator import cli_doe; cli_doe.register(app)  # noqa: E702,I001,E402
from orchestrator import cli_campaign; cli_campaign.register(app)  # noqa: E702,I001,E402
from orchestrator import cli_report; cli_report.register(app)  # noqa: E702,I001,E402
from orchestrator import cli_noise; cli_noise.register(app)  # noqa: E702,I001,E402
# ---------------------------------------------------------------------------------------


#: numpy reprs that may reach a message from a computed value: np.float64(5.0) -> 5.0
_NUMPY_REPR = re.compile(r"\bnp\.(?:float|int|uint|bool_)\w*\(([^()]*)\)")


INTERRUPTED = ("interrupted: the running LIGGGHTS were stopped; a campaign or noise study keeps what had "
               "finished, and the same command resumes it")


def _fail(message: str, code: int) -> None:
    plain = _NUMPY_REPR.sub(lambda m: m.group(1), message)
    typer.echo(f"error: {plain}", err=True)
    sys.exit(code)


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the app and turn asdem's errors into messages and exit codes."""
    global _debug
    _debug = "--debug" in (sys.argv[1:] if argv is None else argv)
    try:
        app(args=argv, prog_name="asdem")
    except AsdemError as exc:
        if _debug:
            traceback.print_exc()
        _fail(str(exc), exc.exit_code)
    except subprocess.TimeoutExpired as exc:
        _fail(f"{' '.join(map(str, exc.cmd)) if isinstance(exc.cmd, list) else exc.cmd}: "
              f"no answer within {exc.timeout:g} s", 3)
    except OSError as exc:
        # a path the user named cannot be read or written (permissions, a directory
        # where a file belongs, a full disk): their input, nothing half-written is kept
        if _debug:
            traceback.print_exc()
        where = f"{exc.filename}: " if exc.filename else ""
        _fail(f"{where}{exc.strerror or exc}", 2)
    except KeyboardInterrupt:
        _fail(INTERRUPTED, 130)
    except SystemExit as exc:
        # Typer turns Ctrl-C into a silent exit 130 (after asdem's pool killed its runs)
        if exc.code == 130:
            _fail(INTERRUPTED, 130)
        raise
    except Exception as exc:  # a bug: say so briefly, the traceback only on request
        if _debug:
            traceback.print_exc()
        _fail(f"internal error ({type(exc).__name__}: {exc}); rerun with asdem --debug ... for the "
              "traceback and report it", 1)


if __name__ == "__main__":
    main()
