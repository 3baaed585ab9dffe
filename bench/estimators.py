"""Which index estimator is the most precise: every picker and first-wave gate definition,
read again from the same finished seeds (no LIGGGHTS run).

    python bench/estimators.py DIR [DIR ...] [--label NAME]

Each DIR holds finished case directories of one case over several packing seeds (e.g. the
``cases/`` of an ``asdem noise`` work directory, or directories given one by one). For
each estimator configuration (detection fraction of the first wave x gate definition x
cycle hysteresis x picker) it prints, per index, the mean, SD and CV over the seeds
(JSON). Re-reading records keeps the realisation, so the configurations are compared on
the same seeds.

Its ``first_wave_margins`` say, per detection fraction, how close each record's reading
was to taking another lobe as its first wave (``first_wave_margin``, flagged under
``indices.min_first_wave_margin``), and on which records the first wave is another lobe
than at the default fraction: whether the flag marks the records whose reading moves.
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _common import arg_parser, emit  # noqa: E402

from orchestrator.errors import AsdemError  # noqa: E402
from orchestrator.evaluate import SEVERE_FLAGS, read_case_signal  # noqa: E402
from orchestrator.indices import GATES, PICKERS, IndexSettings, compute_indices, first_wave  # noqa: E402
from orchestrator.noise import summarize  # noqa: E402


DETECT_FRACTIONS = (0.01, 0.02, 0.05, 0.1, 0.2)
GATE_PERIODS = (8.0, 16.0)
RECORD_FLOORS = (0.002, 0.005, 0.01, 0.02)
CYCLE_HYSTERESES = (0.05, 0.1, 0.2)


def case_dirs(paths: list[Path]) -> list[Path]:
    out = []
    for p in paths:
        if not p.is_dir():
            continue
        if (p / "case.json").is_file():
            out.append(p)
        else:
            out.extend(sorted(d for d in p.iterdir() if (d / "case.json").is_file()))
    return out


def main() -> None:
    ap = arg_parser(__doc__)
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--label", default="")
    args = ap.parse_args()
    records, skipped = [], []
    for d in case_dirs(args.dirs):
        try:
            sig, wave, settings = read_case_signal(d)
        except AsdemError as exc:
            print(f"skipped {d}: {exc}", file=sys.stderr)
            continue
        path, freq = float(wave["path_length"]), float(wave["frequency"])
        severe = [f for f in compute_indices(sig, path, freq, settings).flags if f in SEVERE_FLAGS]
        if severe:
            # a packing that gives no usable record at the default settings (e.g. a soil
            # near jamming): counted, not compared
            skipped.append({"case": str(d), "flags": severe})
            continue
        records.append((d, sig, path, freq, settings))
    configs = {}
    variants = [({"detect_fraction": d, "gate_periods": g}, f"detect {d:g}, drive_periods gate {g:g}")
                for d, g in itertools.product(DETECT_FRACTIONS, GATE_PERIODS)]
    variants += [({"threshold_basis": "record_max", "threshold_floor": f, "gate_periods": 16.0},
                  f"threshold {f:g} x record max") for f in RECORD_FLOORS]
    variants.append(({"threshold_basis": "first_wave", "threshold_floor": 0.01, "gate_periods": 16.0},
                     "threshold 0.01 x first wave (the earlier default)"))
    # a cycle counts only swings past this fraction of the record's largest: a notch in a
    # lobe no longer ends the cycle-counting gates early
    variants += [({"detect_fraction": d, "cycle_hysteresis": h}, f"detect {d:g}, cycle hysteresis {h:g}")
                 for d, h in itertools.product(DETECT_FRACTIONS, CYCLE_HYSTERESES) if d >= 0.05]
    for changes, label in variants:
        per = {f"velocity_{p}": [] for p in PICKERS}
        per.update({f"frequency_{g}": [] for g in GATES})
        per["whole_record_frequency"] = []
        for _, sig, path, freq, settings in records:
            opts = IndexSettings.from_mapping({**settings, **changes})
            ind = compute_indices(sig, path, freq, opts)
            for p in PICKERS:
                per[f"velocity_{p}"].append(ind.pickers[p].velocity)
            for g in GATES:
                per[f"frequency_{g}"].append(ind.gates.get(g, (None, None, float("nan")))[2])
            per["whole_record_frequency"].append(ind.whole_record_frequency)
        configs[label] = {
            k: {key: summarize(v)[key] for key in ("n", "mean", "sd", "cv_pct")} for k, v in per.items()}
    emit({"benchmark": "estimators", "label": args.label, "seeds": [str(r[0]) for r in records],
          "skipped": skipped,
          "configurations": configs,
          "first_wave_margins": first_wave_margins(records)})


def first_wave_margins(records: list) -> dict:
    """Per detection fraction: each record's first-wave margin, its first peak and largest
    earlier lobe as fractions of A_max, whether it is flagged, and whether its first wave is
    another lobe than at the default fraction (its first peak at another time: the same
    lobe gives the same samples, hence the same time)."""
    default = IndexSettings.detect_fraction
    out = {}
    per_record, first_waves = {}, {}
    for d, sig, path, freq, settings in records:
        opts = {f: IndexSettings.from_mapping({**settings, "detect_fraction": f}) for f in DETECT_FRACTIONS}
        per_record[str(d)] = {f: compute_indices(sig, path, freq, o) for f, o in opts.items()}
        first_waves[str(d)] = {f: first_wave(sig.time, sig.force, sig.noise, o) for f, o in opts.items()}
    for f in DETECT_FRACTIONS:
        rows = {}
        for name, by_fraction in per_record.items():
            ind, ref = by_fraction[f], by_fraction[default]
            fw = first_waves[name][f]
            rows[name] = {
                "margin": ind.first_wave_margin,
                "first_peak_of_a_max": fw.amplitude / fw.record_max if fw else None,
                "largest_earlier_lobe_of_a_max": fw.precursor / fw.record_max if fw else None,
                "flagged": "first_wave_marginal" in ind.flags,
                "another_lobe_than_default": ind.first_peak_time != ref.first_peak_time,
                "first_peak_time": ind.first_peak_time,
                "first_wave_frequency": ind.dominant_frequency,
            }
        moved = [r for r in rows.values() if r["another_lobe_than_default"]]
        out[f"{f:g}"] = {"records": len(rows), "flagged": sum(r["flagged"] for r in rows.values()),
                         "another_lobe": len(moved), "another_lobe_flagged": sum(r["flagged"] for r in moved),
                         "per_record": rows}
    return out


if __name__ == "__main__":
    main()
