"""Bounded runs and truthful final values: step budget, minimum step, wall-clock limit,
output-memory limit, Ctrl-C, and the final outputs of a multi-support run."""
import numpy as np
import pytest

from conftest import WON
from generator.runtime import Options


def _multi(variant="L-C1"):
    from generator import topology
    data, _ = topology.read_toml(WON)
    data["model"]["excitation"] = "multi"
    return topology.load_dict(data, variant=variant)


@pytest.fixture(scope="module")
def multi():
    from generator.model import compile_network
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
