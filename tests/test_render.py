"""Rendering: golden decks, the injection guard, StrictUndefined, the template search path,
the case id, and the CLI's render / templates export.

Golden files: ``ASDEM_UPDATE_GOLDEN=1 pytest tests/test_render.py`` rewrites
tests/data/golden/smoke/ from the current templates; review the diff before committing.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator import config as cfg
from orchestrator import render
from orchestrator.errors import ConfigError

ROOT = Path(__file__).resolve().parent.parent
SMOKE = ROOT / "cases" / "smoke.toml"
GOLDEN = Path(__file__).resolve().parent / "data" / "golden" / "smoke"
GOLDEN_FILES = ["in.packing", "in.wave_reference", "in.wave_excited"]
EVIL = "epsd2\nshell rm -rf /"


def smoke(overrides: list[str] | None = None) -> cfg.Case:
    return cfg.load_case(SMOKE, overrides or [])


def decks(deck: render.Deck) -> str:
    return "\n".join(deck.files[name] for name in GOLDEN_FILES)


# --- golden files -----------------------------------------------------------------------


@pytest.mark.skipif(os.environ.get("ASDEM_UPDATE_GOLDEN") != "1", reason="set ASDEM_UPDATE_GOLDEN=1 to regenerate")
def test_regenerate_golden():
    deck = render.render_case(smoke())
    GOLDEN.mkdir(parents=True, exist_ok=True)
    for name in GOLDEN_FILES:
        (GOLDEN / name).write_text(deck.files[name])
    (GOLDEN / "case_id").write_text(deck.case_id + "\n")


@pytest.mark.parametrize("name", GOLDEN_FILES)
def test_smoke_decks_match_golden(name):
    deck = render.render_case(smoke())
    expected = (GOLDEN / name).read_text()
    assert deck.files[name] == expected, (
        f"{name} differs from tests/data/golden/smoke/{name}; if the change is intended, "
        "rerun with ASDEM_UPDATE_GOLDEN=1 and review the diff")


def test_smoke_case_id_matches_golden():
    assert render.render_case(smoke()).case_id == (GOLDEN / "case_id").read_text().strip()
    # the same id by a second route: sha256 of the validated parameters as sorted compact
    # JSON, without what does not change the numbers (name, templates, execution, indices)
    data = smoke().model_dump(mode="json")
    for key in ("name", "templates", "execution", "indices"):
        data.pop(key, None)
    # protocol options that are off (added after ids were stored) are not part of the id
    for key in ("seating_stress", "seating_speed", "settled_speed", "insertion_speed"):
        data["protocol"].pop(key)
    # so are the disc transducers' fields of a whole-wall bench
    for section in ("excitation", "receiver"):
        for key in ("diameter", "centre_height"):
            assert data[section].pop(key) is None
    blob = json.dumps(data, sort_keys=True, separators=(",", ":")).encode()
    assert hashlib.sha256(blob).hexdigest()[:16] == (GOLDEN / "case_id").read_text().strip()


def test_rendered_smoke_deck_content():
    deck = render.render_case(smoke())
    for name in GOLDEN_FILES:
        text = deck.files[name]
        # steel's E = 1.975e11 Pa > 1e9: LIGGGHTS needs hard_particles
        assert "\nhard_particles  yes\n" in text
        # never split the domain along the height
        assert "\nprocessors      * * 1\n" in text
        assert "rolling_friction epsd2" in text
        # soil E = 2 * 1.4e9 * 1.3
        assert "youngsModulus peratomtype 3640000000 197500000000 198000000000" in text
    assert "wiggle amplitude 0. 1e-05 0. period 2.5e-05" in deck.files["in.wave_excited"]
    assert "wiggle amplitude 0. 0 0. period 2.5e-05" in deck.files["in.wave_reference"]
    assert deck.stages == GOLDEN_FILES
    assert set(deck.files) == set(GOLDEN_FILES) | {f"meshes/{m}.stl" for m in ("box", "exciter", "receiver", "plate")}


def test_soft_materials_need_no_hard_particles():
    soft = {"shear_modulus": 1e8, "poisson_ratio": 0.25, "density": 7000}
    case = cfg.case_from_dict({"soil": {"shear_modulus": 1e8}, "steel": soft, "pzt": soft,
                               "protocol": {"fill_time_step": 1e-6}})
    text = decks(render.render_case(case))
    assert "hard_particles" not in text.replace("# some Young", "")
    assert "processors      * * 1" in text


def test_variants_render():
    # size distribution + count, smooth excitation, no rolling friction, VTK
    # the smoke file gives a radius and a volume fraction: replace the whole section
    data = cfg.read_toml(SMOKE)
    data["particles"] = {"size_distribution": [{"radius": 0.001, "fraction": 1}, {"radius": 0.0008, "fraction": 1}],
                         "count": 1500, "seed": 3}
    data["excitation"]["shape"] = "smooth"
    data["contacts"] = {"rolling_model": "off"}
    data["output"] = {"vtk": True}
    case = cfg.case_from_dict(data)
    deck = render.render_case(case)
    pack = deck.files["in.packing"]
    assert "particledistribution/discrete" in pack and " pts1 0.5 pts2 0.5" in pack
    assert "particles_in_region 1500" in pack and "volumefraction_region" not in pack
    assert "rolling_friction" not in pack.split("coefficientRollingFriction")[1]
    assert "dump            dpart all custom/vtk" in pack and "mesh/vtk" in pack
    exc = deck.files["in.wave_excited"]
    assert "linear/variable v_zero v_vexc v_zero" in exc and "wiggle" not in exc
    assert "custom/vtk" in exc


# --- the injection guard ----------------------------------------------------------------


@pytest.mark.parametrize("override", [
    # TOML "\n" is a newline in the value
    'name="smoke\\nshell echo pwned"',
    'templates="x\\nshell echo pwned"',
    'indices.picker="threshold\\nshell echo pwned"',
    'contacts.rolling_model="epsd2\\nshell echo pwned"',
    'excitation.shape="sine\\nshell echo pwned"',
    'indices.baseline="mean\\nshell echo pwned"',
    'name="smoke shell"',
    'indices.picker="shell"',
    'contacts.rolling_model="shell"',
])
def test_strings_with_newlines_or_commands_refused_at_load(override):
    data = cfg.apply_overrides(cfg.read_toml(SMOKE), [override])
    with pytest.raises(ConfigError):
        cfg.case_from_dict(data)


def test_no_case_string_reaches_a_deck(tmp_path):
    # every free string field set to something valid but recognisable
    tdir = tmp_path / "my_templates_dir"
    tdir.mkdir()
    data = cfg.read_toml(SMOKE)
    data["name"] = "zz-unique-name"
    data["templates"] = str(tdir)
    data["indices"] = {"picker": "first_extremum", "baseline": "linear"}
    text = decks(render.render_case(cfg.case_from_dict(data)))
    for s in ("zz-unique-name", "my_templates_dir", "first_extremum"):
        assert s not in text
    assert "shell" not in text.replace("shell           mkdir post", "")


def test_finalize_refuses_strings_that_bypass_validation():
    # model_construct skips validation: the Jinja finalize guard is the last line
    case = smoke()
    evil = case.model_copy(update={"contacts": cfg.Contacts.model_construct(
        rolling_model=EVIL, soil_steel=case.contacts.soil_steel, soil_pzt=case.contacts.soil_pzt)})
    with pytest.raises(ConfigError, match="refusing to write"):
        render.render_case(evil)
    assert render._deck_value("epsd2") == "epsd2"
    assert render._deck_value(3) == "3" and render._deck_value(1.5e-7) == "1.5e-07"
    for bad in ("a b", "x\ny", "a;b", "$(shell)", "", None, True, float("nan"), float("inf"), [1]):
        with pytest.raises(ConfigError):
            render._deck_value(bad)


# --- template search path and StrictUndefined -------------------------------------------


def test_user_template_dir_searched_first(tmp_path):
    (tmp_path / "partials").mkdir()
    setup = (render.packaged_template_dir() / "partials" / "setup.j2").read_text()
    (tmp_path / "partials" / "setup.j2").write_text("# USER SETUP OVERRIDE\n" + setup)
    base = decks(render.render_case(smoke()))
    user = decks(render.render_case(smoke([f'templates="{tmp_path}"'])))
    assert "USER SETUP OVERRIDE" not in base
    assert user.count("USER SETUP OVERRIDE") == 3  # one per deck, the rest from the package
    assert user.replace("# USER SETUP OVERRIDE\n", "") == base


def test_asdem_templates_env_read_at_call_time(tmp_path, monkeypatch):
    (tmp_path / "partials").mkdir()
    (tmp_path / "partials" / "setup.j2").write_text("# ENV SETUP\n" + (
        render.packaged_template_dir() / "partials" / "setup.j2").read_text())
    monkeypatch.setenv("ASDEM_TEMPLATES", str(tmp_path))
    assert "# ENV SETUP" in render.render_case(smoke()).files["in.packing"]
    monkeypatch.delenv("ASDEM_TEMPLATES")
    assert "# ENV SETUP" not in render.render_case(smoke()).files["in.packing"]


def test_missing_user_template_dir(tmp_path):
    with pytest.raises(ConfigError, match="no such template directory"):
        render.render_case(smoke([f'templates="{tmp_path / "nope"}"']))


def test_missing_variable_is_an_error(tmp_path):
    (tmp_path / "packing.liggghts.j2").write_text("timestep {{ fill.dt }}\nrun {{ fill.no_such_number }}\n")
    with pytest.raises(ConfigError, match="no_such_number"):
        render.render_case(smoke([f'templates="{tmp_path}"']))
    (tmp_path / "packing.liggghts.j2").write_text("run {{ undefined_top_level }}\n")
    with pytest.raises(ConfigError, match="undefined_top_level"):
        render.render_case(smoke([f'templates="{tmp_path}"']))


def test_boolean_printed_into_a_deck_is_a_template_bug(tmp_path):
    (tmp_path / "packing.liggghts.j2").write_text("hard_particles {{ hard_particles }}\n")
    with pytest.raises(ConfigError, match="boolean"):
        render.render_case(smoke([f'templates="{tmp_path}"']))


# --- case id ----------------------------------------------------------------------------


def test_case_id_stable():
    a, b = render.case_id(smoke()), render.case_id(smoke())
    assert a == b and len(a) == 16
    assert render.render_case(smoke()).case_id == a


@pytest.mark.parametrize("override", [
    "soil.shear_modulus=1.5e9", "soil.poisson_ratio=0.31", "soil.density=2651", "soil.restitution=0.51",
    "soil.friction=0.51", "soil.rolling_friction=0.26", "steel.shear_modulus=8e10", "pzt.density=7901",
    "contacts.rolling_model=epsd", "contacts.soil_pzt={restitution=0.5, friction=0.41, rolling_friction=0.04}",
    "particles.seed=2", "particles.radius=0.00099", "particles.volume_fraction=0.34",
    "box.length=0.051", "box.height=0.051", "box.thickness=0.017", "box.fill_height_fraction=0.8",
    "protocol.compression_ratio=0.1", "protocol.plate_speed=0.4", "protocol.fill_duration=0.05",
    "protocol.hold_duration=0.004", "protocol.fill_time_step=8e-7", "protocol.wave_time_step=5e-8",
    "protocol.record_length=5e-4", "protocol.baseline=3e-5",
    "excitation.amplitude=2e-5", "excitation.frequency=20000", "excitation.cycles=2", "excitation.shape=smooth",
    "receiver.sampling_interval=2e-7",
])
def test_case_id_changes_with_physics(override):
    assert render.case_id(smoke([override])) != render.case_id(smoke())


@pytest.mark.parametrize("override", ["execution.np=2", "execution.timeout=60", 'name="other"'])
def test_case_id_ignores_execution_and_name(override, tmp_path):
    assert render.case_id(smoke([override])) == render.case_id(smoke())


def test_case_id_ignores_template_dir(tmp_path):
    assert render.case_id(smoke([f'templates="{tmp_path}"'])) == render.case_id(smoke())


def test_case_json_contents():
    deck = render.render_case(smoke(["execution.np=2"]))
    j = deck.case_json
    assert j["case_id"] == deck.case_id and j["name"] == "smoke"
    assert j["execution"]["np"] == 2
    assert j["derived"]["youngs_modulus"]["soil"] == pytest.approx(3.64e9)
    assert j["derived"]["hard_particles"] is True
    assert j["wave"] == render.wave_meta(smoke())
    assert j["wave"]["dt"] == 1e-7 and j["wave"]["path_length"] == 0.05
    # the rest by hand from cases/smoke.toml
    assert j["wave"] == {"dt": 1e-7, "sample_interval": 1e-7, "baseline": 2e-5, "record_length": 4e-4,
                         "path_length": 0.05, "frequency": 40000.0, "amplitude": 1e-5, "cycles": 1, "shape": "sine"}
    assert j["records"] == render.RECORD_FILES
    # the record files named in case.json are the files the wave decks write
    assert j["records"] == {"reference": "recv_reference.txt", "excited": "recv_excited.txt"}
    for run, name in j["records"].items():
        assert name in deck.files[f"in.wave_{run}"], run


# --- CLI: nothing written on bad input; templates export --------------------------------


def asdem(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def test_render_cli_writes_nothing_for_a_bad_case(tmp_path):
    out = tmp_path / "case"
    r = asdem("render", str(SMOKE), "-o", str(out), "--set", "soil.poisson_ratio=0.5", cwd=tmp_path)
    assert r.returncode == 2
    assert "soil.poisson_ratio = 0.5" in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_render_cli_writes_a_case_dir(tmp_path):
    out = tmp_path / "case"
    r = asdem("render", str(SMOKE), "-o", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert {p.name for p in out.iterdir()} >= {"case.json", "in.packing", "in.wave_excited", "in.wave_reference", "meshes"}
    assert (out / "in.packing").read_text() == (GOLDEN / "in.packing").read_text()


def test_templates_export_and_use(tmp_path):
    exported = tmp_path / "tpl"
    r = asdem("templates", "export", str(exported), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for name in ("packing.liggghts.j2", "wave.liggghts.j2", "partials/setup.j2", "partials/materials.j2",
                 "partials/walls.j2"):
        assert (exported / name).is_file(), name
    # a case pointing at the exported copy renders the same decks
    assert decks(render.render_case(smoke([f'templates="{exported}"']))) == decks(render.render_case(smoke()))
    # exporting over a non-empty directory is refused
    r = asdem("templates", "export", str(exported), cwd=tmp_path)
    assert r.returncode == 2 and "not empty" in r.stderr


# --- the template sandbox ------------------------------------------------------------------

#: a template that, outside a sandbox, reaches Python's os module through a Jinja global
#: and runs a command (creating the marker file)
HOSTILE = '{{ cycler.__init__.__globals__.os.system("touch MARKER") }}\n'


def hostile_templates(tmp_path: Path, name: str = "packing.liggghts.j2") -> tuple[Path, Path]:
    tpl, marker = tmp_path / "hostile", tmp_path / "pwned"
    tpl.mkdir(parents=True)
    (tpl / name).write_text(HOSTILE.replace("MARKER", str(marker)))
    return tpl, marker


def test_a_hostile_template_cannot_run_a_command(tmp_path):
    import jinja2

    tpl, marker = hostile_templates(tmp_path)
    # what the template would do in a plain Jinja environment (run here on a harmless
    # marker, to show the test template is a real attack)
    plain = jinja2.Environment(loader=jinja2.FileSystemLoader(str(tpl)))
    plain.get_template("packing.liggghts.j2").render()
    assert marker.exists()
    marker.unlink()
    with pytest.raises(ConfigError, match=r"packing\.liggghts\.j2: refused by the template sandbox"):
        render.render_case(smoke([f'templates="{tpl}"']))
    assert not marker.exists()


def test_render_cli_refuses_a_hostile_template_without_a_traceback(tmp_path):
    tpl, marker = hostile_templates(tmp_path)
    out = tmp_path / "case"
    r = asdem("render", str(SMOKE), "-o", str(out), "--set", f'templates="{tpl}"', cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "refused by the template sandbox" in r.stderr and str(tpl / "packing.liggghts.j2") in r.stderr
    assert "Traceback" not in r.stderr
    assert not marker.exists() and not out.exists()


@pytest.mark.parametrize("reuse", ["none", "fill"])
def test_calibrate_dry_run_refuses_a_hostile_template(tmp_path, reuse):
    for name in ("packing.liggghts.j2", "wave.liggghts.j2"):
        tpl, marker = hostile_templates(tmp_path / name, name)
        base = tmp_path / name / "base.toml"
        base.write_text(f'templates = "{tpl}"\n' + SMOKE.read_text())
        campaign = tmp_path / name / "c.toml"
        campaign.write_text(f'name = "c"\nbase_case = "{base}"\nreuse_packings = "{reuse}"\n'
                            "responses = { velocity = 500.0 }\n"
                            '[[factors]]\nname = "soil.density"\nlow = 2000\nhigh = 3000\n'
                            '[[factors]]\nname = "soil.friction"\nlow = 0.3\nhigh = 0.6\n')
        r = asdem("calibrate", str(campaign), "--dry-run", cwd=tmp_path)
        assert r.returncode == 2, r.stdout + r.stderr
        assert "refused by the template sandbox" in r.stderr and name in r.stderr
        assert "Traceback" not in r.stderr
        assert not marker.exists()
        assert not (tmp_path / name / "c.sqlite").exists() and not (tmp_path / name / "c.runs").exists()


# --- protocol options -------------------------------------------------------------------


@pytest.mark.parametrize("speed, dt, steps", [
    (0.5, 5.5e-7, 100), (1.0, 5.5e-7, 50),   # the demo's known soil: its decks as measured
    (1.0, 1.1e-7, 250), (1.0, 1e-8, 2750),   # a finer fill step: more steps, the same travel
    (0.1, 9e-7, 306), (0.5, 9e-7, 61),       # a slow plate, the smoke bench's step
    (20.0, 5.5e-7, 10),                      # so fast that the fewest steps rule
])
def test_the_plate_force_is_checked_every_same_travel(speed, dt, steps):
    """The stop overshoots alike at any plate speed and fill step: the force is checked
    every PLATE_CHECK_TRAVEL of travel (the demo's 50 steps of 5.5e-7 s at 1 m/s)."""
    over = [f"protocol.plate_speed={speed}", f"protocol.fill_time_step={dt}"]
    packing = render.render_case(smoke(over)).files["in.packing"]
    assert f"fix             fpavg all ave/time 1 {steps} {steps} f_plate[3]" in packing
    assert f"label           approach\nrun             {steps}\n" in packing
    stress = render.render_case(smoke(over + ["protocol.plate_stress=1e5"])).files["in.packing"]
    assert f"label           compress\nrun             {steps}\n" in stress
    if steps > cfg.MIN_PLATE_CHECK_STEPS:
        assert steps * speed * dt == pytest.approx(cfg.PLATE_CHECK_TRAVEL, rel=0.01)


def test_an_option_that_is_off_leaves_the_case_id_alone():
    base = render.render_case(smoke()).case_id
    # seating_speed means nothing without seating_stress: the same physics, the same id
    assert render.render_case(smoke(["protocol.seating_speed=3.0"])).case_id == base
    assert render.render_case(smoke(["protocol.seating_stress=1e4"])).case_id != base
    assert render.render_case(smoke(["protocol.settled_speed=0.05"])).case_id != base
    assert render.render_case(smoke(["protocol.insertion_speed=1.0"])).case_id != base
    seated = render.render_case(smoke(["protocol.seating_stress=1e4"])).case_id
    assert render.render_case(smoke(["protocol.seating_stress=1e4", "protocol.seating_speed=3.0"])).case_id != seated


def test_the_insertion_speed_reaches_the_fill_and_bounds_the_settled_speed():
    insert = "vel constant 0. 0. -{} region ins"
    assert insert.format(0.5) in render.render_case(smoke()).files["in.packing"]
    assert insert.format(1.5) in render.render_case(smoke(["protocol.insertion_speed=1.5"])).files["in.packing"]
    # a settled speed must stay below the drop speed actually used, default or given
    smoke(["protocol.insertion_speed=1.5", "protocol.settled_speed=0.8"])
    with pytest.raises(ConfigError, match=r"protocol.settled_speed = 0.8 m/s must be below the insertion speed 0.5 m/s"):
        smoke(["protocol.settled_speed=0.8"])
    with pytest.raises(ConfigError, match=r"protocol.settled_speed = 1.2 m/s must be below protocol.insertion_speed 1 m/s"):
        smoke(["protocol.insertion_speed=1", "protocol.settled_speed=1.2"])
    with pytest.raises(ConfigError, match=r"protocol.insertion_speed"):
        smoke(["protocol.insertion_speed=0.01"])


DISCS = ["excitation.diameter=0.008", "excitation.centre_height=0.008",
         "receiver.diameter=0.006", "receiver.centre_height=0.007"]


def test_disc_transducers_change_the_meshes_the_id_and_the_packing_key():
    whole, discs = render.render_case(smoke()), render.render_case(smoke(DISCS))
    assert discs.case_id != whole.case_id
    assert discs.files["meshes/exciter.stl"] != whole.files["meshes/exciter.stl"]
    assert discs.files["meshes/box.stl"] != whole.files["meshes/box.stl"]
    # the steel frame touches the soil where the whole wall was pzt: another packing
    assert cfg.packing_parameters(smoke(DISCS))["transducers"] == {"excitation": [0.008, 0.008],
                                                                  "receiver": [0.006, 0.007]}
    assert "transducers" not in cfg.packing_parameters(smoke())
    assert render.render_packing(smoke(DISCS)).case_id != render.render_packing(smoke()).case_id


@pytest.mark.parametrize("sets, message", [
    (["excitation.diameter=0.008"], "excitation.diameter = 0.008 m needs excitation.centre_height"),
    (["receiver.centre_height=0.01"], "receiver.centre_height = 0.01 m needs receiver.diameter"),
    (["receiver.diameter=0.003", "receiver.centre_height=0.01"],
     r"receiver.diameter = 0.003 m is below two particle diameters \(0.004 m\)"),
    (["excitation.diameter=0.02", "excitation.centre_height=0.02"],
     r"excitation.diameter = 0.02 m at excitation.centre_height = 0.02 m needs a wall at least"),
])
def test_a_disc_transducer_that_cannot_be_is_refused_naming_its_fields(sets, message):
    with pytest.raises(ConfigError, match=message):
        smoke(sets)
