"""The calibration report, made from a stored small real campaign (tests/data/campaign).

The fixture ``mini.sqlite`` is a real 30-run LIGGGHTS campaign (see make_fixture.py). The
tests check that every figure exists and is a non-empty PNG, that the tables hold the
numbers stored in the SQLite file (read here directly with sqlite3), that failures and
user text are shown (escaped), and that the HTML renders in headless Chromium to a
screenshot without console messages.

Chromium: the Debian package ``chromium`` must be installed (the test fails, not skips,
without it). Console errors are detected from ``--enable-logging=stderr --v=0``, where
Chromium writes every page console message (console.error, uncaught exceptions) as an
``INFO:CONSOLE`` line; a control page with a deliberate error proves the check works.
The report has no JavaScript, so any console line is a failure; broken image links are
not console messages, so every ``<img src>`` is also checked on disk.
"""

from __future__ import annotations

import json
import re
import shutil
import sqlite3
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

import orchestrator
from orchestrator.report import fmt, fmt_p, write_report

DATA = Path(__file__).parent / "data" / "campaign"
FIXTURE = DATA / "mini.sqlite"
REPO = Path(__file__).resolve().parent.parent


def _copy_store(tmp: Path) -> Path:
    tmp.mkdir(parents=True, exist_ok=True)
    dest = tmp / "mini.sqlite"
    shutil.copy(FIXTURE, dest)  # the Store opens in WAL mode: never touch the committed file
    return dest


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("report")
    return write_report(_copy_store(tmp), tmp / "out")


def _db() -> sqlite3.Connection:
    return sqlite3.connect(f"file:{FIXTURE}?mode=ro", uri=True)


def _stage(name: str) -> dict:
    with _db() as c:
        return json.loads(c.execute("SELECT result FROM stages WHERE name = ?", (name,)).fetchone()[0])


def _responses() -> list[str]:
    with _db() as c:
        meta = json.loads(c.execute("SELECT value FROM meta WHERE key = 'campaign'").fetchone()[0])
    return list(meta["campaign"]["responses"])


# --- the report's tables, parsed ---------------------------------------------------------------

#: the report's column headings and table titles of the two responses, written out here
HEADING = {"velocity": "wave velocity c (m/s)", "dominant_frequency": "dominant frequency f (Hz)"}


class _Tables(HTMLParser):
    """Every ``<figure class="table">`` of the page: title -> rows as {column: cell text}."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, list[dict[str, str]]] = {}
        self._title: str | None = None
        self._cols: list[str] = []
        self._row: list[str] | None = None
        self._text: list[str] | None = None
        self._in_caption = False

    def handle_starttag(self, tag, attrs):
        cls = dict(attrs).get("class") or ""
        if tag == "figure" and "table" in cls.split():
            self._title, self._cols = "", []
        elif self._title is not None:
            if tag == "figcaption":
                self._in_caption = True
            elif tag == "tr":
                self._row = []
            elif tag in ("th", "td"):
                self._text = []

    def handle_data(self, data):
        if self._in_caption:
            self._title += data
        elif self._text is not None:
            self._text.append(data)

    def handle_endtag(self, tag):
        if self._title is None:
            return
        if tag == "figcaption":
            self._in_caption = False
            assert self._title not in self.tables, f"two tables titled {self._title!r}"
            self.tables[self._title] = []
        elif tag == "th":
            self._cols.append("".join(self._text))
            self._text = None
        elif tag == "td":
            self._row.append("".join(self._text))
            self._text = None
        elif tag == "tr" and self._row:
            assert len(self._row) == len(self._cols), (self._title, self._row)
            self.tables[self._title].append(dict(zip(self._cols, self._row)))
            self._row = None
        elif tag == "figure":
            self._title = None


def html_tables(html: str) -> dict[str, list[dict[str, str]]]:
    parser = _Tables()
    parser.feed(html)
    return parser.tables


def md_tables(md: str) -> dict[str, list[dict[str, str]]]:
    """The Markdown tables (``**title**`` then a pipe table): title -> rows as {column: cell}."""
    out: dict[str, list[dict[str, str]]] = {}
    lines = md.splitlines()
    cells = lambda line: [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]  # noqa: E731
    for i, line in enumerate(lines):
        m = re.fullmatch(r"\*\*(.+)\*\*", line.strip())
        if not m:
            continue
        j = i + 1
        while j < len(lines) and not lines[j].startswith("|"):
            j += 1
        cols, rows = cells(lines[j]), []
        assert set(lines[j + 1].replace("|", "")) <= {"-"}, lines[j + 1]
        for row in lines[j + 2:]:
            if not row.startswith("|"):
                if row.strip():
                    break
                continue
            rows.append(dict(zip(cols, cells(row), strict=True)))
        out[m.group(1)] = rows
    return out


def the_row(rows: list[dict[str, str]], **match: str) -> dict[str, str]:
    """The one row whose named cells hold the given texts."""
    found = [r for r in rows if all(r.get(k) == v for k, v in match.items())]
    assert len(found) == 1, (match, len(found))
    return found[0]


def test_fmt_writes_six_significant_digits_by_hand():
    """The tables' number format, by hand (the table checks below compare cells with it)."""
    assert fmt(2902482.440267052) == "2.90248e+06" and fmt(0.12000095210837397) == "0.120001"
    assert fmt(439.4313018768045) == "439.431" and fmt(8954.492223244106, 4) == "8954"
    assert fmt(3) == "3" and fmt(True) == "yes" and fmt(None) == "–" and fmt(float("nan")) == "–"
    assert fmt_p(5e-5) == "< 0.0001" and fmt_p(0.01234) == "0.0123" and fmt_p(None) == "–"


def test_the_table_parsers_read_cells_by_row_and_column():
    """The parsers themselves, on a hand-written table: a number elsewhere on the page or
    in another column does not count."""
    page = ('<p>42</p><figure class="table"><figcaption>T</figcaption><table><thead><tr><th>case</th><th>v</th>'
            '</tr></thead><tbody><tr class=""><td>a</td><td>1.5</td></tr><tr><td>b</td><td>42</td></tr></tbody>'
            '</table></figure>')
    assert html_tables(page) == {"T": [{"case": "a", "v": "1.5"}, {"case": "b", "v": "42"}]}
    assert the_row(html_tables(page)["T"], case="a")["v"] == "1.5"
    md = "**T**\n\n| case | v | \n|---|---|\n| a \\| x | 1.5 | \n| b | 42 | \n\n_note_\n"
    assert md_tables(md) == {"T": [{"case": "a | x", "v": "1.5"}, {"case": "b", "v": "42"}]}


# --- figures ---------------------------------------------------------------------------------


def _png_ok(path: Path) -> None:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", path
    assert path.stat().st_size > 5000, path
    img = mpimg.imread(path)
    assert img.shape[0] > 200 and img.shape[1] > 200, path
    assert float(np.std(img[..., :3])) > 0.02, f"{path} is blank"


def test_every_figure_exists_and_is_a_nonempty_png(report):
    figs = report["figures"]
    responses = _responses()
    expected = {f"pareto_{r}.png" for r in responses} | {f"pred_vs_actual_{r}.png" for r in responses} \
        | {f"curves_{r}.png" for r in responses} | {"verification.png", "contours_all.png"} \
        | {f"contours_{r}_alone.png" for r in responses}
    names = {p.name for p in figs.glob("*.png")}
    assert expected <= names, expected - names
    signals = sorted(n for n in names if n.startswith("signal_"))
    n_verify = len(_stage("verify")["points"])
    assert len(signals) == 1 + n_verify  # the typical case and each verification run
    for p in figs.glob("*.png"):
        _png_ok(p)


def test_html_links_only_existing_figures(report):
    html = report["html"].read_text()
    srcs = re.findall(r'<img src="([^"]+)"', html)
    assert len(srcs) == len(list(report["figures"].glob("*.png")))
    for s in srcs:
        assert (report["html"].parent / s).is_file(), s


# --- tables hold the stored numbers ---------------------------------------------------------------


DESIGN_TABLES = {"screening": "Screening design with the simulated indices",
                 "surface": "Response-surface design with results",
                 "verify": "Verification runs (one per optimum, in the order of the optima above)"}


def test_design_tables_hold_the_stored_indices(report):
    tables = html_tables(report["html"].read_text())
    with _db() as c:
        rows = c.execute("SELECT d.stage, d.run, d.case_id, r.velocity, r.dominant_frequency, r.plate_stress "
                         "FROM design_points d JOIN results r USING (case_id)").fetchall()
    assert len(rows) >= 27
    for stage, run, case_id, v, f, stress in rows:
        row = the_row(tables[DESIGN_TABLES[stage]], case=case_id, run=str(run))
        assert row[HEADING["velocity"]] == fmt(v), (stage, case_id)
        assert row[HEADING["dominant_frequency"]] == fmt(f), (stage, case_id)
        assert row["plate stress (Pa)"] == fmt(stress), (stage, case_id)


def test_anova_fit_and_equations_hold_the_stored_stage_results(report):
    html = report["html"].read_text()
    tables = html_tables(html)
    screening, surface = _stage("screening"), _stage("surface")
    for r, a in screening["anova"].items():
        shown = tables[f"Screening ANOVA (main effects): {HEADING[r]}"]
        assert len(shown) == len(a["anova"])
        for cells, row in zip(shown, a["anova"]):  # the stored order
            assert cells["sum of squares"] == fmt(row["ss"]) and cells["df"] == str(row["df"]), (r, row["source"])
            if row["source"] in a["contribution_pct"]:
                assert cells["contribution (%)"] == fmt(a["contribution_pct"][row["source"]], 3), (r, row["source"])
    with _db() as c:
        factors = [f["name"] for f in json.loads(c.execute(
            "SELECT value FROM meta WHERE key = 'campaign'").fetchone()[0])["campaign"]["factors"]]
    ranking = tables["Contribution ranking and factors kept"]
    assert len(ranking) == len(factors)
    for name, cells in zip(factors, ranking):  # the campaign's order
        assert (cells["decision"] == "kept") == (name in screening["kept"]), name
    for r, entry in surface["fits"].items():
        full = entry["full"]
        stats = the_row(tables[f"Fit statistics: {HEADING[r]}"], model="full quadratic")
        for key, column in (("r2", "R2"), ("adj_r2", "adjusted R2"), ("pred_r2", "predicted R2")):
            assert stats[column] == fmt(full[key]), (r, key)
        lof = next(row for row in full["anova"] if row["source"] == "Lack of Fit")
        lof_cells = the_row(tables[f"ANOVA, full model: {HEADING[r]}"], source="Lack of Fit")
        assert lof_cells["F"] == fmt(lof["f"]) and lof_cells["p"] == fmt_p(lof["p"])
        section = html[html.index(f"<h3>{HEADING[r]}</h3>", html.index('id="surface"')):]
        assert f"lack of fit F = {fmt(lof['f'], 4)}, p = {fmt_p(lof['p'])}" in section.split("<h3>", 2)[1]
        for key in ("equation_coded", "equation_natural", "reduced_equation_coded", "reduced_equation_natural"):
            if entry.get(key):
                assert f'<code class="eq">{entry[key]}</code>' in html, (r, key)


def test_optimum_and_verification_hold_the_stored_numbers(report):
    html = html_tables(report["html"].read_text())
    md = md_tables(report["markdown"].read_text())
    optimize, verify = _stage("optimize"), _stage("verify")
    title = "Optima (Derringer-Suich desirability, goal = measured target)"
    for label, o in optimize["optima"].items():
        for tables in (html, md):
            row = the_row(tables[title], **{"optimised for": label})
            assert row["D"] == fmt(o["desirability"], 4)
            factor_cells = list(row.values())[2:2 + len(o["optimum"]["natural"])]  # after "optimised for", "D"
            assert factor_cells == [fmt(v) for v in o["optimum"]["natural"].values()], label
            for r, v in o["predicted"].items():
                assert row[f"predicted {HEADING[r]}"] == fmt(v), (label, r)
    title = "Verification: predicted vs simulated vs measured"
    for tables in (html, md):
        assert len(tables[title]) == len(verify["table"])
        for cells, row in zip(tables[title], verify["table"]):  # the stored order
            assert (cells["optimised for"], cells["index"]) == (row["optimum"], HEADING[row["response"]])
            assert cells["predicted"] == fmt(row["predicted"])
            assert cells["simulated (mean)"] == fmt(row["simulated"])
            assert cells["measured"] == fmt(row["measured"])
            assert cells["error simulated (%)"] == fmt(row["error_pct"], 3)


def test_bench_shows_versions_hash_and_confining_stress(report):
    tables = html_tables(report["html"].read_text())
    with _db() as c:
        stresses = [s for (s,) in c.execute("SELECT plate_stress FROM results WHERE status = 'ok'")]
        version = json.loads(c.execute("SELECT value FROM meta WHERE key = 'liggghts_version'").fetchone()[0])
    packing = the_row(tables["Packing after compression (over all finished cases)"],
                      quantity="plate confining stress after compression")
    assert packing["mean"] == fmt(sum(stresses) / len(stresses))
    assert (packing["min"], packing["max"]) == (fmt(min(stresses)), fmt(max(stresses)))
    assert packing["cases"] == str(len(stresses))
    info = tables["Campaign"]
    assert the_row(info, item="LIGGGHTS version")["value"] == version
    assert re.fullmatch(r"[0-9a-f]{16}", the_row(info, item="base case id (hash of canonical parameters)")["value"])
    assert the_row(info, item="asdem version (this report)")["value"] == orchestrator.__version__


# --- failures, escaping, a row without a stored signal ----------------------------------------------


def test_failed_case_reason_escaped_and_missing_signal(tmp_path):
    store = _copy_store(tmp_path)
    with sqlite3.connect(store) as c:
        (cid,) = c.execute("SELECT case_id FROM design_points WHERE stage = 'screening' AND run = 2").fetchone()
        c.execute("UPDATE results SET status = 'failed', reason = ? WHERE case_id = ?",
                  ("LIGGGHTS exited 1: ERROR: <script>alert(1)</script>", cid))
        # a row from before signal_preview existed, whose case directory is gone
        (vid, ind) = c.execute("SELECT r.case_id, r.indices FROM results r JOIN design_points d USING (case_id) "
                               "WHERE d.stage = 'verify' AND d.run = 1").fetchone()
        ind = json.loads(ind)
        ind.pop("signal_preview")
        c.execute("UPDATE results SET indices = ? WHERE case_id = ?", (json.dumps(ind), vid))
    paths = write_report(store, tmp_path / "out")
    html = paths["html"].read_text()
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html and "<script>" not in html
    failed = the_row(html_tables(html)["Failed or flagged cases"], case=cid)
    assert failed["status"] == "failed" and failed["reason"] == "LIGGGHTS exited 1: ERROR: <script>alert(1)</script>"
    assert f"{vid} (signal unavailable" in html
    assert "LIGGGHTS exited 1" in paths["markdown"].read_text()


# --- the command ------------------------------------------------------------------------------


def test_cli_report_writes_next_to_the_campaign(tmp_path):
    from typer.testing import CliRunner

    from orchestrator.cli import app

    _copy_store(tmp_path)
    text = (DATA / "mini.toml").read_text().replace('"../../../cases/smoke.toml"', json.dumps(str(REPO / "cases/smoke.toml")))
    (tmp_path / "mini.toml").write_text(text)
    result = CliRunner().invoke(app, ["report", str(tmp_path / "mini.toml")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "mini.report" / "report.html").is_file()
    assert (tmp_path / "mini.report" / "summary.md").is_file()


# --- rendering in headless Chromium -------------------------------------------------------------


def _chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.fail("headless Chromium is needed to test the report: apt-get install -y chromium")
    return exe


def _render(page: Path, shot: Path, profile: Path) -> tuple[int, list[str]]:
    argv = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={profile}",
            "--enable-logging=stderr", "--v=0", f"--screenshot={shot}", "--window-size=1280,4000",
            page.resolve().as_uri()]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    console = [ln for ln in proc.stderr.splitlines() if ":CONSOLE" in ln or "Uncaught" in ln]
    return proc.returncode, console


def test_console_check_catches_errors(tmp_path):
    """Control: the stderr check does see a page's console errors."""
    bad = tmp_path / "bad.html"
    bad.write_text("<html><body><p>x</p><script>console.error('boom'); nope();</script></body></html>")
    rc, console = _render(bad, tmp_path / "bad.png", tmp_path / "profile")
    assert rc == 0
    assert any("boom" in ln for ln in console) and any("Uncaught" in ln for ln in console)


def test_report_renders_in_headless_chromium(report, tmp_path):
    shot = tmp_path / "report.png"
    rc, console = _render(report["html"], shot, tmp_path / "profile")
    assert rc == 0
    assert console == [], console
    _png_ok(shot)
    shutil.copy(shot, report["html"].parent / "screenshot.png")  # for a human look (pytest -s shows the path)
    print(f"screenshot: {report['html'].parent / 'screenshot.png'}")


def test_every_dimensional_case_field_has_a_unit_in_the_bench_table():
    """A field named like a time, length or rate must not show "-" as its unit."""
    from orchestrator import config as cfg
    from orchestrator.report import PARAM_UNITS

    dimensional = re.compile(r"(_duration|_time_step|_interval|_length|_speed|_modulus|^height|^length|"
                             r"^thickness|^radius|^density|^frequency|^amplitude|^timeout|^baseline)$")
    sections = [cfg.Box, cfg.Particles, cfg.Soil, cfg.Protocol, cfg.Excitation, cfg.Receiver, cfg.Output]
    missing = [f"{model.__name__}.{name}" for model in sections for name in model.model_fields
               if dimensional.search(name) and name not in PARAM_UNITS]
    assert missing == []


# --- the answer at the top: verdict, parameters, bands ----------------------------------------


def test_answer_verdict_and_bands_open_the_report(tmp_path):
    """The bands the optimize stage now stores (computed here from the stored surface
    with a measured velocity SD), and the verdict of the optimum for every target,
    are the first tables of the report, cell by cell."""
    from orchestrator import bands
    from orchestrator.calibrate import surface_models
    from orchestrator.design import Factor
    from orchestrator.store import Store

    path = _copy_store(tmp_path)
    with Store(path) as store:
        opt = store.stage("optimize")
        surface = store.stage("surface")["result"]
        campaign = store.meta("campaign")["campaign"]
        t = store.results_table("surface")
        responses = list(campaign["responses"])
        t = t[(t["status"] == "ok") & t[responses].notna().all(axis=1)].reset_index(drop=True)
        models = surface_models(t, surface, campaign)
        factors = [Factor(f["name"], f["low"], f["high"]) for f in surface["factors"]]
        bounds = [tuple(opt["result"]["bounds_coded"][f.name]) for f in factors]
        b = bands.parameter_bands(models, factors, bounds, campaign["responses"], {"velocity": 20.0},
                                  surface.get("per_point", 1))
        store.save_stage("optimize", opt["inputs_hash"], "done", {**opt["result"], "bands": b})
    paths = write_report(path, tmp_path / "out")
    html = paths["html"].read_text()
    assert html.index("Verdict:") < html.index('id="bench"') and html.index("Parameter bands") < html.index('id="bench"')
    tables = html_tables(html)
    by_start = lambda prefix: next(rows for title, rows in tables.items() if title.startswith(prefix))  # noqa: E731
    verdict, params = by_start("Verdict: "), tables["Calibrated parameters"]
    band = tables["Parameter bands (response surfaces over the searched region)"]
    rows = [r for r in _stage("verify")["table"] if r["optimum"] == "all"]
    assert len(verdict) == len(rows)
    for cell, row in zip(verdict, rows):
        assert cell["simulated (mean)"] == fmt(row["simulated"])
        assert cell["verdict"] == (row.get("verdict") or "")
    natural = _stage("optimize")["optima"]["all"]["optimum"]["natural"]
    fixed = _stage("screening")["fixed"]
    assert [c["value"] for c in params] == [fmt(v, 5) for v in [*natural.values(), *fixed.values()]]
    assert [c["how"] for c in params] == ["calibrated"] * len(natural) + ["fixed by the screening (mid level)"] * len(fixed)
    assert len(band) == len(b["factors"])
    for cell, fb in zip(band, b["factors"]):
        expect = "none" if fb["band_low"] is None else f"{fmt(fb['band_low'], 4)} .. {fmt(fb['band_high'], 4)}"
        assert cell["band (consistent values)"] == expect
        assert ("not identified" in cell["identified by the targets"]) == fb["unidentified"]
        kind = bands.band_kinds(b)[fb["name"]]
        assert cell["identified by the targets"].startswith({"identified": "identified", "one-sided": "on one side",
                                                              "not identified": "not identified",
                                                              "none": "no consistent"}[kind])
    # the desirability maps of the optimum for every target carry the band
    assert "hatched" in html


def test_a_signal_plot_with_nothing_to_label_draws_without_a_warning(tmp_path):
    """A case whose preview is not stored and whose pickers all failed still gets its
    figure, with no legend and no matplotlib warning (an empty legend warns)."""
    import warnings

    from orchestrator.plots_report import seeds_figure, signal_figure
    indices = {"velocity": None, "dominant_frequency": None, "pickers": {"threshold": {"arrival_time": None}},
               "spectrum": {}}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = signal_figure(None, indices, tmp_path / "signal.png", "no picks")
        seeds = seeds_figure({}, tmp_path / "seeds.png", "no seeds")
    for png in (out, seeds):
        assert mpimg.imread(png).size > 0
