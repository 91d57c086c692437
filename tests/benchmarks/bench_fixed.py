"""Benchmark: the fixed cost of one simulate call from Python, bridgegen against the lean baseline (issue 26).

What a user pays per analysis besides the integration itself: options checked and marshalled,
buffers, the C call, the Result. Measured on the reference bridge (won2008 N-L, bench_lean.py's
model, record and outputs) with records so short that the integration is a few steps: the first
3 samples (0.02 s) and the first 0.5 s. Each call is timed alone (process CPU time and wall
time, ns clocks), bridgegen and lean interleaved call by call, warm (the model open, one call
of each before timing); medians over ``--calls`` calls, in microseconds.

Rows: bridgegen with the study's 7 requested outputs (energy off), bridgegen's default run
(every output, energy balance), each against the lean DOPRI5 at the same rtol (1e-6); the ratio
is bridgegen / lean. The lean baseline's call is a bare ctypes call (two pointers and a result
struct), its floor.

    python tests/benchmarks/bench_fixed.py [--calls 400]
"""
import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import bench_lean as BL                      # noqa: E402  (the model, the record, the lean build)
import generator as bridgegen                # noqa: E402

RTOL = 1e-6
SHORT = (("3 samples (0.02 s)", 3), ("0.5 s", None))


def timed(fn) -> tuple[int, int]:
    """(process CPU ns, wall ns) of one call of ``fn``."""
    c0, w0 = time.process_time_ns(), time.perf_counter_ns()
    fn()
    return time.process_time_ns() - c0, time.perf_counter_ns() - w0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--calls", type=int, default=400, help="timed calls of each variant (default 400)")
    args = ap.parse_args()

    class A:
        quick, records = True, 1
    t_start = time.time()
    with tempfile.TemporaryDirectory() as td:
        B = BL.Bench(A(), Path(td))
        rec = B.recs[0]
        opts = bridgegen.Options(method="dopri5", rtol=RTOL, atol=RTOL * 1e-2)
        rows = []
        for label, n in SHORT:
            n = n or int(round(0.5 / rec.dt)) + 1
            acc = rec.acc[:n].copy()
            variants = {
                "bg7": lambda: B.cm.simulate(acc, rec.dt, opts, outputs=BL.OUTPUTS),
                "bgall": lambda: B.cm.simulate(acc, rec.dt, opts),
                "lean": lambda: B.lean_run(0, RTOL, n=n),
            }
            for fn in variants.values():      # warm: buffers, tables, caches
                fn()
                fn()
            ts = {k: ([], []) for k in variants}
            for _ in range(args.calls):
                for k, fn in variants.items():
                    c, w = timed(fn)
                    ts[k][0].append(c)
                    ts[k][1].append(w)
            med = {k: (statistics.median(c) / 1e3, statistics.median(w) / 1e3) for k, (c, w) in ts.items()}
            steps = B.cm.simulate(acc, rec.dt, opts, outputs=BL.OUTPUTS).stats["steps"]
            rows.append((label, n, steps, med))
    print(f"fixed cost of one call, reference bridge {BL.VARIANT}, DOPRI5 rtol {RTOL:g}; medians of {args.calls} "
          "calls per variant, interleaved call by call; microseconds")
    print(f"{'record':<22}{'what':<40}{'CPU us':>10}{'wall us':>10}{'CPU ratio':>11}")
    for label, n, steps, med in rows:
        lean = med["lean"]
        for k, what in (("bg7", "bridgegen, 7 outputs (energy off)"), ("bgall", "bridgegen, default run (every output)"),
                        ("lean", "lean DOPRI5 (bare ctypes call)")):
            c, w = med[k]
            ratio = f"{c / lean[0]:11.2f}" if k != "lean" else f"{'':>11}"
            print(f"{label:<22}{what:<40}{c:10.1f}{w:10.1f}{ratio}")
        print(f"{'':<22}({n} samples, {steps} bridgegen steps)")
    print(f"(bench_fixed.py took {time.time() - t_start:.0f} s; load {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
