"""The calibration report: a self-contained HTML page (PNG figures beside it) and a
Markdown summary, made from the campaign store alone (nothing is rerun).

Layers (see docs/report.md):

* :func:`read_store` - the one read of the SQLite store (through ``Store`` methods) and of
  the few case-directory files the report shows: a plain ``Snapshot`` of the meta row,
  every stage's result JSON, the results tables and the per-case result rows.
* :mod:`orchestrator.report_sections` - the sections, pure: snapshot in, tables
  (``Table``: title, columns, rows of strings, note) out, listed in page order in
  ``SECTIONS``.
* :func:`make_figures` - the side effect: PNGs via :mod:`orchestrator.plots_report`;
  surfaces are refitted from the stored surface table exactly as the pipeline did
  (:func:`orchestrator.calibrate.surface_models`) for the contour maps and curves.
* :func:`write_report` - renders ``templates/report/*.j2`` with a Jinja environment of
  its own (autoescape on for HTML) and writes ``report.html``, ``summary.md`` and
  ``figures/*.png`` into the output directory.
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any, Mapping

import jinja2

from orchestrator import __version__, desirability, templating
from orchestrator import plots_report as pr
from orchestrator.calibrate import surface_models
from orchestrator.casedir import try_read_case_json, write_atomic
from orchestrator.errors import ConfigError
from orchestrator.evaluate import case_signal_and_indices, signal_preview
from orchestrator.plots_report import Axis
from orchestrator.report_sections import (  # noqa: F401 - re-exported: the report's public names
    FIELD_NAMES, PARAM_UNITS, RESPONSE_NAMES, SECTIONS, Snapshot, Table, base_case_hash, bench_section,
    design_table, display_unit, failures_section, fmt, fmt_p, optimize_section, response_heading, screening_section,
    sections, signal_cases, stage_result, stages_section, surface_section, verify_section)
from orchestrator.store import Store


def template_dir() -> Path:
    """``templates/report`` of the packaged templates (checkout or wheel)."""
    return templating.packaged_template_dir() / "report"


# --- reading ---------------------------------------------------------------------------------


def read_store(store_path: Path) -> Snapshot:
    """Read the campaign store (read-only use; nothing is written) and, from the case
    directories that still exist, their asdem versions and (when the store has none) the
    LIGGGHTS version line."""
    store_path = Path(store_path)
    if not store_path.exists():
        raise ConfigError(f"{store_path}: no campaign store (run asdem calibrate first)")
    with Store(store_path) as store:
        meta = store.meta("campaign") or {}
        stages = {}
        for s in store.stages():
            stages[s["name"]] = store.stage(s["name"])
        all_table = store.results_table()
        tables = {st: g.reset_index(drop=True) for st, g in all_table.groupby("stage")} if len(all_table) else {}
        results = store.result_rows()
        case_dirs = store.case_dirs()
        attempts: dict[str, list[dict[str, Any]]] = {}
        for a in store.attempts():
            attempts.setdefault(a["case_id"], []).append(a)
        extra = {k: store.meta(k) for k in ("liggghts_version",)}
    meta = dict(meta)
    meta.update({k: v for k, v in extra.items() if v is not None})
    return Snapshot(store_path, meta, stages, tables, results, case_dirs, attempts,
                    case_asdem_versions=_case_asdem_versions(case_dirs),
                    liggghts_version_from_cases=None if meta.get("liggghts_version")
                    else _liggghts_version_from_cases(case_dirs))


def _case_asdem_versions(case_dirs: Mapping[str, str]) -> set[str]:
    metas = (try_read_case_json(Path(d)) for d in case_dirs.values())
    return {str(meta.get("asdem_version")) for meta in metas if meta is not None}


def _liggghts_version_from_cases(case_dirs: Mapping[str, str]) -> str | None:
    """The version line LIGGGHTS writes at the top of its log, from the first readable
    case directory (the store itself does not record it)."""
    for d in case_dirs.values():
        log = Path(d) / "log.packing"
        try:
            with open(log) as fh:
                for _ in range(5):
                    line = fh.readline()
                    m = re.search(r"LIGGGHTS \((Version [^)]*)\)", line)
                    if m:
                        return m.group(1) + " (from a case log)"
        except OSError:
            continue
    return None


def signal_preview_of(snap: Snapshot, case_id: str) -> tuple[dict[str, Any] | None, dict[str, Any] | None, str]:
    """(preview {time, force}, indices JSON, source note) for a case: the stored
    ``signal_preview``; else the case directory's receiver files if it still exists."""
    res = snap.results.get(case_id)
    ind = (res or {}).get("indices")
    if ind and ind.get("signal_preview"):
        return ind["signal_preview"], ind, "signal from the store"
    d = snap.case_dirs.get(case_id)
    if d and Path(d).is_dir():
        try:
            sig, fresh = case_signal_and_indices(d)
            return signal_preview(sig.time, sig.force), ind or fresh.to_json(), f"signal read from {d}"
        except Exception as exc:  # noqa: BLE001 - a broken case dir only loses this plot
            return None, ind, f"signal unavailable: {exc}"
    return None, ind, "signal unavailable: not in the store and the case directory is gone"


# --- figures (side effects) -------------------------------------------------------------------


def factor_axes(campaign: Mapping[str, Any]) -> dict[str, Axis]:
    """Factor name -> how figures show it (name with symbol, display unit and scale)."""
    out = {}
    for f in campaign.get("factors", []):
        name, unit = FIELD_NAMES.get(f["name"], (f["name"].split(".")[-1].replace("_", " "), ""))
        name = f.get("label") or name
        unit = f.get("unit") or unit
        disp, scale = display_unit(unit, [f["low"], f["high"]])
        out[f["name"]] = Axis(name, disp, scale)
    return out


def response_axes(campaign: Mapping[str, Any]) -> dict[str, Axis]:
    out = {}
    for r, target in (campaign.get("responses") or {}).items():
        name, unit = RESPONSE_NAMES.get(r, (r, ""))
        disp, scale = display_unit(unit, [target])
        out[r] = Axis(name, disp, scale)
    return out


def _refit(snap: Snapshot) -> dict[str, Any] | None:
    """The surface fits the optimiser used, refitted from the stored surface table."""
    res = stage_result(snap, "surface")
    t = snap.tables.get("surface")
    if res is None or t is None:
        return None
    campaign = snap.meta.get("campaign", {})
    responses = list(campaign.get("responses") or {})
    table = t[(t["status"] == "ok") & t[responses].notna().all(axis=1)].reset_index(drop=True)
    return surface_models(table, res, campaign)


def make_figures(snap: Snapshot, fig_dir: Path) -> dict[str, Any]:
    """Write every figure; returns {kind: [(caption, file name)]}."""
    fig_dir.mkdir(parents=True, exist_ok=True)
    for old in fig_dir.glob("*.png"):
        old.unlink()
    campaign = snap.meta.get("campaign", {})
    fax = factor_axes(campaign)
    rax = response_axes(campaign)
    targets = campaign.get("responses") or {}
    out: dict[str, list[dict[str, str]]] = {"signals": [], "pareto": [], "pva": [], "curves": [], "contours": [],
                                            "verify": []}

    for k, (title, cid) in enumerate(signal_cases(snap)):
        preview, ind, source = signal_preview_of(snap, cid)
        if ind is None:
            out["signals"].append({"caption": f"{title}, case {cid}: no indices stored", "file": ""})
            continue
        name = f"signal_{k:02d}_{cid}.png"
        pr.signal_figure(preview, ind, fig_dir / name, f"{title}, case {cid}")
        out["signals"].append({"caption": f"{title}, case {cid} ({source})", "file": name})

    scr = stage_result(snap, "screening")
    if scr is not None:
        labels = {n: fax[n].name for n in fax}
        for r, a in scr["anova"].items():
            name = f"pareto_{r}.png"
            pr.pareto_figure(a, labels, rax.get(r, Axis(r, "")), fig_dir / name)
            out["pareto"].append({"caption": f"Screening: standardised effects on {rax[r].name}", "file": name})

    fits = _refit(snap)
    opt = stage_result(snap, "optimize")
    if fits:
        surface = stage_result(snap, "surface") or {}
        stored = surface.get("fits", {})
        for r, fit in fits.items():
            name = f"pred_vs_actual_{r}.png"
            pr.predicted_vs_actual_figure(fit.y, fit.fitted, rax[r], fig_dir / name, fit.r2)
            kind = "reduced" if stored.get(r, {}).get("reduced") else "full"
            out["pva"].append({"caption": f"Predicted vs actual, {kind} model: {rax[r].name}", "file": name})
        hold = opt["optima"]["all"]["optimum"]["coded"] if opt and "all" in opt["optima"] else {}
        bounds = opt.get("bounds_coded", {}) if opt else {}
        for r, fit in fits.items():
            name = f"curves_{r}.png"
            pr.response_curves_figure(fit, fax, rax[r], hold, bounds, fig_dir / name, target=targets.get(r))
            out["curves"].append({"caption": f"One-factor curves of {rax[r].name}", "file": name})
        if opt and len(next(iter(fits.values())).names) >= 2:
            for label, o in opt["optima"].items():
                rs = list(targets) if label == "all" else [label.removesuffix(" alone")]
                rs = [r for r in rs if r in fits]
                goals = [desirability.Goal(r, "target", target=targets[r]) for r in rs]
                name = "contours_" + re.sub(r"[^A-Za-z0-9]+", "_", label) + ".png"
                what = "both indices together" if label == "all" else f"{rax[rs[0]].name} alone"
                # the targets' bands (as the optimize stage computed them) on the maps
                band = {"targets": {r: targets[r] for r in rs}, "sd": campaign.get("response_sd") or {},
                        "per_point": surface.get("per_point", 1)}
                pr.desirability_maps_figure({r: fits[r] for r in rs}, goals, fax, o["optimum"]["coded"],
                                            o.get("bounds_coded") or bounds, o["optimum"]["natural"],
                                            f"Desirability for {what} (D at optimum = {o['desirability']:.3f})",
                                            fig_dir / name, band=band)
                out["contours"].append({"caption": f"Desirability contour maps: {what}; hatched: the parameter "
                                                   "points whose predictions lie within every target's band",
                                        "file": name})
    ver = stage_result(snap, "verify")
    if ver is not None and ver.get("table"):
        name = "verification.png"
        rounds = (stage_result(snap, "verdict") or {}).get("rounds") or []
        rows = [*ver["table"], *(row for r in rounds for row in r["verify"]["table"])]
        pr.verification_figure(rows, rax, fig_dir / name)
        out["verify"].append({"caption": "Verification: predicted, simulated and measured indices", "file": name})
    return out


# --- writing ----------------------------------------------------------------------------------


def report_context(snap: Snapshot) -> dict[str, Any]:
    """Everything the templates show except the figures: every section of
    ``report_sections.SECTIONS`` by its key, and the page's header and helpers."""
    campaign = snap.meta.get("campaign", {})
    return {
        "name": snap.meta.get("name", "campaign"),
        "generated": time.strftime("%Y-%m-%d %H:%M:%S"),
        "asdem_version": __version__,
        **sections(snap),
        "responses": campaign.get("responses") or {},
        "response_heading": response_heading,
        "fmt": fmt,
    }


def _environment() -> jinja2.Environment:
    """The report's environment (sandboxed, see ``templating``): autoescape for HTML
    (names and reasons come from users and logs), none for Markdown."""
    return templating.environment(
        [template_dir()], keep_trailing_newline=False,
        autoescape=jinja2.select_autoescape(enabled_extensions=("html", "html.j2"), default_for_string=False))


_NUMBER = re.compile(r"^[-+]?(\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)?$|^–$|^< 0\.0001$")


def _is_number_text(v: Any) -> bool:
    """A table cell that holds a formatted number (right-aligned in HTML)."""
    return bool(_NUMBER.match(str(v)))


def _md_cell(v: Any) -> str:
    return str(v).replace("|", "\\|").replace("\n", " ")


def write_report(store_path: Path, out_dir: Path) -> dict[str, Path]:
    """Write ``report.html``, ``summary.md`` and ``figures/*.png`` into ``out_dir`` from
    the store at ``store_path``; returns {"html", "markdown", "figures"} paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    snap = read_store(Path(store_path))
    ctx = report_context(snap)
    ctx["figures"] = make_figures(snap, out_dir / "figures")
    env = _environment()
    env.filters["md"] = _md_cell
    env.tests["number_text"] = _is_number_text
    html = out_dir / "report.html"
    md = out_dir / "summary.md"
    for path, template in ((html, "report.html.j2"), (md, "summary.md.j2")):
        write_atomic(path, templating.render_template(env, template, ctx, "report template"))
    return {"html": html, "markdown": md, "figures": out_dir / "figures"}
