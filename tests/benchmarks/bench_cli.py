"""Whole-process cost of the CLI on a cached model, side by side with interpreter start-up.

Run on demand: ``python tests/benchmarks/bench_cli.py [REPEATS]``. Prints medians (s) of

* ``python -c pass`` and ``python -c "import numpy"`` (the floor),
* ``bridgegen simulate`` of the reference bridge on a short record, model cached (the
  input-keyed cache: no sympy, no derivation), and the first (uncached) call,
* ``bridgegen.load()`` in-process on a cached model (the API's open),

and the ratio of the cached simulate to the floor (issue 14 target: ~2x).
"""
from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
WON = REPO / "examples" / "won2008" / "bridge.toml"


def timed(cmd, env, n):
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 7
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "BRIDGEGEN_CACHE": str(Path(tmp) / "cache")}
        rec = Path(tmp) / "r.txt"
        rec.write_text("".join(f"{0.01 * i:.2f} {((i * 37) % 19 - 9) * 0.3:.3f}\n" for i in range(500)))
        sim = [py, "-m", "generator", "simulate", str(WON), "--record", str(rec), "--json"]
        t_first = timed(sim, env, 1)
        rows = [("python -c pass", timed([py, "-c", "pass"], env, n)),
                ("python -c 'import numpy'", timed([py, "-c", "import numpy"], env, n)),
                ("bridgegen simulate, first call (derive + build)", t_first),
                ("bridgegen simulate, cached model", timed(sim, env, n))]
        load = [py, "-c", "import time, sys; sys.path.insert(0, '.'); t = time.perf_counter(); import generator as b; "
                f"m = b.load({str(WON)!r}); print(time.perf_counter() - t, 'sympy' in sys.modules)"]
        r = subprocess.run(load, env=env, cwd=REPO, capture_output=True, text=True, check=True)
        t_load, sympy_loaded = r.stdout.split()
    print(f"{'what':<52}{'median s':>10}")
    for what, t in rows:
        print(f"{what:<52}{t:10.3f}")
    print(f"{'bridgegen.load() of a cached model (in-process)':<52}{float(t_load):10.4f}  sympy imported: {sympy_loaded}")
    floor = rows[1][1]
    print(f"cached simulate / (interpreter + numpy): {rows[3][1] / floor:.2f}x")


if __name__ == "__main__":
    main()
