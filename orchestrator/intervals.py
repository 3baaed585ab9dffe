"""Intervals at a point of a fitted surface for m confirmation runs (pure; scipy).

At a coded point ``x0`` of a fit with residual mean square ``s^2`` on ``df`` degrees of
freedom and ``h = x0' (X'X)^-1 x0`` (the variance of the predicted mean in units of
``sigma^2``; with blocks, ``x0`` has the block contrasts at 0, so the prediction is the
mean over blocks):

- **confidence interval** of the mean response: ``yhat +- t(1 - alpha/2, df) s sqrt(h)``;
- **prediction interval for the mean of m future runs** (Design-Expert's confirmation
  node): ``yhat +- t(1 - alpha/2, df) s sqrt(1/m + h)``; ``m = 1`` is the usual
  prediction interval of one run;
- **tolerance interval** (two-sided, normal): ``yhat +- k s``, which covers at least the
  proportion ``coverage`` of individual runs at ``x0`` with confidence ``1 - alpha``. ``k``
  is the exact factor (Odeh's integral, as in Krishnamoorthy & Mathew, *Statistical
  Tolerance Regions*, 2009, section 3.3: the one-sample factor with ``1/n`` replaced by
  ``h`` and ``n - 1`` by ``df``), computed by quadrature.

A fit to point means over B shared packing seeds (``per_point = B``) leaves out of ``s^2``
the shift a seed gives every point alike; runs at fresh seeds vary by it too
(``orchestrator.seedvar``). With its variance ``sigma_b^2`` given (``seed``):

- mean response: ``s^2 h + sigma_b^2 / B`` (the design seeds' mean shift is in the fit);
- mean of m fresh-seed runs: ``s^2 (B / m + h) + sigma_b^2 (1 / m + 1 / B)``;
- tolerance: one run's variance ``B s^2 + sigma_b^2``, the leverage the mean response's
  variance over it;

each with Welch-Satterthwaite degrees of freedom, ``sigma_b^2`` on (seeds - 1): an
approximation, since the estimate is not exactly chi-square.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from scipy import optimize, stats

from orchestrator.analysis import SurfaceFit
from orchestrator.design import to_natural
from orchestrator.errors import ConfigError
from orchestrator.seedvar import SeedVariance, satterthwaite_df

__all__ = ["ConfirmationIntervals", "confirmation_intervals", "tolerance_factor"]

# Gauss-Legendre nodes on [0, 1] for the tolerance integral (smooth integrand).
_GL_X, _GL_W = np.polynomial.legendre.leggauss(96)
_GL_X = (_GL_X + 1) / 2
_GL_W = _GL_W / 2


def _half_width(z: np.ndarray, coverage: float) -> np.ndarray:
    """r(z) with ``Phi(z + r) - Phi(z - r) = coverage`` (vectorised Newton from the
    z = 0 value; the function is increasing and concave in r, so Newton converges)."""
    r = np.full_like(z, stats.norm.ppf((1 + coverage) / 2) + np.abs(z))
    for _ in range(50):
        g = stats.norm.cdf(z + r) - stats.norm.cdf(z - r) - coverage
        dg = stats.norm.pdf(z + r) + stats.norm.pdf(z - r)
        step = g / np.maximum(dg, 1e-300)
        r = np.maximum(r - step, 1e-12)
        if np.max(np.abs(step)) < 1e-13:
            break
    return r


def tolerance_factor(h: float, df: float, coverage: float = 0.99, confidence: float = 0.95) -> float:
    """Exact two-sided normal tolerance factor ``k``: ``yhat +- k s`` contains at least
    ``coverage`` of the population with probability ``confidence``, when
    ``yhat ~ N(mu, h sigma^2)`` and ``s^2 ~ sigma^2 chi2(df) / df`` independently.
    For one sample of n, ``h = 1/n`` and ``df = n - 1``. ``df`` may be fractional (a
    Satterthwaite approximation)."""
    if not (0 < coverage < 1 and 0 < confidence < 1):
        raise ConfigError(f"tolerance interval: coverage and confidence must be in (0, 1), got {coverage}, {confidence}")
    if not (df >= 1 and h > 0 and math.isfinite(h)):
        raise ConfigError(f"tolerance interval: needs df >= 1 and h > 0, got df={df}, h={h}")
    # P(coverage >= P) = 2 / sqrt(2 pi h) * int_0^inf chi2.sf(df r(z)^2 / k^2; df) exp(-z^2 / 2h) dz
    zmax = 10.0 * math.sqrt(h)
    z = _GL_X * zmax
    w = _GL_W * zmax * 2.0 / math.sqrt(2 * math.pi * h) * np.exp(-z * z / (2 * h))
    r2 = _half_width(z, coverage) ** 2

    def conf(k: float) -> float:
        return float(w @ stats.chi2.sf(df * r2 / (k * k), df))

    lo = stats.norm.ppf((1 + coverage) / 2)  # k for a known mean and sigma
    hi = lo * 2
    while conf(hi) < confidence:
        hi *= 2
        if hi > 1e6:
            raise ConfigError("tolerance interval: factor did not converge")
    return float(optimize.brentq(lambda k: conf(k) - confidence, lo * 0.5, hi, xtol=1e-10))


@dataclass(frozen=True)
class ConfirmationIntervals:
    """Intervals for ``m`` confirmation runs at one point (see the module docstring)."""

    response: str
    coded: dict[str, float]
    natural: dict[str, float]
    m: int
    alpha: float
    coverage: float
    predicted: float
    df: int
    std_dev: float
    se_mean: float
    se_prediction: float
    t_critical: float
    tolerance_k: float
    #: the packing seed's variance in the intervals (None: the fit's residual holds it, or
    #: it could not be estimated), and the Satterthwaite df of the prediction and the mean
    seed: SeedVariance | None
    df_prediction: float
    df_mean: float
    confidence_interval: tuple[float, float]
    prediction_interval: tuple[float, float]
    tolerance_interval: tuple[float, float]

    def to_json(self) -> dict[str, Any]:
        return {
            "response": self.response,
            "coded": self.coded,
            "natural": self.natural,
            "m": self.m,
            "alpha": self.alpha,
            "predicted": self.predicted,
            "df": self.df,
            "std_dev": self.std_dev,
            "se_mean": self.se_mean,
            "se_prediction": self.se_prediction,
            "t_critical": self.t_critical,
            "seed": None if self.seed is None else self.seed.to_json(),
            "df_prediction": self.df_prediction,
            "df_mean": self.df_mean,
            "confidence_interval": {"low": self.confidence_interval[0], "high": self.confidence_interval[1]},
            "prediction_interval": {"low": self.prediction_interval[0], "high": self.prediction_interval[1]},
            "tolerance_interval": {"low": self.tolerance_interval[0], "high": self.tolerance_interval[1],
                                   "coverage": self.coverage, "k": self.tolerance_k},
        }


def confirmation_intervals(
    fit: SurfaceFit,
    coded_point: Mapping[str, float] | Any,
    m: int = 1,
    alpha: float = 0.05,
    tolerance_coverage: float = 0.99,
    per_point: int = 1,
    seed: SeedVariance | None = None,
) -> ConfirmationIntervals:
    """Confidence, prediction (mean of ``m`` runs) and tolerance intervals of ``fit`` at
    ``coded_point`` (a mapping factor -> coded value, or a sequence in factor order), at
    confidence ``1 - alpha``. Refuses a fit without residual degrees of freedom.

    ``per_point``: the fit's observations are means of this many runs (a surface fitted
    to point means over packing seeds); the prediction and tolerance intervals are then
    still for the mean of ``m`` single runs (their variance is ``per_point`` times a point
    mean's), the confidence interval is that of the mean response. ``seed``: the packing
    seed's variance component, for a fit to means over shared seeds whose intervals are
    for runs at fresh seeds (ignored when ``per_point`` is 1: each run's own seed is then
    in the residual)."""
    if not (isinstance(m, (int, np.integer)) and not isinstance(m, bool) and m >= 1):
        raise ConfigError(f"confirmation runs m must be a positive integer, got {m!r}")
    if not (isinstance(per_point, (int, np.integer)) and not isinstance(per_point, bool) and per_point >= 1):
        raise ConfigError(f"per_point must be a positive integer, got {per_point!r}")
    if not 0 < alpha < 1:
        raise ConfigError(f"interval alpha must be between 0 and 1, got {alpha!r}")
    if fit.df_resid < 1 or fit.std_dev is None or fit.xtx_inv is None:
        raise ConfigError(f"response {fit.response!r}: no residual degrees of freedom, so no intervals")
    if isinstance(coded_point, Mapping):
        missing = [n for n in fit.names if n not in coded_point]
        if missing:
            raise ConfigError(f"confirmation point: no coded value for factor(s) {missing}")
        x = np.array([float(coded_point[n]) for n in fit.names])
    else:
        x = np.asarray(coded_point, dtype=float).reshape(-1)
        if x.size != len(fit.names):
            raise ConfigError(f"confirmation point: expected {len(fit.names)} coded values, got {x.size}")
    if not np.all(np.isfinite(x)):
        raise ConfigError(f"confirmation point: coded values must be finite, got {x.tolist()}")
    x0 = fit.prediction_rows(x[None, :])[0]
    h = float(x0 @ np.asarray(fit.xtx_inv) @ x0)
    s = float(fit.std_dev)
    df = int(fit.df_resid)
    yhat = float(fit.predict(x[None, :])[0])
    b = per_point
    vb = seed.variance if (seed is not None and b > 1 and seed.df >= 1) else 0.0
    seed_df = seed.df if vb > 0 else 1
    var_mean = [(s * s * h, df), (vb / b, seed_df)]
    var_pred = [(s * s * (b / m + h), df), (vb * (1 / m + 1 / b), seed_df)]
    var_run = [(s * s * b, df), (vb, seed_df)]  # one run at a fresh seed
    total = lambda parts: sum(v for v, _ in parts)  # noqa: E731
    # a fit without residual scatter and no seed variance: nothing to pool, the fit's df
    dof = lambda parts: satterthwaite_df(parts) if total(parts) > 0 else float(df)  # noqa: E731
    df_mean, df_pred, df_run = dof(var_mean), dof(var_pred), dof(var_run)
    t = float(stats.t.ppf(1 - alpha / 2, df_pred))
    t_mean = float(stats.t.ppf(1 - alpha / 2, df_mean))
    se_mean = math.sqrt(total(var_mean))
    se_pred = math.sqrt(total(var_pred))
    # in units of single runs: SD s_run, leverage the mean response's variance over s_run^2
    s_run = math.sqrt(total(var_run))
    k = tolerance_factor(h / b if total(var_run) == 0 else total(var_mean) / total(var_run), df_run,
                         tolerance_coverage, 1 - alpha)
    nat = to_natural(fit.factors, x[None, :])[0]
    return ConfirmationIntervals(
        response=fit.response,
        coded={n: float(v) for n, v in zip(fit.names, x)},
        natural={n: float(v) for n, v in zip(fit.names, nat)},
        m=int(m),
        alpha=float(alpha),
        coverage=float(tolerance_coverage),
        predicted=yhat,
        df=df,
        std_dev=s,
        se_mean=se_mean,
        se_prediction=se_pred,
        t_critical=t,
        tolerance_k=k,
        seed=seed if (seed is not None and b > 1) else None,
        df_prediction=float(df_pred),
        df_mean=float(df_mean),
        confidence_interval=(yhat - t_mean * se_mean, yhat + t_mean * se_mean),
        prediction_interval=(yhat - t * se_pred, yhat + t * se_pred),
        tolerance_interval=(yhat - k * s_run, yhat + k * s_run),
    )
