"""The buffers of a run are reused by the next run of the model in the thread (issue 26: their
allocation was half the fixed cost of a call): a Result must not share them."""
import copy

import numpy as np
import pytest


def test_a_result_is_not_changed_by_the_next_run(won, record):
    cm = won("N-L")
    a, b = record(0.4, 1), record(0.3, 2)
    n = int(3.0 / a.dt)
    r1 = cm.simulate(a.acc[:n], a.dt, rtol=1e-6, outputs=["unit.A1", "joint.A1-P1"], sample=["unit.A1"])
    keep = {k: copy.deepcopy(getattr(r1, k)) for k in ("peak_max", "peak_min", "t_max", "t_min", "x_final",
                                                       "d_final", "final_outputs", "t", "y", "events")}
    log1 = list(r1.event_log)
    assert len(log1) > 10                       # a run with events (measured 151)
    r2 = cm.simulate(b.acc[:n], b.dt, rtol=1e-6, outputs=["unit.A1", "joint.A1-P1"], sample=["unit.A1"])
    pool = cm.__dict__["_buf_pool"].bufs
    assert pool and not any(b.busy for b in pool.values())
    # the second run differs (another record), the first result is as it was
    assert r2.peak("unit.A1")["max"] != r1.peak("unit.A1")["max"]
    for k, v in keep.items():
        if isinstance(v, np.ndarray):
            assert np.array_equal(getattr(r1, k), v, equal_nan=True), k
        else:
            assert getattr(r1, k) == v, k
    assert list(r1.event_log) == log1


def test_alternating_output_sets_reuse_their_buffers(won, record):
    """A study alternating the requested outputs with the default run keeps the buffers of each
    (the pool holds POOL_KEYS keys): the second round allocates nothing, and each result is that
    of a fresh run bit for bit."""
    from generator.runtime import POOL_KEYS
    cm = won("N-L")
    a = record(0.4, 1)
    n = int(1.0 / a.dt)
    sets = [["unit.A1"], None, ["joint.A1-P1", "unit.P1"]]
    assert len(sets) <= POOL_KEYS
    first = [cm.simulate(a.acc[:n], a.dt, rtol=1e-6, outputs=s) for s in sets]
    pool = cm.__dict__["_buf_pool"].bufs
    held = {k: id(b) for k, b in pool.items()}
    again = [cm.simulate(a.acc[:n], a.dt, rtol=1e-6, outputs=s) for s in sets]
    assert {k: id(b) for k, b in pool.items()} == held          # the same buffers, none new
    for r1, r2 in zip(first, again):
        for k in ("peak_max", "peak_min", "t_max", "t_min", "x_final", "final_outputs"):
            assert np.array_equal(getattr(r1, k), getattr(r2, k), equal_nan=True), k
        assert r1.stats["steps"] == r2.stats["steps"] and list(r1.event_log) == list(r2.event_log)


def test_all_finite_fast_path_agrees_with_the_elementwise_test():
    """runtime.all_finite (the dot product's finiteness, the elementwise test when the squares
    overflow) against np.isfinite on the cases where the shortcut could err."""
    from generator.runtime import all_finite
    rng = np.random.default_rng(3)
    cases = [rng.normal(size=50), np.full(10, 1e200), np.array([1e308, -1e308]), np.zeros(0), np.zeros((4, 3))]
    for bad in (np.nan, np.inf, -np.inf):
        for big in (1.0, 1e200):                  # a non-finite value beside values whose squares overflow
            a = np.full(20, big)
            a[7] = bad
            cases.append(a)
    cases.append(np.array([[1.0, np.nan], [2.0, 3.0]]))
    for a in cases:
        assert all_finite(a) == bool(np.all(np.isfinite(a))), a


def test_accepted_options_are_not_a_pass_for_changed_ones(won, record):
    """check_options remembers the options it accepted by value and type: the same Options object
    changed after a run, or a bool where an int was accepted, is refused with the field's message."""
    from generator.common.errors import IntegrationError
    from generator.runtime import Options, check_options
    cm = won("N-L")
    a = record(0.4, 1)
    n = int(0.2 / a.dt)
    opts = Options(method="dopri5", rtol=1e-6, max_steps=100000)
    cm.simulate(a.acc[:n], a.dt, opts)
    check_options(opts)                                   # accepted, remembered
    opts.rtol = -1e-6
    with pytest.raises(IntegrationError, match="'rtol' must be finite and > 0"):
        cm.simulate(a.acc[:n], a.dt, opts)
    opts.rtol = 1e-6
    opts.max_steps = True                                  # == 1 and hashes as 1, but not an integer option
    with pytest.raises(IntegrationError, match="'max_steps' must be an integer"):
        check_options(opts)
    opts.max_steps = 100000
    with pytest.raises(IntegrationError, match="'duration' must be finite and > 0"):
        check_options(opts, duration=float("nan"))       # remembered options, a bad duration
