"""The error hierarchy: each class says *when* the problem happened.

- ``ConfigError``: bad input, found before anything was written or run.
- ``SimulationError``: LIGGGHTS failed while running (carries case dir, argv, exit code,
  first ``ERROR:`` line).
- ``OutputError``: a finished run left output that cannot be read (file and line named).

The CLI maps them to exit codes 2, 3 and 4.
"""

from __future__ import annotations

from pathlib import Path


class AsdemError(Exception):
    """Base of every error asdem raises on purpose."""

    exit_code = 1


class ConfigError(AsdemError):
    """Invalid case, campaign, table or command-line input (nothing was changed)."""

    exit_code = 2


class SimulationError(AsdemError):
    """LIGGGHTS did not finish a case."""

    exit_code = 3

    def __init__(
        self,
        message: str,
        *,
        case_dir: Path | None = None,
        argv: list[str] | None = None,
        returncode: int | None = None,
        error_line: str | None = None,
        reason: str = "failed",
    ) -> None:
        super().__init__(message)
        self.case_dir = case_dir
        self.argv = argv or []
        self.returncode = returncode
        self.error_line = error_line
        self.reason = reason


class OutputError(AsdemError):
    """A result file is missing, truncated or malformed."""

    exit_code = 4

    def __init__(self, message: str, *, path: Path | str | None = None, line: int | None = None):
        where = ""
        if path is not None:
            where = f"{path}" + (f", line {line}" if line is not None else "") + ": "
        super().__init__(where + message)
        self.path = path
        self.line = line
