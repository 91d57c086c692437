"""Any SciPy solver with the event rules of the C integrator (issue 24 item 4):
``simulate(..., method="scipy:<solver>")`` gives the same events (counts by name) and the same
peaks as native DOPRI5 at a tight tolerance, and says which step limit it set."""
import numpy as np
import pytest

from conftest import REPO, WON

pytest.importorskip("scipy", reason="the scipy: methods need scipy")

TWO_SPAN = REPO / "examples" / "two_span" / "bridge.toml"
RTOL = 1e-10
PEAK_REL = 1e-5      # the requirement; measured errors are written beside each case


def _worst(nat, res):
    """The largest relative difference of the peak |value| over every output (those above 1e-12)."""
    worst, name = 0.0, None
    for n in nat.peak_names:
        a, b = nat.peak(n)["absmax"], res.peak(n)["absmax"]
        if a > 1e-12:
            e = abs(a - b) / a
            if e > worst:
                worst, name = e, n
    return worst, name


@pytest.fixture(scope="module")
def two_span():
    from generator.build.model import load_model
    return load_model(TWO_SPAN)


@pytest.fixture(scope="module")
def two_span_run(two_span, record):
    rec = record(0.4, 1)
    acc = rec.acc[: int(2.5 / rec.dt) + 1]
    nat = two_span.simulate(acc, rec.dt, rtol=RTOL)
    assert sum(nat.events.values()) >= 20          # the run has contact and friction events to match
    return acc, rec.dt, nat


# measured on this layout, 2.5 s of the 0.4 g SIMQKE record (seed 1), 40 events: worst peak difference
# LSODA 2.9e-8, DOP853 3.4e-8 (footing_sway.P1.damping); event times 1.8e-10 s and 4.8e-9 s
@pytest.mark.parametrize("solver", ["LSODA", "DOP853"])
def test_scipy_solver_matches_native_events_and_peaks_on_two_span(two_span, two_span_run, solver):
    acc, dt, nat = two_span_run
    res = two_span.simulate(acc, dt, rtol=RTOL, method=f"scipy:{solver}")
    assert res.method == f"scipy:{solver}"
    assert res.events == nat.events
    assert [e[2] for e in res.event_log] == [e[2] for e in nat.event_log]
    t_nat = np.array([e[0] for e in nat.event_log])
    t_sp = np.array([e[0] for e in res.event_log])
    assert np.max(np.abs(t_nat - t_sp)) < 1e-7                      # measured 1.8e-10 (LSODA), 4.8e-9 s (DOP853)
    worst, name = _worst(nat, res)
    assert worst < PEAK_REL, (worst, name)
    # the same Result: peaks with times, energy balance, final state
    e_nat, e_sp = nat.energy(), res.energy()
    assert e_sp["balance_error"] < 1e-6 and abs(e_sp["input"] - e_nat["input"]) <= 1e-6 * abs(e_nat["input"])
    assert np.allclose(res.x_final, nat.x_final, rtol=1e-4, atol=1e-8)
    for n in ("unit.A1", "unit.P1") if "unit.A1" in nat.peak_names else nat.peak_names[:2]:
        assert res.peak(n)["t_absmax"] == pytest.approx(nat.peak(n)["t_absmax"], abs=2e-3)
    # the step limit is set and said
    assert res.stats["max_step"] == pytest.approx(dt)
    assert "max_step" in res.stats["note"] and "2 ms" in res.stats["note"]


def test_scipy_sampled_histories_match_native(two_span, two_span_run):
    acc, dt, nat0 = two_span_run
    acc = acc[: int(1.0 / dt) + 1]
    name = nat0.peak_names[0]
    nat = two_span.simulate(acc, dt, rtol=RTOL, sample=[name])
    res = two_span.simulate(acc, dt, rtol=RTOL, sample=[name], method="scipy:LSODA")
    assert np.array_equal(res.t, nat.t)
    scale = np.max(np.abs(nat.series(name)))
    assert np.max(np.abs(res.series(name) - nat.series(name))) < 1e-8 * scale   # measured 2.9e-10 of the peak


def test_scipy_runs_meet_the_native_record_rules(two_span, two_span_run):
    """t0 = 1e300 / NaN and a one-sample record returned zero peaks and 0 steps (review): the same
    refusals as the native integrator."""
    from generator.common.errors import IntegrationError
    acc, dt, _ = two_span_run
    for t0 in (1e300, float("nan")):
        with pytest.raises(IntegrationError, match="t0"):
            two_span.simulate(acc, dt, method="scipy:LSODA", t0=t0)
    with pytest.raises(IntegrationError, match="at least 2 samples"):
        two_span.simulate(acc[:1], dt, method="scipy:LSODA")
    # review: a NaN sample ran (to a failed step, or to exit 0 when it lay past the duration); the
    # native refusal, before any step, wherever it lies
    for i, kw in ((40, {}), (len(acc) - 2, {"duration": 0.5 * (len(acc) - 1) * dt})):
        bad = acc.copy()
        bad[i] = np.nan
        for m in ("dopri5", "scipy:LSODA"):
            with pytest.raises(IntegrationError, match=f"non-finite ground acceleration in sample {i} "):
                two_span.simulate(bad, dt, method=m, **kw)


def test_scipy_method_names_are_checked(two_span, two_span_run):
    from generator.common.errors import IntegrationError
    acc, dt, _ = two_span_run
    with pytest.raises(IntegrationError, match="scipy:<solver>.*LSODA"):
        two_span.simulate(acc, dt, method="scipy:Euler")
    with pytest.raises(IntegrationError, match="method"):
        two_span.simulate(acc, dt, method="lsoda")


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["LSODA", "DOP853"])
def test_scipy_solver_matches_native_on_the_reference_bridge(won, record, solver):
    """The reference bridge N-L, 5 s of the 0.4 g record. Measured: events identical (212),
    worst peak difference LSODA 2.3e-8, DOP853 6.7e-6 (both joint.P1-P2, the joint's opening,
    whose peak is its value at the end of the run: a drift, so DOP853's global error after 212
    restarts; 1.5e-6 with hmax = 1 ms)."""
    cm = won("N-L")
    rec = record(0.4, 1)
    acc = rec.acc[: int(5.0 / rec.dt) + 1]
    nat = cm.simulate(acc, rec.dt, rtol=RTOL)
    # DOP853 at its default step limit drifts to 6.7e-6, within 2x of PEAK_REL: a 1 ms step limit
    # keeps the bound about 7x above it (1.5e-6)
    extra = {"hmax": 1e-3} if solver == "DOP853" else {}
    res = cm.simulate(acc, rec.dt, rtol=RTOL, method=f"scipy:{solver}", **extra)
    assert res.events == nat.events
    worst, name = _worst(nat, res)
    assert worst < PEAK_REL, (worst, name)


MULTI = """[model]
name = "two_supports_gap"
level = "network"
excitation = "multi"
[parameters]
m = { value = 100.0, unit = "t" }
k = { value = 3947.8417604357433, unit = "kN/m" }
[laws.s]
type = "kelvin"
k = "k"
zeta = 0.05
[[masses]]
name = "uB"
mass = "m"
support = "B"
[[masses]]
name = "uA"
mass = "m"
support = "A"
[[elements]]
name = "eB"
law = "s"
deformation = "uB"
[[elements]]
name = "eA"
law = "s"
deformation = "uA"
"""


def test_scipy_solver_on_a_multi_support_model(tmp_path):
    """Two supports with different motions: the support velocities and displacements that
    enter u are the driver's own integrals of the piecewise-linear accelerations."""
    from generator.build.model import load_model
    topo = tmp_path / "multi.toml"
    topo.write_text(MULTI)
    cm = load_model(topo)
    t = np.arange(0.0, 3.0 + 1e-12, 0.01)
    acc = np.column_stack([2.0 * np.sin(2 * np.pi * t), 3.0 * np.sin(2 * np.pi * 1.7 * t + 0.3)])
    nat = cm.simulate(acc, 0.01, rtol=RTOL)
    res = cm.simulate(acc, 0.01, rtol=RTOL, method="scipy:LSODA")
    worst, name = _worst(nat, res)
    assert worst < 2e-7, (worst, name)       # measured 2.2e-8 (energy.input)


def test_scipy_one_column_to_a_plan_model_is_x_only(record):
    """A plan model given one column: x only, with the native path's warning, not the column
    repeated onto y (red team: skew_single at skew 30 read a transverse bearing force of 4.06e3 kN
    under scipy:LSODA where the native run reads 0)."""
    from generator.build.model import load_model
    cm = load_model(REPO / "examples" / "skew_single" / "bridge.toml")
    rec = record(0.4, 1)
    acc = rec.acc[: int(1.5 / rec.dt) + 1]
    with pytest.warns(UserWarning, match="excites x only"):
        res = cm.simulate(acc, rec.dt, rtol=1e-8, method="scipy:LSODA")
    nat = cm.simulate(np.column_stack([acc, np.zeros_like(acc)]), rec.dt, rtol=1e-8)
    # x only: no transverse motion (measured 0.0 m on both paths; u_S1 1.08e-2 m)
    assert res.peak("v_S1")["absmax"] < 1e-9 * res.peak("u_S1")["absmax"], res.peak("v_S1")
    worst, name = _worst(nat, res)
    assert worst < 3e-6, (worst, name)      # measured 2.7e-7 (joint.A1-S1.N.deformation), 17 events


# measured on block_stickslip (exact stick/slip: zero-start, grazing and breakaway rules), 3 s of
# 3 sin(2 pi t), 11 events: worst peak difference RK45 4.2e-8, RK23 2.2e-7 (rtol 1e-8), DOP853
# 6.0e-8, Radau 5.2e-9, BDF 2.5e-8, LSODA 5.1e-9; events identical for every method
@pytest.mark.parametrize("solver,tol", [("RK45", 6e-7), ("RK23", 3e-6), ("DOP853", 6e-7), ("Radau", 6e-7),
                                        ("BDF", 6e-7), ("LSODA", 6e-7)])
def test_every_solve_ivp_method_on_exact_stick_slip(solver, tol):
    from conftest import NETS
    from generator.build.model import load_model
    cm = load_model(NETS / "block_stickslip.toml")
    t = np.arange(301) * 0.01
    acc = 3.0 * np.sin(2 * np.pi * t)
    nat = cm.simulate(acc, 0.01, rtol=RTOL)
    res = cm.simulate(acc, 0.01, rtol=1e-8 if solver == "RK23" else RTOL, method=f"scipy:{solver}")
    assert res.events == nat.events and sum(nat.events.values()) == 11
    worst, name = _worst(nat, res)
    assert worst < tol, (worst, name)


def test_scipy_runs_keep_the_bounds_of_a_run(two_span, two_span_run):
    """max_steps and max_wall stop a scipy: run as they stop a native one: IntegrationError with
    the time inside the run; the step budget counts the solver's accepted steps."""
    from generator.common.errors import IntegrationError
    acc, dt, _ = two_span_run
    with pytest.raises(IntegrationError, match="step budget of 50 steps") as ei:
        two_span.simulate(acc, dt, method="scipy:LSODA", max_steps=50)
    assert 0 < ei.value.t < 2.5
    with pytest.raises(IntegrationError, match="wall-clock limit"):
        two_span.simulate(acc, dt, rtol=RTOL, method="scipy:LSODA", max_wall=0.05)
