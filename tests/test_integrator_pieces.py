"""The integrator's step-size rules (issue 22 item 5): Hairer's initial step when none is given,
and no growth right after a rejected step. Both are read from outside through the step budget:
a run with max_steps = N stops after N attempted steps and names the time it reached."""
import math
import re

import numpy as np
import pytest

from generator.common.errors import IntegrationError
from generator.build.model import compile_network
from generator.runtime import Options
from nets import sdof

T_END = 10.0     # s: one record interval (2 samples 10 s apart): no step is cut at a record sample


@pytest.fixture(scope="module")
def osc():
    cm = compile_network(sdof())
    p = cm.params()
    x0 = cm.init_state(p)
    x0[0], x0[1] = 0.05, 0.3       # m, m/s: free vibration
    return cm, p, x0


def t_after(cm, x0, opts):
    """The time (s) a run reaches when its step budget (opts.max_steps attempted steps) runs out,
    as the message prints it (9 significant digits)."""
    with pytest.raises(IntegrationError) as e:
        cm.simulate(np.zeros(2), T_END, opts, sample=["disp"], x0=x0)
    m = re.search(r"step budget of \d+ steps exhausted at t = (\S+) s", str(e.value))
    assert m, str(e.value)
    return float(m.group(1))


def hinit(f, x, t, rtol, atol, weighted=None):
    """Hairer's hinit (dopri5, order 5) with RMS norms, written from the book's recipe, over the
    states the error norm weighs (``weighted``: a mask; the energy quadratures are out of it)."""
    wt = np.ones(len(x), bool) if weighted is None else np.asarray(weighted, bool)
    f0 = f(t, x)
    sk = atol + rtol * np.abs(x)
    dnf, dny = np.mean((f0[wt] / sk[wt]) ** 2), np.mean((x[wt] / sk[wt]) ** 2)
    h = 1e-6 if dnf <= 1e-10 or dny <= 1e-10 else 0.01 * math.sqrt(dny / dnf)
    f1 = f(t + h, x + h * f0)
    der2 = math.sqrt(np.mean(((f1[wt] - f0[wt]) / sk[wt]) ** 2)) / h
    der12 = max(der2, math.sqrt(dnf))
    h1 = max(1e-6, h * 1e-3) if der12 <= 1e-15 else (0.01 / der12) ** 0.2
    return min(100 * h, h1)


def test_the_first_dopri5_step_is_hairers_initial_step(osc):
    cm, p, x0 = osc
    d, u = np.zeros(0), np.zeros(1)       # no modes; the ground at rest
    for rtol in (1e-4, 1e-6, 1e-8):
        weighted = [s.kind != "energy" for s in cm.ir.states]     # from the IR, not the C table under test
        h0 = hinit(lambda t, x: cm.rhs(t, x, d, p, u), x0, 0.0, rtol, 1e-2 * rtol, weighted)
        t1 = t_after(cm, x0, Options(method="dopri5", rtol=rtol, atol=1e-2 * rtol, max_steps=1))
        # the first step is accepted (t moved) and is h0, to the message's 9 digits (<= 2.2e-9)
        assert t1 == pytest.approx(h0, rel=2e-8, abs=0)


@pytest.mark.xfail(strict=True, reason="the rule is reverted (b90099b): with it, a slip_pos event of won2008 N-L "
                   "(seed-2 record 10 at 0.8 g, t = 13.8275 s) is located 32 us late and chatters; "
                   "see tests/test_integrator.py::test_a_friction_bearing_force_stays_at_mu_n")
def test_no_step_grows_right_after_a_rejection(osc):
    cm, p, x0 = osc
    # at rtol 1e-2 the step after each of the 4 rejections grew by 1.4-5 % without the rule
    opts = dict(method="dopri5", rtol=1e-2, atol=1e-4)
    st = cm.simulate(np.zeros(2), T_END, Options(**opts), sample=["disp"], x0=x0).stats
    assert st["rejected"] >= 3, st          # the rule must be exercised (measured 4 rejections)
    ts = [0.0] + [t_after(cm, x0, Options(**opts, max_steps=n)) for n in range(1, st["steps"] + st["rejected"])]
    h = np.diff(ts)                          # attempted step n: h[n] > 0 accepted, 0 rejected
    checked = 0
    for n in range(1, len(h) - 1):
        if h[n - 1] == 0.0 and h[n] > 0.0 and h[n + 1] > 0.0:
            # accepted after a rejection, then the next accepted: no larger (9-digit times: 2e-8 s)
            assert h[n + 1] <= h[n] + 2e-8, (n, h[n - 1: n + 2])
            checked += 1
    assert checked >= 3, checked
