"""Case -> Deck: the deck environment and the deck context. Writes nothing and starts
nothing (it reads the templates); ``casedir`` writes a Deck to disk.

Template search path: the case's ``templates`` directory (if any), then
``$ASDEM_TEMPLATES`` (if set), then the packaged templates. Only validated numbers and
names from fixed sets reach a deck: the environment's ``finalize`` refuses any other
string, so a newline can never smuggle a LIGGGHTS command (``shell``) into a deck.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jinja2

from orchestrator import __version__, templating
from orchestrator import config as cfg
from orchestrator.casedir import (FILLED_RESTART, MESH_DIR, RECORD_COLUMNS, RECORD_FILES, RELAXED_RESTART,
                                   RESTART_FILE)
from orchestrator.config import Case
from orchestrator.deckcheck import check_decks
from orchestrator.errors import ConfigError
from orchestrator.geometry import bench_meshes
from orchestrator.templating import packaged_template_dir

#: The deck files of one case, in the order they run.
PACKING_DECK = "in.packing"
COMPRESS_DECK = "in.compress"
RELAX_DECK = "in.relax"
#: what a shared packing holds: the settled fill (each case compresses it with its own
#: soil) or the compressed packing (each case only re-assigns its soil and relaxes)
SHARE_LEVELS = ("fill", "compressed")
WAVE_DECKS = {"reference": "in.wave_reference", "excited": "in.wave_excited"}

_SAFE_WORD = re.compile(r"^[A-Za-z0-9_.\-/]+$")


def template_search_path(user_dir: str | Path | None = None) -> list[Path]:
    dirs = []
    if user_dir:
        dirs.append(Path(user_dir).expanduser())
    env_dir = os.environ.get("ASDEM_TEMPLATES")  # read at call time, not import time
    if env_dir:
        dirs.append(Path(env_dir).expanduser())
    dirs.append(packaged_template_dir())
    return dirs


def _deck_value(value: Any) -> Any:
    """Every ``{{ }}`` in a deck goes through here."""
    if isinstance(value, jinja2.Undefined):
        # finalize sees StrictUndefined before it is printed: raise its own error, which
        # names the missing variable, instead of a vague refusal
        value._fail_with_undefined_error()
    if isinstance(value, bool):
        raise ConfigError(f"template bug: boolean {value!r} printed into a deck")
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ConfigError(f"non-finite number {value!r} would reach the deck")
        return format(value, ".15g")
    if isinstance(value, str) and _SAFE_WORD.match(value):
        return value
    raise ConfigError(f"refusing to write {value!r} into a deck: only numbers and plain names are allowed")


def environment(user_dir: str | Path | None = None) -> jinja2.Environment:
    """The deck environment (sandboxed, see ``templating``): every printed value goes
    through :func:`_deck_value`."""
    for d in template_search_path(user_dir)[:-1]:
        if not d.is_dir():
            raise ConfigError(f"templates = {str(d)!r}: no such template directory")
    return templating.environment(template_search_path(user_dir), finalize=_deck_value)


# --- the case's derived numbers --------------------------------------------------------


def _is_prime(k: int) -> bool:
    """Miller-Rabin with bases 2, 3, 5, 7: exact below 3,215,031,751 (all LIGGGHTS seeds)."""
    if k < 2:
        return False
    for p in (2, 3, 5, 7):
        if k % p == 0:
            return k == p
    d, r = k - 1, 0
    while d % 2 == 0:
        d, r = d // 2, r + 1
    for a in (2, 3, 5, 7):
        x = pow(a, d, k)
        if x in (1, k - 1):
            continue
        for _ in range(r - 1):
            x = x * x % k
            if x == k - 1:
                break
        else:
            return False
    return True


def _next_prime(n: int) -> int:
    while not _is_prime(n):
        n += 1
    return n


#: LIGGGHTS reads seeds as 32-bit ints; user seeds up to this one map to 1e6 * (seed + 1)
_SEED_SPACING = 1_000_000
_LOW_SEEDS = (2**31 - 1) // _SEED_SPACING - 1  # 2146
#: larger seeds use the free room between those blocks, 1000 numbers each
_SEED_SLOT = 1_000


def liggghts_seeds(seed: int, count: int) -> list[int]:
    """LIGGGHTS wants distinct primes > 10000 (and below 2**31) as seeds; derive ``count``
    (at most 2 + cfg.MAX_SIZE_CLASSES) of them from one user seed (0..cfg.MAX_SEED),
    deterministically, different user seeds never sharing one.

    Seeds up to 2146 start the prime search at 1e6 * (seed + 1); larger ones start in a
    slot of 1000 numbers between those blocks (the primes of one start are < 1000 apart).

    >>> liggghts_seeds(1, 3)
    [2000003, 2000029, 2000039]
    >>> max(liggghts_seeds(2_000_000, 12)) < 2**31
    True
    """
    if not 0 <= seed <= cfg.MAX_SEED:
        raise ConfigError(f"particles.seed = {seed}: allowed 0 to {cfg.MAX_SEED}")
    if seed <= _LOW_SEEDS:
        n = _SEED_SPACING * (seed + 1)
    else:
        block, slot = divmod(seed - _LOW_SEEDS - 1, _SEED_SPACING // _SEED_SLOT - 1)
        n = _SEED_SPACING * (block + 1) + _SEED_SLOT * (slot + 1)
    out = []
    for _ in range(count):
        n = _next_prime(n + 1)
        out.append(n)
    return out


def _pair_matrix(case: Case, attr: str) -> list[float]:
    """3x3 per-type-pair matrix, types 1 soil, 2 steel, 3 pzt. Mesh-mesh pairs never
    touch; they get the soil-steel value."""
    soil = getattr(case.soil, attr)
    ss = getattr(case.contacts.soil_steel, attr)
    sp = getattr(case.contacts.soil_pzt, attr)
    return [soil, ss, sp,
            ss, ss, ss,
            sp, ss, ss]


def wave_meta(case: Case) -> dict[str, Any]:
    """What the signal stage needs to read a record (written to case.json as ``wave``)."""
    return {
        "dt": cfg.wave_time_step(case),
        "sample_interval": case.receiver.sampling_interval,
        "baseline": case.protocol.baseline,
        "record_length": case.protocol.record_length,
        "path_length": case.box.length,
        "frequency": case.excitation.frequency,
        "amplitude": case.excitation.amplitude,
        "cycles": case.excitation.cycles,
        "shape": case.excitation.shape,
    }


def plate_check_steps(speed: float, dt_fill: float) -> int:
    """Steps between two checks of the plate force: ``PLATE_CHECK_TRAVEL`` of travel at
    ``speed``, at least ``MIN_PLATE_CHECK_STEPS``."""
    return max(cfg.MIN_PLATE_CHECK_STEPS, round(cfg.PLATE_CHECK_TRAVEL / (speed * dt_fill)))


def deck_context(case: Case) -> dict[str, Any]:
    """All numbers and names the templates use (SI units)."""
    b, parts, p, exc = case.box, case.particles, case.protocol, case.excitation
    dt_fill, dt_wave = cfg.fill_time_step(case), cfg.wave_time_step(case)
    margin = parts.max_radius
    region = cfg.insertion_region(case)
    seeds = liggghts_seeds(parts.seed, 2 + len(parts.classes))
    period = 1.0 / exc.frequency
    n_exc = cfg.whole_steps(exc.cycles * period, dt_wave)
    n_record = round(p.record_length / dt_wave)
    # steps between two checks of the plate force (and its averaging window): as many as
    # make the same plate travel at any speed and fill step, so that the stop overshoots
    # alike (at 1 m/s with 100 steps the stress after the stroke scattered 1.76x more over
    # seeds; at a 5x finer step with 50 it came out 5.4 % lower: docs/noise.md)
    nchunk = plate_check_steps(p.plate_speed, dt_fill)
    fill_steps = max(1, round(p.fill_duration / dt_fill))
    check_steps = min(fill_steps, max(1, round(cfg.SETTLE_CHECK_INTERVAL / dt_fill)))
    vtk_every = max(1, round(case.output.vtk_interval / dt_fill))
    return {
        "asdem_version": __version__,
        "hard_particles": cfg.needs_hard_particles(case),
        "domain": {"xlo": -margin, "xhi": b.thickness + margin, "ylo": -margin, "yhi": b.length + margin,
                   "zlo": -margin, "zhi": b.height + margin},
        "box": {"thickness": b.thickness, "length": b.length, "height": b.height},
        "area_plate": b.thickness * b.length,
        "neighbor_skin": 0.2 * parts.min_radius,
        "materials": {
            "youngs": [case.soil.youngs_modulus, case.steel.youngs_modulus, case.pzt.youngs_modulus],
            "poisson": [case.soil.poisson_ratio, case.steel.poisson_ratio, case.pzt.poisson_ratio],
            "restitution": _pair_matrix(case, "restitution"),
            "friction": _pair_matrix(case, "friction"),
            "rolling_friction": _pair_matrix(case, "rolling_friction"),
        },
        "rolling_model": case.contacts.rolling_model,
        "mesh_dir": MESH_DIR,
        "restart_file": RESTART_FILE,
        "fill": {
            "dt": dt_fill,
            "region": [v for lohi in region for v in lohi],
            "seed_insert": seeds[0],
            "seed_distribution": seeds[1],
            "templates": [{"id": f"pts{i + 1}", "seed": seeds[2 + i], "radius": r, "fraction": f}
                          for i, (r, f) in enumerate(parts.classes)],
            "density": case.soil.density,
            "volume_fraction": parts.volume_fraction if parts.count is None else None,
            "count": parts.count,
            "steps": fill_steps,
            # settled-soil end: checks of check_steps each, as many as fill_duration holds
            "insertion_speed": p.drop_speed,
            "settled_speed": p.settled_speed,
            "check_steps": check_steps,
            "checks": math.ceil(fill_steps / check_steps),
            "max_radius": parts.max_radius,
        },
        "relax": {"dt": dt_fill, "steps": max(1, round(p.relax_duration / dt_fill)), "density": case.soil.density},
        "compress": {
            "ratio": p.compression_ratio,
            # stress control: the plate force to reach (N) and the travel limit
            "target_force": None if p.plate_stress is None else p.plate_stress * b.thickness * b.length,
            "max_ratio": p.max_compression_ratio,
            "speed": p.plate_speed,
            # seating: the plate force up to which the plate moves at the seating speed
            "seating_force": None if p.seating_stress is None else p.seating_stress * b.thickness * b.length,
            "seating_speed": p.seating_speed,
            "gap": 0.2 * parts.max_radius,
            "nchunk": nchunk,
            # enough approach chunks for the plate to travel the whole wall height
            "max_chunks": math.ceil(b.height / (p.approach_speed * dt_fill * nchunk)) + 1,
            "hold_steps": max(1, round(p.hold_duration / dt_fill)),
        },
        "wave": {
            "dt": dt_wave,
            "sample_steps": cfg.whole_steps(case.receiver.sampling_interval, dt_wave),
            "baseline_steps": cfg.whole_steps(p.baseline, dt_wave),
            "excite_steps": n_exc,
            "free_steps": max(1, n_record - n_exc),
            "frequency": exc.frequency,
            "period": period,
            "omega": 2.0 * math.pi * exc.frequency,
            "envelope_rate": math.pi / (exc.cycles * period),
            "shape": exc.shape,
            "columns": list(RECORD_COLUMNS),
        },
        "vtk": {"enabled": case.output.vtk, "fill_every": vtk_every,
                "wave_every": max(1, round(case.output.vtk_wave_interval / dt_wave))},
    }


# --- the product: texts ----------------------------------------------------------------


@dataclass(frozen=True)
class Deck:
    """Everything a case directory holds before LIGGGHTS runs: file name -> text."""

    case_id: str
    files: dict[str, str]
    case_json: dict[str, Any] = field(default_factory=dict)
    #: what LIGGGHTS will do with these files (see :func:`run_key`); checked on resume
    run_key: str = ""

    @property
    def stages(self) -> list[str]:
        """Deck files in run order."""
        return list(self.case_json["stages"])


def case_id(case: Case, packing_key: str | None = None) -> str:
    """Hash of the canonical parameters (sorted JSON): same physics, same id. A case that
    starts from a shared packing is a different case from one that makes its own. The
    ``[indices]`` settings are left out: they only read the records, so a campaign whose
    picker changes re-evaluates its finished runs instead of rerunning LIGGGHTS."""
    params = cfg.canonical_parameters(case)
    params.pop("indices", None)
    if packing_key is not None:
        params = {**params, "shared_packing": packing_key}
    blob = json.dumps(params, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def run_key(files: dict[str, str], ranks: int, build: str | None, packing_key: str | None = None) -> str:
    """Hash of everything that decides a run's numbers beyond the parameters: the rendered
    decks and meshes (a user-edited template, or an asdem upgrade that changes one, gives
    another key), the MPI rank count (it changes how LIGGGHTS inserts and sums), the
    LIGGGHTS build (its version line) and the shared packing it starts from. The asdem
    version stamped in the deck headers is left out, so an upgrade that changes no deck
    keeps its results; index settings are not in the decks (they only re-read records).

    >>> from orchestrator import __version__ as v
    >>> a = run_key({"in.x": f"# asdem {v}: run 1"}, 1, "LIGGGHTS (Version 3.8.0)")
    >>> a == run_key({"in.x": "# asdem: run 1"}, 1, "LIGGGHTS (Version 3.8.0)")
    True
    >>> a == run_key({"in.x": f"# asdem {v}: run 2"}, 1, "LIGGGHTS (Version 3.8.0)")
    False
    >>> a == run_key({"in.x": f"# asdem {v}: run 1"}, 2, "LIGGGHTS (Version 3.8.0)")
    False
    >>> a == run_key({"in.x": f"# asdem {v}: run 1"}, 1, "LIGGGHTS (Version 3.7.0)")
    False
    """
    stamp = f"asdem {__version__}"
    texts = {name: text.replace(stamp, "asdem") for name, text in sorted(files.items())}
    blob = json.dumps({"files": texts, "ranks": int(ranks), "liggghts": build, "shared_packing": packing_key},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _render(env: jinja2.Environment, name: str, ctx: dict[str, Any], user_dir: str | None, **extra: Any) -> str:
    return templating.render_template(env, name, {**ctx, **extra}, "deck template")


def _meshes(case: Case) -> dict[str, str]:
    discs = cfg.transducer_discs(case)
    return {f"{MESH_DIR}/{name}": text
            for name, text in bench_meshes(case.box.thickness, case.box.length, case.box.height,
                                           discs["excitation"], discs["receiver"]).items()}


def render_packing(case: Case, level: str = "fill", allow_shell: bool = False, *, ranks: int | None = None,
                   build: str | None = None) -> Deck:
    """A packing to be shared by every case with the same geometry, particles, seed and
    fill protocol: the settled fill (``level = "fill"``) or the compressed packing
    (``"compressed"``). Its id (the cache key) is its :func:`run_key`: the deck and mesh
    texts, the rank count (default ``execution.np``) and the LIGGGHTS build, so any change
    to what makes it, templates included, makes a new one."""
    if level not in SHARE_LEVELS:
        raise ConfigError(f"shared packing level {level!r}: choose one of {SHARE_LEVELS}")
    env = environment(case.templates)
    restart = FILLED_RESTART if level == "fill" else RESTART_FILE
    ctx = {**deck_context(case), "restart_file": restart}
    files = {PACKING_DECK: _render(env, "packing.liggghts.j2", ctx, case.templates, fill_only=level == "fill"),
             **_meshes(case)}
    check_decks(files, allow_shell, case.templates)
    ranks = case.execution.np if ranks is None else ranks
    key = run_key(files, ranks, build)
    case_json = {"case_id": key, "run_key": key, "identity": {"ranks": ranks, "liggghts": build}, "kind": "packing", "level": level, "name": f"packing-{case.name}",
                 "asdem_version": __version__, "parameters": cfg.packing_parameters(case),
                 "execution": case.execution.model_dump(mode="json"), "stages": [PACKING_DECK], "restart": restart}
    return Deck(case_id=key, files=files, case_json=case_json, run_key=key)


def render_case(case: Case, packing_key: str | None = None, level: str = "fill", allow_shell: bool = False, *,
                ranks: int | None = None, build: str | None = None) -> Deck:
    """Render every deck and mesh of a case: returns texts, writes nothing.

    The case id hashes the parameters (the physics point); the run key (:func:`run_key`)
    adds the decks and meshes as rendered, ``ranks`` (default ``execution.np``) and the
    LIGGGHTS ``build`` (its version line): a stored result is reused only when both match.

    Without ``packing_key`` the case makes its own packing (``in.packing``). With it, the
    case starts from that shared packing's restart (put in the case directory before it
    runs): from a shared fill (``level = "fill"``, ``filled.restart``), ``in.compress``
    gives the particles this case's soil and compresses and holds with it; from a shared
    compressed packing (``"compressed"``, ``packing.restart``), ``in.relax`` re-assigns the
    soil and relaxes at the held plate. Then both wave runs.
    """
    env = environment(case.templates)
    ctx = deck_context(case)
    files: dict[str, str] = {}
    if packing_key is None:
        first, wave_restart = PACKING_DECK, RESTART_FILE
        files[PACKING_DECK] = _render(env, "packing.liggghts.j2", ctx, case.templates, fill_only=False)
    elif level == "fill":
        first, wave_restart = COMPRESS_DECK, RESTART_FILE
        files[COMPRESS_DECK] = _render(env, "compress.liggghts.j2", ctx, case.templates, fill_restart=FILLED_RESTART)
    elif level == "compressed":
        first, wave_restart = RELAX_DECK, RELAXED_RESTART
        files[RELAX_DECK] = _render(env, "relax.liggghts.j2", ctx, case.templates, restart_file_out=RELAXED_RESTART)
    else:
        raise ConfigError(f"shared packing level {level!r}: choose one of {SHARE_LEVELS}")
    for run, deck in WAVE_DECKS.items():
        amp = case.excitation.amplitude if run == "excited" else 0.0
        files[deck] = _render(env, "wave.liggghts.j2", {**ctx, "restart_file": wave_restart}, case.templates,
                              run=run, amplitude=amp, record_file=RECORD_FILES[run])
    files.update(_meshes(case))
    check_decks(files, allow_shell, case.templates)
    cid = case_id(case, packing_key)
    ranks = case.execution.np if ranks is None else ranks
    key = run_key(files, ranks, build, packing_key)
    p = case.protocol
    case_json = {
        "case_id": cid,
        "run_key": key,
        "identity": {"ranks": ranks, "liggghts": build},
        "name": case.name,
        "asdem_version": __version__,
        "parameters": cfg.canonical_parameters(case),
        "derived": {
            "youngs_modulus": {"soil": case.soil.youngs_modulus, "steel": case.steel.youngs_modulus,
                               "pzt": case.pzt.youngs_modulus},
            "rayleigh_time_step": cfg.critical_time_step(case),
            "fill_time_step": cfg.fill_time_step(case),
            "wave_time_step": cfg.wave_time_step(case),
            "hard_particles": cfg.needs_hard_particles(case),
        },
        "wave": wave_meta(case),
        "indices": cfg.index_settings_json(case),
        "execution": case.execution.model_dump(mode="json"),
        "stages": [first, *WAVE_DECKS.values()],
        "records": dict(RECORD_FILES),
        "shared_packing": packing_key,
        "shared_packing_level": level if packing_key else None,
        "early_stop": {"margin": p.early_stop_margin} if p.early_stop else None,
    }
    return Deck(case_id=cid, files=files, case_json=case_json, run_key=key)
