"""Benchmark: the shared C integrator against scipy.integrate.solve_ivp (RK45, NumPy
right-hand side) on the same model, record and tolerance; and the adaptive method's accuracy
against the paper's RK4 on the reference bridge. Prints medians and ratios.

    python tests/benchmarks/bench_integrator.py
"""
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))


def two_masses_numpy(cm, acc, dt, rtol):
    """The two-masses-with-gap network in NumPy, events by terminal restarts (solve_ivp)."""
    from scipy.integrate import solve_ivp
    v = cm.defaults()
    m1, m2, k1, k2, z, gap, S, e = (v[k] for k in ("m1", "m2", "k1", "k2", "zeta", "gap", "S", "e"))
    c1, c2 = 2 * z * math.sqrt(k1 * m1), 2 * z * math.sqrt(k2 * m2)
    le = math.log(e)
    C = 2 * (-le / math.sqrt(math.pi**2 + le**2)) * math.sqrt(S * m1 * m2 / (m1 + m2))
    t = dt * np.arange(len(acc))
    M = np.array([m1, m2])
    K = np.array([[k1, 0], [0, k2]])
    Cm = np.array([[c1, 0], [0, c2]])

    def f(tt, y, contact):
        q, qd = y[:2], y[2:]
        F = S * (q[0] - q[1] - gap) + C * (qd[0] - qd[1]) if contact else 0.0
        fe = -M * np.interp(tt, t, acc) - K @ q - Cm @ qd + np.array([-F, F])
        return np.concatenate([qd, fe / M])

    def ev(tt, y, contact):
        return y[0] - y[1] - gap
    ev.terminal = True
    y, t0, contact, calls = np.zeros(4), 0.0, False, 0
    while t0 < t[-1]:
        ev.direction = -1 if contact else 1
        sol = solve_ivp(f, (t0, t[-1]), y, args=(contact,), method="RK45", rtol=rtol, atol=rtol * 1e-2, events=ev)
        calls += sol.nfev
        if sol.status != 1:
            break
        t0, y, contact = sol.t_events[0][0], sol.y_events[0][0], not contact
    return calls


def timeit(fn, n):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main():
    from generator import topology
    from generator.model import compile_network, load_model
    from generator.motions import simqke, spectra
    from generator.runtime import Options
    rec, _ = simqke.generate(spectra.moct2005(0.4, "I"), 3)
    cm = compile_network(topology.load(REPO / "examples/networks/two_masses_gap.toml"))
    acc = rec.acc * 0.5
    rtol = 1e-6
    t_ivp = timeit(lambda: two_masses_numpy(cm, acc, rec.dt, rtol), 3)
    t_bg = timeit(lambda: cm.simulate(acc, rec.dt, Options(method="dopri5", rtol=rtol, atol=rtol * 1e-2)), 9)
    r = cm.simulate(acc, rec.dt, Options(method="dopri5", rtol=rtol, atol=rtol * 1e-2))
    print(f"two oscillators with a pounding gap, 20 s record, rtol {rtol:g}: {r.stats['events']} events")
    print(f"{'integrator':<44}{'median wall (ms)':>18}")
    print(f"{'scipy solve_ivp RK45 + NumPy rhs + events':<44}{t_ivp * 1e3:18.1f}")
    print(f"{'bridgegen DOPRI5 (C, generated model)':<44}{t_bg * 1e3:18.2f}")
    print(f"speed-up: {t_ivp / t_bg:.0f}x")
    print()
    names = ["unit.A1", "unit.P1", "unit.P2", "unit.A2", "joint.A1-P1", "joint.P1-P2", "joint.P2-A2"]
    print("reference bridge, 20 s record at 0.4 g: DOPRI5 peaks against RK4 at dt = 2e-5 s")
    print(f"{'variant':<8}{'rtol':>8}{'wall (ms)':>11}{'RK4 wall (s)':>14}{'max |peak err|':>16}")
    for variant in ("N-L", "L-C1", "L-C2"):
        m = load_model(REPO / "examples/won2008/bridge.toml", variant)
        ref = m.simulate(rec.acc, rec.dt, Options(method="rk4", dt=2e-5))
        for tol in (1e-6, 1e-7, 1e-8):
            res = m.simulate(rec.acc, rec.dt, Options(method="dopri5", rtol=tol))
            err = max(abs(res.peak(n)["absmax"] / ref.peak(n)["absmax"] - 1) for n in names)
            w = timeit(lambda: m.simulate(rec.acc, rec.dt, Options(method="dopri5", rtol=tol)), 5)
            print(f"{variant:<8}{tol:8.0e}{w * 1e3:11.1f}{ref.stats['wall_s']:14.3f}{err:16.2e}")


if __name__ == "__main__":
    main()
