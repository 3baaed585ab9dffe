"""What is recorded: the receiver's force against its time derivative, on the same runs.

    python bench/recorded.py WORKDIR [WORKDIR ...]

For every finished case under each WORKDIR/cases/ (an `asdem noise` study, say), the
indices of the recorded receiver force and of its time derivative dF/dt (what a
transducer that responds to the rate of loading would see). No LIGGGHTS run: both come
from the same records, so the comparison is paired, seed by seed: per index the mean of
the per-seed ratio derivative / force and its 95 % confidence interval. (The pressure over
a whole-wall receiver is the force over a constant area: the same indices.) JSON.
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _common import arg_parser, emit  # noqa: E402

from orchestrator.casedir import read_run_record  # noqa: E402
from orchestrator.evaluate import read_case_signal  # noqa: E402
from orchestrator.indices import IndexSettings, compute_indices  # noqa: E402

INDICES = ("velocity", "dominant_frequency", "whole_record_frequency")


def derivative(signal):
    """The signal with its force replaced by dF/dt (N/s), its pre-trigger noise recomputed."""
    d = np.gradient(np.asarray(signal.force, dtype=float), np.asarray(signal.time, dtype=float))
    pre = np.asarray(signal.time) < 0
    noise = float(np.sqrt(np.mean(d[pre] ** 2))) if pre.any() else 0.0
    return replace(signal, force=d, noise=noise, baseline=0.0)


def both(case_dir: Path) -> dict[str, dict[str, float | None]]:
    sig, wave, settings = read_case_signal(case_dir)
    opts = IndexSettings.from_mapping(settings)
    out = {}
    for name, s in (("force", sig), ("derivative", derivative(sig))):
        ind = compute_indices(s, float(wave["path_length"]), float(wave["frequency"]), opts).to_json()
        out[name] = {k: ind.get(k) for k in INDICES}
    return out


def paired(ratios: list[float]) -> dict:
    r = np.asarray([x for x in ratios if x is not None and math.isfinite(x)])
    if r.size < 2:
        return {"n": int(r.size)}
    half = float(stats.t.ppf(0.975, r.size - 1) * r.std(ddof=1) / math.sqrt(r.size))
    return {"n": int(r.size), "mean_ratio": float(r.mean()), "ci": [float(r.mean() - half), float(r.mean() + half)],
            "min": float(r.min()), "max": float(r.max())}


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("workdirs", type=Path, nargs="+")
    args = ap.parse_args()
    result = {}
    for workdir in args.workdirs:
        rows = []
        for d in sorted((workdir / "cases").iterdir()):
            record = read_run_record(d)
            if record is None or not record.ok:
                continue
            rows.append({"case_id": d.name, **both(d)})
        ratios = {k: paired([r["derivative"][k] / r["force"][k] if r["force"][k] and r["derivative"][k] else None
                             for r in rows]) for k in INDICES}
        result[str(workdir)] = {"cases": len(rows), "derivative_over_force": ratios, "rows": rows}
    emit({"benchmark": "recorded", "studies": result})


if __name__ == "__main__":
    main()
