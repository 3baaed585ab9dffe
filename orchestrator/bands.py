"""How well the targets pin the parameters down: per factor, the values whose predicted
responses all stay within the targets' bands (pure).

A response's band at a parameter point x is ``target +- max(sd, se(x))``: ``sd`` is the
measured target's uncertainty (0 when the campaign gives a plain number) and ``se(x)``
the model's prediction error there, the standard error of one new run at x (residual
noise plus the fitted surface's own uncertainty: ``s sqrt(per_point + h(x))``, ``h`` the
leverage, the same terms as the confirmation prediction interval; for a fit to means over
shared seeds, plus the packing seed's variance ``sigma_b^2 (1 + 1 / per_point)``, see
``orchestrator.seedvar``). The points whose
predictions lie inside every band form the *consistent set*; a factor's band is that set's
extent along it. A band that spans the whole searched range means the targets do not
identify that factor: any of its values can be matched by moving the others.

The set is found on a grid over the optimisation region (coded units), so a band's ends
are known to one grid step (``step`` in the result).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from orchestrator.analysis import SurfaceFit
from orchestrator.design import Factor
from orchestrator.errors import ConfigError

#: grid points evaluated at most (per axis: this to the power 1/k, at least 5)
GRID_BUDGET = 200_000


@dataclass(frozen=True)
class FactorBand:
    name: str
    #: the searched range (natural units)
    low: float
    high: float
    #: the consistent values' extent (natural units); None when no point is consistent
    band_low: float | None
    band_high: float | None
    #: the band spans the searched range (to one grid step at each end)
    unidentified: bool

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "low": self.low, "high": self.high, "band_low": self.band_low,
                "band_high": self.band_high, "unidentified": self.unidentified}


def grid_points(bounds_coded: Sequence[tuple[float, float]], budget: int = GRID_BUDGET) -> tuple[np.ndarray, list[float]]:
    """A regular grid over the coded box (rows = points) and its step per axis."""
    k = len(bounds_coded)
    if k == 0:
        raise ConfigError("parameter bands: no factors")
    n = max(5, int(math.floor(budget ** (1.0 / k))))
    axes = [np.linspace(lo, hi, n) for lo, hi in bounds_coded]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([m.ravel() for m in mesh]), [(hi - lo) / (n - 1) for lo, hi in bounds_coded]


def prediction_se(fit: SurfaceFit, coded: np.ndarray, per_point: int = 1, seed_variance: float = 0.0) -> np.ndarray:
    """Standard error of one new run at a fresh seed at each coded point:
    ``sqrt(s^2 (per_point + h) + sigma_b^2 (1 + 1 / per_point))`` (``s`` the fit's residual
    SD; a fit to means of ``per_point`` runs has a within-seed run SD of ``s sqrt(per_point)``;
    ``seed_variance`` = ``sigma_b^2``, counted only then). Zero where the fit has no residual
    degrees of freedom."""
    if fit.std_dev is None or fit.xtx_inv is None or fit.df_resid < 1:
        return np.zeros(len(coded))
    rows = fit.prediction_rows(coded)
    h = np.einsum("ij,jk,ik->i", rows, np.asarray(fit.xtx_inv), rows)
    vb = float(seed_variance) if per_point > 1 else 0.0
    s = float(fit.std_dev)
    return np.sqrt(s * s * (per_point + np.maximum(h, 0.0)) + vb * (1 + 1 / per_point))


def consistent_mask(models: Mapping[str, SurfaceFit], coded: np.ndarray, targets: Mapping[str, float],
                    sd: Mapping[str, float], per_point: int = 1,
                    seed_variance: Mapping[str, float] | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Which coded points predict every target within its band; also each response's
    band half-width at every point."""
    mask = np.ones(len(coded), dtype=bool)
    half: dict[str, np.ndarray] = {}
    for r, target in targets.items():
        fit = models[r]
        vb = float((seed_variance or {}).get(r) or 0.0)
        half[r] = np.maximum(float(sd.get(r) or 0.0), prediction_se(fit, coded, per_point, vb))
        mask &= np.abs(fit.predict(coded) - target) <= half[r]
    return mask, half


def parameter_bands(models: Mapping[str, SurfaceFit], factors: Sequence[Factor],
                    bounds_coded: Sequence[tuple[float, float]], targets: Mapping[str, float],
                    sd: Mapping[str, float] | None = None, per_point: int = 1,
                    budget: int = GRID_BUDGET, seed_variance: Mapping[str, float] | None = None) -> dict[str, Any]:
    """Per factor, the interval of its values at which some parameter point predicts
    every target within its band (see the module doc). ``bounds_coded``: the searched
    region per factor (the optimisation bounds). ``seed_variance``: per response, the
    packing seed's variance of a fit to means over shared seeds."""
    if len(bounds_coded) != len(factors):
        raise ConfigError(f"parameter bands: {len(bounds_coded)} bounds for {len(factors)} factors")
    missing = [r for r in targets if r not in models]
    if missing:
        raise ConfigError(f"parameter bands: no fitted model for {missing}")
    sd = dict(sd or {})
    grid, step = grid_points(bounds_coded, budget)
    mask, half = consistent_mask(models, grid, targets, sd, per_point, seed_variance)
    inside = grid[mask]
    out = []
    for j, (f, (lo, hi)) in enumerate(zip(factors, bounds_coded)):
        nat_lo, nat_hi = float(f.to_natural(lo)), float(f.to_natural(hi))
        if len(inside) == 0:
            out.append(FactorBand(f.name, nat_lo, nat_hi, None, None, False))
            continue
        c_lo, c_hi = float(inside[:, j].min()), float(inside[:, j].max())
        spans = c_lo <= lo + 0.5 * step[j] and c_hi >= hi - 0.5 * step[j]
        out.append(FactorBand(f.name, nat_lo, nat_hi, float(f.to_natural(c_lo)), float(f.to_natural(c_hi)), spans))
    return {
        "factors": [b.to_json() for b in out],
        "consistent_points": int(mask.sum()), "grid_points": int(len(grid)),
        "step_coded": {f.name: float(s) for f, s in zip(factors, step)},
        "sd": {r: float(sd.get(r) or 0.0) for r in targets},
        # the band half-widths met on the grid (the model's part varies over the region)
        "half_width": {r: [float(h.min()), float(h.max())] for r, h in half.items()},
        "per_point": int(per_point),
        "seed_variance": {r: float((seed_variance or {}).get(r) or 0.0) for r in targets} if per_point > 1 else {},
        "rule": "target +- max(measured sd, SE of one new run at a fresh seed predicted there)",
    }


def band_kind(band: Mapping[str, Any], step_coded: float, half_range: float) -> str:
    """``identified`` (inside the range), ``one-sided`` (reaches one end of the searched
    range: the targets bound the factor on one side only), ``not identified`` (spans it)
    or ``none`` (no consistent point). ``step_coded`` x ``half_range``: the grid step in
    natural units, the tolerance at the ends."""
    if band["band_low"] is None:
        return "none"
    if band["unidentified"]:
        return "not identified"
    tol = 0.5 * step_coded * half_range
    at_low, at_high = band["band_low"] <= band["low"] + tol, band["band_high"] >= band["high"] - tol
    return "one-sided" if at_low or at_high else "identified"


def band_kinds(bands: Mapping[str, Any]) -> dict[str, str]:
    """:func:`band_kind` of every factor of a :func:`parameter_bands` result."""
    return {b["name"]: band_kind(b, bands["step_coded"][b["name"]], (b["high"] - b["low"]) / 2)
            for b in bands["factors"]}


def band_summary(bands: Mapping[str, Any]) -> list[str]:
    """One line per factor, for the console and the report."""
    lines = []
    if not bands.get("consistent_points"):
        return ["no parameter set in the searched region predicts every target within its band"]
    kinds = band_kinds(bands)
    for b in bands["factors"]:
        text = f"{b['name']}: {b['band_low']:.4g} .. {b['band_high']:.4g} (searched {b['low']:.4g} .. {b['high']:.4g})"
        if kinds[b["name"]] == "not identified":
            text += ": not identified by the targets (the band spans the range)"
        elif kinds[b["name"]] == "one-sided":
            text += ": bounded on one side only (the band reaches an end of the range)"
        lines.append(text)
    return lines
