"""Benchmark: one spectrum-compatible 20 s record at dt = 0.01 s, and the study's suite of 60
(10 per PGA, 6 PGAs), serially on one core. Prints medians.

    python tests/benchmarks/bench_motions.py
"""
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))


def main():
    from generator.motions import simqke, spectra
    spec = spectra.moct2005(0.3, "I")
    simqke.generate(spec, 0)   # build the spectrum kernel once
    ts, its = [], []
    for seed in range(1, 12):
        t0 = time.perf_counter()
        _, info = simqke.generate(spec, seed)
        ts.append(time.perf_counter() - t0)
        its.append(info["iterations"])
    print(f"one record (20 s, dt 0.01 s): median {statistics.median(ts):.3f} s, max {max(ts):.3f} s, "
          f"median {statistics.median(its)} iterations")
    t0 = time.perf_counter()
    worst = 1e9
    for li, pga in enumerate((0.1, 0.2, 0.3, 0.4, 0.5, 0.6)):
        s = spectra.moct2005(pga, "I")
        suite = simqke.suite(s, [2008 + 1000 * li + i for i in range(10)])
        c = simqke.compatibility([r for r, _ in suite], s)
        worst = min(worst, min(p["min_ratio"] for p in c["records"]))
    print(f"suite of 60 records: {time.perf_counter() - t0:.1f} s (with the compatibility checks); "
          f"lowest ordinate / target in 0.05-4 s: {worst:.3f}")


if __name__ == "__main__":
    main()
