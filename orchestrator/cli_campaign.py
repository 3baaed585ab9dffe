"""``asdem calibrate``, ``status`` and ``export``: whole campaigns."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table

from orchestrator.errors import ConfigError
from orchestrator.models import STAGES
from orchestrator.paths import output_file

# The pipeline (statsmodels, scipy, pandas) is imported inside the commands: `asdem run`,
# `asdem --help` and friends should not pay for it.

# wide enough for the verification table's labels when the output is not a terminal
console = Console(width=None if Console().is_terminal else 170)


def _verification(result: dict, title: str = "Verification") -> Table:
    crit = result.get("criterion") or {}
    n = len(crit.get("seeds") or [])
    table = Table(title=f"{title}: predicted vs simulated (mean of {n} fresh seeds) vs measured")
    cols = ("optimum", "response", "predicted", "model PI", "simulated", "95 % CI", "measured", "error %",
            "tol. %", "verdict")
    for col in cols:
        left = col in ("optimum", "response", "verdict")
        table.add_column(col, justify="left" if left else "right", no_wrap=left)
    fmt = lambda v: "-" if v is None else f"{v:.5g}"  # noqa: E731
    span = lambda lo, hi: "-" if lo is None or hi is None else f"{lo:.5g} .. {hi:.5g}"  # noqa: E731
    for row in result["table"]:
        verdict = row.get("verdict") or "-"
        style = {"pass": "green", "fail": "red"}.get(verdict, "")
        inside = {True: " (target inside CI)", False: " (target outside CI)"}.get(row.get("target_in_ci"), "")
        table.add_row(row["optimum"], row["response"], fmt(row["predicted"]), span(row.get("pi_low"), row.get("pi_high")),
                      fmt(row["simulated"]), span(row.get("ci_low"), row.get("ci_high")), fmt(row["measured"]),
                      "-" if row["error_pct"] is None else f"{row['error_pct']:.2f}", fmt(row.get("tolerance_pct")),
                      f"[{style}]{verdict}[/]{inside}" if style else verdict + inside)
    seed_sd = {row["response"]: row["pi_seed_sd"] for row in result["table"] if row.get("pi_seed_sd") is not None}
    if seed_sd:
        table.caption = ("model PI: for runs at fresh seeds, with the packing seed's own SD (" +
                         ", ".join(f"{r} {v:.4g}" for r, v in seed_sd.items()) + "), which the fit to means over "
                         "the design's shared seeds leaves out of its residual")
    return table


def _print_answer(result: dict) -> None:
    """The calibration's answer: the verdict of the final all-targets optimum and how well
    the targets pin each kept factor down."""
    from orchestrator.bands import band_summary

    verdict = result.get("verdict")
    if verdict:
        where = "the first verification" if verdict["round"] == 0 else f"refinement round {verdict['round']}"
        errors = ", ".join(f"{row['response']} {row['error_pct']:.2f} % (tolerance {row['tolerance_pct']:g} %)"
                           for row in verdict["rows"] if row.get("error_pct") is not None)
        word = "[green]PASS[/]" if verdict["passed"] else "[red]FAIL[/]"
        console.print(f"calibration verdict: {word} after {where}: {errors}", highlight=False)
        console.print("  parameters: " + ", ".join(f"{k} = {v:.4g}" for k, v in verdict["parameters"].items())
                      + "".join(f", {k} = {v:.4g} (fixed)" for k, v in (verdict.get("fixed") or {}).items()),
                      highlight=False)
    bands = (result.get("optimize") or {}).get("bands")
    if bands:
        console.print("parameter bands (predicted responses within target +- max(measured sd, model prediction "
                      "error)):", highlight=False)
        for line in band_summary(bands):
            console.print(f"  {line}", highlight=False)


def calibrate_cmd(
    campaign_file: Path = typer.Argument(..., help="Campaign file (TOML)."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Print the plan (cases to run, skip, retry) and run nothing."),
    retry_failed: bool = typer.Option(False, "--retry-failed", help="Rerun cases that failed before."),
    drop_failed: bool = typer.Option(False, "--drop-failed", help="Analyse without runs that failed (says which)."),
    executor: Optional[str] = typer.Option(None, "--executor", help="local or slurm (overrides executor.kind)."),
    jobs: Optional[int] = typer.Option(None, "--jobs", min=1, help="Concurrent local cases (default cores / ranks)."),
    report: bool = typer.Option(True, "--report/--no-report", help="Write the HTML/Markdown report at the end."),
    until: Optional[str] = typer.Option(None, "--until", help="Stop after this stage: noise, screening, surface, optimize, verify (before any refinement round) or refine."),
    allow_shell: bool = typer.Option(
        False, "--allow-shell",
        help="Accept decks with commands that run programs (shell, dump movie, ...): only for templates you trust."),
    allow_large: bool = typer.Option(
        False, "--allow-large",
        help="Accept cases above the size limits (steps, particles, core-hours): execution.allow_large = true."),
) -> None:
    """Run (or resume) the whole calibration study of a campaign.

    [Optional: the base case over fresh seeds, [noise] seeds.] Screening
    (Plackett-Burman, ANOVA, ranking) -> significant factors go on, others
    fixed at mid levels -> optional steepest ascent -> Box-Behnken -> quadratic fits and
    term reduction -> desirability optimisation (all targets together and each alone)
    -> verification on fresh seeds with a verdict per target -> while the all-targets
    optimum fails, refinement rounds ([refine] max_rounds: a local design around it,
    refitted, re-optimised, re-verified) -> the verdict and each factor's band (the values
    consistent with the targets). Every case and stage is
    stored in CAMPAIGN.sqlite beside the campaign file; rerunning the same command skips
    what is done and resumes at the first unfinished stage.

    Example: asdem calibrate cases/demo-calibration.toml --dry-run (then without
    --dry-run); asdem status cases/demo-calibration.toml shows progress and failures.
    """
    from orchestrator import calibrate as pipeline
    from orchestrator.campaign import load_campaign

    if until not in (None, *STAGES):
        raise ConfigError(f"--until {until!r}: choose one of {', '.join(STAGES)}")
    if executor not in (None, "local", "slurm"):
        raise ConfigError(f"--executor {executor!r}: choose local or slurm")
    loaded = load_campaign(campaign_file, ["execution.allow_large=true"] if allow_large else None,
                           allow_shell=allow_shell)
    options = pipeline.RunOptions(retry_failed=retry_failed, drop_failed=drop_failed, dry_run=dry_run,
                                  executor=executor, jobs=jobs, until=until)
    result = pipeline.calibrate(loaded, options, console=Console(stderr=True))
    if dry_run or "verify" not in result:
        return
    console.print(_verification(result["verify"]))
    for r in result.get("rounds") or []:
        console.print(_verification(r["verify"], f"Refinement round {r['round']} ({r['points_fitted']} points "
                                                 f"fitted on narrowed ranges)"))
    _print_answer(result)
    if report:
        from orchestrator.report import write_report

        paths = write_report(loaded.store_path, loaded.path.parent / f"{loaded.campaign.name}.report")
        console.print(f"report: {paths['html']} (figures beside it); summary: {paths['markdown']}")
    console.print(f"results: {loaded.store_path} (asdem export {campaign_file} -o results.csv)")


def status_cmd(campaign_file: Path = typer.Argument(..., help="Campaign file (TOML).")) -> None:
    """Show where a campaign stands: stages done, cases per status, failures and why."""
    from orchestrator import calibrate as pipeline
    from orchestrator.campaign import load_campaign

    loaded = load_campaign(campaign_file, allow_shell=True)  # reads the store; runs nothing
    st = pipeline.status(loaded)
    console.print(f"store: {st['store']}")
    table = Table(title="Stages")
    table.add_column("stage")
    table.add_column("status")
    done = {s["name"]: s["status"] for s in st["stages"]}
    # refine1, verify1, refine2, ...: by round, the refinement before its verification
    rounds = sorted((m for m in (re.fullmatch(r"(refine|verify)(\d+)", s["name"]) for s in st["stages"]) if m),
                    key=lambda m: (int(m[2]), m[1] == "verify"))
    rounds = [m[0] for m in rounds]
    # the refinement rounds as they are stored (refine1, verify1, ...), then the answer
    shown = [n for n in STAGES if n != "refine" and (n != "noise" or loaded.campaign.noise.seeds or n in done)]
    for name in (*shown, *rounds, "verdict"):
        counts = st["cases"].get(name, {})
        cases = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
        state = done.get(name, "not started")
        if name == "verdict" and st.get("verdict"):
            v = st["verdict"]
            state += f": {'pass' if v['passed'] else 'fail'} (round {v['round']})"
        table.add_row(name, state + (f"  ({cases})" if cases else ""))
    console.print(table)
    for f in st.get("failures", []):
        # one line per failure, never wrapped: scripts grep these
        typer.echo(f"{f['stage']} run {f['run']} rep {f['replicate']} {f['case_id']}: {f['status']}: {f['reason']}")


def export_cmd(
    campaign_file: Path = typer.Argument(..., help="Campaign file (TOML)."),
    out: Path = typer.Option(..., "-o", "--out", help="results.csv or results.parquet"),
) -> None:
    """Export the campaign's results table (every design point and its result) to CSV or parquet."""
    from orchestrator.campaign import load_campaign
    from orchestrator.store import Store

    loaded = load_campaign(campaign_file, allow_shell=True)  # renders nothing to run: read only
    if not loaded.store_path.exists():
        raise ConfigError(f"{loaded.store_path}: no results yet (run asdem calibrate first)")
    if out.suffix not in (".csv", ".parquet"):
        raise ConfigError(f"--out {out}: use a .csv or .parquet file name")
    output_file(out, "--out")
    with Store(loaded.store_path) as store:
        typer.echo(str(store.export(out)))


def register(app: typer.Typer) -> None:
    app.command("calibrate")(calibrate_cmd)
    app.command("status")(status_cmd)
    app.command("export")(export_cmd)
