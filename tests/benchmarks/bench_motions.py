"""Benchmark: SIMQKE records (20 s at dt = 0.01 s, MOCT 2005 soil I, 0.3 g) and the response
spectra they cost, now and "before" (an older commit of generator/, exported from git into a
temporary folder and run in a child process), serially on one core. Times are CPU seconds of
the process (time.process_time), medians over the seeds, so that other work on a shared
machine disturbs them less.

    python tests/benchmarks/bench_motions.py                  # before = the commit before issue 15
    python tests/benchmarks/bench_motions.py --before HEAD~3  # any revision; --before none skips it
    python tests/benchmarks/bench_motions.py --suite          # also the study's suite of 60 records

Columns: ms per record (median), response spectra per record (median, all attempts), ms per
spectrum of the 300 control periods (min of 30), best iteration (median), lowest ordinate /
target over the 100 checking periods of compatibility() (worst record).
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
BEFORE = "77956a0"   # main just before the issue 15 work on records (response spectra, SIMQKE)
SEEDS = range(1, 12)


def measure() -> dict:
    """Runs in the process whose sys.path selects the code; returns the figures as a dict."""
    import numpy as np
    from generator.motions import simqke, spectra
    spec = spectra.moct2005(0.3, "I")
    count = [0]
    inner = simqke.response_spectrum

    def counted(*a, **k):
        count[0] += 1
        return inner(*a, **k)

    simqke.response_spectrum = counted
    simqke.generate(spec, 0)   # builds the spectrum kernel once
    ts, nsp, its, recs = [], [], [], []
    for seed in SEEDS:
        count[0] = 0
        t0 = time.process_time()
        rec, info = simqke.generate(spec, seed)
        ts.append(time.process_time() - t0)
        nsp.append(count[0])
        its.append(info["iterations"])
        recs.append(rec)
    comp = simqke.compatibility(recs, spec)
    a = np.ascontiguousarray(recs[0].acc)
    Tc = np.geomspace(0.045, 4.4, 300)
    per = {}
    backends = [("c", {})]
    if hasattr(spectra, "simd_available"):
        backends = [("c", {"sd_only": True}), ("c-portable", {"sd_only": True})]
    for b, kw in backends:
        tt = []
        for _ in range(30):
            t0 = time.process_time()
            spectra.response_spectrum(a, 0.01, Tc, 0.05, backend=b, **kw)
            tt.append(time.process_time() - t0)
        per[b] = min(tt)
    return {"record_ms": 1e3 * statistics.median(ts), "record_max_ms": 1e3 * max(ts),
            "spectra": statistics.median(nsp), "spectrum_ms": 1e3 * per["c"],
            "portable_ms": 1e3 * per.get("c-portable", per["c"]),
            "simd": bool(getattr(spectra, "simd_available", lambda: False)()),
            "iterations": statistics.median(its),
            "worst_min_ratio": min(p["min_ratio"] for p in comp["records"])}


def run_before(rev: str) -> dict | None:
    """measure() on generator/ as of ``rev``, in a child process (None if git cannot export it)."""
    with tempfile.TemporaryDirectory() as tmp:
        arch = subprocess.run(["git", "-C", str(REPO), "archive", rev, "generator"], capture_output=True)
        if arch.returncode != 0:
            print(f"before: cannot export {rev}: {arch.stderr.decode().strip()}")
            return None
        subprocess.run(["tar", "-x", "-C", tmp], input=arch.stdout, check=True)
        code = (f"import sys, json; sys.path.insert(0, {tmp!r}); sys.path.insert(1, {str(REPO / 'tests' / 'benchmarks')!r}); "
                "import bench_motions as b; print(json.dumps(b.measure()))")
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=dict(os.environ))
        if r.returncode != 0:
            print(f"before: {rev} failed:\n{r.stderr[-2000:]}")
            return None
        return json.loads(r.stdout.strip().splitlines()[-1])


def suite() -> None:
    from generator.motions import simqke, spectra
    t0 = time.process_time()
    worst, mean = 1e9, 1e9
    for li, pga in enumerate((0.1, 0.2, 0.3, 0.4, 0.5, 0.6)):
        s = spectra.moct2005(pga, "I")
        recs = simqke.suite(s, [2008 + 1000 * li + i for i in range(10)])
        c = simqke.compatibility([r for r, _ in recs], s)
        worst = min(worst, min(p["min_ratio"] for p in c["records"]))
        mean = min(mean, c["suite_mean_min_ratio"])
    print(f"suite of 60 records (6 PGAs x 10): {time.process_time() - t0:.2f} s CPU with the compatibility checks; "
          f"lowest ordinate / target in 0.05-4 s: {worst:.3f}; lowest suite mean / target: {mean:.3f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default=BEFORE, help="git revision for the 'before' column, or 'none'")
    ap.add_argument("--suite", action="store_true", help="also time the study's suite of 60 records")
    a = ap.parse_args()
    sys.path.insert(0, str(REPO))
    rows = [("now", measure())]
    if a.before != "none":
        b = run_before(a.before)
        if b:
            rows.insert(0, (f"before ({a.before})", b))
    print("SIMQKE, 20 s record at dt 0.01 s, MOCT 2005 soil I 0.3 g, seeds 1-11 (CPU time)")
    print(f"{'':22}{'ms/record':>10}{'max':>8}{'spectra':>9}{'ms/spectrum':>13}{'portable C':>12}"
          f"{'best it.':>10}{'worst ratio':>13}")
    for name, r in rows:
        print(f"{name:22}{r['record_ms']:10.1f}{r['record_max_ms']:8.1f}{r['spectra']:9.0f}{r['spectrum_ms']:13.2f}"
              f"{r['portable_ms']:12.2f}{r['iterations']:10.0f}{r['worst_min_ratio']:13.3f}")
    if len(rows) == 2:
        b, n = rows[0][1], rows[1][1]
        print(f"speed-up: {b['record_ms'] / n['record_ms']:.1f}x per record, "
              f"{b['spectrum_ms'] / n['spectrum_ms']:.1f}x per spectrum ({'AVX2' if n['simd'] else 'portable C'}), "
              f"{b['spectra'] / n['spectra']:.1f}x fewer spectra")
    if a.suite:
        suite()


if __name__ == "__main__":
    main()
