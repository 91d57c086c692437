"""The linear outputs' peaks with the rows lin_skip leaves out (bg_integrator.c, issue 26): a row is
skipped while a bound of its drift since its last evaluation stays below its room to the running
extremes, so every step end's value must still be inside the tracked extremes, and the extremes
must be the step ends' values up to the cubic Hermite's bulge between them."""
import math

import numpy as np
import pytest

from generator.build.model import compile_network
from generator.runtime import Options
from nets import sdof


@pytest.fixture(scope="module")
def osc():
    return compile_network(sdof())


def resonance(T=1.0, dt=1e-3, dur=12.0):
    """a ground acceleration at the oscillator's period (m/s^2): the amplitude grows for about
    1 / (zeta omega) = 3.2 s, so every cycle of the first seconds sets a new extreme, and the
    steady cycles after it come back to within a few per mille of them (rows near, then below
    their extremes: evaluated, then skipped)"""
    t = np.arange(0.0, dur + dt / 2, dt)
    return 0.5 * np.sin(2 * math.pi * t / T) * np.minimum(1.0, t / 4.0)


@pytest.mark.parametrize("opts", [Options(method="rk4", dt=1e-3, out_dt=1e-3),
                                  Options(method="dopri5", rtol=1e-8, atol=1e-10, out_dt=1e-3)])
def test_every_step_end_lies_inside_the_skipped_rows_extremes(osc, opts):
    acc = resonance()
    r = osc.simulate(acc, 1e-3, opts, sample=["disp"])
    y = r.series("disp")
    pk = r.peak("disp")
    scale = float(np.max(np.abs(y)))
    # the samples are at every 1 ms: each is a step end (RK4) or on the step's interpolant (DOPRI5),
    # and the extremes enclose them: a skipped row that passed its extreme would read below
    assert pk["max"] >= y.max() - 1e-15 * scale and pk["min"] <= y.min() + 1e-15 * scale
    # and exceed them by no more than the curvature between samples: a sine's crest within half a
    # sample of one lies (omega dt)^2 / 8 = 4.9e-6 of its amplitude above it (measured 3.0e-6 at the
    # max, 3.5e-6 at the min, RK4 and DOPRI5 alike)
    assert pk["max"] - y.max() < 1e-5 * scale and y.min() - pk["min"] < 1e-5 * scale
    # the times of the extremes are those of the samples there, within half a sample interval
    # (measured 0.39 and 0.42 ms)
    assert abs(pk["t_max"] - r.t[np.argmax(y)]) <= 5e-4 and abs(pk["t_min"] - r.t[np.argmin(y)]) <= 5e-4
