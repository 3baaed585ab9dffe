"""The report's sections: one function per section, the campaign's snapshot in, tables
(``Table``: title, columns, rows of strings, note) and text out.

Pure given the snapshot: :func:`orchestrator.report.read_store` reads the store (through
``Store`` methods) and the few case-directory files the report shows into a
:class:`Snapshot` once; nothing here opens the store, reads a case directory, draws a
figure or writes a file. Numbers are written with :func:`fmt` (6 significant digits).

:data:`SECTIONS` lists the sections in page order (``(context key, function)``);
:func:`sections` runs them. A new section is a function ``Snapshot -> value`` added to
that list and shown by the templates (``templates/report/*.j2``) under its key.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import pandas as pd

from orchestrator import __version__
from orchestrator import config as cfg
from orchestrator.bands import band_kinds
from orchestrator.render import case_id
from orchestrator.verdict import final_verdict

# readable names of the case-file fields a campaign can vary (a campaign's own
# ``label`` / ``unit`` win over these)
FIELD_NAMES = {
    "soil.poisson_ratio": ("Poisson's ratio nu", ""),
    "soil.shear_modulus": ("shear modulus G", "Pa"),
    "soil.density": ("density rho", "kg/m3"),
    "soil.restitution": ("restitution e (soil-soil)", ""),
    "soil.friction": ("static friction mu_s (soil-soil)", ""),
    "soil.rolling_friction": ("rolling friction mu_r (soil-soil)", ""),
}
RESPONSE_NAMES = {
    "velocity": ("wave velocity c", "m/s"),
    "dominant_frequency": ("dominant frequency f", "Hz"),
    "arrival_time": ("arrival time", "s"),
    "whole_record_frequency": ("whole-record frequency", "Hz"),
}
# SI unit of a case parameter by its key (bench table)
PARAM_UNITS = {
    "height": "m", "length": "m", "thickness": "m", "radius": "m", "amplitude": "m", "diameter": "m", "centre_height": "m",
    "shear_modulus": "Pa", "density": "kg/m3", "plate_speed": "m/s", "frequency": "Hz",
    "seating_stress": "Pa", "seating_speed": "m/s", "settled_speed": "m/s", "insertion_speed": "m/s",
    "fill_time_step": "s", "wave_time_step": "s", "fill_duration": "s", "hold_duration": "s", "relax_duration": "s",
    "baseline": "s", "record_length": "s", "sampling_interval": "s", "min_plausible_velocity": "m/s",
    "timeout": "s", "vtk_interval": "s", "vtk_wave_interval": "s",
}
BENCH_SECTIONS = ("box", "particles", "soil", "steel", "pzt", "contacts", "protocol", "excitation", "receiver",
                  "indices")
STAGE_TITLES = {"noise": "noise (base case)", "screening": "screening", "steepest_ascent": "steepest ascent", "surface": "response surface",
                "verify": "verification", **{f"refine{k}": f"refinement round {k}" for k in range(1, 11)},
                **{f"verify{k}": f"verification, round {k}" for k in range(1, 11)}}


def fmt(v: Any, digits: int = 6) -> str:
    """A number as text (``digits`` significant digits); None / NaN as an en dash."""
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        if isinstance(v, float) and not math.isfinite(v):
            return "–"
        if isinstance(v, int):
            return str(v)
        return f"{v:.{digits}g}"
    return str(v)


def fmt_p(p: Any) -> str:
    if p is None or not isinstance(p, (int, float)) or not math.isfinite(p):
        return "–"
    return "< 0.0001" if p < 1e-4 else f"{p:.4f}"


@dataclass
class Table:
    title: str
    columns: list[str]
    rows: list[list[str]]
    note: str = ""
    #: per row: "ok" | "bad" | "" (row styling)
    marks: list[str] = field(default_factory=list)


@dataclass
class Snapshot:
    """Everything the report needs, read once from the store."""

    store_path: Path
    meta: dict[str, Any]
    stages: dict[str, dict[str, Any]]  # name -> {status, inputs_hash, finished_at, result}
    tables: dict[str, pd.DataFrame]  # stage -> results table
    results: dict[str, dict[str, Any]]  # case id -> results row (indices, packing parsed)
    case_dirs: dict[str, str]
    attempts: dict[str, list[dict[str, Any]]]
    #: ``asdem_version`` of the readable case directories' ``case.json``
    case_asdem_versions: set[str] = field(default_factory=set)
    #: the LIGGGHTS version line of the first readable case log, when the store has none
    liggghts_version_from_cases: str | None = None


# --- names and units -------------------------------------------------------------------------


def display_unit(unit: str, values: list[float]) -> tuple[str, float]:
    """A readable unit for SI values: GPa / MPa for Pa, kHz for Hz, us for s."""
    m = max((abs(v) for v in values if isinstance(v, (int, float)) and math.isfinite(v)), default=0.0)
    if unit == "Pa":
        if m >= 1e9:
            return "GPa", 1e-9
        if m >= 1e6:
            return "MPa", 1e-6
        if m >= 1e3:
            return "kPa", 1e-3
    if unit == "Hz" and m >= 1e3:
        return "kHz", 1e-3
    if unit == "s" and 0 < m < 1e-3:
        return "us", 1e6
    return unit, 1.0


def factor_heading(name: str, campaign: Mapping[str, Any]) -> str:
    """Column heading of a factor: readable name and SI unit, e.g. ``shear modulus G (Pa)``."""
    spec = next((f for f in campaign.get("factors", []) if f["name"] == name), {})
    label, unit = FIELD_NAMES.get(name, (name, ""))
    label = spec.get("label") or label
    unit = spec.get("unit") or unit
    return f"{label} ({unit or '-'})"


def response_heading(r: str) -> str:
    name, unit = RESPONSE_NAMES.get(r, (r, ""))
    return f"{name} ({unit or '-'})"


# --- sections ----------------------------------------------------------------------------------


def base_case_hash(base_case: Mapping[str, Any]) -> tuple[str, str]:
    """(case id of the validated base case, sha256 of its raw TOML data as sorted JSON)."""
    raw = hashlib.sha256(json.dumps(base_case, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
    try:
        cid = case_id(cfg.case_from_dict(dict(base_case), "base case"))
    except Exception as exc:  # noqa: BLE001 - a base case this version no longer accepts is reported, not fatal
        cid = f"not valid under asdem {__version__}: {str(exc).splitlines()[0]}"
    return cid, raw


def _full_base_case(base_case: Mapping[str, Any]) -> dict[str, Any]:
    """The base case with every default filled in (or the raw data if it no longer validates)."""
    try:
        return cfg.case_from_dict(dict(base_case), "base case").model_dump(mode="json")
    except Exception:  # noqa: BLE001 - see base_case_hash
        return dict(base_case)


def _flatten(d: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    out = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.extend(_flatten(v, key + "."))
        else:
            out.append((key, v))
    return out


def bench_section(snap: Snapshot) -> dict[str, Any]:
    """The bench and base case (every parameter with its unit), versions, hashes, and the
    plate's confining stress after compression over all finished cases."""
    meta = snap.meta
    campaign = meta.get("campaign", {})
    base = meta.get("base_case", {})
    full = _full_base_case(base)
    rows = []
    varied = {f["name"] for f in campaign.get("factors", [])}
    for section in BENCH_SECTIONS:
        if section not in full or not isinstance(full[section], Mapping):
            continue
        for key, value in _flatten(full[section]):
            if value is None:
                continue
            leaf = key.split(".")[-1]
            dotted = f"{section}.{key}"
            unit = PARAM_UNITS.get(leaf, "")
            if isinstance(value, list):
                value = json.dumps(value)
            rows.append([section, key, fmt(value), unit or "-", "varied by the campaign" if dotted in varied else ""])
    bench = Table("Bench and base case (all parameters, SI units)", ["section", "parameter", "value", "unit", "note"],
                  rows, note="Values of the base case; factors of the campaign vary around them.")
    cid, raw = base_case_hash(base)
    ligg = meta.get("liggghts_version") or snap.liggghts_version_from_cases or \
        "not recorded in the store (and no case log readable)"
    info = Table("Campaign", ["item", "value"], [
        ["campaign", str(meta.get("name", "?"))],
        ["campaign file", str(meta.get("path", "?"))],
        ["base case", str(campaign.get("base_case", "?"))],
        ["base case id (hash of canonical parameters)", cid],
        ["base case file hash (sha256 of its TOML data)", raw[:16]],
        ["store", str(snap.store_path)],
        ["LIGGGHTS version", ligg],
        ["asdem version (case dirs)", ", ".join(sorted(snap.case_asdem_versions)) or "not recorded"],
        ["asdem version (this report)", __version__],
        ["measured targets", ", ".join(f"{response_heading(r)} = {fmt(t)}" for r, t in
                                      (campaign.get("responses") or {}).items())],
        ["significance level alpha", fmt(campaign.get("alpha"))],
        ["replicates", fmt(campaign.get("replicates"))],
    ])
    stresses = [r["packing"].get("plate_stress") for r in snap.results.values() if r["status"] == "ok"]
    stresses = [s for s in stresses if isinstance(s, (int, float)) and math.isfinite(s)]
    ratios = [r["packing"].get("compression_ratio") for r in snap.results.values() if r["status"] == "ok"]
    ratios = [s for s in ratios if isinstance(s, (int, float)) and math.isfinite(s)]
    atoms = [r["packing"].get("atoms") for r in snap.results.values() if r["status"] == "ok"]
    atoms = [s for s in atoms if isinstance(s, (int, float)) and math.isfinite(s)]
    packing_rows = []
    for what, vals, unit in (("plate confining stress after compression", stresses, "Pa"),
                             ("compression ratio alpha = h1 / h", ratios, "-"),
                             ("particles", atoms, "-")):
        if vals:
            packing_rows.append([what, fmt(sum(vals) / len(vals)), fmt(min(vals)), fmt(max(vals)), unit,
                                 str(len(vals))])
    packing = Table("Packing after compression (over all finished cases)",
                    ["quantity", "mean", "min", "max", "unit", "cases"], packing_rows)
    return {"info": info, "bench": bench, "packing": packing, "stress_mean": (sum(stresses) / len(stresses)) if stresses else None}


def stage_result(snap: Snapshot, name: str) -> dict[str, Any] | None:
    s = snap.stages.get(name)
    return s["result"] if s and s.get("status") == "done" else None


def design_table(snap: Snapshot, stage: str, factors: list[str], responses: list[str], title: str) -> Table:
    """A stage's design in natural units with the simulated indices per run."""
    campaign = snap.meta.get("campaign", {})
    t = snap.tables.get(stage)
    cols = ["run", "rep", "case"] + [factor_heading(f, campaign) for f in factors] + \
        [response_heading(r) for r in responses] + ["plate stress (Pa)", "status", "flags"]
    rows, marks = [], []
    if t is not None:
        for rec in t.to_dict("records"):
            flags = json.loads(rec["flags"]) if isinstance(rec.get("flags"), str) else []
            rows.append([str(rec["run"]), str(rec["replicate"]), rec["case_id"]]
                        + [fmt(_num(rec.get(f))) for f in factors] + [fmt(_num(rec.get(r))) for r in responses]
                        + [fmt(_num(rec.get("plate_stress"))), rec["status"], ", ".join(flags)])
            marks.append("bad" if rec["status"] != "ok" else ("flag" if flags else ""))
    return Table(title, cols, rows, marks=marks)


def _num(v: Any) -> Any:
    if v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return v
    return None if math.isnan(f) else f


def anova_table(fit_json: Mapping[str, Any], title: str, campaign: Mapping[str, Any],
                contribution: bool = True) -> Table:
    contrib = fit_json.get("contribution_pct") or {}
    rows = []
    for r in fit_json.get("anova", []):
        p = r.get("p")
        rows.append([_term_label(r["source"], campaign), fmt(r.get("ss")), str(r.get("df")), fmt(r.get("ms")),
                     fmt(r.get("f")), fmt_p(p),
                     ("significant" if p is not None and p <= campaign.get("alpha", 0.05) else "") if p is not None else "",
                     fmt(contrib.get(r["source"]), 3) if contribution and r["source"] in contrib else ""])
    cols = ["source", "sum of squares", "df", "mean square", "F", "p", "", "contribution (%)"]
    return Table(title, cols, rows)


def _term_label(term: str, campaign: Mapping[str, Any]) -> str:
    """A model term with readable factor names: ``G x nu``, ``G^2``."""
    short = _short_names(campaign)
    for name in sorted(short, key=len, reverse=True):
        term = term.replace(name, short[name])
    return term.replace("*", " x ")


def _short_names(campaign: Mapping[str, Any]) -> dict[str, str]:
    out = {}
    for f in campaign.get("factors", []):
        label = f.get("label") or FIELD_NAMES.get(f["name"], (f["name"], ""))[0]
        out[f["name"]] = label
    return out


def screening_section(snap: Snapshot) -> dict[str, Any] | None:
    res = stage_result(snap, "screening")
    if res is None:
        return None
    campaign = snap.meta.get("campaign", {})
    responses = list(campaign.get("responses") or {})
    factors = [f["name"] for f in campaign.get("factors", [])]
    anova = {r: anova_table(res["anova"][r], f"Screening ANOVA (main effects): {response_heading(r)}", campaign)
             for r in res["anova"]}
    fit_stats = {r: Table(f"Screening fit: {response_heading(r)}", ["item", "value"], [
        ["effect test", str(a.get("effect_test"))], ["critical value", fmt(a.get("t_critical"))],
        ["R2", fmt(a.get("r2"))], ["adjusted R2", fmt(a.get("adj_r2"))],
        ["significant (p <= alpha)", ", ".join(_short_names(campaign).get(s, s) for s in a.get("significant", [])) or "none"],
    ]) for r, a in res["anova"].items()}
    rank_rows = []
    for n in factors:
        row = [factor_heading(n, campaign)]
        for r in responses:
            a = res["anova"].get(r, {})
            row += [fmt(a.get("effects", {}).get(n), 4), fmt(a.get("contribution_pct", {}).get(n), 3),
                    str(a.get("ranking", []).index(n) + 1) if n in a.get("ranking", []) else "–"]
        row += ["kept" if n in res["kept"] else f"fixed at {fmt(res['fixed'].get(n))}", res["reasons"].get(n, "")]
        rank_rows.append(row)
    cols = ["factor"] + [x for r in responses for x in (f"effect on {r}", f"contribution to {r} (%)", f"rank ({r})")] + \
        ["decision", "why"]
    ranking = Table("Contribution ranking and factors kept", cols, rank_rows,
                    marks=["ok" if n in res["kept"] else "" for n in factors],
                    note="Effect = change of the response from the low to the high level (response units); "
                         "contribution = the factor's sum of squares over the corrected total, in %.")
    design = design_table(snap, "screening", factors, responses, "Screening design with the simulated indices")
    return {"design": design, "anova": anova, "fit_stats": fit_stats, "ranking": ranking, "kept": res["kept"],
            "fixed": res["fixed"], "dropped": res.get("dropped", []), "result": res}


def surface_section(snap: Snapshot) -> dict[str, Any] | None:
    res = stage_result(snap, "surface")
    if res is None:
        return None
    campaign = snap.meta.get("campaign", {})
    responses = list(campaign.get("responses") or {})
    factors = [f["name"] for f in res["factors"]]
    per = {}
    for r, entry in res["fits"].items():
        full, red = entry["full"], entry.get("reduced")
        stats_rows = []
        for label, fj in (("full quadratic", full), ("reduced", red)):
            if fj is None:
                continue
            stats_rows.append([label, fmt(fj.get("r2")), fmt(fj.get("adj_r2")), fmt(fj.get("pred_r2")),
                               fmt(fj.get("adeq_precision")), fmt(fj.get("std_dev")), fmt(fj.get("cv_pct"), 4),
                               str(len(fj.get("terms", [])))])
        lof = next((row for row in full.get("anova", []) if row["source"] == "Lack of Fit"), None)
        per[r] = {
            "anova": anova_table(full, f"ANOVA, full model: {response_heading(r)}", campaign),
            "anova_reduced": anova_table(red, f"ANOVA, reduced model: {response_heading(r)}", campaign) if red else None,
            "stats": Table(f"Fit statistics: {response_heading(r)}",
                           ["model", "R2", "adjusted R2", "predicted R2", "adeq. precision", "std. dev.", "C.V. (%)",
                            "terms"], stats_rows),
            "lack_of_fit": ("no replicated points: lack of fit not tested" if lof is None else
                            f"lack of fit F = {fmt(lof.get('f'), 4)}, p = {fmt_p(lof.get('p'))}" +
                            (" (significant: the model misses curvature or interactions)"
                             if lof.get("p") is not None and lof["p"] <= campaign.get("alpha", 0.05) else
                             " (not significant)")),
            "equations": [("full, coded units", entry.get("equation_coded")),
                          ("full, natural units (SI)", entry.get("equation_natural")),
                          ("reduced, coded units", entry.get("reduced_equation_coded")),
                          ("reduced, natural units (SI)", entry.get("reduced_equation_natural"))],
            "removed": [(_term_label(x["term"], campaign), fmt_p(x.get("p"))) for x in (red or {}).get("removed", [])],
        }
    design = design_table(snap, "surface", factors, responses, "Response-surface design with results")
    legend = [(n, factor_heading(n, campaign),
               fmt(next(f for f in res["factors"] if f["name"] == n)["low"]),
               fmt(next(f for f in res["factors"] if f["name"] == n)["high"])) for n in factors]
    return {"design": design, "fits": per, "factors": factors, "legend": legend, "result": res}


def optimize_section(snap: Snapshot) -> dict[str, Any] | None:
    res = stage_result(snap, "optimize")
    if res is None:
        return None
    campaign = snap.meta.get("campaign", {})
    responses = list(campaign.get("responses") or {})
    any_opt = next(iter(res["optima"].values()))
    factors = list(any_opt["optimum"]["natural"])
    cols = ["optimised for", "D"] + [factor_heading(f, campaign) for f in factors] + \
        [f"predicted {response_heading(r)}" for r in responses] + [f"d({r})" for r in responses]
    rows, alt_rows = [], []
    for label, o in res["optima"].items():
        rows.append([label, fmt(o["desirability"], 4)] + [fmt(o["optimum"]["natural"][f]) for f in factors]
                    + [fmt(o["predicted"].get(r)) for r in responses] + [fmt(o["individual"].get(r), 4) for r in responses])
        for k, a in enumerate(o.get("alternatives", []), start=1):
            alt_rows.append([label, str(k), fmt(a["desirability"], 4)] + [fmt(a["natural"][f]) for f in factors]
                            + [fmt(a["predicted"].get(r)) for r in responses])
    optima = Table("Optima (Derringer-Suich desirability, goal = measured target)", cols, rows)
    alternatives = Table("Alternatives (other points within 0.05 of the best D)",
                         ["optimised for", "#", "D"] + [factor_heading(f, campaign) for f in factors]
                         + [f"predicted {response_heading(r)}" for r in responses], alt_rows,
                         note="" if alt_rows else "no distinct alternative reached the best D within 0.05")
    bounds = Table("Optimisation bounds", ["factor", "low", "high"],
                   [[factor_heading(f, campaign), fmt(any_opt["bounds_natural"][f][0]),
                     fmt(any_opt["bounds_natural"][f][1])] for f in factors if f in any_opt.get("bounds_natural", {})])
    return {"optima": optima, "alternatives": alternatives, "bounds": bounds, "result": res}


def verification_rows_table(res: Mapping[str, Any], title: str) -> Table:
    """A verification stage's table: predicted, model PI, simulated mean and CI, measured,
    error, tolerance, verdict, per optimum and response."""
    rows = []
    span = lambda lo, hi: "" if lo is None or hi is None else f"{fmt(lo)} .. {fmt(hi)}"  # noqa: E731
    for row in res["table"]:
        inside = {True: "yes", False: "no"}.get(row.get("target_in_ci"), "")
        rows.append([row["optimum"], response_heading(row["response"]), fmt(row.get("predicted")),
                     span(row.get("pi_low"), row.get("pi_high")), fmt(row.get("simulated")),
                     span(row.get("ci_low"), row.get("ci_high")), fmt(row.get("measured")),
                     fmt(row.get("error_pct"), 3), fmt(row.get("tolerance_pct")), row.get("verdict") or "", inside,
                     fmt(row.get("predicted_error_pct"), 3)])
    crit = res.get("criterion") or {}
    seed_sd = {response_heading(r["response"]): r["pi_seed_sd"] for r in res["table"] if r.get("pi_seed_sd") is not None}
    seed_note = ("" if not seed_sd else
                 " The model's prediction interval is for runs at fresh seeds: besides the surface's uncertainty "
                 "and the scatter within a seed, it holds the packing seed's own variance, which the fit to means "
                 "over shared seeds leaves out of its residual (SD "
                 + ", ".join(f"{k} {fmt(v)}" for k, v in seed_sd.items()) + "; estimated over the design's seeds).")
    return Table(title,
                  ["optimised for", "index", "predicted", "model prediction interval (mean of the runs)",
                   "simulated (mean)", "95 % CI of the mean", "measured", "error simulated (%)", "tolerance (%)",
                   "verdict", "target inside CI", "error predicted (%)"], rows,
                  marks=["ok" if r.get("verdict") == "pass" else "bad" for r in res["table"]],
                  note=f"simulated = mean of the runs at {len(crit.get('seeds') or [])} fresh packing seeds "
                       f"{crit.get('seeds', '')}; error = |value - measured| / measured x 100 %; the verdict "
                       "(pass when the error is within the tolerance) was fixed in the store before the runs."
                       + seed_note)


def verify_section(snap: Snapshot) -> dict[str, Any] | None:
    res = stage_result(snap, "verify")
    if res is None:
        return None
    table = verification_rows_table(res, "Verification: predicted vs simulated vs measured")
    campaign = snap.meta.get("campaign", {})
    first = next(iter(res.get("points", {}).values()), {})
    runs = design_table(snap, "verify", list(first), list(campaign.get("responses") or {}),
                        "Verification runs (one per optimum, in the order of the optima above)")
    return {"table": table, "runs": runs, "result": res}


def answer(snap: Snapshot) -> dict[str, Any] | None:
    """The stored answer: the final all-targets optimum, its verification rows and the
    rounds that led to it (the ``verdict`` stage), or, from a store written before
    refinement rounds existed, the first verification's all-targets rows."""
    res = stage_result(snap, "verdict")
    if res is not None:
        return res
    ver, opt = stage_result(snap, "verify"), stage_result(snap, "optimize")
    if ver is None or opt is None or "all" not in opt["optima"]:
        return None
    return {"rounds": [], "verdict": final_verdict({"optimize": opt, "verify": ver, "rounds": [],
                                                    "screening": stage_result(snap, "screening")})}


def bands_table(bands: Mapping[str, Any], campaign: Mapping[str, Any], title: str) -> Table:
    """Each factor's band: the values at which the surfaces predict every target within
    its band, against the searched range."""
    rows, marks = [], []
    kinds = band_kinds(bands)
    words = {"none": "no consistent parameter set", "not identified": "not identified (the band spans the range)",
             "one-sided": "on one side only (the band reaches an end of the range)", "identified": "identified"}
    for b in bands["factors"]:
        kind = kinds[b["name"]]
        band = "none" if kind == "none" else f"{fmt(b['band_low'], 4)} .. {fmt(b['band_high'], 4)}"
        rows.append([factor_heading(b["name"], campaign), band, f"{fmt(b['low'], 4)} .. {fmt(b['high'], 4)}",
                     words[kind]])
        marks.append("ok" if kind == "identified" else "flag")
    sd = ", ".join(f"{response_heading(r)} {fmt(v, 4)}" for r, v in bands.get("sd", {}).items())
    half = ", ".join(f"{response_heading(r)} {fmt(lo, 3)} .. {fmt(hi, 3)}" for r, (lo, hi) in
                     bands.get("half_width", {}).items())
    return Table(title, ["factor", "band (consistent values)", "searched range", "identified by the targets"], rows,
                 marks=marks,
                 note=f"band of a response = target +- max(measured SD, the model's SE of one new run there); "
                      f"measured SD: {sd or 'none given'}; half widths met: {half}. {bands['consistent_points']} of "
                      f"{bands['grid_points']} grid points of the searched region are consistent with every target.")


def answer_section(snap: Snapshot) -> dict[str, Any] | None:
    """The top of the report: the verdict of the final all-targets optimum (with the
    round it came from), its parameters, and how well the targets pin each factor down."""
    res = answer(snap)
    if res is None:
        return None
    v = res["verdict"]
    campaign = snap.meta.get("campaign", {})
    rows = [[response_heading(r["response"]), fmt(r.get("simulated")),
             "" if r.get("ci_low") is None else f"{fmt(r['ci_low'])} .. {fmt(r['ci_high'])}", fmt(r.get("measured")),
             fmt(r.get("error_pct"), 3), fmt(r.get("tolerance_pct")), r.get("verdict") or "",
             {True: "yes", False: "no"}.get(r.get("target_in_ci"), "")] for r in v["rows"]]
    where = "the first verification" if v["round"] == 0 else f"refinement round {v['round']}"
    verdict = Table(f"Verdict: {'PASS' if v['passed'] else 'FAIL'} ({where}, optimum for every target together)",
                    ["index", "simulated (mean)", "95 % CI of the mean", "measured", "error (%)", "tolerance (%)",
                     "verdict", "target inside CI"], rows,
                    marks=["ok" if r.get("verdict") == "pass" else "bad" for r in v["rows"]])
    params = Table("Calibrated parameters", ["factor", "value", "how"],
                   [[factor_heading(n, campaign), fmt(x, 5), "calibrated"] for n, x in v["parameters"].items()]
                   + [[factor_heading(n, campaign), fmt(x, 5), "fixed by the screening (mid level)"]
                      for n, x in (v.get("fixed") or {}).items()])
    opt = stage_result(snap, "optimize") or {}
    bands = opt.get("bands")
    return {"passed": v["passed"], "round": v["round"], "verdict": verdict, "parameters": params,
            "bands": bands_table(bands, campaign, "Parameter bands (response surfaces over the searched region)")
            if bands else None}


def rounds_section(snap: Snapshot) -> list[dict[str, Any]]:
    """Each refinement round: its narrowed ranges, the points fitted, the new optimum and
    its verification."""
    res = answer(snap) or {}
    campaign = snap.meta.get("campaign", {})
    out = []
    for r in res.get("rounds") or []:
        ranges = Table(f"Round {r['round']}: narrowed ranges ({r['design'].get('kind', '')}, "
                       f"{r['points_fitted']} design points inside them fitted)",
                       ["factor", "low", "high", "new optimum"],
                       [[factor_heading(f["name"], campaign), fmt(f["low"], 5), fmt(f["high"], 5),
                         fmt(r["optimum"]["optimum"]["natural"][f["name"]], 5)] for f in r["factors"]])
        fits = Table(f"Round {r['round']}: local fits", ["index", "model", "terms", "R2", "std. dev.", "equation (natural)"],
                     [[response_heading(k), m["model"], str(m["terms"]), fmt(m["r2"], 4), fmt(m["std_dev"], 4),
                       m["equation_natural"]] for k, m in r["fits"].items()])
        out.append({"round": r["round"], "ranges": ranges, "fits": fits,
                    "verify": verification_rows_table(r["verify"], f"Round {r['round']}: verification")})
    return out


def noise_section(snap: Snapshot) -> Table | None:
    """The campaign's noise stage: every index over the base case's fresh seeds."""
    res = stage_result(snap, "noise")
    if res is None:
        return None
    rows = []
    for name, st in res["summary"].items():
        ci = st.get("ci")
        rows.append([st["label"], st["unit"], str(st["n"]), fmt(st["mean"], 4), fmt(st["sd"], 4),
                     fmt(st["cv_pct"], 3), "" if not ci else f"{fmt(ci[0], 4)} .. {fmt(ci[1], 4)}"])
    return Table(f"Packing noise at the base case ({res['usable']} of {len(res['seeds'])} seeds usable)",
                 ["index", "unit", "n", "mean", "SD", "CV (%)", "95 % CI of the mean"], rows,
                 note=f"the base case at the fresh packing seeds {res['seeds'][0]}..{res['seeds'][-1]}, each its own "
                      "fill: one run is one draw of the packing (docs/noise.md)")


def failures_section(snap: Snapshot) -> Table:
    """Every failed or flagged case of every stage, with its reason."""
    rows, marks = [], []
    for stage, t in snap.tables.items():
        for rec in t.to_dict("records"):
            res = snap.results.get(rec["case_id"])
            flags = res["flags"] if res else []
            if rec["status"] == "ok" and not flags:
                continue
            details = (res.get("indices") or {}).get("flag_details", {}) if res else {}
            why = rec.get("reason") or ""
            if rec["status"] == "ok":
                why = ""
            detail = "; ".join(f"{k}: {v}" for k, v in details.items()) or ", ".join(flags)
            n_att = len(snap.attempts.get(rec["case_id"], []))
            rows.append([STAGE_TITLES.get(stage, stage), str(rec["run"]), str(rec["replicate"]), rec["case_id"],
                         rec["status"], str(n_att), why, detail])
            marks.append("bad" if rec["status"] != "ok" else "flag")
    return Table("Failed or flagged cases", ["stage", "run", "rep", "case", "status", "attempts", "reason", "flags"],
                 rows, marks=marks, note="" if rows else "none: every case finished without a quality flag")


def typical_case(snap: Snapshot) -> str | None:
    """A representative finished case: the first centre point of the surface design,
    else the first finished screening run, else any finished case."""
    t = snap.tables.get("surface")
    if t is not None and len(t):
        coded = [c for c in t.columns if c.endswith("_coded")]
        centre = t[(t["status"] == "ok") & (t[coded].abs().max(axis=1) < 1e-9)] if coded else t.iloc[0:0]
        if len(centre):
            return str(centre.iloc[0]["case_id"])
    for stage in ("screening", "surface", "verify"):
        t = snap.tables.get(stage)
        if t is not None and len(t[t["status"] == "ok"]):
            return str(t[t["status"] == "ok"].iloc[0]["case_id"])
    return None


def signal_cases(snap: Snapshot) -> list[tuple[str, str]]:
    """(title, case id) of the typical case and of each verification run."""
    out = []
    tc = typical_case(snap)
    if tc:
        out.append(("typical case (surface centre point)" if _is_centre(snap, tc) else "typical case", tc))
    ver = stage_result(snap, "verify")
    t = snap.tables.get("verify")
    if ver is not None and t is not None:
        labels = list(ver["points"])
        for rec in t.to_dict("records"):
            i = int(rec["run"]) - 1
            label = labels[i] if 0 <= i < len(labels) else f"point {rec['run']}"
            what = "both indices together" if label == "all" else label
            out.append((f"verification at the optimum for {what} (replicate {rec['replicate']})", rec["case_id"]))
    return out


def _is_centre(snap: Snapshot, case_id: str) -> bool:
    t = snap.tables.get("surface")
    if t is None:
        return False
    rows = t[t["case_id"] == case_id]
    coded = [c for c in t.columns if c.endswith("_coded")]
    return bool(len(rows)) and bool(coded) and float(rows[coded].abs().max(axis=1).iloc[0]) < 1e-9


def stages_section(snap: Snapshot) -> Table:
    """Each stage's status, its cases by status and when it finished (local time)."""
    rows = []
    res = answer(snap) or {}
    rounds = [n for r in res.get("rounds") or [] for n in (f"refine{r['round']}", f"verify{r['round']}")]
    for name in ("noise", "screening", "steepest_ascent", "surface", "optimize", "verify", *rounds):
        if name == "noise" and name not in snap.stages:
            continue
        s = snap.stages.get(name)
        t = snap.tables.get(name)
        counts = t["status"].value_counts().to_dict() if t is not None else {}
        rows.append([name, s["status"] if s else "not started",
                     ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) or "–",
                     time.strftime("%Y-%m-%d %H:%M", time.localtime(s["finished_at"]))
                     if s and s.get("finished_at") else "–"])
    return Table("Stages", ["stage", "status", "cases", "finished"], rows)


#: the report's sections in page order: (template context key, function of the snapshot).
#: A section returns a ``Table``, a dict of tables and text, or None when its stage has
#: not finished (the templates then say so).
SECTIONS: list[tuple[str, Callable[[Snapshot], Any]]] = [
    ("answer", answer_section),
    ("bench", bench_section),
    ("stages", stages_section),
    ("noise", noise_section),
    ("screening", screening_section),
    ("surface", surface_section),
    ("optimize", optimize_section),
    ("verify", verify_section),
    ("rounds", rounds_section),
    ("failures", failures_section),
]


def sections(snap: Snapshot) -> dict[str, Any]:
    """Every section of :data:`SECTIONS`, by its key, in page order."""
    return {key: section(snap) for key, section in SECTIONS}
