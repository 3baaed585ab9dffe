"""Derived-size checks: step counts, particle count, memory and expected core-hours of a case.

Each field of a case has a plausible range of its own (config.py), but fields combine: a
long fill at a tiny step, or a big box of small particles, gives a deck that would run for
years. These checks run when a case validates (so before any deck is written), name the
fields that cause the size, and have an explicit override for big runs that are meant:
``execution.allow_large = true`` in the case file, or ``--allow-large`` on the command line.
Hard ceilings that LIGGGHTS itself cannot exceed (32-bit step and atom counts) hold even then.

Pure: numbers in, messages out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from orchestrator.config import Case

#: LIGGGHTS (LAMMPS 2013) reads ``run N`` and atom ids as 32-bit ints.
INT32_MAX = 2**31 - 1
#: Above these a case needs ``execution.allow_large = true`` (or --allow-large).
MAX_RUN_STEPS = 20_000_000
MAX_PARTICLES = 2_000_000
MAX_CORE_HOURS = 200.0
MAX_VTK_FRAMES = 5_000
#: Rough cost model, from the smoke case (2,200 particles, ~60,000 steps, ~20 s on one
#: core): about 150 ns per particle-step on one core.
SECONDS_PER_PARTICLE_STEP = 150e-9
#: Rough LIGGGHTS memory per particle (atom arrays, neighbour lists, contact history).
BYTES_PER_PARTICLE = 2_000
OVERRIDE = "set execution.allow_large = true (or pass --allow-large) if this run is meant"


@dataclass(frozen=True)
class Sizes:
    """What a case would cost: each run command's steps (with the fields that set it),
    the particles, memory and core-hours."""

    runs: list[tuple[str, int]]
    particles: int
    particles_cause: str
    vtk_frames: list[tuple[str, int]]
    #: steps of the whole case (fill, compression, hold, both wave runs)
    total_steps: int
    core_hours: float

    @property
    def memory_gb(self) -> float:
        return self.particles * BYTES_PER_PARTICLE / 1e9


def _steps(duration: float, dt: float) -> int:
    return max(1, round(duration / dt))


def sizes(case: "Case") -> Sizes:
    """The sizes of a case that passed the per-field and physics checks (pure). The
    derived quantities it needs (time steps, insertion region, particle volume) are the
    case's own methods, so this module needs nothing from config at run time."""
    p, parts = case.protocol, case.particles
    dt_fill, dt_wave = case.fill_dt, case.wave_dt
    fill_dt_name = f"fill time step {dt_fill:g} s (protocol.fill_time_step)"
    wave_dt_name = f"wave time step {dt_wave:g} s (protocol.wave_time_step)"
    # the plate approach loop may, at worst, travel the whole wall height (render.py); the
    # approach and a seating run at the approach speed, the rest at the plate speed: the
    # slower of the two bounds both
    slowest = min(p.plate_speed, p.approach_speed)
    approach = math.ceil(case.box.height / (slowest * dt_fill))
    # stress control may travel up to max_compression_ratio
    ratio = p.compression_ratio if p.plate_stress is None else p.max_compression_ratio
    compress = _steps(ratio * case.box.height / slowest, dt_fill)
    runs = [
        (f"protocol.fill_duration = {p.fill_duration:g} s at the {fill_dt_name}", _steps(p.fill_duration, dt_fill)),
        (f"box.height = {case.box.height:g} m at protocol.plate_speed = {p.plate_speed:g} m/s "
         f"and the {fill_dt_name} (the plate approach)", approach),
        (f"protocol.hold_duration = {p.hold_duration:g} s at the {fill_dt_name}", _steps(p.hold_duration, dt_fill)),
        (f"protocol.relax_duration = {p.relax_duration:g} s at the {fill_dt_name}", _steps(p.relax_duration, dt_fill)),
        (f"protocol.record_length = {p.record_length:g} s at the {wave_dt_name}", _steps(p.record_length, dt_wave)),
        (f"protocol.baseline = {p.baseline:g} s at the {wave_dt_name}", _steps(p.baseline, dt_wave)),
    ]
    if parts.count is not None:
        particles, cause = parts.count, f"particles.count = {parts.count}"
    else:
        volume = math.prod(max(0.0, hi - lo) for lo, hi in case.insertion_region)
        particles = math.ceil(parts.volume_fraction * volume / case.mean_particle_volume)
        cause = (f"particles.volume_fraction = {parts.volume_fraction:g} of the box "
                 f"({case.box.thickness:g} x {case.box.length:g} x {case.box.height:g} m) "
                 f"with particles of radius {parts.min_radius:g} m")
    frames = []
    if case.output.vtk:
        fill_steps = runs[0][1]
        frames.append((f"output.vtk_interval = {case.output.vtk_interval:g} s over protocol.fill_duration",
                       fill_steps // max(1, round(case.output.vtk_interval / dt_fill))))
        frames.append((f"output.vtk_wave_interval = {case.output.vtk_wave_interval:g} s over protocol.record_length",
                       runs[4][1] // max(1, round(case.output.vtk_wave_interval / dt_wave))))
    # fill, compression, hold, then two wave runs (reference and excited)
    steps = runs[0][1] + compress + runs[2][1] + 2 * (runs[4][1] + runs[5][1])
    core_hours = particles * steps * SECONDS_PER_PARTICLE_STEP / 3600.0
    return Sizes(runs, particles, cause, frames, steps, core_hours)


def size_problems(case: "Case") -> list[str]:
    """Messages for every size above its limit; the hard ceilings hold even with
    ``execution.allow_large``."""
    s = sizes(case)
    allow = case.execution.allow_large
    out = []
    for cause, steps in s.runs:
        if steps > INT32_MAX:
            out.append(f"{cause} gives a run of {steps:.3g} steps: LIGGGHTS cannot run more than {INT32_MAX} "
                       "in one go")
        elif steps > MAX_RUN_STEPS and not allow:
            out.append(f"{cause} gives a run of {steps:.3g} steps (limit {MAX_RUN_STEPS:.3g}); {OVERRIDE}")
    if s.particles > INT32_MAX:
        out.append(f"{s.particles_cause} gives {s.particles:.3g} particles: LIGGGHTS cannot hold more than {INT32_MAX}")
    elif s.particles > MAX_PARTICLES and not allow:
        out.append(f"{s.particles_cause} gives about {s.particles:.3g} particles, ~{s.memory_gb:.3g} GB of memory "
                   f"(limit {MAX_PARTICLES:.3g} particles); {OVERRIDE}")
    for cause, frames in s.vtk_frames:
        if frames > MAX_VTK_FRAMES and not allow:
            out.append(f"{cause} writes {frames} VTK frames per run (limit {MAX_VTK_FRAMES}); {OVERRIDE}")
    if not out and s.core_hours > MAX_CORE_HOURS and not allow:
        out.append(f"the case would take about {s.core_hours:.3g} core-hours ({s.particles_cause}; "
                   f"{s.total_steps:.3g} steps in all; limit {MAX_CORE_HOURS:g}); {OVERRIDE}")
    return out
