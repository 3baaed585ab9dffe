"""Campaign files and the pure planning of their cases.

A campaign names a base case file, the factors (any numeric case-file field by its dotted
name, with low/high levels in natural units), the screening and response-surface designs,
the responses with their measured targets, the executor, and replicates (each design point
runs over N packing seeds; they enter the analysis as real replicates).

``load_campaign`` reads the campaign and base case files; the planning after it writes
nothing and starts nothing: ``design_cases`` turns a design into validated ``Case``
objects with their ids and run keys (rendering their decks in memory, which reads the
templates); the pipeline in ``calibrate.py`` runs them.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from orchestrator import config as cfg
from orchestrator.design import Design, Factor
from orchestrator.errors import ConfigError
from orchestrator.render import render_case, render_packing

#: Seed offset between repeats of one design point (centre points), see design_cases.
SEED_OFFSET_PER_REPEAT = 1000

#: Verification seeds start above this (design seeds are the replicate seeds + 1000 k).
VERIFY_SEED_BASE = 100_000

#: The campaign's noise stage runs the base case from this seed + 1 up.
NOISE_SEED_BASE = 300_000

#: Index names a campaign can use as responses (keys of the indices JSON).
RESPONSES = ("velocity", "dominant_frequency", "arrival_time", "whole_record_frequency")


class _Section(BaseModel):
    # strict like case files: a quoted number or a boolean is never read as a number
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


Finite = cfg.Real()
#: seeds of the design randomisation and the optimiser's starts (numpy takes 32 bits)
DesignSeed = cfg.Count(0, 2**32 - 1)


class FactorSpec(_Section):
    #: dotted case-file field, e.g. "soil.shear_modulus"
    name: Annotated[str, Field(pattern=r"^[a-z_]+(\.[a-z_]+)+$")]
    low: Finite
    high: Finite
    #: how figures and tables name it, e.g. "X2 shear modulus"
    label: str | None = None
    unit: str = ""

    @field_validator("name")
    @classmethod
    def _a_factor_field(cls, v: str) -> str:
        allowed = cfg.factor_fields()
        if v not in allowed:
            why = ("not a field of the case schema" if v not in cfg.numeric_fields() else
                   "not a continuous physical quantity (integers, execution and output settings cannot be factors)")
            raise ValueError(f"{v!r} is {why}; a factor is a real-valued field of [box], [particles], [soil], "
                             "[steel], [pzt], [contacts], [protocol], [excitation] or [receiver]")
        return v

    @model_validator(mode="after")
    def _ordered(self) -> "FactorSpec":
        if not self.low < self.high:
            raise ValueError(f"factor {self.name}: low = {self.low} must be below high = {self.high}")
        return self

    @property
    def factor(self) -> Factor:
        return Factor(self.name, self.low, self.high)

    @property
    def mid(self) -> float:
        return 0.5 * (self.low + self.high)


class Screening(_Section):
    design: Literal["pb", "factorial"] = "pb"
    randomize: bool = True
    seed: DesignSeed = 1
    #: a factor goes on if significant for "any" response, or only if for "all"
    keep: Literal["any", "all"] = "any"


class Surface(_Section):
    design: Literal["bbd", "ccd"] = "bbd"
    center: Annotated[int, Field(ge=1, le=20)] = 5
    model: Literal["linear", "interaction", "quadratic"] = "quadratic"
    #: true = backward elimination at alpha; or a mode: "backward", "oneshot" (every term
    #: insignificant in the full model at once), "forward" (docs/doe.md); false = full model
    reduce: bool | Literal["backward", "oneshot", "forward"] = True
    #: significance level of the reduction (Design-Expert's backward default is 0.10);
    #: default: the campaign's alpha
    alpha_out: Annotated[float, Field(gt=0, lt=1)] | None = None
    #: keep a term while a higher-order term containing it remains
    hierarchical: bool = False
    #: a Box-Behnken design needs 3 factors: fewer significant ones are topped up with the
    #: next by contribution (printed and recorded)
    min_factors: Annotated[int, Field(ge=2, le=7)] = 3
    max_factors: Annotated[int, Field(ge=2, le=7)] = 3
    randomize: bool = True
    seed: DesignSeed = 2


class SteepestAscent(_Section):
    enabled: bool = False
    step: cfg.Real(gt=0, le=10) = 0.5
    steps: Annotated[int, Field(ge=1, le=20)] = 4


class Optimize(_Section):
    #: natural ranges wider than the design, e.g. {"soil.restitution" = [0.3, 0.8]}
    widen: dict[str, Annotated[list[Finite], Field(min_length=2, max_length=2)]] = {}
    n_starts: Annotated[int, Field(ge=1, le=500)] = 40
    seed: DesignSeed = 1

    @field_validator("widen")
    @classmethod
    def _ordered_ranges(cls, v: dict[str, list[float]]) -> dict[str, list[float]]:
        for name, (lo, hi) in v.items():
            if not lo < hi:
                raise ValueError(f"{name}: [{lo}, {hi}] must be [low, high] with low < high")
        return v
    alternatives: Annotated[int, Field(ge=0, le=20)] = 4


class Verify(_Section):
    """Verification of each optimum: ``runs`` fresh packing seeds (never used by a design),
    a verdict per response fixed before they run: pass when the mean of the runs is within
    ``tolerance_pct`` of the measured target."""

    runs: cfg.Count(1, 50) = 3
    #: the fresh seeds (default VERIFY_SEED_BASE + 1 .. + runs)
    seeds: list[cfg.Count(0, cfg.MAX_SEED)] | None = None
    #: % of the measured target, one number for every response or one per response
    tolerance_pct: cfg.Real(gt=0, le=100) | dict[str, cfg.Real(gt=0, le=100)] = 5.0
    #: "own": every verification run fills and compresses its own packing with the
    #: optimum's soil, whatever the design shared, so the verdict does not rest on shared
    #: fills (at the demo design's far corner they moved the first-wave frequency -2.2 %
    #: over 16 seeds: bench/sharing.py); "shared": as the design (``reuse_packings``)
    packings: Literal["own", "shared"] = "own"

    def tolerance(self, response: str) -> float:
        t = self.tolerance_pct
        return float(t) if not isinstance(t, dict) else float(t.get(response, 5.0))


class Target(_Section):
    """A measured target with its uncertainty: ``{ value = 507, sd = 10 }``."""

    value: cfg.Real(gt=0, le=1e9)
    #: the measurement's standard deviation (response units); widens the parameter bands
    sd: cfg.Real(ge=0, le=1e9) = 0.0


class NoiseStage(_Section):
    """A first stage at the base case: its indices over ``seeds`` fresh packing seeds
    (``asdem noise`` inside the campaign), reported with the design; 0 = none."""

    seeds: cfg.Count(0, 200) = 0
    first_seed: cfg.Count(0, cfg.MAX_SEED) = NOISE_SEED_BASE + 1

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.first_seed, self.first_seed + self.seeds))


class Refine(_Section):
    """Refinement rounds: when a verdict of the all-targets optimum fails, a local design
    on narrowed ranges around it (``half_width`` of the current coded range, in the same
    shared seeds), a surface refitted to the points inside those ranges, a new optimum
    there and its verification on fresh seeds; at most ``max_rounds`` times."""

    max_rounds: Annotated[int, Field(ge=0, le=10)] = 2
    #: half width of the local ranges, in coded units of the current surface's ranges
    half_width: cfg.Real(gt=0, le=1) = 0.5
    design: Literal["bbd", "ccd", "factorial"] = "bbd"
    center: Annotated[int, Field(ge=1, le=20)] = 2


class Executor(_Section):
    kind: Literal["local", "slurm"] = "local"
    #: concurrent cases; default = cores / ranks_per_case
    jobs: Annotated[int, Field(ge=1, le=1024)] | None = None
    ranks_per_case: Annotated[int, Field(ge=1, le=1024)] = 1
    timeout: cfg.Real(ge=1, le=2.6e6) = 1800.0
    #: extra attempts of a failed case within one run
    retries: Annotated[int, Field(ge=0, le=10)] = 0
    #: Slurm settings (see docs/slurm.md), used when kind = "slurm"
    slurm: dict[str, Any] = {}


class Campaign(_Section):
    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.\-]{1,64}$")] = "campaign"
    base_case: str
    #: share packings: each distinct one (geometry, particles, seed, fill protocol) is made
    #: once with the base case's soil. "fill": the settled fill is shared and every case
    #: compresses it with its own soil; "compressed": the compressed packing is shared and
    #: every case only re-assigns its soil and relaxes (faster, but see docs/campaign.md:
    #: friction changes the compressed state); "none" (or false): every case packs its own.
    #: true means "fill". Default "none": measured on the demo screening (bench/protocol.py),
    #: sharing moved the indices as far as another packing seed does (6-12 % on average)
    #: and changed the screening's kept factors, for 14 % less time ("fill").
    reuse_packings: Literal["fill", "compressed", "none"] = "none"
    #: soil fields a shared packing is made with, taken from each case (so cases that
    #: differ in them get their own packing); the other soil fields come from the base
    #: case and are re-assigned per case. Friction, rolling friction and restitution
    #: decide how the soil settles: measured, sharing across them moves the indices
    #: (docs/campaign.md).
    packing_soil: list[Literal["shear_modulus", "poisson_ratio", "density", "restitution", "friction",
                               "rolling_friction"]] = ["friction", "rolling_friction", "restitution"]

    @field_validator("reuse_packings", mode="before")
    @classmethod
    def _bool_levels(cls, v: Any) -> Any:
        return {True: "fill", False: "none"}.get(v, v) if isinstance(v, bool) else v
    factors: list[FactorSpec]
    #: measured targets, e.g. {velocity = 507, dominant_frequency = 18000}; a target may
    #: carry its measurement SD: {velocity = { value = 507, sd = 10 }} (read into
    #: ``responses`` = the values and ``response_sd``)
    responses: dict[str, cfg.Real(gt=0, le=1e9)]
    #: the measured targets' standard deviations (0 when not given)
    response_sd: dict[str, cfg.Real(ge=0, le=1e9)] = {}
    alpha: Annotated[float, Field(gt=0, lt=1)] = 0.05
    replicates: Annotated[int, Field(ge=1, le=50)] = 1
    #: packing seeds of the replicates (default 1..replicates)
    #: design seeds stay below VERIFY_SEED_BASE (+ 1000 per repeat of a point)
    seeds: list[cfg.Count(0, 79_999)] | None = None
    screening: Screening = Screening()
    steepest_ascent: SteepestAscent = SteepestAscent()
    surface: Surface = Surface()
    optimize: Optimize = Optimize()
    verify: Verify = Verify()
    refine: Refine = Refine()
    noise: NoiseStage = NoiseStage()
    executor: Executor = Executor()

    @model_validator(mode="before")
    @classmethod
    def _targets_with_sd(cls, data: Any) -> Any:
        """``responses.X = { value, sd }`` -> ``responses.X = value``, ``response_sd.X = sd``
        (plain numbers keep working)."""
        if not isinstance(data, dict) or not isinstance(data.get("responses"), dict):
            return data
        if not any(isinstance(v, dict) for v in data["responses"].values()):
            return data
        values, sds = {}, dict(data.get("response_sd") or {})
        for name, v in data["responses"].items():
            if isinstance(v, dict):
                try:
                    t = Target.model_validate(v)
                except ValidationError as e:
                    problems = "; ".join(f"{'.'.join(map(str, err['loc']))}: {err['msg']}" for err in e.errors())
                    raise ValueError(f"responses.{name} = {v!r}: {problems} (write a number, or "
                                     "{ value = NUMBER, sd = NUMBER })") from None
                if name in sds:
                    raise ValueError(f"responses.{name}: sd given twice (in the table and in response_sd)")
                values[name], sds[name] = t.value, t.sd
            else:
                values[name] = v
        return {**data, "responses": values, "response_sd": sds}

    @field_validator("responses")
    @classmethod
    def _known_responses(cls, v: dict[str, float]) -> dict[str, float]:
        unknown = sorted(set(v) - set(RESPONSES))
        if unknown:
            raise ValueError(f"unknown response(s) {unknown}; choose from {list(RESPONSES)}")
        if not v:
            raise ValueError("at least one response with its measured target is needed")
        return v

    @model_validator(mode="after")
    def _consistent(self) -> "Campaign":
        names = [f.name for f in self.factors]
        if len(set(names)) != len(names):
            raise ValueError(f"factors: duplicate names in {names}")
        if not 2 <= len(names) <= 11:
            raise ValueError(f"factors: {len(names)} given; a 12-run screening takes 2 to 11")
        if self.seeds is not None and len(self.seeds) != self.replicates:
            raise ValueError(f"seeds: {len(self.seeds)} given for replicates = {self.replicates}")
        for name in self.optimize.widen:
            if name not in names:
                raise ValueError(f"optimize.widen: {name!r} is not a factor")
        v = self.verify
        if v.seeds is not None and len(v.seeds) != v.runs:
            raise ValueError(f"verify.seeds: {len(v.seeds)} given for verify.runs = {v.runs}")
        design_seeds = {s + SEED_OFFSET_PER_REPEAT * k for s in self.replicate_seeds for k in range(25)}
        for r in range(self.refine.max_rounds + 1):
            seeds = self.round_verify_seeds(r)
            where = "verify.seeds" if r == 0 else f"verify.seeds + {SEED_OFFSET_PER_REPEAT * r} (refinement round {r})"
            reused = sorted(set(seeds) & design_seeds)
            if reused:
                raise ValueError(f"{where}: {reused} are design seeds; verification needs fresh packings")
            if max(seeds) > cfg.MAX_SEED:
                raise ValueError(f"{where}: {max(seeds)} is above the largest seed {cfg.MAX_SEED}")
        fresh = {s for r in range(self.refine.max_rounds + 1) for s in self.round_verify_seeds(r)}
        reused = sorted(set(self.noise.seed_list) & (design_seeds | fresh))
        if reused:
            raise ValueError(f"noise.seeds: {reused[:5]} are design or verification seeds; the noise stage needs "
                             "its own (noise.first_seed)")
        if self.noise.seeds and max(self.noise.seed_list) > cfg.MAX_SEED:
            raise ValueError(f"noise: seeds up to {max(self.noise.seed_list)} exceed the largest seed {cfg.MAX_SEED}")
        unknown = sorted(set(self.response_sd) - set(self.responses))
        if unknown:
            raise ValueError(f"response_sd: {unknown} are not responses of this campaign")
        if isinstance(v.tolerance_pct, dict):
            unknown = sorted(set(v.tolerance_pct) - set(self.responses))
            if unknown:
                raise ValueError(f"verify.tolerance_pct: {unknown} are not responses of this campaign")
        return self

    @property
    def verify_seeds(self) -> list[int]:
        v = self.verify
        return list(v.seeds) if v.seeds is not None else [VERIFY_SEED_BASE + i for i in range(1, v.runs + 1)]

    def round_verify_seeds(self, round_no: int) -> list[int]:
        """The fresh seeds of refinement round ``round_no`` (0 = the first verification):
        the verification seeds + 1000 per round, never a design's."""
        return [s + SEED_OFFSET_PER_REPEAT * round_no for s in self.verify_seeds]

    @property
    def replicate_seeds(self) -> list[int]:
        return list(self.seeds) if self.seeds is not None else list(range(1, self.replicates + 1))

    def factor_spec(self, name: str) -> FactorSpec:
        return next(f for f in self.factors if f.name == name)


@dataclass(frozen=True)
class LoadedCampaign:
    """A validated campaign with its base case data (the raw TOML dict, paths resolved)."""

    campaign: Campaign
    path: Path
    base_data: dict[str, Any]
    #: decks with program-running commands are accepted (--allow-shell)
    allow_shell: bool = False
    #: the LIGGGHTS version line the cases will run on (part of their run keys); the
    #: pipeline fills it in (``launch.liggghts_version``), planning stays pure
    liggghts_build: str | None = None

    @property
    def base_case(self) -> cfg.Case:
        return cfg.case_from_dict(self.base_data, "base case")

    @property
    def store_path(self) -> Path:
        return self.path.with_suffix(".sqlite")

    @property
    def workdir(self) -> Path:
        return self.path.parent / f"{self.campaign.name}.runs"


@dataclass(frozen=True)
class PlannedCase:
    """One run of a design: design point ``run`` (1-based, run order) and replicate seed."""

    stage: str
    run: int
    replicate: int
    seed: int
    coded: dict[str, float]
    natural: dict[str, float]
    case: cfg.Case
    case_id: str
    #: the shared packing this case starts from (None: it makes its own), and its level
    packing_key: str | None = None
    packing_level: str = "fill"
    #: decks, meshes, ranks and LIGGGHTS build (``render.run_key``): a stored result of
    #: this case id with another run key is stale and runs again
    run_key: str = ""
    ranks: int = 1

    @property
    def index_settings(self) -> dict[str, Any]:
        """The complete index settings (every default filled in) its result must be computed with."""
        return cfg.effective_index_settings(self.case)

    @property
    def result_key(self) -> str:
        """What a stage's result depends on for this run: the case (its LIGGGHTS run) and
        the index settings that read it."""
        return f"{self.case_id}/{self.run_key}/{inputs_hash(self.index_settings)}"


def load_campaign(path: Path, overrides: list[str] | None = None, allow_shell: bool = False) -> LoadedCampaign:
    """Read and validate a whole campaign before anything is written: the campaign (its
    executor settings included), its base case, every factor level and widened range, the
    screening design's cases, and the decks its templates render (deckcheck). A dry run and
    a real run load the same way. Later designs are validated by ``design_cases``."""
    path = Path(path).resolve()
    data = cfg.read_toml(path, "campaign file")
    try:
        campaign = Campaign.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(cfg.format_validation_error(exc, str(path), "campaign")) from None
    _check_slurm(campaign, path)
    base_path = (path.parent / campaign.base_case).resolve()
    base = cfg.read_toml(base_path, f"base case file (base_case = {campaign.base_case!r})")
    if isinstance(base.get("templates"), str) and base["templates"]:
        base["templates"] = str((base_path.parent / base["templates"]).resolve())
    base = cfg.apply_overrides(base, overrides or [])
    base_case = cfg.case_from_dict(base, str(base_path))
    for f in campaign.factors:
        for level in (f.low, f.high):
            case_at(base, {f.name: level}, f"factor {f.name} = {level:g}")
    for name, (lo, hi) in campaign.optimize.widen.items():
        for level in (lo, hi):
            case_at(base, {name: level}, f"optimize.widen {name} = {level:g}")
    loaded = LoadedCampaign(campaign, path, base, allow_shell)
    # the templates of every deck kind this campaign renders, checked once on the base case
    render_case(base_case, allow_shell=allow_shell)
    if campaign.reuse_packings != "none":
        render_packing(packing_case(loaded, base_case), campaign.reuse_packings, allow_shell=allow_shell)
        render_case(base_case, "check", campaign.reuse_packings, allow_shell=allow_shell)
    design_cases(loaded, "screening", screening_design(campaign))
    return loaded


def _check_slurm(campaign: Campaign, path: Path) -> None:
    """The Slurm settings are validated even for a local campaign (--executor slurm)."""
    from orchestrator.slurm_settings import SlurmSettings

    ex = campaign.executor
    try:
        SlurmSettings.from_mapping({"ranks_per_case": ex.ranks_per_case, **ex.slurm})
    except ConfigError as exc:
        text = str(exc).replace("slurm: unknown setting(s)", "executor.slurm: unknown setting(s)")
        if text.startswith("slurm."):
            text = "executor." + text
        raise ConfigError(f"{path}: invalid campaign\n  {text}") from None
    except TypeError as exc:
        raise ConfigError(f"{path}: invalid campaign\n  executor.slurm: {exc}") from None


def screening_design(campaign: Campaign) -> Design:
    """The screening design of a campaign (Plackett-Burman or full factorial)."""
    from orchestrator import design as doe

    factors = [f.factor for f in campaign.factors]
    sc = campaign.screening
    if sc.design == "pb":
        return doe.plackett_burman(factors, seed=sc.seed, randomize=sc.randomize)
    return doe.full_factorial(factors, seed=sc.seed, randomize=sc.randomize)


def case_at(base: dict[str, Any], values: dict[str, float], what: str) -> cfg.Case:
    # an int stays an int (particles.seed), a factor level is a float (numpy or not)
    data = cfg.apply_overrides(base, [f"{name}={json.dumps(v if isinstance(v, int) and not isinstance(v, bool) else float(v))}"
                                      for name, v in values.items()])
    return cfg.case_from_dict(data, what)  # "WHAT: invalid case" and a line per field


def packing_case(loaded: LoadedCampaign, case: cfg.Case) -> cfg.Case:
    """The case whose packing deck makes ``case``'s shared packing: the same geometry,
    particles, seed and fill protocol, with the base case's (reference) soil but for the
    ``packing_soil`` fields, which are the case's own."""
    own = {name: getattr(case.soil, name) for name in loaded.campaign.packing_soil}
    soil = loaded.base_case.soil.model_copy(update=own)
    return case.model_copy(update={"soil": soil})


def _planned(loaded: LoadedCampaign, stage: str, run: int, replicate: int, seed: int, coded: dict[str, float],
             natural: dict[str, float], case: cfg.Case, own_packing: bool = False) -> PlannedCase:
    level = "none" if own_packing else loaded.campaign.reuse_packings
    ranks, build = loaded.campaign.executor.ranks_per_case, loaded.liggghts_build
    key = (render_packing(packing_case(loaded, case), level, allow_shell=loaded.allow_shell, ranks=ranks,
                          build=build).case_id if level != "none" else None)
    level = level if key else "fill"
    deck = render_case(case, key, level, allow_shell=loaded.allow_shell, ranks=ranks, build=build)
    return PlannedCase(stage, run, replicate, seed, coded, natural, case, deck.case_id, key, level,
                       run_key=deck.run_key, ranks=ranks)


def design_cases(loaded: LoadedCampaign, stage: str, design: Design,
                 fixed: dict[str, float] | None = None) -> list[PlannedCase]:
    """Every (design point, replicate) of a design as a validated case. ``fixed`` holds
    factors left out of this design, at their natural values."""
    fixed = dict(fixed or {})
    out = []
    natural = design.natural
    repeats: dict[tuple[float, ...], int] = {}
    for i in range(design.runs):
        coded = {n: float(design.coded[i, j]) for j, n in enumerate(design.names)}
        nat = {n: float(natural[i, j]) for j, n in enumerate(design.names)}
        # A repeated design point (the centre points) is a replicate only if its packing
        # differs: DEM is deterministic, the same seed would give the same numbers and a
        # pure error of zero. Each repeat gets its own seed offset.
        key = tuple(np.round(design.coded[i], 9))
        repeat = repeats.get(key, 0)
        repeats[key] = repeat + 1
        for r, base_seed in enumerate(loaded.campaign.replicate_seeds, start=1):
            seed = base_seed + SEED_OFFSET_PER_REPEAT * repeat
            values = {**fixed, **nat, "particles.seed": seed}
            case = case_at(loaded.base_data, values, f"{stage} run {i + 1} replicate {r}")
            out.append(_planned(loaded, stage, i + 1, r, seed, coded, {**fixed, **nat}, case))
    return out


def point_cases(loaded: LoadedCampaign, stage: str, points: list[dict[str, float]],
                seeds: list[int] | None = None, own_packings: bool = False) -> list[PlannedCase]:
    """Cases at given natural factor values, at each of ``seeds`` (default: the replicate
    seeds; the verification gives its fresh ones); with ``own_packings`` each makes its
    own packing, whatever ``reuse_packings`` says."""
    out = []
    specs = {f.name: f for f in loaded.campaign.factors}
    for i, values in enumerate(points, start=1):
        coded = {n: (v - specs[n].mid) / (0.5 * (specs[n].high - specs[n].low)) for n, v in values.items() if n in specs}
        for r, seed in enumerate(seeds or loaded.campaign.replicate_seeds, start=1):
            case = case_at(loaded.base_data, {**values, "particles.seed": seed}, f"{stage} point {i} replicate {r}")
            out.append(_planned(loaded, stage, i, r, seed, coded, dict(values), case, own_packings))
    return out


def inputs_hash(*parts: Any) -> str:
    """Hash of a stage's inputs: a changed campaign restarts that stage, never reuses it."""
    blob = json.dumps(parts, sort_keys=True, default=_jsonable)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, BaseModel):
        return x.model_dump(mode="json")
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON-able: {type(x)}")
