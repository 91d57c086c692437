"""Peaks of nonlinear outputs across a kink between samples (red team, issue 26's peak refinement).

The peak of a nonlinear output was the vertex of the parabola through three samples whenever the
middle one was a local extremum. Across a kink (a corner's regularised friction reversing and
saturating at mu N within a step) three samples hold no parabola: at RK4 dt = 1e-3 s the reported
peak of a corner's friction force was 2139 kN where the force can never exceed mu max(N) = 1797 kN.
The vertex is now checked on the step's interpolant (peak_point / vertex_value in bg_integrator.c).
"""
from __future__ import annotations

from pathlib import Path

import pytest

from generator.build.model import load_model
from generator.motions import simqke, spectra
from generator.runtime import Options

SINGLE = Path(__file__).resolve().parents[1] / "examples" / "skew_single" / "bridge.toml"


@pytest.fixture(scope="module")
def pair():
    """The red team's pair: `bridgegen motions --pga 0.3 --components 2 --ratio-y 0.85 --duration 5`, seed 1."""
    rec, _ = simqke.generate_pair(spectra.moct2005(0.3, "I"), 1, simqke.SimqkeOptions(duration=5.0), "pair", 0.85)
    return rec


@pytest.mark.parametrize("opts", [dict(method="rk4", dt=1e-3), dict(method="rk4", dt=5e-4), dict(method="dopri5")])
def test_a_friction_force_peak_never_exceeds_mu_times_the_largest_normal_force(pair, opts):
    cm = load_model(SINGLE, "skew30")
    mu = cm.defaults()["mu_joint"]
    r = cm.simulate(pair, pga=0.5, options=Options(**opts))
    pairs = [(n, n[: -len(".friction.force")] + ".force") for n in cm.output_names if n.endswith(".friction.force")]
    assert pairs
    worst = 0.0
    for f, nf in pairs:
        bound = mu * max(r.peak(nf)["max"], 0.0)      # |F| = mu max(N, 0) |tanh| <= mu max_t N
        if bound == 0.0:                               # a corner never in contact carries no friction
            assert r.peak(f)["absmax"] == 0.0, f
            continue
        worst = max(worst, r.peak(f)["absmax"] / bound)
    # measured 1 + 6.7e-16, 1 + 8.9e-16, 1.0 (rk4 1e-3, rk4 5e-4, dopri5: the force saturates at the largest
    # N, to the rounding of mu N tanh); the parabola's vertex gave 1.19 and 1.11 at rk4 1e-3 and 5e-4
    assert worst <= 1.0 + 1e-14
    assert worst > 0.9            # the corners slide: the bound is nearly reached


WON = Path(__file__).resolve().parents[1] / "examples" / "won2008" / "bridge.toml"


@pytest.mark.parametrize("rtol", [1e-6, 1e-10])
def test_a_peak_holds_every_value_the_run_passes_through_after_an_event(won, record, rtol):
    """The outputs of the restart state in its new modes were left out of the peaks whenever a
    disarmed guard sat below 0 by round-off (the new mode's own guard, -5e-20 after a backfill's
    switch from active to passive: half of the restarts). The backfill's damping force jumps up at
    that switch (c to c / sqrt(ratio_active)) and decays: its peak read 825.11 kN at rtol 1e-10
    (823.44 at 1e-6 on the guards' general path) while the run passed through 826.14 kN at
    1.928045 s. Every nonlinear output's peak now holds its own sampled history (2 s at 1e-5 s):
    measured excess 0 at both tolerances (1.2e-3 of the peak before, at 1e-10)."""
    import numpy as np
    cm = won("N-L")
    rec = record(0.4, 1)
    n = int(2.0 / rec.dt)
    nonlinear = [name for i, name in enumerate(cm.output_names) if not cm.model_struct.y_linear[i]]
    assert "backfill.A2.damping" in nonlinear
    r = cm.simulate(rec.acc[:n], rec.dt, Options(rtol=rtol, atol=rtol * 1e-2, out_dt=1e-5), sample=nonlinear)
    worst = 0.0
    for name in nonlinear:
        y, pk = r.series(name), r.peak(name)
        scale = max(pk["absmax"], 1e-300)
        worst = max(worst, (np.max(y) - pk["max"]) / scale, (pk["min"] - np.min(y)) / scale)
    assert worst < 1e-8, worst
    assert r.peak("backfill.A2.damping")["max"] == pytest.approx(826.1386, rel=1e-5)   # rtol 1e-10: 826.13859


REAL = Path(__file__).resolve().parents[1] / "examples" / "records_real"


@pytest.mark.parametrize("variant, record, pga, duration, rtol, name, side, before", [
    # a backfill's damping force just after its switch to passive: the maximum between the restart
    # and the first scan point (the samples fall away from the segment's start)
    ("L-C2", "A-ELC180.AT2", 0.5, 9.7, 1e-6, "backfill.A2.damping", "max", 2444.1545),
    # a contact force's maximum 0.1 ms before a bearing's event (the samples rise into its end)
    ("N-L", "RIO270.AT2", 0.6, 7.6, 1e-8, "joint.P2-A2.force", "max", 16890.779),
    # a linear output (a Kelvin damping force): its extremum on the dense output, not the Hermite's
    ("N-L", "TAP094-E.AT2", 0.6, 17.2, 1e-6, "footing_rocking.P1.damping", "min", -44.5975),
])
def test_peaks_at_the_ends_of_a_mode_segment_and_of_linear_outputs(won, variant, record, pga, duration, rtol, name,
                                                                   side, before):
    """Red team: three peaks read 7.3e-5, 1.1e-5 and 1.0e-4 of their value away from a tight run
    (the values in `before`, for the record; not asserted: they test no current code): an extremum inside the first or the last sample interval of a mode
    segment, which the middle-sample test cannot see, and a linear output's extremum taken on the
    cubic Hermite of (y, dy/dt). Now each is within 1e-6 of rtol 1e-11 (measured 9.7e-8, 5.7e-8,
    5.3e-8)."""
    from generator.motions.records import read_record
    cm = won(variant)
    rec = read_record(REAL / record).scaled_to_pga(pga)
    r = cm.simulate(rec, duration=duration, rtol=rtol)
    ref = cm.simulate(rec, duration=duration, rtol=1e-11)
    got, tight = r.peak(name)[side], ref.peak(name)[side]
    assert abs(got - tight) < 1e-6 * abs(tight), (got, tight)


def test_sampled_friction_forces_stay_at_mu_n_up_to_an_event(won):
    """Red team: a movable bearing's band force sampled 0.98 us before its band->slip event read
    147.170 kN for mu N = 147.15 (1.4e-4 over): the samples of an event step came from the attempted
    step's interpolant, which had passed the band edge before the step map reached it. They come
    from the redo step's own dense output now, the solution that reaches the event state: measured
    excess 0 over the whole record (all three movable bearings, out_dt 1e-4 s)."""
    import numpy as np
    from generator.motions.records import read_record
    cm = won("L-C2")
    rec = read_record(REAL / "A-ELC180.AT2").scaled_to_pga(0.6)
    names = [f"bearing.{b}.force" for b in ("S1.P1", "S2.P2", "S3.A2")]
    r = cm.simulate(rec, sample=names, out_dt=1e-4)
    muN = 0.05 * 600.0 * 9.81 / 2
    worst = max(float(np.max(np.abs(r.series(n)))) for n in names) / muN - 1
    assert worst < 1e-9, worst
