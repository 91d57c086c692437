"""Two wrong answers RK4 gave without a word (red team), now right or said.

1. RK4's peaks of a nonlinear output between step ends are taken on the interpolant that holds
them: a vertex that lies in the previous step on that step's own cubic Hermite, never on the
current step's polynomial continued back across its start.

Red team: a restrainer (k 5e4 kN/m, no slack, F_y = 300 kN, alpha 0) on a 600 t oscillator
(T = 1 s) under RK4 at dt = 0.01 s reported a peak force of 300.78 kN, a value the run never
took: each unload starts a mode segment at the force's maximum, and the vertex of the segment's
first interval, 0.83 of a step before the current step's start, was read on the current step's
Hermite extrapolated there (the previous step was not kept under RK4). 31 of 72 runs (6 records,
2 PGAs, 3 steps) showed such a phantom, up to 0.78 kN; after the fix none (the largest excess over
F_y 2.6e-10 kN).

2. A new extreme found between step ends on an interpolant is taken only where the current modes
hold there (no armed guard below 0): a friction bearing's RK4 peak read 148.73 kN for mu N =
147.15 on the cubic Hermite past a band -> slip the step-end checks missed (red team 2).

3. A run whose energy balance does not close warns (the last test).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nets import sdof
from generator.build.model import compile_network
from generator.motions import simqke, spectra

FY = 300.0


@pytest.fixture(scope="module")
def cable_osc():
    law = {"type": "restrainer", "k": 5e4, "slack": 0.0, "Fy": FY, "alpha": 0.0, "du": 1e3}
    return compile_network(sdof(m=600.0, T=1.0, zeta=0.02, name="rk4_prev_cable",
                                extra_elements=[{"name": "cable", "law": law, "deformation": "-u"}]))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_rk4_peaks_of_a_yielding_cable_stay_on_the_envelope(cable_osc, seed):
    """Under RK4 at dt 0.01 and 0.005 s the cable's reported peak force is at most F_y (the
    envelope, alpha = 0; every mode's force is <= F_y by the law) and at least the largest value of
    its own series at 1e-3 s. Measured excess over F_y <= 2.6e-10 kN (72 runs); tolerance 3e-9 kN.
    Before the fix: 0.781, 0.183 and 0.151 kN above F_y on seeds 1, 2, 3 (pga 1.0 g, dt 0.01 s).
    (The red team's sweep was 72 runs; each case here runs 4.)"""
    rec, _ = simqke.generate(spectra.moct2005(0.3, "I"), seed)
    worst = []
    for pga in (0.5, 1.0):
        for dt in (0.01, 0.005):
            r = cable_osc.simulate(rec.acc, rec.dt, pga=pga, method="rk4", dt=dt, sample=["cable.force"],
                                   out_dt=1e-3)
            p = r.peak("cable.force")
            worst.append((p["max"] - FY, pga, dt, p["t_max"]))
            assert p["max"] >= r.series("cable.force").max() - 1e-9
    exc = max(worst)
    assert exc[0] <= 3e-9, f"peak above F_y by {exc[0]:.4g} kN (pga {exc[1]} g, dt {exc[2]} s, t {exc[3]:.6f} s)"


def test_rk4_peaks_of_a_friction_bearing_stay_at_its_capacity():
    """won2008 L-C1 under SIMQKE seed 1 at 0.3 g, 10 s, RK4 at dt 1e-3 s: every bearing force with a
    capacity mu N = 147.15 kN peaks at most there (the step ends never exceed it). Before: 148.73 kN
    (bearing.S1.P1, the Hermite of the step before a missed band -> slip, 2d1d36c extrapolating the
    current step: 147.39). Measured excess on this one run 4.5e-9 kN (a sweep of 48 runs, 3 variants,
    4 steps, 2 records, 2 PGAs, outside the suite: 0.0000 to four decimals); tolerance 5e-8 kN."""
    import generator as bg
    m = bg.load(str(Path(__file__).resolve().parents[1] / "examples/won2008/bridge.toml"), "L-C1")
    rec, _ = simqke.generate(spectra.moct2005(0.3, "I"), 1)
    r = m.simulate(rec.acc, rec.dt, method="rk4", dt=1e-3, duration=10.0)
    mun = m.defaults()["mu"] * 2943.0        # N: half a span's weight, 2943 kN (the builder's, examples/won2008)
    # the movable (friction) bearings: each span's right one (examples/won2008/bridge.toml: F M per span)
    names = ["bearing.S1.P1.force", "bearing.S2.P2.force", "bearing.S3.A2.force"]
    worst = max(max(r.peak(n)["max"], -r.peak(n)["min"]) for n in names)
    assert worst <= mun + 5e-8, f"a bearing force peaks at {worst:.6f} kN for mu N = {mun}"


def test_a_run_whose_energy_balance_does_not_close_says_so():
    """Red team: a stiff cable (k 4e7 kN/m, slack 0.02 m, F_y 1500 kN) under RK4 at dt 0.01 s: its
    yield guard went negative and back inside one step, the force read 78309 kN, exit 0, no word;
    the RK4 check at rest cannot see a cable that is slack there. The run's energy balance closed
    to 0.19: such a run now warns (BALANCE_WARN 1e-3). The same record at dt 0.005 s closes to
    9.8e-7 and gives F_y (9.4e-10 kN above it): no warning (the largest balance of 15 correct runs, RK4 0.01-2e-4 s and
    DOPRI5: 5.6e-6)."""
    import warnings
    law = {"type": "restrainer", "k": 4e7, "slack": 0.02, "Fy": 1500.0, "alpha": 0.0, "du": 1e3}
    cm = compile_network(sdof(m=600.0, T=1.0, zeta=0.02, name="rk4_stiff_cable",
                              extra_elements=[{"name": "cable", "law": law, "deformation": "-u"}]))
    rec, _ = simqke.generate(spectra.moct2005(0.3, "I"), 3)
    with pytest.warns(UserWarning, match=r"energy balance closes only to 0\.\d+ of its largest term.*rk4 at dt = 0\.01"):
        r = cm.simulate(rec.acc, rec.dt, pga=1.0, method="rk4", dt=0.01)
    assert r.energy()["balance_error"] > 0.1 and r.peak("cable.force")["max"] > 1e4      # the wrong answer
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = cm.simulate(rec.acc, rec.dt, pga=1.0, method="rk4", dt=0.005)
    assert r.energy()["balance_error"] < 1e-5 and abs(r.peak("cable.force")["max"] - 1500.0) < 1e-8


def test_the_balance_note_of_a_loose_dopri5_run_at_the_default_atol():
    """Red team: the note formatted opts.atol, None when atol is left to its default, so any loose
    DOPRI5 run without --atol stopped with a TypeError (exit 3) instead of the note. It names the
    atol the run used (rtol/100). Measured: the reference bridge L-C1, 10 s at 0.3 g, rtol 0.1:
    balance 0.048; at rtol 1e-6: 3.1e-6, no note."""
    from conftest import WON
    from generator.build.model import load_model
    import warnings
    cm = load_model(WON, "L-C1")
    rec, _ = simqke.generate(spectra.moct2005(0.3, "I"), 1)
    with pytest.warns(UserWarning, match=r"closes only to 0\.0\d+ .*dopri5 at rtol = 0\.1, atol = 0\.001:"):
        r = cm.simulate(rec.acc[:1001], rec.dt, rtol=0.1)
    assert r.energy()["balance_error"] > 1e-2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = cm.simulate(rec.acc[:1001], rec.dt, rtol=1e-6)
    assert r.energy()["balance_error"] < 3e-5
