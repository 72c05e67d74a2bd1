#!/usr/bin/env python3
"""Throughput of the robustness study on a local dask cluster: 1 worker against 2 workers.

Same run, same study (the 'model' calibration, the shipped uncertainty, the thesis' Table 1
settings so that no tuning is timed, PPF and RFC at 2.8 / 5.7 / 8.5 deg, a fixed seed):
for each worker count a local cluster is started and warmed up (the workers import the project
on their first task; not timed), then the sample evaluation of :func:`robustness_response`
(``RobustnessResult.elapsed_s``: map, compute, gather) is timed ``--repeats`` times.  Reported:
the median samples/s per worker count, their ratio, whether both gave the same numbers, and the
1-minute load average at the start and the end (on a shared machine the absolute rates move with
the load; the ratio is taken within one run).  The last line is ``key=value`` figures.

Usage: ``.venv/bin/python benchmarks/robustness.py [--samples 32] [--repeats 3]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexhinge_robustness.cluster import study_client  # noqa: E402
from flexhinge_robustness.study import robustness_response  # noqa: E402
from flexhinge_tuning.thesis import TABLE_1  # noqa: E402

LAWS = ("ppf", "rfc")


def _study(client, samples: int, seed: int):
    return robustness_response(
        client,
        "model",
        LAWS,
        samples,
        None,
        seed=seed,
        settings={law: TABLE_1[law] for law in LAWS},
    )


def timed_rates(workers: int, samples: int, repeats: int, seed: int):
    """Median samples/s over ``repeats`` studies on a fresh local cluster, and the last result."""
    with study_client(workers=workers) as client:
        _study(client, 2 * workers, seed + 1)  # warm-up: imports on every worker
        rates, result = [], None
        for _ in range(repeats):
            result = _study(client, samples, seed)
            rates.append(samples / result.elapsed_s)
            print(f"  {workers} worker(s): {samples} samples in {result.elapsed_s:.2f} s")
    return statistics.median(rates), rates, result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    load_start = os.getloadavg()[0]
    one, rates_1, r1 = timed_rates(1, args.samples, args.repeats, args.seed)
    two, rates_2, r2 = timed_rates(2, args.samples, args.repeats, args.seed)
    load_end = os.getloadavg()[0]
    same = all(
        np.array_equal(getattr(r1, name), getattr(r2, name), equal_nan=name != "stable")
        for name in ("stable", "peak_reduction_db", "h2_reduction", "inv_ms")
    )
    per_sample = len(LAWS) * len(r2.deflections_deg)
    print(
        f"1 worker {one:.2f} samples/s, 2 workers {two:.2f} samples/s (x{two / one:.2f}); "
        f"{per_sample} closed-loop evaluations per sample; same numbers: {same}; "
        f"load average {load_start:.1f} -> {load_end:.1f} on {os.cpu_count()} cores"
    )
    figures = {
        "samples_per_s_1_worker": f"{one:.3f}",
        "samples_per_s_2_workers": f"{two:.3f}",
        "speedup_2_vs_1": f"{two / one:.2f}",
        "est_1000_samples_2_workers_s": f"{1000 / two:.0f}",
        "samples": str(args.samples),
        "repeats": str(args.repeats),
        "same_numbers": str(same).lower(),
        "load_avg_start": f"{load_start:.1f}",
        "load_avg_end": f"{load_end:.1f}",
    }
    print(" ".join(f"{k}={v}" for k, v in figures.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
