"""The calibration pipeline: screen -> (climb) -> surface -> optimise -> verify -> report.

This is the one module that composes side effects (case directories, executors, the
store). Every stage's result is stored with a hash of its inputs; rerunning the same
command resumes at the first unfinished stage, and a changed campaign recomputes the
stages it changes (its cases get new ids, never a stale result).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd
from rich.console import Console

from orchestrator import analysis, bands, config as cfg, design as doe, desirability, intervals, launch, noise, seedvar
from orchestrator.campaign import (LoadedCampaign, PlannedCase, case_at, design_cases, inputs_hash, packing_case,
                                   point_cases, screening_design)
from orchestrator import casedir
from orchestrator.casedir import link_packing, packing_ready, read_run_record, write_case_dir
from orchestrator.errors import ConfigError
from orchestrator.evaluate import evaluate
from orchestrator.executors.base import Executor
from orchestrator.executors.local import LocalExecutor
from orchestrator.executors.slurm_adapter import SlurmCampaignExecutor
from orchestrator.models import STAGES, RunRecord  # noqa: F401  (STAGES: re-exported)
from orchestrator.progress import CaseProgress
from orchestrator.render import render_case, render_packing
from orchestrator.store import Store
from orchestrator.verdict import failed_verdicts, final_verdict  # noqa: F401  (re-exported)


@dataclass(frozen=True)
class RunOptions:
    retry_failed: bool = False
    drop_failed: bool = False
    dry_run: bool = False
    executor: str | None = None  # overrides the campaign's executor.kind
    jobs: int | None = None
    live_progress: bool | None = None
    until: str | None = None  # stop after this stage (e.g. "screening")


@dataclass(frozen=True)
class CasePlan:
    """What a batch would do: ids to run, to skip (done), to retry, failed and kept as is,
    and finished runs to re-evaluate (read again with changed index settings)."""

    run: list[PlannedCase] = field(default_factory=list)
    skip: list[PlannedCase] = field(default_factory=list)
    retry: list[PlannedCase] = field(default_factory=list)
    failed: list[PlannedCase] = field(default_factory=list)
    reevaluate: list[PlannedCase] = field(default_factory=list)
    #: of ``run``: a stored result made from other decks, meshes, ranks or LIGGGHTS build
    stale: list[PlannedCase] = field(default_factory=list)


# --- pure planning -----------------------------------------------------------------------


def plan_cases(planned: list[PlannedCase], results: dict[str, Any], retry_failed: bool) -> CasePlan:
    """Sort a stage's cases by what their stored results say (one entry per case id)."""
    plan = CasePlan()
    seen: set[str] = set()
    for p in planned:
        if p.case_id in seen:
            continue
        seen.add(p.case_id)
        row = results.get(p.case_id)
        if row is None:
            plan.run.append(p)
        elif row.run_key != p.run_key:
            # same parameters, but LIGGGHTS would not do the same (an edited template, other
            # ranks, another build): the stored result is not this case's; run it again
            plan.run.append(p)
            plan.stale.append(p)
        elif row.indices is not None and row.indices.get("settings") != p.index_settings:
            # LIGGGHTS finished and its records were read with other index settings: read
            # them again (seconds) rather than rerun the simulation (minutes to hours)
            plan.reevaluate.append(p)
        elif row.ok:
            plan.skip.append(p)
        elif retry_failed or row.status == "cancelled":
            # a cancelled job (scancel, preemption) is no fault of the case: always rerun
            plan.retry.append(p)
        else:
            plan.failed.append(p)
    return plan


def keep_factors(screens: dict[str, analysis.ScreeningResult], names: list[str], rule: str,
                 min_factors: int, max_factors: int) -> tuple[list[str], dict[str, str]]:
    """Factors that go on to the response surface, in campaign order, with the reason for
    each decision. Significant ones (for any/all responses) first; topped up or trimmed by
    the summed contribution (%) over the responses."""
    sig = {r: set(s.significant()) for r, s in screens.items()}
    chosen = set.union(*sig.values()) if rule == "any" else set.intersection(*sig.values())
    contribution = {n: sum(s.contribution_pct.get(n, 0.0) for s in screens.values()) for n in names}
    by_rank = sorted(names, key=lambda n: -contribution[n])
    reasons = {}
    for n in names:
        where = [r for r in sig if n in sig[r]]
        reasons[n] = (f"significant for {', '.join(where)}" if where else "not significant") + \
            f" (summed contribution {contribution[n]:.1f} %)"
    if len(chosen) > max_factors:
        keep = [n for n in by_rank if n in chosen][:max_factors]
        for n in chosen - set(keep):
            reasons[n] += f"; dropped: only the {max_factors} largest go on"
        chosen = set(keep)
    for n in by_rank:
        if len(chosen) >= min_factors:
            break
        if n not in chosen:
            chosen.add(n)
            reasons[n] += f"; kept to reach the {min_factors} factors the surface design needs"
    return [n for n in names if n in chosen], reasons


def verification_table(optima: dict[str, dict[str, Any]], runs: dict[str, dict[str, list[float]]],
                       targets: dict[str, float], tolerance_pct: dict[str, float] | None = None,
                       intervals: dict[str, dict[str, dict[str, Any]]] | None = None) -> list[dict[str, Any]]:
    """Rows of predicted vs simulated vs measured, per optimum and response (pure).

    ``runs``: the verification runs' values (one per fresh seed); the simulated value is
    their mean, with its 95 % CI (Student t; none for one run). ``error_pct`` =
    ``|mean - measured| / measured x 100``; the verdict is ``pass`` when it is within the
    response's tolerance (fixed before the runs), ``target_in_ci`` says whether the
    measured target lies inside the CI of the simulated mean. ``intervals``: the model's
    intervals at the optimum (e.g. the prediction interval for the mean of the m runs).
    """
    rows = []
    for label, opt in optima.items():
        for response, measured in targets.items():
            values = [v for v in runs.get(label, {}).get(response, []) if v is not None and math.isfinite(v)]
            stats = noise.summarize(values)
            sim, pred = stats["mean"], opt["predicted"].get(response)
            tol = (tolerance_pct or {}).get(response)
            error = abs(sim - measured) / abs(measured) * 100 if sim is not None else None
            ci = stats["ci"]
            rows.append({
                "optimum": label, "response": response, "predicted": pred, "simulated": sim,
                "measured": measured, "runs": stats["n"], "simulated_sd": stats["sd"],
                "ci_low": ci[0] if ci else None, "ci_high": ci[1] if ci else None,
                "error_pct": error,
                "predicted_error_pct": abs(pred - measured) / abs(measured) * 100 if pred is not None else None,
                "tolerance_pct": tol,
                "verdict": None if tol is None else ("no runs" if error is None else
                                                     "pass" if error <= tol else "fail"),
                "target_in_ci": None if ci is None else bool(ci[0] <= measured <= ci[1]),
                **{k: v for k, v in ((intervals or {}).get(label, {}).get(response) or {}).items()},
            })
    return rows


def seeds_are_blocks(planned: list[PlannedCase]) -> bool:
    """True when the packing seed is a block of the design (pure): every case of one seed
    starts from the same shared packing (``reuse_packings`` with no factor among the
    fields the packing is made with), and at least two seeds are shared by several design
    points. The points of one seed then differ only by their factors from the compression
    on: common random numbers."""
    keys: dict[int, set[str | None]] = {}
    for p in planned:
        keys.setdefault(p.seed, set()).add(p.packing_key)
    if any(None in k or len(k) > 1 for k in keys.values()):
        return False
    uses = [sum(p.seed == seed for p in planned) for seed in keys]
    return sum(n > 1 for n in uses) >= 2


def whole_plot_factors(planned: list[PlannedCase]) -> dict[str, int]:
    """The factors that shared packings are made per level of (pure): each packing used by
    several design points has one level of them, so they are the whole-plot factors of a
    split plot (``packing_soil`` fields that are factors, with ``reuse_packings``). Their
    effects rest on the packings, not on the runs; returned with the packings' count."""
    by_key: dict[str, list[PlannedCase]] = {}
    for p in planned:
        if p.packing_key is not None:
            by_key.setdefault(p.packing_key, []).append(p)
    if not any(len({p.run for p in cases}) > 1 for cases in by_key.values()):
        return {}  # no packing is shared by two design points
    factors = {name for p in planned for name in p.coded}
    out = {}
    for name in sorted(factors):
        levels = [{p.coded.get(name) for p in cases} for cases in by_key.values()]
        if all(len(lv) == 1 for lv in levels) and len(set().union(*levels)) > 1:
            out[name] = len(by_key)
    return out


def split_plot_warning(planned: list[PlannedCase], stage: str) -> str | None:
    """What the analysis of ``stage`` cannot see when its packings are shared per factor
    level (pure): those factors' standard errors take the runs as independent."""
    whole = whole_plot_factors(planned)
    if not whole:
        return None
    fills = next(iter(whole.values()))
    return (f"{stage}: the shared packings are made per level of {', '.join(whole)} (packing_soil), so "
            f"{'its' if len(whole) == 1 else 'their'} effect rests on {fills} packings for {len(planned)} runs; "
            "the standard errors take the runs as independent and are too small for "
            f"{'it' if len(whole) == 1 else 'them'} (a split plot). For common random numbers use "
            "packing_soil = [] (one fill per seed, the seed a block); for independent runs, "
            'reuse_packings = "none" (docs/campaign.md#shared-packings)')


def point_means(table: pd.DataFrame, responses: list[str]) -> pd.DataFrame:
    """One row per design point (``run``): its factor columns and the mean of each
    response (and plate stress) over its replicate seeds, with their count ``n`` (pure).
    Fitting a surface to point means keeps the seed-to-seed noise shared by the points out
    of the residual; repeated points (centre points, each with its own seeds) still give
    the pure error."""
    measured = [*responses, "plate_stress"]
    keys = [c for c in table.columns if c not in (*measured, "replicate", "seed", "case_id", "status", "reason",
                                                   "attempts", "wall_time", "flags", "compression_ratio",
                                                   *(r for r in ("velocity", "dominant_frequency", "arrival_time",
                                                                 "whole_record_frequency") if r not in responses))]
    agg = table.groupby("run", sort=True)
    out = agg[[k for k in keys if k != "run"]].first()
    for r in measured:
        if r in table:
            out[r] = agg[r].mean()
    out["n"] = agg.size()
    return out.reset_index()


# --- running a batch ---------------------------------------------------------------------


def case_dir_for(loaded: LoadedCampaign, case_id: str) -> Path:
    return loaded.workdir / "cases" / case_id


def _harvest(case_dir: Path, case_id: str) -> RunRecord | None:
    """A finished run.json of this very case (a run that ended after the store last heard
    of it: asdem killed between LIGGGHTS and the commit, or a Slurm job done meanwhile)."""
    record = read_run_record(case_dir)
    return record if record is not None and record.case_id == case_id and record.ok else None


def _sync_index_settings(case_dir: Path, p: PlannedCase) -> bool:
    """Give a rendered case directory of this case the index settings of the campaign as
    it is now. False when the directory does not hold this case (another id or run key)."""
    return casedir.sync_index_settings(case_dir, p.case_id, p.run_key, cfg.index_settings_json(p.case))


def _reevaluate(store: Store, case_dir: Path, p: PlannedCase) -> bool:
    """Recompute a finished run's indices with the case's index settings and store them;
    no attempt is counted. False when the run's records are gone (then it runs again)."""
    if not _sync_index_settings(case_dir, p):
        return False
    record = read_run_record(case_dir)
    if record is None or record.case_id != p.case_id or not record.ok:
        return False
    record, indices = evaluate(case_dir, record)
    if indices is None:
        return False
    store.record_result(record, indices, attempt=False, run_key=p.run_key)
    return True


def make_executor(loaded: LoadedCampaign, options: RunOptions, store: Store) -> Executor:
    ex = loaded.campaign.executor
    kind = options.executor or ex.kind
    if kind == "local":
        # early stop runs a case's two wave runs side by side: two processes per case
        base = loaded.base_case
        return LocalExecutor(jobs=options.jobs or ex.jobs, ranks_per_case=ex.ranks_per_case,
                             processes_per_case=2 if base.protocol.early_stop else 1,
                             timeout=ex.timeout, retries=ex.retries)
    if kind == "slurm":
        return SlurmCampaignExecutor.from_campaign(loaded, store)
    raise ConfigError(f"executor = {kind!r}: choose local or slurm")


def run_stage_cases(loaded: LoadedCampaign, store: Store, stage: str, planned: list[PlannedCase],
                    options: RunOptions, console: Console) -> CasePlan:
    """Register a stage's design points, then run what is not done yet."""
    if options.dry_run:
        plan = plan_cases(planned, store.results(), options.retry_failed)
        _print_plan(stage, planned, plan, console, detail=True)
        return plan
    store.set_design_points(stage, [
        {"run": p.run, "replicate": p.replicate, "seed": p.seed, "case_id": p.case_id, "coded": p.coded,
         "natural": p.natural, "parameters": p.case.model_dump(mode="json"),
         "case_dir": case_dir_for(loaded, p.case_id)} for p in planned])
    plan = plan_cases(planned, store.results(), options.retry_failed)
    _print_plan(stage, planned, plan, console, detail=False)
    todo: list[Path] = []
    executor_name = options.executor or loaded.campaign.executor.kind
    pending = [p for p in plan.reevaluate if not _reevaluate(store, case_dir_for(loaded, p.case_id), p)]
    for p in plan.run + plan.retry:
        directory = case_dir_for(loaded, p.case_id)
        harvested = _harvest(directory, p.case_id) if p in plan.run else None
        if harvested is not None and _sync_index_settings(directory, p):
            record, indices = evaluate(directory, harvested)
            store.record_result(record, indices, executor="harvested", run_key=p.run_key)
            continue
        pending.append(p)
    if not pending:
        return plan
    executor = make_executor(loaded, options, store)
    run_keys: dict[Path, str] = {}
    packing_failures = ensure_packings(loaded, [p for p in pending if p.packing_key], executor, options)
    for p in pending:
        directory = case_dir_for(loaded, p.case_id)
        if p.packing_key in packing_failures:
            status, why = packing_failures[p.packing_key]
            store.record_result(RunRecord(p.case_id, status, f"shared packing {p.packing_key} {status}: {why}", 0.0),
                                None, executor=executor_name, run_key=p.run_key)
            continue
        if not _sync_index_settings(directory, p):
            # same id = same decks: a directory that is already there (perhaps being run by
            # a queued Slurm task) is left as it is, but for its index settings
            deck = render_case(p.case, p.packing_key, p.packing_level, allow_shell=loaded.allow_shell, ranks=p.ranks,
                               build=loaded.liggghts_build)
            assert deck.run_key == p.run_key, "run key changed between planning and running"
            write_case_dir(deck, directory)
        if p.packing_key:
            link_packing(packing_dir(loaded, p.packing_key), directory)
        todo.append(directory)
        run_keys[directory] = p.run_key
    if not todo:
        return plan
    with CaseProgress(stage, len(todo), console=Console(stderr=True), live=options.live_progress) as progress:
        def finished(case_dir: Path, record: RunRecord, indices: dict | None) -> None:
            store.record_result(record, indices, executor=executor_name, run_key=run_keys.get(Path(case_dir)))
            summary = ""
            if indices and indices.get("velocity") is not None:
                summary = f"v = {indices['velocity']:.0f} m/s, f = {indices['dominant_frequency']:.0f} Hz"
            progress.finished(case_dir, record.status, record.reason, record.wall_time, summary)

        executor.run(todo, finished, on_started=progress.started)
    return plan


# --- shared packings --------------------------------------------------------------------

def packing_dir(loaded: LoadedCampaign, key: str) -> Path:
    return loaded.workdir / "packings" / key


def ensure_packings(loaded: LoadedCampaign, cases: list[PlannedCase], executor: Executor,
                    options: RunOptions) -> dict[str, tuple[str, str]]:
    """Build every shared packing these cases need that is not in the cache (in parallel
    through the executor); returns {key: (status, reason)} of those that failed."""
    needed: dict[str, PlannedCase] = {}
    for p in cases:
        needed.setdefault(p.packing_key, p)
    todo = []
    for key, p in needed.items():
        directory = packing_dir(loaded, key)
        if packing_ready(directory):
            continue
        deck = render_packing(packing_case(loaded, p.case), p.packing_level, allow_shell=loaded.allow_shell,
                              ranks=p.ranks, build=loaded.liggghts_build)
        assert deck.case_id == key, "packing key changed between planning and running"
        write_case_dir(deck, directory)  # a stale or corrupt one is replaced whole
        todo.append(directory)
    failures: dict[str, tuple[str, str]] = {}
    if not todo:
        return failures
    executor = executor.for_single_process()
    with CaseProgress("packings", len(todo), console=Console(stderr=True), live=options.live_progress) as progress:
        def finished(directory: Path, record: RunRecord, _indices: dict | None) -> None:
            if not (record.ok and casedir.seal_packing(directory)):
                failures[directory.name] = (record.status if record.status != "ok" else "failed", record.reason)
            stress = record.packing.get("plate_stress")
            progress.finished(directory, record.status, record.reason, record.wall_time,
                              f"plate stress {stress:.3g} Pa" if stress is not None else "shared fill")

        executor.run(todo, finished, on_started=progress.started)
    return failures


def _print_plan(stage: str, planned: list[PlannedCase], plan: CasePlan, console: Console, detail: bool) -> None:
    console.print(f"[bold]{stage}[/]: {len(planned)} runs, {len(plan.skip)} done, {len(plan.run)} to run, "
                  f"{len(plan.retry)} to retry, {len(plan.failed)} failed"
                  + (" (kept; --retry-failed reruns them)" if plan.failed else "")
                  + (f", {len(plan.reevaluate)} to re-evaluate (index settings changed; no rerun)"
                     if plan.reevaluate else "")
                  + (f"; of those to run, {len(plan.stale)} had a result from other decks, ranks or LIGGGHTS build"
                     if plan.stale else ""), highlight=False)
    if not detail:
        return
    packings = {p.packing_key for p in plan.run + plan.retry if p.packing_key}
    if packings:
        console.print(f"  shared packings used: {len(packings)}", highlight=False)
    for what, items in (("run", plan.run), ("retry", plan.retry), ("skip", plan.skip), ("failed", plan.failed),
                        ("reeval", plan.reevaluate)):
        for p in items:
            values = ", ".join(f"{k}={v:g}" for k, v in p.natural.items())
            console.print(f"  {what:6s} {p.case_id}  run {p.run} rep {p.replicate} seed {p.seed}  {values}",
                          highlight=False, soft_wrap=True)


def stage_table(store: Store, stage: str, responses: list[str], drop_failed: bool) -> tuple[pd.DataFrame, list[str]]:
    """The stage's results table with only finished rows; refuses missing runs unless
    ``drop_failed`` (then says which were dropped)."""
    table = store.results_table(stage)
    bad = table[(table["status"] != "ok") | table[responses].isna().any(axis=1)]
    dropped = [f"run {r.run} replicate {r.replicate} ({r.case_id}): {r.status}" for r in bad.itertuples()]
    if dropped and not drop_failed:
        raise ConfigError(f"{stage}: {len(dropped)} run(s) have no result, so the design is incomplete:\n  "
                          + "\n  ".join(dropped) + "\nrerun with --retry-failed, or analyse without them with --drop-failed")
    return table.drop(index=bad.index).reset_index(drop=True), dropped


# --- the pipeline ------------------------------------------------------------------------


def _factor(loaded: LoadedCampaign, name: str) -> doe.Factor:
    return loaded.campaign.factor_spec(name).factor


def _stage_done(store: Store, name: str, key: str, options: RunOptions | None = None) -> dict | None:
    """The stored result of a stage with these inputs; None if it must be (re)computed,
    also when it was analysed without some failed runs and those are to be retried."""
    row = store.stage(name)
    if not row or row["status"] != "done" or row["inputs_hash"] != key:
        return None
    if options is not None and options.retry_failed and (row["result"] or {}).get("dropped"):
        return None
    return row["result"]


def calibrate(loaded: LoadedCampaign, options: RunOptions, console: Console | None = None,
              on_stage: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run (or resume) the whole study; returns every stage's result."""
    console = console or Console(stderr=True)
    if loaded.liggghts_build is None:
        # part of every case's run key: a result from another LIGGGHTS build is not reused
        loaded = dataclasses.replace(loaded, liggghts_build=launch.liggghts_version())
    c = loaded.campaign
    responses = list(c.responses)
    names = [f.name for f in c.factors]
    out: dict[str, Any] = {}

    def stop_after(name: str) -> bool:
        """Tell the caller a stage ended; True if the run stops after it (--until)."""
        if on_stage:
            on_stage(name)
        return options.until == name

    # a dry run changes nothing: it reads the store if there is one, else plans in memory
    store_path = ":memory:" if options.dry_run and not loaded.store_path.exists() else loaded.store_path
    with Store(store_path) as store:
        if not options.dry_run:
            store.set_meta("campaign", {"name": c.name, "path": str(loaded.path), "campaign": c.model_dump(mode="json"),
                                        "base_case": loaded.base_data, "liggghts_version": loaded.liggghts_build})

        # 0. optional noise study at the base case ---------------------------------------
        if c.noise.seeds:
            result = _noise_stage(loaded, store, options, console)
            if result is None:
                return {"dry_run": True}
            out["noise"] = result
            if stop_after("noise"):
                return out

        # 1. screening -----------------------------------------------------------------
        factors = [f.factor for f in c.factors]
        screen_design = screening_design(c)
        planned = design_cases(loaded, "screening", screen_design)
        # common random numbers: the points of one seed share its packing, so the seed is a
        # block whose sum of squares is taken out of the error (randomized complete blocks)
        block = "seed" if seeds_are_blocks(planned) else None
        if warning := split_plot_warning(planned, "screening"):
            console.print(f"[yellow]warning:[/] {warning}", highlight=False)
        key = inputs_hash("screening", [p.result_key for p in planned], c.alpha, c.screening, block)

        def analyse_screening(table: pd.DataFrame) -> dict[str, Any]:
            screens = {r: analysis.screening_anova(table, factors, r, alpha=c.alpha, block=block) for r in responses}
            kept, reasons = keep_factors(screens, names, c.screening.keep, c.surface.min_factors, c.surface.max_factors)
            return {"design": screen_design.metadata(), "block": block,
                    "anova": {r: s.to_json() for r, s in screens.items()},
                    "kept": kept, "reasons": reasons, "fixed": {n: c.factor_spec(n).mid for n in names if n not in kept}}

        result = _case_stage(store, loaded, options, console, "screening", planned, key, options.drop_failed,
                             analyse_screening)
        if result is None:
            return {"dry_run": True}
        out["screening"] = result
        kept, fixed = result["kept"], result["fixed"]
        console.print(f"screening: going on with {', '.join(kept)}; fixed at mid levels: "
                      + (", ".join(f"{n} = {v:g}" for n, v in fixed.items()) or "none"), highlight=False)
        if stop_after("screening"):
            return out

        # 2. optional climbing test ------------------------------------------------------
        surface_factors = [_factor(loaded, n) for n in kept]
        if c.steepest_ascent.enabled:
            result = _steepest_ascent(loaded, store, options, console, kept, fixed, out["screening"])
            out["steepest_ascent"] = result
            if result.get("centre"):
                centre = result["centre"]
                surface_factors = [_recentred(loaded, f, centre[f.name]) for f in surface_factors]

        # 3. response surface ------------------------------------------------------------
        s = c.surface
        if s.design == "bbd" and len(surface_factors) >= 3:
            surf_design = doe.box_behnken(surface_factors, center=s.center, seed=s.seed, randomize=s.randomize)
        else:
            surf_design = doe.central_composite(surface_factors, center=s.center, seed=s.seed, randomize=s.randomize)
        planned = design_cases(loaded, "surface", surf_design, fixed=fixed)
        # common random numbers: fit the point means over the shared seeds (the seed-to-seed
        # noise the points share stays out of the residual; centre points keep pure error)
        per_point = len(c.replicate_seeds) if seeds_are_blocks(planned) else 1
        if warning := split_plot_warning(planned, "surface"):
            console.print(f"[yellow]warning:[/] {warning}", highlight=False)
        key = inputs_hash("surface", [p.result_key for p in planned], s, c.alpha, per_point)

        def analyse_surface(table: pd.DataFrame) -> dict[str, Any]:
            fits = {}
            table = point_means(table, responses) if per_point > 1 else table
            for r in responses:
                full = analysis.fit_surface(table, surface_factors, r, model=s.model)
                entry = {"full": full.to_json(), "equation_coded": full.equation("coded"),
                         "equation_natural": full.equation("natural")}
                if s.reduce:
                    red = analysis.reduce_terms(full, **_reduction(c))
                    entry.update(reduced=red.to_json(), reduced_equation_coded=red.equation("coded"),
                                 reduced_equation_natural=red.equation("natural"))
                fits[r] = entry
            return {"design": surf_design.metadata(), "fits": fits, "per_point": per_point,
                    "fitted_to": f"point means over {per_point} shared seeds" if per_point > 1 else "runs",
                    "factors": [{"name": f.name, "low": f.low, "high": f.high} for f in surface_factors]}

        result = _case_stage(store, loaded, options, console, "surface", planned, key, options.drop_failed,
                             analyse_surface)
        if result is None:
            return {"dry_run": True}
        out["surface"] = result
        if stop_after("surface"):
            return out

        # 4. desirability optimisation -------------------------------------------------
        key = inputs_hash("optimize", out["surface"], c.optimize, c.responses, c.response_sd)
        result = _stage_done(store, "optimize", key)
        if result is None:
            runs, _ = stage_table(store, "surface", responses, True)
            per_point = out["surface"].get("per_point", 1)
            table = point_means(runs, responses) if per_point > 1 else runs
            models = _surface_models(table, surface_factors, responses, s.model, s.reduce, _reduction(c))
            # fitted to means over shared seeds: the seed's own variance, for fresh-seed intervals
            seeds = {r: seedvar.seed_variance(models[r], runs) for r in responses} if per_point > 1 else {}
            bounds = _coded_bounds(surface_factors, c.optimize.widen)
            combos = {"all": responses} | ({f"{r} alone": [r] for r in responses} if len(responses) > 1 else {})
            # labels: "all" = every target together; "<response> alone" = that target only
            optima = {label: _optimum(c, models, surface_factors, bounds, rs, per_point, seeds)
                      for label, rs in combos.items()}
            result = {"optima": optima, "bounds_coded": {f.name: list(b) for f, b in zip(surface_factors, bounds)},
                      "seed_variance": {r: v.to_json() if v else None for r, v in seeds.items()},
                      "bands": bands.parameter_bands(models, surface_factors, bounds, c.responses, c.response_sd,
                                                     per_point, seed_variance=_variances(seeds))}
            store.save_stage("optimize", key, "done", result)
        out["optimize"] = result
        if stop_after("optimize"):
            return out

        # 5. verification runs: fresh seeds, verdict fixed before they run -------------
        optima = out["optimize"]["optima"]
        result = _verify_stage(loaded, store, options, console, "verify", optima, fixed, c.verify_seeds)
        if result is None:
            return {"dry_run": True}
        out["verify"] = result
        if stop_after("verify"):
            return out

        # 6. refinement rounds: while the all-targets optimum fails a verdict ---------------
        out["rounds"] = []
        for round_no in range(1, c.refine.max_rounds + 1):
            last, label = (out["rounds"][-1]["verify"], out["rounds"][-1]["label"]) if out["rounds"] \
                else (out["verify"], "all")
            if not failed_verdicts(last["table"], label):
                break
            result = _refine_round(loaded, store, options, console, round_no, surface_factors, fixed, out)
            if result is None:
                return {"dry_run": True}
            out["rounds"].append(result)
        out["verdict"] = final_verdict(out)
        if not options.dry_run:
            # which rounds belong to this answer (a stored refine stage of an earlier run
            # with other settings is not part of it)
            store.save_stage("verdict", inputs_hash("verdict", out["verify"], out["rounds"]), "done",
                             {"rounds": out["rounds"], "verdict": out["verdict"]})
        stop_after("refine")
    return out


def _noise_stage(loaded: LoadedCampaign, store: Store, options: RunOptions, console: Console
                 ) -> dict[str, Any] | None:
    """The base case over the noise stage's fresh seeds, each with its own fill: every
    index's mean, SD, CV and CI over them (``orchestrator.noise``). None on a dry run."""
    seeds = loaded.campaign.noise.seed_list
    planned = noise_cases(loaded.base_case, seeds, loaded.liggghts_build, loaded.allow_shell)
    key = inputs_hash(NOISE_STAGE, [p.result_key for p in planned])

    def analyse_noise(_table: pd.DataFrame) -> dict[str, Any]:
        results = store.results([p.case_id for p in planned])
        values = [noise.index_values(r.indices, r.packing) for r in results.values() if r.ok]
        return {"seeds": seeds, "usable": len(values), "summary": noise.noise_summary(values)}

    return _case_stage(store, loaded, options, console, NOISE_STAGE, planned, key, True, analyse_noise)


def _variances(seeds: dict[str, seedvar.SeedVariance | None]) -> dict[str, float]:
    return {r: v.variance for r, v in seeds.items() if v is not None}


def _optimum(c, models: dict[str, analysis.SurfaceFit], factors: list[doe.Factor], bounds: list[tuple[float, float]],
             rs: list[str], per_point: int, seeds: dict[str, seedvar.SeedVariance | None]) -> dict[str, Any]:
    """The desirability optimum for the targets ``rs`` with the predictions of every
    response there and the model's intervals for the mean of the verification runs (at
    fresh seeds: with ``seeds``' variance when the fit is to means over shared seeds)."""
    goal = {r: desirability.Goal(r, "target", target=t) for r, t in c.responses.items()}
    opt = desirability.optimize({r: models[r] for r in rs}, [goal[r] for r in rs], bounds_coded=bounds,
                                n_starts=c.optimize.n_starts, seed=c.optimize.seed,
                                n_alternatives=c.optimize.alternatives)
    entry = opt.to_json()
    # predictions of every response at this optimum (also those not optimised)
    x = np.array([[opt.coded[f.name] for f in factors]])
    entry["predicted"] = {r: float(models[r].predict(x)[0]) for r in c.responses}
    entry["intervals"] = {r: _intervals_at(models[r], opt.coded, len(c.verify_seeds), per_point, seeds.get(r))
                          for r in c.responses}
    return entry


def _verify_stage(loaded: LoadedCampaign, store: Store, options: RunOptions, console: Console, stage: str,
                  optima: dict[str, dict[str, Any]], fixed: dict[str, float], seeds: list[int]
                  ) -> dict[str, Any] | None:
    """Run every optimum at the fresh ``seeds``; the criterion goes into the store before
    the runs start. None on a dry run."""
    c = loaded.campaign
    responses = list(c.responses)
    labels = list(optima)
    points = [{**fixed, **optima[label]["optimum"]["natural"]} for label in labels]
    planned = point_cases(loaded, stage, points, seeds=seeds, own_packings=c.verify.packings == "own")
    tolerance = {r: c.verify.tolerance(r) for r in responses}
    criterion = {"seeds": seeds, "tolerance_pct": tolerance, "targets": c.responses, "packings": c.verify.packings,
                 "rule": "pass when |mean of the runs - measured| / measured x 100 <= tolerance_pct"}
    key = inputs_hash(stage, [p.result_key for p in planned], c.responses, criterion)
    if not options.dry_run and _stage_done(store, stage, key) is None:
        store.set_meta("verification_criterion" if stage == "verify" else f"verification_criterion_{stage}",
                       criterion)

    def analyse_verification(table: pd.DataFrame) -> dict[str, Any]:
        runs, simulated = {}, {}
        for i, label in enumerate(labels, start=1):
            rows = table[table["run"] == i]  # this optimum's fresh seeds
            if len(rows):
                runs[label] = {r: [float(v) for v in rows[r]] for r in responses}
                simulated[label] = {r: float(rows[r].mean()) for r in responses}
                simulated[label]["plate_stress"] = float(rows["plate_stress"].mean())
        intervals_at = {label: (optima[label].get("intervals") or {}) for label in labels}
        return {"points": dict(zip(labels, points)), "simulated": simulated, "runs": runs, "criterion": criterion,
                "table": verification_table(optima, runs, c.responses, tolerance, intervals_at)}

    return _case_stage(store, loaded, options, console, stage, planned, key, True, analyse_verification)


def local_box(factors: list[doe.Factor], bounds: list[tuple[float, float]], centre_natural: dict[str, float],
              half_width: float) -> tuple[list[float], list[float]]:
    """Centre and half width (coded units of ``factors``) of a refinement round's local
    ranges (pure): ``half_width`` around the optimum, moved inwards so that the ranges
    stay inside the optimisation ``bounds`` and narrowed where those are narrower."""
    centre, half = [], []
    for f, (lo, hi) in zip(factors, bounds):
        h = min(half_width, (hi - lo) / 2)
        x = float(f.to_coded(centre_natural[f.name]))
        centre.append(min(max(x, lo + h), hi - h))
        half.append(h)
    return centre, half


def _points_inside(frames: list[pd.DataFrame], factors: tuple[doe.Factor, ...]) -> pd.DataFrame:
    """The design points (one row each) of several stages that lie inside the ranges of
    ``factors`` (to a relative 1e-9 of each range), numbered 1.. in order."""
    table = pd.concat(frames, ignore_index=True)
    inside = np.ones(len(table), dtype=bool)
    for f in factors:
        eps = 1e-9 * (f.high - f.low)
        inside &= (table[f.name] >= f.low - eps).to_numpy() & (table[f.name] <= f.high + eps).to_numpy()
    table = table[inside].reset_index(drop=True)
    table["run"] = np.arange(1, len(table) + 1)
    return table


def _refine_round(loaded: LoadedCampaign, store: Store, options: RunOptions, console: Console, round_no: int,
                  factors: list[doe.Factor], fixed: dict[str, float], out: dict[str, Any]) -> dict[str, Any] | None:
    """One refinement round: a local design on narrowed ranges around the last
    all-targets optimum (in the design's shared seeds), a surface fitted to every design
    point inside those ranges, its all-targets optimum there, verified on fresh seeds."""
    c = loaded.campaign
    responses = list(c.responses)
    s = c.surface
    previous = out["rounds"][-1]["optimum"] if out["rounds"] else out["optimize"]["optima"]["all"]
    bounds = _coded_bounds(factors, c.optimize.widen)
    centre, half = local_box(factors, bounds, previous["optimum"]["natural"], c.refine.half_width ** round_no)
    local = doe.local_factors(factors, centre, half)
    kind = c.refine.design if c.refine.design != "bbd" or len(local) >= 3 else "ccd"
    if kind == "bbd":
        local_design = doe.box_behnken(local, center=c.refine.center, seed=s.seed, randomize=s.randomize)
    elif kind == "ccd":
        local_design = doe.central_composite(local, center=c.refine.center, alpha="faced", seed=s.seed,
                                             randomize=s.randomize)
    else:
        local_design = doe.full_factorial(local, center=c.refine.center, seed=s.seed, randomize=s.randomize)
    stage = f"refine{round_no}"
    planned = design_cases(loaded, stage, local_design, fixed=fixed)
    per_point = out["surface"].get("per_point", 1)
    earlier = ["surface", *(f"refine{k}" for k in range(1, round_no))]
    key = inputs_hash(stage, [p.result_key for p in planned], earlier, [r["key"] for r in out["rounds"]],
                      out["surface"], s, c.refine, c.optimize, c.responses, c.response_sd, c.alpha)
    if _stage_done(store, stage, key, options) is None:
        console.print(f"[bold]refinement round {round_no}[/]: the all-targets optimum failed its verdict; a local "
                      f"{kind} around it on " + ", ".join(f"{f.name} {f.low:.4g}..{f.high:.4g}" for f in local),
                      highlight=False)

    def analyse_round(table: pd.DataFrame) -> dict[str, Any]:
        frames = []
        for name in [*earlier, stage]:
            rows = table if name == stage else stage_table(store, name, responses, True)[0]
            frames.append(point_means(rows, responses) if per_point > 1 else rows)
        points = _points_inside(frames, local)
        model = s.model if len(points) > len(analysis.model_terms([f.name for f in local], s.model)) + 1 else "auto"
        models = _surface_models(points, list(local), responses, model, s.reduce, _reduction(c))
        inner = [(-1.0, 1.0)] * len(local)
        # the packing seed's variance is the design's (a round's few points add little to it)
        seeds = {r: seedvar.SeedVariance.from_json(v)
                 for r, v in (out["optimize"].get("seed_variance") or {}).items()}
        optimum = _optimum(c, models, list(local), inner, responses, per_point, seeds)
        return {"round": round_no, "key": key, "label": f"all, round {round_no}", "design": local_design.metadata(),
                "factors": [{"name": f.name, "low": f.low, "high": f.high} for f in local], "points_fitted": len(points),
                "fits": {r: {"model": m.model, "terms": len(m.terms), "r2": m.r2, "std_dev": m.std_dev,
                             "equation_natural": m.equation("natural")} for r, m in models.items()},
                "optimum": optimum,
                "bands": bands.parameter_bands(models, list(local), inner, c.responses, c.response_sd, per_point,
                                               seed_variance=_variances(seeds))}

    result = _case_stage(store, loaded, options, console, stage, planned, key, options.drop_failed, analyse_round)
    if result is None:
        return None
    verify = _verify_stage(loaded, store, options, console, f"verify{round_no}", {result["label"]: result["optimum"]},
                           fixed, c.round_verify_seeds(round_no))
    if verify is None:
        return None
    return {**result, "verify": verify}


def _case_stage(store: Store, loaded: LoadedCampaign, options: RunOptions, console: Console, name: str,
                planned: list[PlannedCase], key: str, drop_failed: bool,
                analyse: Callable[[pd.DataFrame], dict[str, Any]]) -> dict[str, Any] | None:
    """One stage that runs cases: its stored result if its inputs are unchanged, else run
    what is missing, analyse the finished rows, store the result. None on a dry run."""
    result = _stage_done(store, name, key, options)
    if result is not None:
        return result
    run_stage_cases(loaded, store, name, planned, options, console)
    if options.dry_run:
        return None
    table, dropped = stage_table(store, name, list(loaded.campaign.responses), drop_failed)
    result = {**analyse(table), "dropped": dropped}
    store.save_stage(name, key, "done", result)
    return result


def _surface_models(table: pd.DataFrame, factors: list[doe.Factor], responses: list[str], model: str,
                    reduce: bool | str, reduction: dict[str, Any]) -> dict[str, analysis.SurfaceFit]:
    fits = {}
    for r in responses:
        fit = analysis.fit_surface(table, factors, r, model=model)
        fits[r] = analysis.reduce_terms(fit, **reduction) if reduce else fit
    return fits


def _reduction(c) -> dict[str, Any]:
    return reduction_args(c.surface.model_dump(), c.alpha)


def reduction_args(surface: dict[str, Any], alpha: float) -> dict[str, Any]:
    """reduce_terms' arguments from a campaign's ``[surface]`` (as stored): ``reduce`` =
    true (backward at alpha) or a mode, ``alpha_out`` (default: alpha), ``hierarchical``."""
    reduce = surface.get("reduce", True)
    alpha_out = surface.get("alpha_out")
    return {"alpha": alpha_out if alpha_out is not None else alpha,
            "mode": reduce if isinstance(reduce, str) else "backward",
            "hierarchical": bool(surface.get("hierarchical", False))}


def surface_models(table: pd.DataFrame, surface_result: dict[str, Any], campaign: dict[str, Any]
                   ) -> dict[str, analysis.SurfaceFit]:
    """The surface fits the optimiser uses, from the surface stage's finished rows, its
    stored result and the stored campaign (pure): point means when the seeds were shared,
    the campaign's model and reduction."""
    responses = list(campaign.get("responses") or {})
    surface = campaign.get("surface", {})
    per_point = surface_result.get("per_point", 1)
    table = point_means(table, responses) if per_point > 1 else table
    factors = [doe.Factor(f["name"], f["low"], f["high"]) for f in surface_result["factors"]]
    return _surface_models(table, factors, responses, surface.get("model", "quadratic"), surface.get("reduce", True),
                           reduction_args(surface, campaign.get("alpha", 0.05)))


def _intervals_at(fit: analysis.SurfaceFit, coded: dict[str, float], m: int, per_point: int,
                  seed: seedvar.SeedVariance | None = None) -> dict[str, Any]:
    """The model's intervals at an optimum for the mean of the ``m`` verification runs:
    prediction interval (pi_*), confidence interval of the mean response (mean_ci_*),
    tolerance interval (tolerance_*), the packing seed's SD in them (pi_seed_sd, None when
    the fit's residual holds it or it could not be estimated) and the prediction's df;
    empty when the fit has no residual df."""
    try:
        ci = intervals.confirmation_intervals(fit, coded, m=m, per_point=per_point, seed=seed)
    except ConfigError:
        return {}
    return {"pi_low": ci.prediction_interval[0], "pi_high": ci.prediction_interval[1],
            "pi_seed_sd": None if ci.seed is None else ci.seed.sd, "pi_df": ci.df_prediction,
            "mean_ci_low": ci.confidence_interval[0], "mean_ci_high": ci.confidence_interval[1],
            "tolerance_low": ci.tolerance_interval[0], "tolerance_high": ci.tolerance_interval[1]}


def _coded_bounds(factors: list[doe.Factor], widen: dict[str, tuple[float, float]]) -> list[tuple[float, float]]:
    """Coded optimisation bounds: -1..+1, or the widened natural range in coded units."""
    out = []
    for f in factors:
        if f.name in widen:
            lo, hi = widen[f.name]
            out.append((float(f.to_coded(lo)), float(f.to_coded(hi))))
        else:
            out.append((-1.0, 1.0))
    return out


def _recentred(loaded: LoadedCampaign, f: doe.Factor, centre: float) -> doe.Factor:
    """The factor's range moved to ``centre``, narrowed (by 20 % steps) until both ends
    give valid cases (e.g. a Poisson's ratio below 0.5)."""
    half = f.half_range
    for _ in range(20):
        try:
            for level in (centre - half, centre + half):
                case_at(loaded.base_data, {f.name: level}, f"{f.name} = {level:g}")
            return doe.Factor(f.name, centre - half, centre + half)
        except ConfigError:
            half *= 0.8
    raise ConfigError(f"steepest ascent: no valid range around {f.name} = {centre:g}")


def _steepest_ascent(loaded, store, options, console, kept, fixed, screening) -> dict[str, Any]:
    """The climbing test: from the screening's first-order fit of the first response, step
    along the path towards its target; the step whose simulated responses lie closest to
    the targets (summed relative error) becomes the centre of the surface design."""
    c = loaded.campaign
    response, target = next(iter(c.responses.items()))
    coeffs = screening["anova"][response]["coefficients"]
    mean = coeffs.get("Intercept", coeffs.get("intercept", 0.0))
    direction = 1.0 if target > mean else -1.0
    grad = np.array([direction * coeffs.get(n, 0.0) for n in kept])
    norm = float(np.linalg.norm(grad))
    if norm == 0:
        return {"skipped": "no gradient"}
    unit = grad / norm
    specs = [c.factor_spec(n) for n in kept]
    points = []
    for k in range(1, c.steepest_ascent.steps + 1):
        coded = unit * c.steepest_ascent.step * k
        points.append({**fixed, **{s.name: s.mid + x * 0.5 * (s.high - s.low) for s, x in zip(specs, coded)}})
    planned = point_cases(loaded, "steepest_ascent", points)
    key = inputs_hash("steepest_ascent", [p.result_key for p in planned])

    def analyse_climb(table: pd.DataFrame) -> dict[str, Any]:
        best, best_err = None, math.inf
        for i, point in enumerate(points, start=1):
            rows = table[table["run"] == i]
            if not len(rows):
                continue
            err = sum(abs(rows[r].mean() - t) / abs(t) for r, t in c.responses.items())
            if err < best_err:
                best, best_err = point, err
        return {"path": points, "centre": {n: best[n] for n in kept} if best else None, "error": best_err}

    return _case_stage(store, loaded, options, console, "steepest_ascent", planned, key, True, analyse_climb) or {}


def status(loaded: LoadedCampaign) -> dict[str, Any]:
    """Where a campaign stands: stages done, cases per status (from the store alone)."""
    if not loaded.store_path.exists():
        return {"store": str(loaded.store_path), "stages": [], "cases": {}}
    with Store(loaded.store_path) as store:
        table = store.results_table()
        counts = {}
        if len(table):
            for (stage, st), n in table.groupby(["stage", "status"]).size().items():
                counts.setdefault(stage, {})[st] = int(n)
        failures = [] if not len(table) else [
            {"stage": r.stage, "run": r.run, "replicate": r.replicate, "case_id": r.case_id, "status": r.status,
             "reason": r.reason} for r in table[~table["status"].isin(["ok", "pending"])].itertuples()]
        verdict = (store.stage("verdict") or {}).get("result") or {}
        return {"store": str(loaded.store_path), "stages": store.stages(), "cases": counts, "failures": failures,
                "verdict": verdict.get("verdict")}


# --- the noise study: one case over N packing seeds -----------------------------------------

NOISE_STAGE = "noise"


def noise_cases(case: cfg.Case, seeds: list[int], build: str | None = None,
                allow_shell: bool = False) -> list[PlannedCase]:
    """The case at each packing seed, as planned runs of the ``noise`` stage (pure);
    ``build``: the LIGGGHTS version line, part of each run key."""
    out = []
    for i, seed in enumerate(seeds, start=1):
        # the fields as given: a full dump would hold both radius and size_distribution
        # (or volume_fraction and count), which a case refuses
        data = case.model_dump(mode="json", exclude_unset=True)
        data.setdefault("particles", {})["seed"] = seed
        c = cfg.case_from_dict(data, f"{case.name} seed {seed}")
        deck = render_case(c, allow_shell=allow_shell, build=build)
        out.append(PlannedCase(NOISE_STAGE, i, 1, seed, {}, {}, c, deck.case_id, run_key=deck.run_key,
                               ranks=c.execution.np))
    return out


def noise_study(case: cfg.Case, seeds: list[int], workdir: Path, options: RunOptions,
                half_width_pct: float | None = None, console: Console | None = None,
                allow_shell: bool = False) -> dict[str, Any]:
    """Run ``case`` over ``seeds`` (finished seeds in ``workdir``'s store are skipped) and
    summarise every index over them (``orchestrator.noise``). Everything lives in
    ``workdir``: ``noise.sqlite`` and ``cases/CASEID/``."""
    console = console or Console(stderr=True)
    workdir = Path(workdir)
    build = launch.liggghts_version()
    planned = noise_cases(case, seeds, build, allow_shell)
    store_path = workdir / "noise.sqlite"
    if options.dry_run and not store_path.exists():
        store_path = ":memory:"
    else:
        workdir.mkdir(parents=True, exist_ok=True)
    with Store(store_path) as store:
        plan = plan_cases(planned, store.results(), options.retry_failed)
        _print_plan(NOISE_STAGE, planned, plan, console, detail=options.dry_run)
        if options.dry_run:
            return {"dry_run": True, "to_run": len(plan.run) + len(plan.retry)}
        store.set_design_points(NOISE_STAGE, [
            {"run": p.run, "replicate": 1, "seed": p.seed, "case_id": p.case_id, "coded": {}, "natural": {},
             "parameters": p.case.model_dump(mode="json"), "case_dir": workdir / "cases" / p.case_id}
            for p in planned])
        pending = [p for p in plan.reevaluate if not _reevaluate(store, workdir / "cases" / p.case_id, p)]
        todo = []
        for p in pending + plan.run + plan.retry:
            directory = workdir / "cases" / p.case_id
            harvested = _harvest(directory, p.case_id) if p in plan.run else None
            if harvested is not None and _sync_index_settings(directory, p):
                store.record_result(*evaluate(directory, harvested), executor="harvested", run_key=p.run_key)
                continue
            if not _sync_index_settings(directory, p):
                write_case_dir(render_case(p.case, allow_shell=allow_shell, build=build), directory)
            todo.append(directory)
        run_keys = {workdir / "cases" / p.case_id: p.run_key for p in planned}
        if todo:
            executor = LocalExecutor(jobs=options.jobs, ranks_per_case=case.execution.np,
                                     processes_per_case=2 if case.protocol.early_stop else 1,
                                     timeout=case.execution.timeout, retries=0)
            with CaseProgress(NOISE_STAGE, len(todo), console=console, live=options.live_progress) as progress:
                def finished(case_dir: Path, record: RunRecord, indices: dict | None) -> None:
                    store.record_result(record, indices, run_key=run_keys.get(Path(case_dir)))
                    summary = ""
                    if indices and indices.get("velocity") is not None:
                        summary = f"v = {indices['velocity']:.0f} m/s, f = {indices['dominant_frequency']:.0f} Hz"
                    progress.finished(case_dir, record.status, record.reason, record.wall_time, summary)

                executor.run(todo, finished, on_started=progress.started)
        results = store.results([p.case_id for p in planned])
        wall = dict(zip(*(store.results_table(NOISE_STAGE)[k] for k in ("case_id", "wall_time"))))
    runs = []
    for p in planned:
        row = results.get(p.case_id)
        entry = {"seed": p.seed, "case_id": p.case_id, "status": row.status if row else "pending",
                 "reason": row.reason if row else "", "wall_time": None, "values": None}
        if row is not None and row.status == "ok":
            entry["values"] = noise.index_values(row.indices, row.packing)
            entry["wall_time"] = wall.get(p.case_id)
        runs.append(entry)
    usable = [r for r in runs if r["values"] is not None]
    costs = [r["wall_time"] for r in usable if r["wall_time"] is not None]
    return {"case": case.name, "parameters": case.model_dump(mode="json"), "seeds": list(seeds),
            "workdir": str(workdir), "runs": runs, "usable": len(usable),
            # core seconds per run: wall time x ranks (the precision-per-cost yardstick)
            "core_seconds_per_run": float(np.mean(costs)) * case.execution.np if costs else None,
            "summary": noise.noise_summary([r["values"] for r in usable], half_width_pct)}
