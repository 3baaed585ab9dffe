"""Derringer-Suich desirability and its multi-start optimiser (pure; scipy).

Conventions
-----------
- Factors are searched in **coded** units; ``bounds_coded`` default to -1..+1 (the
  design region). A range widened beyond the design is a coded bound beyond +-1 (e.g.
  restitution 0.3-0.8 on a 0.3-0.7 design: coded upper bound 1.5). Results are
  reported in coded and natural units.
- Individual desirabilities (response ``y``, limits ``L < U``, weight ``w``):
  maximise ``((y-L)/(U-L))^w`` clipped to 0..1; minimise ``((U-y)/(U-L))^w``;
  target ``T``: ``((y-L)/(T-L))^w`` below T, ``((U-y)/(U-T))^w_upper`` above, 0 outside
  ``L..U``; in range: 1 inside ``L..U``, 0 outside (a constraint, left out of the mean,
  as Design-Expert does).
- Overall desirability ``D = (prod d_i^r_i)^(1/sum r_i)``, ``r_i`` the importances.
- Limits default to the lowest and highest observed values of the response (the fit's
  data). A target outside the observed range moves that limit to the target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.optimize import minimize

from orchestrator.analysis import SurfaceFit
from orchestrator.design import Factor, to_natural
from orchestrator.errors import ConfigError

__all__ = ["Goal", "Solution", "Optimum", "optimize", "overall_desirability", "resolve_goals", "coded_bounds"]

KINDS = ("target", "minimize", "maximize", "range")


@dataclass(frozen=True)
class Goal:
    """One response's goal. ``low``/``high`` are the desirability limits (response
    units); None means "observed minimum / maximum". ``weight`` shapes the curve
    (``weight_upper`` for the upper side of a target; default = ``weight``);
    ``importance`` weights the geometric mean."""

    response: str
    kind: str = "target"
    target: float | None = None
    low: float | None = None
    high: float | None = None
    weight: float = 1.0
    weight_upper: float | None = None
    importance: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"goal for {self.response!r}: kind must be one of {KINDS}, got {self.kind!r}")
        if self.kind == "target" and (self.target is None or not math.isfinite(self.target)):
            raise ConfigError(f"goal for {self.response!r}: a target goal needs a finite target value")
        for what, v in (("weight", self.weight), ("weight_upper", self.weight_upper), ("importance", self.importance)):
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ConfigError(f"goal for {self.response!r}: {what} must be positive, got {v!r}")
        if self.low is not None and self.high is not None and not self.low < self.high:
            raise ConfigError(f"goal for {self.response!r}: low {self.low!r} must be below high {self.high!r}")

    def resolved(self, observed: np.ndarray) -> "Goal":
        """Fill missing limits from the observed values (and stretch them to a target)."""
        lo = float(np.min(observed)) if self.low is None else float(self.low)
        hi = float(np.max(observed)) if self.high is None else float(self.high)
        if self.kind == "target":
            t = float(self.target)  # type: ignore[arg-type]
            if self.low is None:
                lo = min(lo, t)
            if self.high is None:
                hi = max(hi, t)
            if not lo <= t <= hi:
                raise ConfigError(
                    f"goal for {self.response!r}: target {t!r} lies outside the limits {lo!r}..{hi!r}"
                )
        if not lo < hi:
            raise ConfigError(f"goal for {self.response!r}: limits {lo!r}..{hi!r} are empty")
        return replace(self, low=lo, high=hi)

    def d(self, y: np.ndarray | float) -> np.ndarray:
        """Individual desirability of response values ``y`` (limits must be resolved)."""
        if self.low is None or self.high is None:
            raise ConfigError(f"goal for {self.response!r}: limits not resolved")
        y = np.asarray(y, dtype=float)
        lo, hi, w = self.low, self.high, self.weight
        if self.kind == "maximize":
            return np.clip((y - lo) / (hi - lo), 0.0, 1.0) ** w
        if self.kind == "minimize":
            return np.clip((hi - y) / (hi - lo), 0.0, 1.0) ** w
        if self.kind == "range":
            return ((y >= lo) & (y <= hi)).astype(float)
        t = float(self.target)  # type: ignore[arg-type]
        wu = self.weight if self.weight_upper is None else self.weight_upper
        out = np.zeros_like(y)
        with np.errstate(divide="ignore", invalid="ignore"):
            below = (y >= lo) & (y <= t)
            above = (y > t) & (y <= hi)
            if t > lo:
                out = np.where(below, ((y - lo) / (t - lo)) ** w, out)
            else:
                out = np.where(y == t, 1.0, out)
            if hi > t:
                out = np.where(above, ((hi - y) / (hi - t)) ** wu, out)
        return out

    def violation(self, y: np.ndarray) -> np.ndarray:
        """Distance outside ``low..high`` in units of the range (0 inside)."""
        span = self.high - self.low  # type: ignore[operator]
        return (np.maximum(self.low - y, 0) + np.maximum(y - self.high, 0)) / span  # type: ignore[operator]

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _fits_map(fits: Mapping[str, SurfaceFit] | Sequence[SurfaceFit]) -> dict[str, SurfaceFit]:
    if isinstance(fits, Mapping):
        m = dict(fits)
    else:
        m = {f.response: f for f in fits}
    if not m:
        raise ConfigError("optimize: no fitted responses given")
    names = None
    for r, f in m.items():
        n = [x.name for x in f.factors]
        if names is None:
            names = n
        elif n != names:
            raise ConfigError(f"optimize: fit for {r!r} has factors {n}, others have {names}")
    return m


def resolve_goals(fits: Mapping[str, SurfaceFit] | Sequence[SurfaceFit], goals: Sequence[Goal]) -> list[Goal]:
    """Goals with limits filled from each fit's observed responses."""
    m = _fits_map(fits)
    if not goals:
        raise ConfigError("optimize: no goals given")
    out = []
    seen = set()
    for g in goals:
        if g.response not in m:
            raise ConfigError(f"goal for {g.response!r}: no fitted response of that name (have {sorted(m)})")
        if g.response in seen:
            raise ConfigError(f"two goals for response {g.response!r}")
        seen.add(g.response)
        out.append(g.resolved(np.asarray(m[g.response].y)))
    return out


def coded_bounds(factors: Sequence[Factor], bounds: Any = None) -> np.ndarray:
    """``(k, 2)`` coded bounds from None (all -1..+1), a sequence of (lo, hi) pairs, or
    a mapping factor name -> (lo, hi) (coded; missing factors -1..+1)."""
    k = len(factors)
    b = np.tile([-1.0, 1.0], (k, 1))
    if bounds is None:
        return b
    names = [f.name for f in factors]
    if isinstance(bounds, Mapping):
        for n, v in bounds.items():
            if n not in names:
                raise ConfigError(f"range given for {n!r}, which is not a factor ({names})")
            b[names.index(n)] = v
    else:
        arr = np.asarray(bounds, dtype=float)
        if arr.shape != (k, 2):
            raise ConfigError(f"bounds must have shape ({k}, 2), got {arr.shape}")
        b = arr.copy()
    for n, (lo, hi) in zip(names, b):
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ConfigError(f"range for {n!r}: coded bounds {lo!r}..{hi!r} are not an interval")
    return b


class _Evaluator:
    """Fast vectorised predictions and desirability for a set of fits and goals."""

    def __init__(self, fits: dict[str, SurfaceFit], goals: list[Goal]):
        self.goals = goals
        self.fits = fits
        self.order = list(fits)
        self.polys = [(np.array([t.powers for t in f.terms], dtype=float), np.asarray(f.params)) for f in fits.values()]
        self.idx = {r: i for i, r in enumerate(self.order)}
        self.mean_goals = [g for g in goals if g.kind != "range"]
        self.rsum = sum(g.importance for g in self.mean_goals)

    def predict(self, x: np.ndarray) -> np.ndarray:
        """``(m, k)`` coded -> ``(m, n_responses)``."""
        x = np.atleast_2d(x)
        out = np.empty((x.shape[0], len(self.polys)))
        for i, (pw, b) in enumerate(self.polys):
            if pw.size:
                mono = np.prod(x[:, None, :] ** pw[None, :, :], axis=2)
                out[:, i] = b[0] + mono @ b[1:]
            else:
                out[:, i] = b[0]
        return out

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(D, individual d (m, goals), predictions, total violation)."""
        y = self.predict(x)
        ds = np.column_stack([g.d(y[:, self.idx[g.response]]) for g in self.goals])
        viol = np.sum([g.violation(y[:, self.idx[g.response]]) for g in self.goals], axis=0)
        ok = np.all(ds[:, [i for i, g in enumerate(self.goals) if g.kind == "range"]] > 0, axis=1) if any(
            g.kind == "range" for g in self.goals
        ) else np.ones(y.shape[0], dtype=bool)
        if self.mean_goals:
            with np.errstate(divide="ignore"):
                logd = sum(
                    g.importance * np.log(ds[:, i]) for i, g in enumerate(self.goals) if g.kind != "range"
                )
            D = np.exp(logd / self.rsum)
        else:
            D = np.ones(y.shape[0])
        D = np.where(ok, D, 0.0)
        return D, ds, y, viol


@dataclass(frozen=True)
class Solution:
    """One point: factors in coded and natural units, its D, each d, predictions."""

    coded: dict[str, float]
    natural: dict[str, float]
    desirability: float
    individual: dict[str, float]
    predicted: dict[str, float]

    def to_json(self) -> dict[str, Any]:
        return {
            "coded": self.coded,
            "natural": self.natural,
            "desirability": self.desirability,
            "individual": self.individual,
            "predicted": self.predicted,
        }


@dataclass(frozen=True)
class Optimum(Solution):
    """The best point found plus distinct near-optimal ``alternatives``."""

    alternatives: tuple[Solution, ...] = ()
    goals: tuple[Goal, ...] = ()
    bounds_coded: dict[str, tuple[float, float]] = field(default_factory=dict)
    bounds_natural: dict[str, tuple[float, float]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        out = {
            "optimum": {"coded": self.coded, "natural": self.natural},
            "desirability": self.desirability,
            "individual": self.individual,
            "predicted": self.predicted,
            "alternatives": [a.to_json() for a in self.alternatives],
            "goals": [g.to_dict() for g in self.goals],
            "bounds_coded": {k: list(v) for k, v in self.bounds_coded.items()},
            "bounds_natural": {k: list(v) for k, v in self.bounds_natural.items()},
        }
        return out


def overall_desirability(
    fits: Mapping[str, SurfaceFit] | Sequence[SurfaceFit], goals: Sequence[Goal], coded_points: np.ndarray
) -> np.ndarray:
    """Overall desirability D at coded points ``(m, k)`` (goal limits resolved here)."""
    m = _fits_map(fits)
    ev = _Evaluator(m, resolve_goals(m, goals))
    return ev.evaluate(np.atleast_2d(np.asarray(coded_points, dtype=float)))[0]


def optimize(
    fits: Mapping[str, SurfaceFit] | Sequence[SurfaceFit],
    goals: Sequence[Goal],
    bounds_coded: Any = None,
    n_starts: int = 24,
    seed: int = 0,
    n_alternatives: int = 5,
    min_distance: float = 0.2,
    near: float = 0.05,
) -> Optimum:
    """Maximise the overall desirability over the coded box ``bounds_coded``.

    Multi-start: ``4000`` random points (seeded) are scored, the best ``n_starts``
    (plus the centre) start bounded Nelder-Mead searches of ``-D`` (plus a tiny pull
    towards the limits where D is 0, so flat zero regions are left). Among the end
    points, ties in D go to the one nearest the design centre. ``alternatives`` are up
    to ``n_alternatives`` other end points with ``D >= best - near``, each more than
    ``min_distance`` (coded, Euclidean) from every point already chosen.
    """
    m = _fits_map(fits)
    gs = resolve_goals(m, goals)
    factors = next(iter(m.values())).factors
    names = [f.name for f in factors]
    b = coded_bounds(factors, bounds_coded)
    ev = _Evaluator(m, gs)
    k = len(factors)
    rng = np.random.default_rng(seed)
    cloud = b[:, 0] + rng.random((4000, k)) * (b[:, 1] - b[:, 0])
    cloud = np.vstack([np.clip(np.zeros(k), b[:, 0], b[:, 1]), cloud])
    D0, _, _, v0 = ev.evaluate(cloud)
    score = D0 - 1e-3 * v0
    starts = cloud[np.argsort(-score, kind="stable")[: max(1, n_starts)]]

    def obj(x: np.ndarray) -> float:
        D, _, _, v = ev.evaluate(x[None, :])
        return float(-D[0] + 1e-3 * v[0])

    ends = []
    for x0 in starts:
        r = minimize(obj, x0, method="Nelder-Mead", bounds=list(map(tuple, b)),
                     options={"xatol": 1e-6, "fatol": 1e-10, "maxiter": 200 * k, "adaptive": k > 3})
        ends.append(np.clip(r.x, b[:, 0], b[:, 1]))
    ends_arr = np.vstack(ends)  # Nelder-Mead never ends worse than its start
    D, ds, ys, _ = ev.evaluate(ends_arr)
    # Best D first; among (near-)ties, the point nearest the centre.
    order = sorted(range(len(D)), key=lambda i: (-round(float(D[i]), 6), float(np.linalg.norm(ends_arr[i]))))

    def sol(i: int) -> Solution:
        x = ends_arr[i]
        nat = to_natural(factors, x[None, :])[0]
        return Solution(
            coded={n: float(v) for n, v in zip(names, x)},
            natural={n: float(v) for n, v in zip(names, nat)},
            desirability=float(D[i]),
            individual={g.response: float(ds[i, j]) for j, g in enumerate(gs)},
            predicted={r: float(ys[i, ev.idx[r]]) for r in ev.order},
        )

    best = order[0]
    chosen = [best]
    for i in order[1:]:
        if len(chosen) > n_alternatives:
            break
        if D[i] < D[best] - near or D[i] <= 0:
            break
        if all(np.linalg.norm(ends_arr[i] - ends_arr[j]) > min_distance for j in chosen):
            chosen.append(i)
    s = sol(best)
    nat_b = to_natural(factors, b.T)
    return Optimum(
        **s.__dict__,
        alternatives=tuple(sol(i) for i in chosen[1:]),
        goals=tuple(gs),
        bounds_coded={n: (float(lo), float(hi)) for n, (lo, hi) in zip(names, b)},
        bounds_natural={n: (float(nat_b[0, j]), float(nat_b[1, j])) for j, n in enumerate(names)},
    )
