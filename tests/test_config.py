"""The case schema: defaults, every validation rule (message names field, value, range),
derived physics (E from G, hard_particles, Rayleigh time step), overrides, variants."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from orchestrator import config as cfg
from orchestrator.errors import ConfigError

ROOT = Path(__file__).resolve().parent.parent
CASE_FILES = [p for p in sorted((ROOT / "cases").glob("*.toml")) if not p.name.endswith("-calibration.toml")]
# campaign files are validated by tests/test_campaign.py


def refused(data: dict) -> str:
    """The error message for a case that must be refused."""
    with pytest.raises(ConfigError) as info:
        cfg.case_from_dict(data, "bad.toml")
    return str(info.value)


# --- defaults ---------------------------------------------------------------------------


def test_defaults_are_the_study_values():
    c = cfg.case_from_dict({})
    assert (c.steel.poisson_ratio, c.steel.shear_modulus, c.steel.density) == (0.25, 7.9e10, 7860.0)
    assert (c.pzt.poisson_ratio, c.pzt.shear_modulus, c.pzt.density) == (0.32, 7.5e10, 7900.0)
    ss, sp = c.contacts.soil_steel, c.contacts.soil_pzt
    assert (ss.restitution, ss.friction, ss.rolling_friction) == (0.5, 0.5, 0.05)
    assert (sp.restitution, sp.friction, sp.rolling_friction) == (0.5, 0.4, 0.04)
    assert c.protocol.compression_ratio == 0.12
    assert (c.excitation.amplitude, c.excitation.frequency, c.excitation.cycles) == (1e-5, 40000.0, 1)
    assert c.excitation.shape == "sine"
    assert c.contacts.rolling_model == "epsd2"  # cdt ruins the wave (LIGGGHTS.md)
    assert c.output.vtk is False


def test_a_contact_pair_given_in_part_keeps_its_other_defaults():
    c = cfg.case_from_dict({"contacts": {"soil_steel": {"restitution": 0.9}, "soil_pzt": {"friction": 0.3}}})
    ss, sp = c.contacts.soil_steel, c.contacts.soil_pzt
    assert (ss.restitution, ss.friction, ss.rolling_friction) == (0.9, 0.5, 0.05)
    assert (sp.restitution, sp.friction, sp.rolling_friction) == (0.5, 0.3, 0.04)
    over = cfg.load_case(CASE_FILES[0], ["contacts.soil_pzt.restitution=0.95"])
    assert (over.contacts.soil_pzt.restitution, over.contacts.soil_pzt.friction) == (0.95, 0.4)
    # the same physics written out in full is the same case
    full = cfg.case_from_dict({"contacts": {"soil_steel": {"restitution": 0.9, "friction": 0.5, "rolling_friction": 0.05}}})
    assert full.contacts == cfg.case_from_dict({"contacts": {"soil_steel": {"restitution": 0.9}}}).contacts
    assert "contacts.soil_steel.colour" in refused({"contacts": {"soil_steel": {"colour": 1}}})


@pytest.mark.parametrize("path", CASE_FILES, ids=[p.name for p in CASE_FILES])
def test_committed_cases_validate(path):
    case = cfg.load_case(path)
    assert case.name == path.stem
    # every committed case is a working case: no step above the warning fraction
    assert cfg.time_step_warnings(case) == []


def test_committed_cases_include_smoke_demo_paper():
    assert {"smoke.toml", "demo.toml", "paper.toml", "study-bench.toml"} <= {p.name for p in CASE_FILES}


# --- derived physics --------------------------------------------------------------------


@pytest.mark.parametrize("g, nu, e", [(1.0e9, 0.25, 2.5e9), (7.9e10, 0.25, 1.975e11),
                                      (5e8, 0.0, 1e9), (2.5e9, 0.45, 7.25e9)])
def test_youngs_modulus_from_shear_modulus(g, nu, e):
    assert cfg.youngs_modulus(g, nu) == pytest.approx(e, rel=1e-12)
    c = cfg.case_from_dict({"soil": {"shear_modulus": g, "poisson_ratio": nu}})
    assert c.soil.youngs_modulus == pytest.approx(e, rel=1e-12)


def test_hard_particles_when_any_modulus_above_1e9():
    # steel's default E = 1.975e11: always hard
    assert cfg.needs_hard_particles(cfg.case_from_dict({}))
    soft = {"shear_modulus": 1e8, "poisson_ratio": 0.25, "density": 7000}
    c = cfg.case_from_dict({"soil": {"shear_modulus": 1e8}, "steel": soft, "pzt": soft,
                            "protocol": {"fill_time_step": 1e-6}})
    assert not cfg.needs_hard_particles(c)
    # E = 2 * 4e8 * 1.25 = 1e9 exactly is not above the limit ...
    at = {"shear_modulus": 4e8, "poisson_ratio": 0.25, "density": 7000}
    assert not cfg.needs_hard_particles(c.model_copy(update={"pzt": cfg.Pzt(**at)}))
    # ... just above it is
    above = {"shear_modulus": 4.0001e8, "poisson_ratio": 0.25, "density": 7000}
    assert cfg.needs_hard_particles(c.model_copy(update={"pzt": cfg.Pzt(**above)}))
    assert cfg.needs_hard_particles(c.model_copy(update={"soil": cfg.Soil(shear_modulus=4.0001e8, poisson_ratio=0.25)}))


def test_rayleigh_time_step_hand_computation():
    # r = 1 mm, G = 1.4 GPa, nu = 0.3, rho = 2650:
    # pi * 1e-3 * sqrt(2650 / 1.4e9) / (0.1631 * 0.3 + 0.8766)
    # = pi * 1e-3 * 1.375811e-3 / 0.92553 = 4.67001e-6 s
    assert cfg.rayleigh_time_step(1e-3, 1.4e9, 0.3, 2650) == pytest.approx(4.67001e-6, rel=1e-5)
    c = cfg.case_from_dict({})
    assert cfg.critical_time_step(c) == pytest.approx(4.67001e-6, rel=1e-5)


def test_rayleigh_uses_the_smallest_particle():
    c = cfg.case_from_dict({"particles": {"size_distribution": [
        {"radius": 0.001, "fraction": 1}, {"radius": 0.0005, "fraction": 1}]},
        "protocol": {"fill_time_step": 2e-7}})
    assert cfg.critical_time_step(c) == pytest.approx(cfg.rayleigh_time_step(0.0005, 1.4e9, 0.3, 2650))
    assert cfg.critical_time_step(c) == pytest.approx(4.67001e-6 / 2, rel=1e-5)


def test_auto_time_steps_are_the_documented_fractions():
    c = cfg.case_from_dict({"protocol": {"fill_time_step": "auto", "wave_time_step": "auto"}})
    crit = cfg.critical_time_step(c)
    assert cfg.fill_time_step(c) == pytest.approx(cfg.AUTO_FILL_FRACTION * crit, rel=0.05)
    dt_w = cfg.wave_time_step(c)
    assert dt_w <= cfg.AUTO_WAVE_FRACTION * crit
    # by hand, the defaults (R = 1 mm, G = 1.4 GPa, nu = 0.3, rho = 2650 kg/m3): Rayleigh
    # pi R sqrt(rho / G) / (0.1631 nu + 0.8766) = 4.32223e-6 / 0.92553 = 4.67001e-6 s; the fill
    # at the documented 15 %, two significant digits: 7.0e-7 s; the wave at most 10 %
    # (4.67e-7 s) and a whole fraction of the 1e-7 s sampling interval: 1e-7 s
    assert crit == pytest.approx(4.67001e-6, rel=1e-5)
    assert cfg.fill_time_step(c) == pytest.approx(7.0e-7, rel=1e-12)
    assert dt_w == pytest.approx(1e-7, rel=1e-12)
    # a whole number of steps per sampling interval
    assert cfg.whole_steps(c.receiver.sampling_interval, dt_w) is not None


def test_time_step_refused_above_the_documented_fraction():
    crit = 4.67001e-6
    too_big = 1.01 * cfg.TIME_STEP_REFUSE_FRACTION * crit
    msg = refused({"protocol": {"fill_time_step": too_big}})
    assert "protocol.fill_time_step" in msg and f"{too_big:g}" in msg
    assert "stability limit" in msg and "Rayleigh" in msg
    # the wave step: 2e-6 s is 43 % of the Rayleigh time (it blew up in LIGGGHTS.md)
    msg = refused({"protocol": {"wave_time_step": 2e-6}, "receiver": {"sampling_interval": 2e-6}})
    assert "protocol.wave_time_step = 2e-06" in msg and "stability limit" in msg


def test_time_step_warned_between_the_two_fractions():
    crit = 4.67001e-6
    dt = 0.25 * crit
    assert cfg.TIME_STEP_WARN_FRACTION < 0.25 < cfg.TIME_STEP_REFUSE_FRACTION
    c = cfg.case_from_dict({"protocol": {"fill_time_step": dt}})
    warnings = cfg.time_step_warnings(c)
    assert len(warnings) == 1 and "protocol.fill_time_step" in warnings[0] and "25%" in warnings[0]
    c = cfg.case_from_dict({"protocol": {"fill_time_step": 0.15 * crit}})
    assert cfg.time_step_warnings(c) == []


def test_wave_step_must_divide_sampling_and_period():
    msg = refused({"protocol": {"wave_time_step": 3e-8}})
    assert "receiver.sampling_interval = 1e-07" in msg and "whole number" in msg
    msg = refused({"excitation": {"frequency": 30000}})
    assert "excitation period" in msg and "whole number" in msg


# --- single-field limits: field, value and allowed range in the message ----------------


@pytest.mark.parametrize("data, field, value, allowed", [
    ({"soil": {"poisson_ratio": 0.5}}, "soil.poisson_ratio", "0.5", "< 0.5"),
    ({"soil": {"poisson_ratio": -0.01}}, "soil.poisson_ratio", "-0.01", ">= 0"),
    ({"steel": {"poisson_ratio": 0.7}}, "steel.poisson_ratio", "0.7", "< 0.5"),
    ({"pzt": {"poisson_ratio": 0.5}}, "pzt.poisson_ratio", "0.5", "< 0.5"),
    ({"soil": {"shear_modulus": 0}}, "soil.shear_modulus", "0", ">= 1000"),
    ({"soil": {"shear_modulus": -1e9}}, "soil.shear_modulus", "-1000000000.0", ">= 1000"),
    ({"steel": {"shear_modulus": 0.0}}, "steel.shear_modulus", "0.0", ">= 1000"),
    ({"soil": {"restitution": 0}}, "soil.restitution", "0", "> 0"),
    ({"soil": {"restitution": 1.01}}, "soil.restitution", "1.01", "<= 1"),
    ({"contacts": {"soil_steel": {"restitution": 1.2, "friction": 0.5, "rolling_friction": 0.05}}},
     "contacts.soil_steel.restitution", "1.2", "<= 1"),
    ({"soil": {"friction": -0.1}}, "soil.friction", "-0.1", ">= 0"),
    ({"soil": {"rolling_friction": -0.2}}, "soil.rolling_friction", "-0.2", ">= 0"),
    ({"contacts": {"soil_pzt": {"restitution": 0.5, "friction": -1, "rolling_friction": 0.04}}},
     "contacts.soil_pzt.friction", "-1", ">= 0"),
    ({"protocol": {"compression_ratio": 0.5}}, "protocol.compression_ratio", "0.5", "< 0.5"),
    ({"protocol": {"compression_ratio": 0}}, "protocol.compression_ratio", "0", "> 0"),
    ({"soil": {"density": 0}}, "soil.density", "0", ">= 1"),
    ({"particles": {"radius": 0}}, "particles.radius", "0", ">= 1e-06"),
    ({"particles": {"volume_fraction": 0.7}}, "particles.volume_fraction", "0.7", "<= 0.64"),
    ({"excitation": {"cycles": 0}}, "excitation.cycles", "0", ">= 1"),
    ({"excitation": {"amplitude": -1e-6}}, "excitation.amplitude", "-1e-06", ">= 0"),
    ({"execution": {"np": 0}}, "execution.np", "0", ">= 1"),
])
def test_out_of_range_value_named(data, field, value, allowed):
    msg = refused(data)
    line = next((ln for ln in msg.splitlines() if ln.strip().startswith(field + " ")), None)
    assert line is not None, msg
    assert f"= {value}" in line, line
    assert allowed in line, line


def test_wrong_enum_value_lists_the_allowed_names():
    msg = refused({"excitation": {"shape": "square"}})
    assert "excitation.shape = 'square'" in msg and "'sine'" in msg and "'smooth'" in msg
    msg = refused({"contacts": {"rolling_model": "cdtt"}})
    assert "contacts.rolling_model = 'cdtt'" in msg and "'epsd2'" in msg


@pytest.mark.parametrize("data, field", [
    ({"soil": {"colour": "red"}}, "soil.colour"),
    ({"boxx": {"height": 0.1}}, "boxx"),
    ({"protocol": {"timestep": 1e-7}}, "protocol.timestep"),
    ({"contacts": {"soil_steel": {"restitution": 0.5, "friction": 0.5, "rolling_friction": 0.05, "mu": 1}}},
     "contacts.soil_steel.mu"),
    ({"particles": {"size_distribution": [{"radius": 1e-3, "fraction": 1, "shape": "cube"}]}},
     "particles.size_distribution.0.shape"),
])
def test_unknown_keys_refused(data, field):
    msg = refused(data)
    assert field in msg and "unknown key" in msg


def test_unknown_indices_setting_and_bad_picker_refused_at_load():
    msg = refused({"indices": {"pickr": "aic"}})
    assert "indices" in msg and "pickr" in msg
    msg = refused({"indices": {"picker": "magic"}})
    assert "indices.picker" in msg and "'magic'" in msg and "threshold" in msg
    assert cfg.case_from_dict({"indices": {"picker": "aic"}}).indices.picker == "aic"


def test_all_problems_reported_together():
    msg = refused({"soil": {"poisson_ratio": 0.6, "shear_modulus": -1}, "protocol": {"compression_ratio": 0.9}})
    for field in ("soil.poisson_ratio", "soil.shear_modulus", "protocol.compression_ratio"):
        assert field in msg


# --- cross-field checks -----------------------------------------------------------------


def test_particles_too_big_for_the_box():
    msg = refused({"box": {"thickness": 0.003}})
    assert "box.thickness = 0.003" in msg and "diameter 0.002" in msg
    msg = refused({"box": {"length": 0.0035}, "protocol": {"record_length": 4e-4}})
    assert "box.length = 0.0035" in msg


def test_particle_count_that_cannot_fit():
    msg = refused({"particles": {"count": 1_000_000}})
    assert "particles.count = 1000000" in msg and "0.64" in msg
    # a count that fits is accepted
    assert cfg.case_from_dict({"particles": {"count": 1000}}).particles.count == 1000


def test_box_too_low_for_any_particle():
    msg = refused({"box": {"height": 0.002}})
    assert "box.height = 0.002" in msg


def test_record_too_short_for_the_wave_to_cross():
    # 50 mm at 150 m/s = 333 us, plus one 25 us period = 358 us
    msg = refused({"protocol": {"record_length": 3e-4}})
    assert "protocol.record_length = 0.0003" in msg and "box.length = 0.05" in msg
    assert "3.58e-04" in msg or "0.000358" in msg
    assert cfg.case_from_dict({"protocol": {"record_length": 3.6e-4}})
    # a slower plausible speed needs a longer record
    msg = refused({"protocol": {"record_length": 4e-4, "min_plausible_velocity": 100}})
    assert "protocol.min_plausible_velocity = 100" in msg


# --- variants ---------------------------------------------------------------------------


def test_size_distribution_variant():
    c = cfg.case_from_dict({"particles": {"size_distribution": [
        {"radius": 0.0005, "fraction": 1}, {"radius": 0.001, "fraction": 3}]},
        "protocol": {"fill_time_step": 2e-7}})
    assert c.particles.classes == [(0.0005, 0.25), (0.001, 0.75)]
    assert (c.particles.min_radius, c.particles.max_radius) == (0.0005, 0.001)
    # mean particle volume of the mass mix: number fractions proportional to f / V
    v1, v2 = 4 / 3 * math.pi * 0.0005**3, 4 / 3 * math.pi * 0.001**3
    n1, n2 = 0.25 / v1, 0.75 / v2
    assert cfg.mean_particle_volume(c.particles) == pytest.approx((n1 * v1 + n2 * v2) / (n1 + n2))


def test_radius_and_size_distribution_are_exclusive():
    msg = refused({"particles": {"radius": 0.001, "size_distribution": [{"radius": 0.001, "fraction": 1}]}})
    assert "particles" in msg and "either radius or size_distribution" in msg


@pytest.mark.parametrize("particles", [
    {"size_distribution": [{"radius": 0.0008, "fraction": 1}, {"radius": 0.001, "fraction": 1}]},
    {"count": 500},
    {"radius": 0.0009},
])
def test_a_full_dump_of_a_case_makes_the_same_case_once_trimmed(particles):
    """case.json's parameters hold every field, both ways of giving the particles among
    them; a bench rebuilding a case from them trims the one not in use."""
    case = cfg.case_from_dict({"particles": particles})
    dump = case.model_dump(mode="json")
    if "radius" not in particles or "count" in particles:
        with pytest.raises(ConfigError, match="either"):
            cfg.case_from_dict(dump)
    trimmed = cfg.trim_dump(dump)
    assert cfg.case_from_dict(trimmed).model_dump() == case.model_dump()
    assert dump == case.model_dump(mode="json")  # the dump itself is left as it was


def test_an_override_of_the_unused_particle_field_is_still_refused_after_trimming():
    dump = cfg.case_from_dict({"particles": {"size_distribution": [{"radius": 0.001, "fraction": 1}]}}).model_dump(
        mode="json")
    with pytest.raises(ConfigError, match="either radius or size_distribution"):
        cfg.case_from_dict(cfg.apply_overrides(cfg.trim_dump(dump), ["particles.radius=0.0009"]))


def test_count_variant_and_exclusivity():
    c = cfg.case_from_dict({"particles": {"count": 500}})
    assert c.particles.count == 500
    msg = refused({"particles": {"count": 500, "volume_fraction": 0.3}})
    assert "either volume_fraction or count" in msg
    msg = refused({"particles": {"count": 0}})
    assert "particles.count = 0" in msg


# --- overrides --------------------------------------------------------------------------


def test_parse_override_types():
    assert cfg.parse_override("soil.shear_modulus=1.4e9") == (["soil", "shear_modulus"], 1.4e9)
    assert cfg.parse_override("excitation.cycles=2") == (["excitation", "cycles"], 2)
    assert cfg.parse_override("output.vtk=true") == (["output", "vtk"], True)
    assert cfg.parse_override("excitation.shape=smooth") == (["excitation", "shape"], "smooth")
    assert cfg.parse_override('name="x y"') == (["name"], "x y")


@pytest.mark.parametrize("text", ["soil.shear_modulus", "soil..friction=1", "=3"])
def test_bad_override_syntax(text):
    with pytest.raises(ConfigError, match="--set"):
        cfg.parse_override(text)


def test_overrides_apply_to_a_file_and_are_validated(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('name = "c"\n[soil]\nshear_modulus = 1.4e9\n')
    c = cfg.load_case(f, ["soil.shear_modulus=2.5e9", "excitation.shape=smooth", "particles.seed=7"])
    assert c.soil.shear_modulus == 2.5e9 and c.excitation.shape == "smooth" and c.particles.seed == 7
    # the file itself is untouched, and an override is validated like the file
    assert cfg.load_case(f).soil.shear_modulus == 1.4e9
    with pytest.raises(ConfigError, match=r"soil\.poisson_ratio = 0\.7"):
        cfg.load_case(f, ["soil.poisson_ratio=0.7"])
    with pytest.raises(ConfigError, match=r"soil\.colour"):
        cfg.load_case(f, ["soil.colour=1"])
    with pytest.raises(ConfigError, match="is a value, not a section"):
        cfg.load_case(f, ["name.x=1"])


def test_missing_and_invalid_toml_files(tmp_path):
    with pytest.raises(ConfigError, match="no such case file"):
        cfg.load_case(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[soil\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        cfg.load_case(bad)


def test_canonical_parameters_fill_defaults_and_drop_execution():
    p = cfg.canonical_parameters(cfg.case_from_dict({"execution": {"np": 2}}))
    assert "execution" not in p and "templates" not in p and "name" not in p
    assert p["steel"]["shear_modulus"] == 7.9e10
    assert p["protocol"]["compression_ratio"] == 0.12


def test_fill_region_too_low_for_one_particle():
    # 5 mm of wall is two diameters, but 20 % of it leaves no room to insert one
    msg = refused({"box": {"height": 0.005, "fill_height_fraction": 0.2}})
    assert "box.fill_height_fraction = 0.2" in msg and "no room" in msg


def test_every_protocol_field_is_documented_with_its_default():
    from doc_tables import documented_defaults

    from orchestrator.config import Protocol

    rows = documented_defaults("case-file.md")
    for name, field in Protocol.model_fields.items():
        assert name in rows, f"docs/case-file.md does not document protocol.{name}"
        assert rows[name] == field.default, f"protocol.{name}: docs {rows[name]!r}, schema {field.default!r}"
