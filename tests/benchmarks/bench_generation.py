"""Benchmark: derive + emit + compile, for the reference bridge and for layouts of 3 to 30
spans (generation must grow about linearly with the span count). Fresh build cache.

    python tests/benchmarks/bench_generation.py
"""
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))


def phases(net, backend="c"):
    from generator import build, emit_c, ir, mechanics
    t = {}
    t0 = time.perf_counter()
    sm = mechanics.derive(net)
    t["derive"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    m = ir.build(sm)
    t["ir+cse"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    files = emit_c.render_files(m)
    t["render"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    P = m.prefix
    build.build_library(P, files, [f"{P}.c", f"{P}_bind.c", "bg_integrator.c"])
    t["compile"] = time.perf_counter() - t0
    t["total"] = sum(t.values())
    return t, len(sm.coords), len(m.states)


def main():
    os.environ["BRIDGEGEN_CACHE"] = tempfile.mkdtemp(prefix="bgbench-")
    from generator import topology
    from layouts import layout
    print(f"{'layout':<22}{'dofs':>6}{'states':>8}" + "".join(f"{k:>10}" for k in
                                                          ("derive", "ir+cse", "render", "compile", "total")) + "  (s)")
    t, n, nx = phases(topology.load(REPO / "examples/won2008/bridge.toml", "N-L"))
    print(f"{'won2008 N-L':<22}{n:6d}{nx:8d}" + "".join(f"{t[k]:10.3f}" for k in
                                                      ("derive", "ir+cse", "render", "compile", "total")))
    rows = []
    for spans in (3, 6, 10, 20, 30):
        net = topology.load_dict(layout(spans, ["FM"] * spans, [True] * (spans - 1)))
        t, n, nx = phases(net)
        rows.append((spans, t["total"]))
        print(f"{f'{spans} spans':<22}{n:6d}{nx:8d}" + "".join(f"{t[k]:10.3f}" for k in
                                                            ("derive", "ir+cse", "render", "compile", "total")))
    (s0, t0), (s1, t1) = rows[1], rows[-1]
    print(f"growth from {s0} to {s1} spans: x{t1 / t0:.1f} time for x{s1 / s0:.1f} spans")


if __name__ == "__main__":
    main()
