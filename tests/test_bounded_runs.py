"""Bounded runs and truthful final values: step budget, minimum step, wall-clock limit,
output-memory limit, Ctrl-C, and the final outputs of a multi-support run."""
import numpy as np
import pytest

from conftest import WON
from generator.runtime import Options


def _multi(variant="L-C1"):
    from generator.describe import topology
    data, _ = topology.read_toml(WON)
    data["model"]["excitation"] = "multi"
    return topology.load_dict(data, variant=variant)


@pytest.fixture(scope="module")
def multi():
    from generator.build.model import compile_network
    return compile_network(_multi())


def _support_input(acc, dt, t):
    """u = [a_s, v_s, u_s] (m/s^2, m/s, m) at t = the last sample time, integrated exactly
    (piecewise-linear acceleration), independently of the C integrator."""
    a0, a1 = acc[:-1], acc[1:]
    v = np.concatenate([np.zeros((1, acc.shape[1])), np.cumsum(0.5 * dt * (a0 + a1), axis=0)])
    d = np.zeros_like(v)
    for j in range(1, len(acc)):
        d[j] = d[j - 1] + v[j - 1] * dt + dt * dt * (2 * acc[j - 1] + acc[j]) / 6
    assert abs(t - (len(acc) - 1) * dt) < 1e-9
    return np.concatenate([acc[-1], v[-1], d[-1]])


def test_final_outputs_of_a_travelling_wave_run_use_the_input_at_the_final_time(multi, record):
    rec = record(0.4, 22)
    lag = [0, 7, 13, 20]
    accw = np.ascontiguousarray(np.stack([np.concatenate([np.zeros(k), rec.acc[: len(rec.acc) - k]]) for k in lag],
                                         axis=1))
    names = ["joint.A1-P1", "joint.P2-A2", "bearing.S1.P1.deformation"]
    r = multi.simulate(accw, rec.dt, Options(rtol=1e-9, out_dt=rec.dt), sample=names)
    assert r.t[-1] == pytest.approx(rec.duration, abs=1e-9)
    u = _support_input(accw, rec.dt, rec.duration)
    y = multi.outputs(rec.duration, r.x_final, r.d_final, multi.params(), u)
    for n in names:
        # the final value is the last sample (same state, same input): measured difference 0 m;
        # 1e-15 m is about 1000 ulp of these 5e-3 m values
        assert r.final(n) == pytest.approx(r.series(n)[-1], rel=0, abs=1e-15), n
        # and the outputs with the support motion integrated here in NumPy: measured difference 0 m
        assert r.final(n) == pytest.approx(y[multi.output_names.index(n)], rel=0, abs=1e-15), n
    # the support motion matters here: with the input set to zero the joint reads 6.18e-3 m, not 5.05e-3 m
    y0 = multi.outputs(rec.duration, r.x_final, r.d_final, multi.params(), np.zeros(len(u)))
    assert abs(y0[multi.output_names.index("joint.A1-P1")] - r.final("joint.A1-P1")) > 1e-4


# ---------------------------------------------------------------- bounded runs -----------------

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

from conftest import REPO
from generator.common.errors import IntegrationError, Interrupted

HANG_TIMEOUT = 180          # s: a subprocess that has not ended by then hangs (the runs take < 2 s)

_ISOLATED = r"""
import json, math, sys
sys.path.insert(0, {tests!r})
import numpy as np
from nets import sdof
from generator.build.model import compile_network
from generator.runtime import Options, integrate, diagnose
from generator.common.errors import BridgegenError
acc = np.sin(np.arange(0, 10.001, 0.01))
{body}
try:
    r = integrate(cm, acc, 0.01, p, opts)
    print(json.dumps({{"ok": True, "steps": r.stats["steps"]}}))
except BridgegenError as e:
    print(json.dumps({{"ok": False, "type": type(e).__name__, "t": getattr(e, "t", None), "msg": str(e),
                      "state": getattr(e, "state", None)}}))
"""


def run_isolated(body):
    """Run an integration in a fresh interpreter (so that a hang cannot take pytest with it)."""
    code = _ISOLATED.format(tests=str(REPO / "tests"), body=body)
    pr = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO,
                        timeout=HANG_TIMEOUT)
    assert pr.returncode == 0, pr.stderr
    return json.loads(pr.stdout.strip().splitlines()[-1])


def test_rk4_at_too_large_a_step_is_refused_before_it_runs():
    # a stiff oscillator, T = 1 ms: omega = 6283.19 rad/s, RK4 stable for h < 2.8 / omega = 4.46e-4 s
    d = run_isolated("cm = compile_network(sdof(T=1e-3, name='stiff')); p = cm.params(); "
                     "opts = Options(method='rk4', dt=1e-3)")
    assert d["type"] == "IntegrationError", d
    assert "larger than the stable step ~2.8/omega_max = 0.000446 s of the model at rest" in d["msg"], d["msg"]
    assert "omega_max = 6283 rad/s in u" in d["msg"] and len(d["msg"].splitlines()) == 1
    d = run_isolated("cm = compile_network(sdof(name='soft')); p = cm.params(); opts = Options(method='rk4', dt=0.02)")
    assert d["type"] == "IntegrationError" and "larger than the record's sampling interval 0.01 s" in d["msg"], d


def test_rk4_at_too_large_a_step_stops_at_the_first_non_finite_state_with_the_stable_step():
    # the same model with the pre-check off (a model stable at rest can still be too stiff in contact)
    d = run_isolated("cm = compile_network(sdof(T=1e-3, name='stiff')); p = cm.params(); "
                     "opts = Options(method='rk4', dt=1e-3, rk4_precheck=False)")
    assert d["type"] == "IntegrationError", d
    assert "non-finite" in d["msg"] and "RK4 step 0.001 s larger than the stable step ~2.8/omega_max = 0.000446 s" \
        in d["msg"] and "omega_max = 6283 rad/s in u" in d["msg"], d["msg"]
    assert 0 < d["t"] < 10 and len(d["msg"].splitlines()) == 1
    assert all(math.isfinite(v) for v in d["state"].values()) and abs(d["state"]["u"]) > 1e100


@pytest.fixture(scope="module")
def stiff():
    from generator.build.model import compile_network
    from nets import sdof
    return compile_network(sdof(T=1e-3, name="stiff"))


@pytest.fixture(scope="module")
def osc():
    from generator.build.model import compile_network
    from nets import sdof
    return compile_network(sdof())


ACC = np.sin(np.arange(0, 10.001, 0.01))     # m/s^2 every 0.01 s, 10 s


def test_the_blow_up_is_reported_at_the_last_finite_state(stiff):
    from generator.runtime import integrate
    p = stiff.params()
    with pytest.raises(IntegrationError) as ei:
        integrate(stiff, ACC, 0.01, p, Options(method="rk4", dt=1e-3, rk4_precheck=False))
    e = ei.value
    # integrating exactly to the reported time reproduces the reported state bit for bit: the
    # run stopped at the step that produced the first non-finite value
    r = integrate(stiff, ACC, 0.01, p, Options(method="rk4", dt=1e-3, duration=e.t, rk4_precheck=False))
    assert np.array_equal(r.x_final, np.array(list(e.state.values())))
    assert abs(r.x_final[0]) > 1e100


def test_diagnosis_finds_the_frequency_and_the_growth_rate(stiff, osc):
    from generator.runtime import diagnose
    p = stiff.params()
    x = stiff.init_state(p)
    dg = diagnose(stiff, p, Options(method="rk4", dt=1e-3), 0.0, x, np.zeros(0))
    # |lambda| = omega = 2 pi / T for any damping; measured relative error 2.2e-16 (1 ulp), the
    # tolerance 1e-14 leaves room for another LAPACK's eigenvalue routine
    assert dg["omega_max"] == pytest.approx(2 * math.pi / 1e-3, rel=1e-14) and dg["stiffest"] == "u"
    # zeta = -20: lambda = omega (20 +- sqrt(399)), the growing root 39.975 omega = 251.17 1/s
    pn = osc.params()
    pn[osc.param_names.index("c")] = -20 * 2 * math.sqrt(pn[0] * pn[1])
    dg = diagnose(osc, pn, Options(method="rk4", dt=1e-3), 0.0, osc.init_state(pn), np.zeros(0))
    w = 2 * math.pi
    # measured relative error 0 (central differences are exact for a linear rhs up to rounding)
    assert dg["growth"] == pytest.approx(w * (20 + math.sqrt(399)), rel=1e-14)
    assert "energy grows: suspected negative damping" in dg["hint"]


NEG_DAMP = ("cm = compile_network(sdof()); p = cm.params(); "
            "p[cm.param_names.index('c')] = -20 * 2 * math.sqrt(p[0] * p[1]); ")


@pytest.mark.parametrize("method", ["rk4", "dopri5"])
def test_negative_damping_stops_with_the_growth_hint(method):
    # a parameter vector passed straight to integrate() bypasses any check of parameter domains;
    # dopri5 used to reject steps forever here (a non-finite state with a finite error norm grew the step)
    opts = "Options(method='rk4', dt=1e-3)" if method == "rk4" else "Options(method='dopri5')"
    d = run_isolated(NEG_DAMP + f"opts = {opts}")
    assert d["type"] == "IntegrationError", d
    assert "energy grows: suspected negative damping or divergence" in d["msg"] and "mostly in u" in d["msg"]
    # the state grows as exp(251.17 t) from ~1e-3 m: it overflows doubles (1.8e308) near t = 1.43 s
    assert 1.0 < d["t"] < 2.0, d
    if method == "dopri5":     # since issue 21 item 5 the overflowing energy output may stop it first
        assert "step size collapsed" in d["msg"] or "non-finite output" in d["msg"]


def test_negative_damping_through_the_api_is_refused_or_stopped():
    from generator.common.errors import BridgegenError
    from generator.build.model import load_model
    cm = load_model(REPO / "examples" / "networks" / "sdof.toml")
    with pytest.raises(BridgegenError) as ei:
        cm.simulate(ACC, 0.01, Options(method="dopri5"), params={"zeta": -20.0})
    msg = str(ei.value)
    # either a domain check refuses zeta < 0 (naming it), or the run stops with the growth hint
    assert "zeta" in msg or "suspected negative damping" in msg, msg


def test_step_budget_stops_with_the_time_and_the_state(osc):
    from generator.runtime import integrate
    p = osc.params()
    with pytest.raises(IntegrationError) as ei:
        integrate(osc, ACC, 0.01, p, Options(method="rk4", dt=1e-3, max_steps=50))
    e = ei.value
    assert "step budget of 50 steps exhausted at t = 0.05 s" in str(e)
    assert e.t == pytest.approx(0.05, abs=1e-12)
    r = integrate(osc, ACC, 0.01, p, Options(method="rk4", dt=1e-3, duration=0.05))
    assert np.array_equal(r.x_final, np.array(list(e.state.values())))
    with pytest.raises(IntegrationError, match=r"step budget of 20 steps exhausted at t = [0-9.]+ s \(20 accepted"):
        integrate(osc, ACC, 0.01, p, Options(method="dopri5", max_steps=20))


def test_default_step_budget_follows_the_duration(osc):
    from generator.runtime import integrate
    p = osc.params()
    r = integrate(osc, ACC, 0.01, p, Options(method="rk4", dt=1e-3))
    assert r.stats["step_budget"] == 2 * 10000 + 100000
    r = integrate(osc, ACC, 0.01, p, Options(method="dopri5"))
    assert r.stats["step_budget"] == math.ceil(10 / 1e-6) + 100000
    r = integrate(osc, ACC, 0.01, p, Options(method="dopri5", h_floor=1e-3))
    assert r.stats["step_budget"] == 10000 + 100000
    with pytest.raises(IntegrationError, match="max_steps"):
        integrate(osc, ACC, 0.01, p, Options(max_steps=-1))


def test_dopri5_step_collapse_below_hmin_stops_with_the_stable_step(stiff):
    from generator.runtime import integrate
    # the explicit method needs steps below ~3.3 / omega = 5.25e-4 s; hmin = 1e-3 s forbids them
    with pytest.raises(IntegrationError) as ei:
        integrate(stiff, ACC, 0.01, stiff.params(), Options(method="dopri5", hmin=1e-3))
    msg = str(ei.value)
    assert "step size collapsed" in msg and "[step size collapsed]" in msg and "minimum 0.001 s" in msg, msg
    assert "dopri5's stable step ~0.000525 s" in msg and 0 <= ei.value.t < 10


def test_wall_clock_limit_stops_a_long_run(osc):
    from generator.runtime import integrate
    # 1e8 RK4 steps (about 10 s of computing); the limit stops it after 0.05 s
    with pytest.raises(IntegrationError) as ei:
        integrate(osc, ACC, 0.01, osc.params(), Options(method="rk4", dt=1e-7, max_wall=0.05))
    msg = str(ei.value)
    assert "wall-clock limit of 0.05 s exceeded" in msg and "takes 100000000 grid steps" in msg, msg
    assert 0 < ei.value.t < 10


def test_sampled_output_memory_is_estimated_and_refused(osc):
    from generator.runtime import integrate
    p = osc.params()
    need = (int(10 / 1e-9) + 2) * 2 * 8
    with pytest.raises(IntegrationError) as ei:
        integrate(osc, ACC, 0.01, p, Options(out_dt=1e-9), sample=["disp"])
    assert f"{need / 1024 ** 3:.3g} GiB" in str(ei.value) and "limit of 2 GiB" in str(ei.value)
    # the limit is an option: a buffer of 1002 samples x (time + 1 output) x 8 bytes = 16032 bytes
    with pytest.raises(IntegrationError, match="limit of"):
        integrate(osc, ACC, 0.01, p, Options(out_dt=0.01, max_output_bytes=16031), sample=["disp"])
    r = integrate(osc, ACC, 0.01, p, Options(out_dt=0.01, max_output_bytes=16032), sample=["disp"])
    assert len(r.t) == 1001


def _when_running(action, always=False):
    """Call ``action`` from a thread as soon as an integration is inside its SIGINT watch (with
    ``always``, after 10 s even when no watch was seen: the action then still ends the run)."""
    from generator import runtime

    def go():
        deadline = time.monotonic() + (10.0 if always else HANG_TIMEOUT)
        while not (runtime._WATCHER is not None and runtime._WATCHER.active):
            if time.monotonic() > deadline:
                if always:
                    break
                return                       # never entered: the run completes and the test fails
            time.sleep(0.005)
        time.sleep(0.05)
        action()
    th = threading.Thread(target=go, daemon=True)
    th.start()
    return th


def test_sigint_stops_a_run_in_process_and_restores_the_handler(osc):
    from generator.runtime import integrate
    p = osc.params()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    th = _when_running(lambda: os.kill(os.getpid(), signal.SIGINT))
    with pytest.raises(Interrupted) as ei:   # 1e8 steps, about 10 s of computing
        integrate(osc, ACC, 0.01, p, Options(method="rk4", dt=1e-7))
    th.join()
    assert 0 < ei.value.t < 10 and f"interrupted at t = {ei.value.t:.6g} s of 10 s" in str(ei.value)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    r = integrate(osc, ACC, 0.01, p, Options(method="rk4", dt=1e-3))     # the stop flag was cleared
    assert r.stats["steps"] == 10000


def test_request_stop_from_another_thread(osc):
    from generator.runtime import integrate, request_stop
    th = _when_running(lambda: request_stop(osc.lib))
    with pytest.raises(Interrupted) as ei:
        integrate(osc, ACC, 0.01, osc.params(), Options(method="rk4", dt=1e-7))
    th.join()
    assert 0 < ei.value.t < 10


@pytest.mark.skipif(not os.path.exists("/proc/self/maps"), reason="readiness is read from /proc/<pid>/maps")
def test_ctrl_c_stops_simulate_with_one_line_and_exit_130(tmp_path, osc):
    from generator.build.model import load_model
    sdof_toml = REPO / "examples" / "networks" / "sdof.toml"
    load_model(sdof_toml)                      # built and cached before the subprocess needs it
    t = np.arange(0, 100.0 + 1e-9, 0.01)
    rec = tmp_path / "long.txt"
    rec.write_text("".join(f"{a:.2f} {b:.6e}\n" for a, b in zip(t, np.sin(2 * np.pi * 1.3 * t))))
    # 5e8 RK4 steps: about a minute of computing
    pr = subprocess.Popen([sys.executable, "-m", "generator", "simulate", str(sdof_toml), "--record", str(rec),
                           "--method", "rk4", "--dt", "2e-7"], cwd=REPO, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True)
    cache = os.environ["BRIDGEGEN_CACHE"]

    def loaded():
        try:
            with open(f"/proc/{pr.pid}/maps") as f:
                return any(cache in ln and ".so" in ln for ln in f)
        except OSError:
            return False
    deadline = time.monotonic() + HANG_TIMEOUT
    while not loaded() and pr.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(2.0)        # the model is loaded; the record read and checked (0.5 s was short on a loaded machine)
    sent = time.monotonic()
    pr.send_signal(signal.SIGINT)
    out, err = pr.communicate(timeout=HANG_TIMEOUT)
    waited = time.monotonic() - sent
    assert pr.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("bridgegen simulate: interrupted at t = "), err
    assert float(lines[0].split("t = ")[1].split()[0]) < 100 and out == ""
    # measured 0.11-0.13 s from the signal to the exit; generous, the run itself would take a minute
    assert waited < 5, waited


def test_non_finite_parameters_inputs_and_initial_states_are_refused_before_the_run(osc):
    from generator.runtime import integrate
    p = osc.params()
    pn = p.copy()
    pn[osc.param_names.index("k")] = float("nan")
    with pytest.raises(IntegrationError, match="non-finite parameter.*: k$"):
        integrate(osc, ACC, 0.01, pn, Options())
    acc = ACC.copy()
    acc[250] = float("inf")
    with pytest.raises(IntegrationError, match=r"sample 250 \(t = 2.5 s\)"):
        integrate(osc, acc, 0.01, p, Options())
    with pytest.raises(IntegrationError, match="initial state"):
        integrate(osc, ACC, 0.01, p, Options(), x0=np.array([np.nan, 0, 0, 0]))
    with pytest.raises(IntegrationError, match="event log of 1000000000000 entries"):
        integrate(osc, ACC, 0.01, p, Options(event_cap=10 ** 12))
    with pytest.raises(IntegrationError, match="'dt' must be finite and > 0 s"):
        integrate(osc, ACC, 0.01, p, Options(method="rk4", dt=0.0))


def test_a_stiff_model_under_dopri5_stops_at_the_default_budget():
    # T = 1 us: omega = 6.28e6 rad/s, stable dopri5 step ~3.3 / omega = 5.25e-7 s, below the 1e-6 s
    # floor of the default budget: 2 s need ~5e6 steps, the budget is 2e6 + 1e5
    d = run_isolated("cm = compile_network(sdof(T=1e-6, name='verystiff')); p = cm.params(); opts = Options(); "
                     "acc = acc[:201]")
    assert d["type"] == "IntegrationError", d
    assert "step budget of 2100000 steps exhausted" in d["msg"] and "(the budget is the default" in d["msg"]
    assert "stiff model: dopri5's stable step ~3.3/omega_max = 5.25e-07 s (omega_max = 6.283e+06 rad/s in u)" \
        in d["msg"], d["msg"]
    assert 0 < d["t"] < 2


def test_an_rk4_run_beyond_the_largest_budget_is_refused_before_it_starts(osc):
    from generator.runtime import integrate
    # 10 s at 1e-9 s: 1e10 steps > 1e9
    with pytest.raises(IntegrationError, match=r"rk4 at dt = 1e-09 s needs 1e\+10 steps for 10 s"):
        integrate(osc, ACC, 0.01, osc.params(), Options(method="rk4", dt=1e-9))


@pytest.fixture(scope="module")
def pounding():
    from generator.build.model import compile_network
    from nets import wall
    return compile_network(wall(gap=0.01))


# 2e6 interior scan points per step: each step evaluates the guards (and the outputs of nonlinear
# laws) 2e6 times, about 0.1-0.3 s a step on this machine; 10 s of record are thousands of steps
SCAN_HEAVY = dict(n_scan=2_000_000)


def test_the_wall_clock_limit_is_honoured_whatever_a_step_costs(pounding):
    """max_wall was checked every 256 steps: with expensive steps (a large n_scan) max_wall = 1
    stopped after 14.3 s. The clock is now read by the work done (model calls), so the limit holds
    within a fraction of a step: measured 0.503 s for max_wall = 0.5 (24.6 s before)."""
    from generator.runtime import integrate
    t0 = time.monotonic()
    with pytest.raises(IntegrationError) as ei:
        integrate(pounding, 5 * ACC, 0.01, pounding.params(), Options(max_wall=0.5, **SCAN_HEAVY))
    el = time.monotonic() - t0
    assert "wall-clock limit of 0.5 s exceeded" in str(ei.value), str(ei.value)
    assert 0.5 <= el < 1.5, el           # generous: a busy machine; measured 0.50 s
    assert 0 <= ei.value.t < 10


def test_a_stop_request_is_honoured_inside_an_expensive_step(pounding):
    """Ctrl-C (bg_request_stop) was seen only between steps: with a large n_scan it took 20.6 s.
    The flag is now read at every scan point: measured 0.3 ms from the request (6.0 s before)."""
    from generator.runtime import integrate, request_stop
    asked = []
    th = _when_running(lambda: (asked.append(time.monotonic()), request_stop(pounding.lib)), always=True)
    with pytest.raises(Interrupted) as ei:      # 1e8 scan points: a step takes seconds
        integrate(pounding, 5 * ACC, 0.01, pounding.params(), Options(n_scan=100_000_000))
    done = time.monotonic()
    th.join()
    assert asked and done - asked[0] < 1.0, done - asked[0]      # generous; measured 0.3 ms
    assert 0 <= ei.value.t < 10
