"""Case files: the pydantic schema, the loader, overrides, and the derived physics.

A case file is TOML, SI units throughout. Every section and default is below; defaults
for steel, pzt and the contact pairs are the study's fixed values (METHOD.md tables).
Unknown keys are refused. Errors are gathered into one ``ConfigError`` whose lines each
name the field (dotted, as in the file and in ``--set``), the value and what is allowed.

Derived quantities (pure functions at the end): Young's modulus ``E = 2 G (1 + nu)``,
the Rayleigh time step, and the time steps actually used.
"""

from __future__ import annotations

import copy
import json
import math
import re
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from orchestrator.errors import ConfigError
from orchestrator.geometry import Disc, disc_problems
from orchestrator.indices import IndexSettings

# --- documented limits ------------------------------------------------------------------
#: A time step above this fraction of the Rayleigh time step is refused. LIGGGHTS.md: a wave
#: step of 43 % of the Rayleigh time blew up; 21 % still gave the same indices.
TIME_STEP_REFUSE_FRACTION = 0.35
#: Above this fraction asdem warns (LIGGGHTS's own check/timestep/gran uses 0.2).
TIME_STEP_WARN_FRACTION = 0.2
#: Fractions of the Rayleigh time used when a time step is "auto". The fill is robust at
#: 0.15. The wave: bench/timestep.py on the demo bench, against 1e-8 s, gave the velocity
#: within 0.03 % and the dominant frequency within 0.2 % up to 0.107 of the Rayleigh time
#: (1 % at 0.21), first-peak amplitude -13 % (an amplitude is not an index).
AUTO_FILL_FRACTION = 0.15
AUTO_WAVE_FRACTION = 0.1
#: m/s: the particles are inserted moving down at this speed (packing deck), unless
#: ``protocol.insertion_speed`` says otherwise
INSERTION_SPEED = 0.5
#: s of simulated time between the settled-soil checks of a fill with ``settled_speed``
SETTLE_CHECK_INTERVAL = 5e-4
#: m of plate travel between two checks of the plate force (approach, seating, stroke to a
#: stress). A travel, not a count of steps: the stop then overshoots alike at any fill step
#: and any plate speed (with a count of 50 steps, a 5x finer fill step left the plate
#: stress 5.4 % lower over 8 seeds: bench/fillstep.py). 27.5 um is the travel the demo's
#: protocol was measured with (50 steps of 5.5e-7 s at 1 m/s), so its decks stand.
PLATE_CHECK_TRAVEL = 27.5e-6
#: fewest steps between two checks, whatever the travel (each check is a LIGGGHTS run)
MIN_PLATE_CHECK_STEPS = 10
#: Random close packing of monodisperse spheres: no fill can be denser.
MAX_PACKING_FRACTION = 0.64
#: Young's modulus above which LIGGGHTS (SI units) needs ``hard_particles yes``.
HARD_PARTICLES_E = 1e9

def Real(**bounds: float) -> Any:
    """A finite float within ``bounds`` (gt/ge/lt/le); ``inf`` and ``nan`` are refused."""
    return Annotated[float, Field(allow_inf_nan=False, **bounds)]


def Count(lo: int, hi: int) -> Any:
    return Annotated[int, Field(ge=lo, le=hi)]


# Physically plausible ranges (docs/case-file.md lists each): wide enough for any soil
# bench, narrow enough that no field alone can make an absurd deck.
Length = Real(gt=0, le=2.0)              # m: a bench, not a landscape
Duration = Real(gt=0, le=100.0)          # s of simulated time
Modulus = Real(ge=1e3, le=1e12)          # Pa: from a gel to diamond
Density = Real(ge=1.0, le=30000.0)       # kg/m3: osmium is 22,600
Friction = Real(ge=0, le=10.0)
Restitution = Real(gt=0, le=1)
Poisson = Real(ge=0, lt=0.5)
Radius = Real(ge=1e-6, le=0.05)          # m
StepSize = Real(ge=1e-12, le=1e-3)       # s: a picosecond is already absurd for grains
TimeStep = StepSize | Literal["auto"]
#: particle seeds asdem can map to distinct LIGGGHTS primes below 2**31 (render.liggghts_seeds)
MAX_SEED = 2_000_000
#: size classes of a distribution (each needs its own LIGGGHTS seed)
MAX_SIZE_CLASSES = 10

#: Rolling-friction models LIGGGHTS 3.8 knows. ``cdt`` ruins the wave signal (LIGGGHTS.md)
#: but stays selectable for comparison.
RollingModel = Literal["epsd2", "epsd", "cdt", "off"]


class _Section(BaseModel):
    # strict: a quoted number or a boolean is never read as a number (ints stay floats' friends)
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class Box(_Section):
    """Inner box: x = thickness, y = wave path (exciter wall at y=0), z = up. Metres."""

    height: Length = 0.07
    length: Length = 0.05
    thickness: Length = 0.016
    #: top of the particle insertion region, as a fraction of the wall height
    fill_height_fraction: Real(gt=0, le=1) = 0.9


class SizeClass(_Section):
    radius: Radius
    #: mass fraction of this class (the fractions are normalised)
    fraction: Real(gt=0, le=1e6)


class Particles(_Section):
    """Either one ``radius`` or a ``size_distribution``; either ``volume_fraction`` of the
    insertion region or a ``count``."""

    radius: Radius | None = 0.001
    size_distribution: Annotated[list[SizeClass], Field(min_length=1, max_length=MAX_SIZE_CLASSES)] | None = None
    volume_fraction: Real(gt=0, le=MAX_PACKING_FRACTION) | None = 0.3
    count: Count(1, 100_000_000) | None = None
    #: 0..MAX_SEED; asdem derives LIGGGHTS's prime seeds from it
    seed: Count(0, MAX_SEED) = 1

    @model_validator(mode="after")
    def _one_of_each(self) -> "Particles":
        if self.size_distribution is not None and "radius" in self.model_fields_set:
            raise ValueError("give either radius or size_distribution, not both")
        if self.count is not None and "volume_fraction" in self.model_fields_set:
            raise ValueError("give either volume_fraction or count, not both")
        return self

    @property
    def classes(self) -> list[tuple[float, float]]:
        """(radius m, mass fraction) pairs, fractions summing to 1."""
        if self.size_distribution:
            total = sum(c.fraction for c in self.size_distribution)
            return [(c.radius, c.fraction / total) for c in self.size_distribution]
        assert self.radius is not None
        return [(self.radius, 1.0)]

    @property
    def min_radius(self) -> float:
        return min(r for r, _ in self.classes)

    @property
    def max_radius(self) -> float:
        return max(r for r, _ in self.classes)


class Material(_Section):
    shear_modulus: Modulus
    poisson_ratio: Poisson
    density: Density

    @property
    def youngs_modulus(self) -> float:
        return youngs_modulus(self.shear_modulus, self.poisson_ratio)


class Soil(Material):
    shear_modulus: Modulus = 1.4e9
    poisson_ratio: Poisson = 0.3
    density: Density = 2650.0
    restitution: Restitution = 0.5
    friction: Friction = 0.5
    rolling_friction: Friction = 0.25


class Steel(Material):
    shear_modulus: Modulus = 7.9e10
    poisson_ratio: Poisson = 0.25
    density: Density = 7860.0


class Pzt(Material):
    shear_modulus: Modulus = 7.5e10
    poisson_ratio: Poisson = 0.32
    density: Density = 7900.0


class ContactPair(_Section):
    restitution: Restitution
    friction: Friction
    rolling_friction: Friction


class Contacts(_Section):
    rolling_model: RollingModel = "epsd2"
    soil_steel: ContactPair = ContactPair(restitution=0.5, friction=0.5, rolling_friction=0.05)
    soil_pzt: ContactPair = ContactPair(restitution=0.5, friction=0.4, rolling_friction=0.04)

    @model_validator(mode="before")
    @classmethod
    def _pairs_given_in_part_keep_their_defaults(cls, data: Any) -> Any:
        # `[contacts.soil_steel] restitution = 0.9` (or --set contacts.soil_steel.restitution)
        # changes that field only, as in every other section; unknown fields still fail
        if not isinstance(data, dict):
            return data
        data = dict(data)
        for name in ("soil_steel", "soil_pzt"):
            if isinstance(data.get(name), dict):
                data[name] = {**cls.model_fields[name].default.model_dump(), **data[name]}
        return data


class Protocol(_Section):
    """Times in seconds, speeds in m/s. Time steps may be "auto" (a documented fraction of
    the Rayleigh time step of the smallest particle)."""

    fill_time_step: TimeStep = "auto"
    #: fill and settle under gravity (the upper bound with ``settled_speed``)
    fill_duration: Duration = 0.05
    #: m/s: end the fill once the soil is settled, when the particles' RMS speed
    #: sqrt(2 KE / mass), checked every ``SETTLE_CHECK_INTERVAL`` of simulated time, falls
    #: below this; None = always the whole ``fill_duration``
    settled_speed: Real(gt=0, le=10.0) | None = None
    #: m/s: the particles' downward speed when inserted; a faster drop lands the top of
    #: the fill sooner (and harder); None = ``INSERTION_SPEED``
    insertion_speed: Real(ge=0.1, le=5.0) | None = None
    #: alpha = h1 / h, plate travel over soil height (the study's strain-controlled protocol)
    compression_ratio: Real(gt=0, lt=0.5) = 0.12
    #: Pa: compress until the plate stress reaches this instead (stress control: the
    #: confining state is the same in every packing, where a fixed ratio gives a stress
    #: that varies several-fold from seed to seed); None = compress to the ratio
    plate_stress: Real(gt=0, le=1e9) | None = None
    #: stress control only: the most plate travel / soil height allowed to reach it
    max_compression_ratio: Real(gt=0, lt=0.6) = 0.3
    plate_speed: Real(ge=1e-4, le=100.0) = 0.5
    #: Pa: seat the plate first (as a testing machine seats its platen): from the approach
    #: on, move at ``seating_speed`` until the plate stress reaches this, then at
    #: ``plate_speed``. The plate's first millimetres only flatten the loose top of the fill;
    #: None = the whole stroke at ``plate_speed``
    seating_stress: Real(gt=0, le=1e9) | None = None
    seating_speed: Real(ge=1e-4, le=100.0) = 2.0
    hold_duration: Duration = 0.005
    wave_time_step: TimeStep = 1e-7
    #: pre-trigger baseline recorded before the excitation starts
    baseline: Real(gt=0, le=1.0) = 2e-5
    #: recorded after the excitation starts
    record_length: Real(gt=0, le=10.0) = 4e-4
    #: slowest wave the record must still catch (sets the shortest allowed record)
    min_plausible_velocity: Real(ge=1.0, le=1e5) = 150.0
    #: a case that reuses a shared packing re-assigns its own materials, then relaxes this
    #: long at the held plate position (at its own fill time step) before the wave
    relax_duration: Duration = 3e-3
    #: stop both wave runs once the first wave has been received and gated, plus
    #: ``early_stop_margin`` gate lengths (``record_length`` stays the upper bound)
    early_stop: bool = False
    early_stop_margin: Real(ge=0.5, le=20) = 2.0

    @property
    def drop_speed(self) -> float:
        """The particles' downward speed at insertion."""
        return INSERTION_SPEED if self.insertion_speed is None else self.insertion_speed

    @property
    def approach_speed(self) -> float:
        """The plate's speed from its start to first contact (and through the seating)."""
        return self.plate_speed if self.seating_stress is None else self.seating_speed


class Excitation(_Section):
    """Exciter wall displacement along the wave path (y).

    ``sine``: ``y = A sin(2 pi f t)`` for ``cycles`` periods, the study's drive. Its
    velocity jumps from 0 to ``2 pi f A`` at t = 0, which is itself a broadband kick.
    ``smooth``: the same sine under a Hann envelope, ``y = A sin(2 pi f t) sin^2(pi t / (N T))``,
    zero displacement and velocity at both ends (no jump), at the price of a broader pulse.
    """

    amplitude: Real(ge=0, le=1e-2) = 1e-5
    frequency: Real(ge=1.0, le=1e8) = 40000.0
    cycles: Count(1, 20) = 1
    shape: Literal["sine", "smooth"] = "sine"
    #: m: a disc transducer of this diameter in a steel end wall, centred across the
    #: thickness at ``centre_height`` above the floor; None = the whole end wall moves
    diameter: Length | None = None
    centre_height: Length | None = None


class Receiver(_Section):
    sampling_interval: StepSize = 1e-7
    #: m: a disc transducer as for the exciter; the force is the disc's alone. None = the
    #: whole end wall records
    diameter: Length | None = None
    centre_height: Length | None = None


class Output(_Section):
    """Optional VTK dumps for ParaView (particles and meshes), every ``vtk_interval`` s."""

    vtk: bool = False
    vtk_interval: Duration = 1e-3
    vtk_wave_interval: Duration = 1e-5


class Indices(_Section):
    """How the acoustic indices are computed (see docs/indices.md). Settings are passed
    as given to the indices module; unknown names are refused there."""

    model_config = ConfigDict(extra="allow", frozen=True)
    picker: str | None = None

    @model_validator(mode="after")
    def _known_settings(self) -> "Indices":
        # refuse a bad picker or setting now, not after LIGGGHTS has run for hours
        try:
            IndexSettings.from_mapping(self.model_dump(exclude_none=True))
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        return self


class Execution(_Section):
    #: MPI ranks for this case (1 = plain ``liggghts``)
    np: Count(1, 1024) = 1
    #: wall-clock limit per case, seconds (up to 30 days)
    timeout: Real(ge=1.0, le=2.6e6) = 3600.0
    #: run a case above the size limits (docs/case-file.md, "Size limits") on purpose
    allow_large: bool = False


class Case(_Section):
    """A whole case file. ``name`` is informative; ``templates`` optionally points at a
    user template directory searched before the packaged one."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.\-]{1,64}$")] = "case"
    templates: str | None = None
    box: Box = Box()
    particles: Particles = Particles()
    soil: Soil = Soil()
    steel: Steel = Steel()
    pzt: Pzt = Pzt()
    contacts: Contacts = Contacts()
    protocol: Protocol = Protocol()
    excitation: Excitation = Excitation()
    receiver: Receiver = Receiver()
    output: Output = Output()
    indices: Indices = Indices()
    execution: Execution = Execution()

    @field_validator("templates")
    @classmethod
    def _no_control_chars(cls, v: str | None) -> str | None:
        if v is not None and any(ord(ch) < 32 for ch in v):
            raise ValueError("must not contain control characters (newlines, tabs)")
        return v

    # derived quantities the size checks (orchestrator.limits) read
    @property
    def fill_dt(self) -> float:
        return fill_time_step(self)

    @property
    def wave_dt(self) -> float:
        return wave_time_step(self)

    @property
    def insertion_region(self) -> tuple[tuple[float, float], ...]:
        return insertion_region(self)

    @property
    def mean_particle_volume(self) -> float:
        return mean_particle_volume(self.particles)

    @model_validator(mode="after")
    def _physics(self) -> "Case":
        problems = physics_problems(self)
        if not problems:  # sizes are only meaningful for a physically consistent case
            from orchestrator.limits import size_problems

            problems = size_problems(self)
        if problems:
            raise ValueError("; ".join(problems))
        return self


# --- derived physics (pure) -------------------------------------------------------------


def youngs_modulus(shear_modulus: float, poisson_ratio: float) -> float:
    """E = 2 G (1 + nu), Pa.

    >>> youngs_modulus(1.0e9, 0.25)
    2500000000.0
    """
    return 2.0 * shear_modulus * (1.0 + poisson_ratio)


def rayleigh_time_step(radius: float, shear_modulus: float, poisson_ratio: float, density: float) -> float:
    """Rayleigh time step (s) of a sphere: pi r sqrt(rho/G) / (0.1631 nu + 0.8766).

    >>> round(rayleigh_time_step(1e-3, 1.4e9, 0.3, 2650) * 1e6, 3)
    4.67
    """
    return math.pi * radius * math.sqrt(density / shear_modulus) / (0.1631 * poisson_ratio + 0.8766)


def critical_time_step(case: Case) -> float:
    """The Rayleigh time step of the smallest soil particle (the binding one)."""
    s = case.soil
    return rayleigh_time_step(case.particles.min_radius, s.shear_modulus, s.poisson_ratio, s.density)


def _round_to_divide(dt_max: float, interval: float) -> float:
    """Largest step <= dt_max that divides ``interval`` into whole steps."""
    return interval / math.ceil(interval / dt_max - 1e-9)


def fill_time_step(case: Case) -> float:
    p = case.protocol
    if p.fill_time_step == "auto":
        return float(f"{AUTO_FILL_FRACTION * critical_time_step(case):.2g}")
    return p.fill_time_step


def wave_time_step(case: Case) -> float:
    """The wave step: a whole number of steps per sampling interval and per period."""
    p = case.protocol
    if p.wave_time_step == "auto":
        return _round_to_divide(AUTO_WAVE_FRACTION * critical_time_step(case), case.receiver.sampling_interval)
    return p.wave_time_step


def whole_steps(interval: float, dt: float) -> int | None:
    """interval / dt if it is a whole number (to 1e-6 relative), else None."""
    n = interval / dt
    if not math.isfinite(n):
        return None
    return round(n) if abs(n - round(n)) <= 1e-6 * max(1.0, n) and round(n) >= 1 else None


def needs_hard_particles(case: Case) -> bool:
    return any(m.youngs_modulus > HARD_PARTICLES_E for m in (case.soil, case.steel, case.pzt))


def time_step_warnings(case: Case) -> list[str]:
    """Steps above the warning fraction (still allowed)."""
    crit = critical_time_step(case)
    out = []
    for name, dt in (("protocol.fill_time_step", fill_time_step(case)), ("protocol.wave_time_step", wave_time_step(case))):
        if TIME_STEP_WARN_FRACTION * crit < dt <= TIME_STEP_REFUSE_FRACTION * crit:
            out.append(f"{name} = {dt:g} s is {dt / crit:.0%} of the Rayleigh time step {crit:.3g} s "
                       f"(above the {TIME_STEP_WARN_FRACTION:.0%} advised)")
    return out


def physics_problems(case: Case) -> list[str]:
    """Cross-field checks, each message naming field, value and the allowed range."""
    out: list[str] = []
    crit = critical_time_step(case)
    limit = TIME_STEP_REFUSE_FRACTION * crit
    for name, dt in (("protocol.fill_time_step", fill_time_step(case)), ("protocol.wave_time_step", wave_time_step(case))):
        if dt > limit:
            out.append(f"{name} = {dt:g} s is above the stability limit {limit:.3g} s "
                       f"({TIME_STEP_REFUSE_FRACTION:.0%} of the Rayleigh time step {crit:.3g} s "
                       f"of the smallest particle, r = {case.particles.min_radius:g} m)")
    dt_w = wave_time_step(case)
    for name, interval in (("receiver.sampling_interval", case.receiver.sampling_interval),
                           ("excitation period 1/excitation.frequency", 1.0 / case.excitation.frequency),
                           ("protocol.baseline", case.protocol.baseline)):
        if whole_steps(interval, dt_w) is None:
            out.append(f"{name} = {interval:g} s is not a whole number of wave time steps ({dt_w:g} s)")

    box, parts = case.box, case.particles
    d_max = 2 * parts.max_radius
    for name, size in (("box.thickness", box.thickness), ("box.length", box.length), ("box.height", box.height)):
        if size < 2 * d_max:
            out.append(f"{name} = {size:g} m cannot hold particles of diameter {d_max:g} m "
                       f"(needs >= {2 * d_max:g} m: two diameters)")
    region = insertion_region(case)
    region_volume = math.prod(hi - lo for lo, hi in region)
    # all_in yes: a particle must fit whole inside the insertion region, on every axis
    axes = (f"box.thickness = {box.thickness:g} m", f"box.length = {box.length:g} m",
            f"box.height = {box.height:g} m with box.fill_height_fraction = {box.fill_height_fraction:g}")
    cramped = [axis for axis, (lo, hi) in zip(axes, region) if hi - lo < d_max]
    for axis in cramped:
        out.append(f"{axis} leaves no room to insert particles of diameter {d_max:g} m "
                   f"(the insertion region keeps {1.1 * parts.max_radius:g} m off the walls)")
    if not cramped and parts.count is not None:
        fraction = parts.count * mean_particle_volume(parts) / region_volume
        if fraction > MAX_PACKING_FRACTION:
            out.append(f"particles.count = {parts.count} needs a volume fraction {fraction:.2f} of the "
                       f"insertion region (allowed <= {MAX_PACKING_FRACTION}): enlarge the box or insert fewer")

    p = case.protocol
    shortest = box.length / p.min_plausible_velocity + case.excitation.cycles / case.excitation.frequency
    if p.record_length < shortest:
        out.append(f"protocol.record_length = {p.record_length:g} s is too short for the wave to cross "
                   f"box.length = {box.length:g} m at protocol.min_plausible_velocity = "
                   f"{p.min_plausible_velocity:g} m/s (needs >= {shortest:.3g} s)")
    if p.settled_speed is not None and p.settled_speed >= p.drop_speed:
        given = "protocol.insertion_speed" if p.insertion_speed is not None else "the insertion speed"
        out.append(f"protocol.settled_speed = {p.settled_speed:g} m/s must be below {given} "
                   f"{p.drop_speed:g} m/s (the fill would end at its first check, before the particles land)")
    if p.seating_stress is not None and p.plate_stress is not None and p.seating_stress >= p.plate_stress:
        out.append(f"protocol.seating_stress = {p.seating_stress:g} Pa must be below protocol.plate_stress = "
                   f"{p.plate_stress:g} Pa (seating is the start of the compression; a few % of it is typical)")
    out += transducer_problems(case)
    return out


def transducer_discs(case: Case) -> dict[str, Disc | None]:
    """The exciter's and the receiver's disc (None: the whole end wall)."""
    return {name: Disc(t.diameter, t.centre_height) if t.diameter is not None and t.centre_height is not None
            else None for name, t in (("excitation", case.excitation), ("receiver", case.receiver))}


def transducer_problems(case: Case) -> list[str]:
    out = []
    for name, t in (("excitation", case.excitation), ("receiver", case.receiver)):
        if t.diameter is None and t.centre_height is not None:
            out.append(f"{name}.centre_height = {t.centre_height:g} m needs {name}.diameter (a disc transducer); "
                       "without it the whole end wall is the transducer")
        elif t.diameter is not None and t.centre_height is None:
            out.append(f"{name}.diameter = {t.diameter:g} m needs {name}.centre_height, the disc's centre "
                       "in m above the floor")
        elif t.diameter is not None:
            d_min = 4 * case.particles.max_radius
            if t.diameter < d_min:
                out.append(f"{name}.diameter = {t.diameter:g} m is below two particle diameters ({d_min:g} m): "
                           "too few particles would touch it")
            for problem in disc_problems(case.box.thickness, case.box.height, Disc(t.diameter, t.centre_height)):
                out.append(f"{name}.diameter = {t.diameter:g} m at {name}.centre_height = {t.centre_height:g} m "
                           f"{problem}: the disc sits inside its end wall")
    return out


def insertion_region(case: Case) -> tuple[tuple[float, float], ...]:
    """(lo, hi) per axis of the insertion region: one radius (plus a margin) off every
    wall, up to ``fill_height_fraction`` of the wall height."""
    margin = 1.1 * case.particles.max_radius
    b = case.box
    return ((margin, b.thickness - margin), (margin, b.length - margin),
            (margin, b.fill_height_fraction * b.height))


def mean_particle_volume(parts: Particles) -> float:
    """Volume per particle for the mass-fraction mix (classes of equal density)."""
    # number fraction of class i is proportional to (mass fraction)/(volume)
    vols = [(4.0 / 3.0) * math.pi * r**3 for r, _ in parts.classes]
    numbers = [f / v for (_, f), v in zip(parts.classes, vols)]
    return sum(n * v for n, v in zip(numbers, vols)) / sum(numbers)


# --- loading, overrides, errors ---------------------------------------------------------


#: loc parts pydantic adds for union members and validators (never a field of ours)
_INTERNAL_LOC = re.compile(r"^(function-\w+|constrained-\w+|literal\[.*\]|(float|int|str|bool|none|list|dict|tuple)(\[.*\])?)$")


def _shown(value: Any) -> str:
    """A value as the user wrote it, never a Python repr of a numpy type."""
    if hasattr(value, "item") and not isinstance(value, (list, dict, str)):
        value = value.item()  # numpy scalars: np.float64(5.0) -> 5.0
    if isinstance(value, bool):
        return "true" if value else "false"  # as written in TOML
    return repr(value)


def format_validation_error(exc: ValidationError, source: str, what: str = "case") -> str:
    """One line per problem field: the dotted field, the value, what is allowed (a field
    that may be a number or a word, e.g. a time step, gets one line for both)."""
    lines = [f"{source}: invalid {what}"]
    by_loc: dict[str, list[str]] = {}
    shown_of: dict[str, str] = {}
    symbols = {"gt": ">", "ge": ">=", "lt": "<", "le": "<="}
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"] if not _INTERNAL_LOC.match(str(p)))
        value = err.get("input")
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = f"unknown key (not part of the {what} schema; check the spelling)"
        elif err["type"] in ("float_type", "int_type", "bool_type", "string_type") and isinstance(value, (str, bool)):
            kind = {"float_type": "a number", "int_type": "an integer", "bool_type": "true or false",
                    "string_type": "a quoted string"}[err["type"]]
            msg = f"must be {kind}, not {'a boolean' if isinstance(value, bool) else 'a string'}" + (
                " (write numbers without quotes)" if isinstance(value, str) and err["type"] != "string_type" else "")
        ctx = err.get("ctx") or {}
        bounds = " and ".join(f"{symbols[k]} {v}" for k, v in ctx.items() if k in symbols)
        if bounds and bounds not in msg:
            msg += f" (allowed: {bounds})"
        key = loc or f"({what})"
        by_loc.setdefault(key, [])
        if msg not in by_loc[key]:
            by_loc[key].append(msg)
        shown_of.setdefault(key, "" if isinstance(value, dict) else f" = {_shown(value)}")
    for key, msgs in by_loc.items():
        lines.append(f"  {key}{shown_of[key]}: " + "; or ".join(msgs))
    return "\n".join(lines)


def parse_override(text: str) -> tuple[list[str], Any]:
    """``soil.shear_modulus=1.4e9`` -> (["soil", "shear_modulus"], 1.4e9).

    The value is read as a TOML value (numbers, booleans, quoted strings, arrays); a bare
    word is taken as a string.

    >>> parse_override("contacts.rolling_model=epsd2")
    (['contacts', 'rolling_model'], 'epsd2')
    """
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected NAME=VALUE, e.g. soil.shear_modulus=1.4e9")
    key, raw = text.split("=", 1)
    path = key.strip().split(".")
    if not all(path):
        raise ConfigError(f"--set {text!r}: empty part in the dotted name {key!r}")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return path, value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """A deep copy of ``data`` with each ``--set NAME=VALUE`` applied."""
    out = json.loads(json.dumps(data))
    for text in overrides:
        path, value = parse_override(text)
        node = out
        for part in path[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"--set {text!r}: {part!r} is a value, not a section")
            node = child
        node[path[-1]] = value
    return out


def case_from_dict(data: dict[str, Any], source: str = "case") -> Case:
    try:
        return Case.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, source)) from None


def trim_dump(data: dict[str, Any]) -> dict[str, Any]:
    """A full dump of a case (``model_dump``: case.json's ``parameters``, every default
    filled in) as a case can be made from again (a copy). A dump holds both ways of
    giving the particles, the default ``radius`` beside a ``size_distribution`` and the
    default ``volume_fraction`` beside a ``count``, which a case refuses; the one not in
    use goes. Trim before applying ``--set`` overrides, so that an override of the one not
    in use is still refused."""
    data = copy.deepcopy(data)
    particles = data.get("particles")
    if isinstance(particles, dict):
        if particles.get("size_distribution") is not None:
            particles.pop("radius", None)
        if particles.get("count") is not None:
            particles.pop("volume_fraction", None)
    return data


#: a case or campaign file is a few kB; refuse anything far bigger (e.g. a device or a dump)
MAX_FILE_BYTES = 1_000_000


def read_toml(path: Path, what: str = "case file") -> dict[str, Any]:
    """Read a TOML file; every way it can be unreadable is a ConfigError naming the path."""
    path = Path(path)
    try:
        if not path.exists():
            raise ConfigError(f"{path}: no such {what}")
        if path.is_dir():
            raise ConfigError(f"{path}: is a directory, not a {what}")
        if not path.is_file():
            raise ConfigError(f"{path}: not a regular file (a device or a pipe?), not a {what}")
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ConfigError(f"{path}: {path.stat().st_size} bytes is too big for a {what} "
                              f"(limit {MAX_FILE_BYTES})")
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the {what}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a text (UTF-8) file: byte {exc.start} is {raw[exc.start]:#04x}; "
                          f"a {what} is TOML") from None
    if "\x00" in text:
        raise ConfigError(f"{path}: contains NUL bytes: not a TOML {what}")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {_toml_message(exc, text)}") from None


_TOML_AT = re.compile(r"\(at line (\d+), column (\d+)\)")


def _toml_message(exc: tomllib.TOMLDecodeError, text: str) -> str:
    """tomllib's message, naming the key when it is a duplicate ("Cannot overwrite a value")."""
    msg = str(exc)
    where = _TOML_AT.search(msg)
    if where and ("overwrite" in msg or "twice" in msg):
        lines = text.splitlines()
        number = int(where.group(1))
        line = lines[number - 1] if 0 < number <= len(lines) else ""
        table = next((ln.strip() for ln in reversed(lines[:number - 1]) if ln.strip().startswith("[")), "")
        key = line.split("=", 1)[0].strip() if "=" in line else line.strip()
        name = (table.strip("[] ") + "." if table and "=" in line else "") + key.strip("[] ")
        return f"duplicate key {name!r} (line {number}): each key may appear only once"
    return msg


def load_case(path: Path, overrides: list[str] | None = None) -> Case:
    """Read, override and validate a case file."""
    data = apply_overrides(read_toml(path), overrides or [])
    return case_from_dict(data, str(path))


def numeric_fields() -> dict[str, Any]:
    """{dotted name: annotation} of every number-valued leaf field of the case schema."""
    out: dict[str, Any] = {}

    def walk(model: type[BaseModel], prefix: str) -> None:
        for name, info in model.model_fields.items():
            ann = info.annotation
            if isinstance(ann, type) and issubclass(ann, BaseModel):
                walk(ann, f"{prefix}{name}.")
            elif any(t in (float, int) for t in _leaf_types(ann)):
                out[prefix + name] = ann

    walk(Case, "")
    return out


def _leaf_types(ann: Any) -> list[Any]:
    from typing import get_args, get_origin

    if get_origin(ann) is Annotated:
        return _leaf_types(get_args(ann)[0])
    args = get_args(ann)
    if args and get_origin(ann) is not Literal:
        return [t for a in args for t in _leaf_types(a)]
    return [ann]


#: sections whose numbers describe how asdem runs or writes, not the physics
NOT_FACTORS = ("execution.", "output.")


def factor_fields() -> list[str]:
    """Case fields a campaign can vary: real-valued physical quantities (not integers such
    as particles.seed or excitation.cycles, not execution or output settings)."""
    return [name for name, ann in numeric_fields().items()
            if float in _leaf_types(ann) and not name.startswith(NOT_FACTORS)]


#: Sections and protocol fields that decide the packing (fill, settle, compression, hold).
PACKING_SECTIONS = ("box", "particles", "soil", "steel", "pzt", "contacts")
PACKING_PROTOCOL = ("fill_time_step", "fill_duration", "settled_speed", "insertion_speed", "compression_ratio", "plate_stress",
                    "max_compression_ratio", "plate_speed", "seating_stress", "seating_speed", "hold_duration")
#: protocol options that may be off (None), each with the settings it alone uses
OPTIONAL_PROTOCOL = {"settled_speed": (), "insertion_speed": (), "seating_stress": ("seating_speed",)}


def _unused_protocol(protocol: dict[str, Any]) -> set[str]:
    """The options that are off and the settings only they use: left out of the case id
    and the packing key, so that the same physics keeps one id (and cases stored before an
    option existed keep theirs)."""
    return {key for name, uses in OPTIONAL_PROTOCOL.items() if protocol[name] is None for key in (name, *uses)}


#: transducer fields that are off (None) for a whole end wall: out of the case id, so that
#: cases stored before discs existed keep their ids
TRANSDUCER_FIELDS = ("diameter", "centre_height")


def _drop_whole_walls(data: dict[str, Any]) -> None:
    for section in ("excitation", "receiver"):
        for key in TRANSDUCER_FIELDS:
            if data[section].get(key, 0) is None:
                del data[section][key]


def packing_parameters(case: Case) -> dict[str, Any]:
    """What determines a compressed packing (the packing cache key hashes this)."""
    data = case.model_dump(mode="json")
    out = {k: data[k] for k in PACKING_SECTIONS}
    unused = _unused_protocol(data["protocol"])
    out["protocol"] = {k: data["protocol"][k] for k in PACKING_PROTOCOL if k not in unused}
    out["fill_time_step_used"] = fill_time_step(case)
    # a disc transducer's steel frame touches the soil where a whole wall was pzt
    discs = {name: list(disc) for name, disc in transducer_discs(case).items() if disc is not None}
    if discs:
        out["transducers"] = discs
    return out


def index_settings_json(case: Case) -> dict[str, Any]:
    """The case's ``[indices]`` settings as given (case.json's ``"indices"``); defaults are
    filled in by the indices module."""
    return case.indices.model_dump(mode="json", exclude_none=True)


def effective_index_settings(case: Case) -> dict[str, Any]:
    """Every index setting the case's records are read with, defaults filled in: what a
    result must be recomputed for when it changes (a default changes with asdem)."""
    return IndexSettings.filled(index_settings_json(case))


def canonical_parameters(case: Case) -> dict[str, Any]:
    """Every parameter with defaults filled in (JSON-ready); the case id hashes this."""
    data = case.model_dump(mode="json")
    # where to find templates and how to execute do not change the physics
    data.pop("templates", None)
    data.pop("execution", None)
    data.pop("name", None)
    for key in _unused_protocol(data["protocol"]):
        del data["protocol"][key]
    _drop_whole_walls(data)
    return data
