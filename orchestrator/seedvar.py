"""The packing seed's variance component of a design that shares its seeds (pure; statsmodels).

When every design point runs at the same B packing seeds (the seed a block), the surface
is fitted to the point means (``calibrate.point_means``): the shift a seed's packing gives
every point alike stays out of the residual, so the fit's ``s^2`` holds only the scatter
within a seed, ``sigma_e^2 / B``. A run at a fresh seed, as a verification run, is
``y = mu(x) + b_seed + e``: it varies by ``sigma_b^2 + sigma_e^2``, and the fitted surface
carries the design seeds' mean shift, ``sigma_b^2 / B``, too. Without ``sigma_b^2`` the
model's intervals for fresh seeds are too narrow (on the demo's surface the seed's SD is
about as large as the within-seed one).

``sigma_b^2`` is estimated from the runs (not their means), with the prediction model's
terms as fixed effects and the seeds as a random effect (Henderson's method III, below),
over every seed the design used; repeated centre points run at seeds of their own, which
inform it too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from orchestrator.analysis import SurfaceFit, prepare_table

__all__ = ["SeedVariance", "seed_variance", "satterthwaite_df"]


@dataclass(frozen=True)
class SeedVariance:
    """Variance components of one response over the design's seeds."""

    response: str
    variance: float  # sigma_b^2, the seed's (>= 0; a negative estimate is 0)
    within: float  # sigma_e^2, the scatter within a seed (the same fit's)
    seeds: int  # distinct seeds
    runs: int

    @property
    def df(self) -> int:
        """Degrees of freedom taken for ``variance`` (as for a one-way random effect)."""
        return self.seeds - 1

    @property
    def sd(self) -> float:
        return math.sqrt(self.variance)

    def to_json(self) -> dict[str, Any]:
        return {"response": self.response, "variance": self.variance, "sd": self.sd, "within": self.within,
                "within_sd": math.sqrt(self.within), "seeds": self.seeds, "runs": self.runs, "df": self.df,
                "method": "Henderson III (ANOVA estimator), seeds a random effect after the model's terms"}

    @classmethod
    def from_json(cls, data: Mapping[str, Any] | None) -> "SeedVariance | None":
        if not data:
            return None
        return cls(str(data["response"]), float(data["variance"]), float(data["within"]),
                   int(data["seeds"]), int(data["runs"]))


def seed_variance(fit: SurfaceFit, runs: pd.DataFrame, seed_column: str = "seed") -> SeedVariance | None:
    """``sigma_b^2`` of ``fit``'s response from the design's single ``runs`` (natural factor
    columns, the response, ``seed_column``), with ``fit``'s terms as the fixed effects.

    Henderson's method III (the ANOVA estimator of a variance component in an unbalanced
    design): the seeds' sum of squares after the model's terms, ``R(b | beta) = SSE(beta)
    - SSE(beta, b)``, has expectation ``q sigma_e^2 + tr(Z' M Z) sigma_b^2`` (``q`` the
    seeds' added rank, ``Z`` the seed indicators, ``M`` the residual projector of the
    model's columns), and ``SSE(beta, b)`` gives ``sigma_e^2``. Closed form, so nothing
    to converge: REML (statsmodels' MixedLM) failed to converge in ~1 in 10 simulated
    designs of the demo's size whose seed variance sits near 0. A negative estimate is 0. With one seed per point
    and no more (each run its own seed) the seeds are the residual: nothing to separate.

    None when it cannot be estimated: fewer than 2 seeds, or no degrees of freedom left
    within the seeds."""
    if seed_column not in runs.columns or fit.response not in runs.columns:
        return None
    _, coded, ys = prepare_table(runs, list(fit.factors), [fit.response])
    y = ys[fit.response]
    x = fit.prediction_rows(coded)[:, :1 + len(fit.terms)]  # model columns, intercept first
    seeds = runs[seed_column].to_numpy()
    levels = np.unique(seeds)
    if len(levels) < 2:
        return None
    z = (seeds[:, None] == levels[None, :]).astype(float)
    xz = np.hstack([x, z])

    def sse_rank(a: np.ndarray) -> tuple[float, int]:
        coef, _, rank, _ = np.linalg.lstsq(a, y, rcond=None)
        r = y - a @ coef
        return float(r @ r), int(rank)

    sse_x, rank_x = sse_rank(x)
    sse_xz, rank_xz = sse_rank(xz)
    q, df_e = rank_xz - rank_x, len(y) - rank_xz
    if q < 1 or df_e < 1:
        return None
    within = sse_xz / df_e
    # tr(Z' M Z), M = I - X X^+ : the seed indicators' residual after the model's columns
    mz = z - x @ np.linalg.lstsq(x, z, rcond=None)[0]
    trace = float(np.sum(mz * mz))
    if not (trace > 0 and within > 0):
        return None
    variance = max((sse_x - sse_xz - q * within) / trace, 0.0)
    return SeedVariance(fit.response, variance, within, len(levels), len(y))


def satterthwaite_df(parts: Sequence[tuple[float, float]]) -> float:
    """Welch-Satterthwaite degrees of freedom of a sum of independent variance estimates,
    ``parts`` = (estimate, its df); parts that are zero carry no uncertainty."""
    parts = [(v, d) for v, d in parts if v > 0]
    if not parts:
        raise ValueError("satterthwaite_df: no positive part")
    total = sum(v for v, _ in parts)
    return total * total / sum(v * v / d for v, d in parts)
