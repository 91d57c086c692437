"""The internal memo variants of the rhs and outputs (issue 26): ``<m>_rhs_memo``,
``<m>_rhs_dynamic_memo`` and ``<m>_outputs_memo`` read the libm calls of an element history state (the backfill's K(xm) = Kref min(xm, xcr)^-n and
c = 2 zeta sqrt(K m)) from a per-run workspace while that state keeps its value. They must give
the pure functions' rates bit for bit, whatever the sequence of states and modes, and a run that
uses them the same run, step for step."""
import ctypes as C

import numpy as np
import pytest

from generator.runtime import abi

DP = C.POINTER(C.c_double)


def _ptr(a):
    return a.ctypes.data_as(DP)


def _fn(cm, name, memo=False):
    f = getattr(cm.lib, f"{cm.ir.prefix}_{name}")
    if memo:
        f.argtypes = [C.c_double, DP, DP, DP, DP, DP, DP]
        f.restype = C.c_int
    return f


def _bits(a):
    return np.ascontiguousarray(a).view(np.int64)


@pytest.mark.parametrize("which", ["rhs", "rhs_dynamic", "outputs"])
def test_memo_rhs_equals_the_pure_rhs_bit_for_bit_along_a_random_walk(won, which):
    """6000 calls with one workspace: states drawn at random, the backfill history states kept
    for runs of calls (memo hits) and changed (misses), modes changed at random (other call
    sites), negative history states among them (NaN forces: the memo keeps NaN too).
    rhs_dynamic_memo does not write the rates of the energy states (the integrator's buffers
    keep their 0): they are left as they were."""
    cm = won("N-L")
    nws = cm.model_struct.nws
    assert nws == 76 + 14 + 14  # 2 backfills x 4 modes x (pow, sqrt) x (key, value) in the rhs and the outputs
    #                            (32 each), and 6 sites of their restoring and damping outputs; then the
    #                            parameter-only operands of rhs_memo and rhs_dynamic_memo (a flag and 13 each)
    energy = np.array([e.kind == "energy" for e in cm.ir.states])
    nx, ny = cm.dims["nx"], cm.dims["ny"]
    nmodes = [len(e.doc.split(",")) for e in cm.ir.modes]
    hist = [i for i, e in enumerate(cm.ir.states) if e.name.endswith(".xm")]
    p = cm.params()
    pure, memo = _fn(cm, which), _fn(cm, which + "_memo", memo=True)
    ws = np.full(nws, np.nan)
    rng = np.random.default_rng(26)
    x = rng.normal(0.0, 0.05, nx)
    x[hist] = np.abs(x[hist]) + 1e-3
    d = np.array([rng.integers(0, k) for k in nmodes], dtype=float)
    tally = {"same_xm": 0, "nonfinite": 0}
    for n in range(6000):
        xm_old = x[hist].copy()
        x = rng.normal(0.0, 0.05, nx)
        if rng.random() < 0.7:
            x[hist] = xm_old                      # the history states kept: the memo's hits
            tally["same_xm"] += 1
        else:
            x[hist] = rng.normal(0.02, 0.015, len(hist))   # a few negative ones: NaN forces
        if rng.random() < 0.2:
            d = np.array([rng.integers(0, k) for k in nmodes], dtype=float)
        u = np.array([rng.normal(0.0, 3.0)])
        m = ny if which == "outputs" else nx
        a, b = np.full(m, 7.0), np.full(m, -7.0)
        rc_a = pure(0.0, _ptr(x), _ptr(d), _ptr(p), _ptr(u), _ptr(a))
        rc_b = memo(0.0, _ptr(x), _ptr(d), _ptr(p), _ptr(u), _ptr(b), _ptr(ws))
        assert rc_a == rc_b, n
        if which == "rhs_dynamic":
            assert np.all(b[energy] == -7.0), n      # not written
            a, b = a[~energy], b[~energy]
        assert np.array_equal(_bits(a), _bits(b)), (n, np.flatnonzero(_bits(a) != _bits(b)))
        tally["nonfinite"] += rc_a > 0
    # both the hits and the non-finite branch were exercised (measured 4226 and 961)
    assert tally["same_xm"] > 3000 and 100 < tally["nonfinite"] < 3000, tally
    # the call sites of this function were filled: measured 30 of its 32 doubles (rhs), 40 of 44
    # (outputs); a site whose mode the walk never met at a finite xm stays NaN
    assert np.isfinite(ws).sum() >= (36 if which == "outputs" else 26)


@pytest.mark.parametrize("energy", [False, True])
def test_a_run_with_the_memo_is_the_run_without_it(won, record, energy):
    """The integrator with the memo variants (bg_model.nws > 0) and with the same model table
    stripped of them (nws 0: the pure rhs): the same steps, rhs calls, events and peaks, bit for
    bit."""
    cm = won("N-L")
    rec = record(0.4, 1)
    n = int(6.0 / rec.dt)
    r_memo = cm.simulate(rec.acc[:n], rec.dt, rtol=1e-6, energy=energy)
    stripped = abi.BGModel.from_buffer_copy(cm.model_struct)
    stripped.nws = 0
    keep = cm.model_ptr
    try:
        cm.model_ptr = C.pointer(stripped)
        r_pure = cm.simulate(rec.acc[:n], rec.dt, rtol=1e-6, energy=energy)
    finally:
        cm.model_ptr = keep
    assert r_memo.stats["events"] > 50          # a run with contacts and backfill events (measured 262)
    for k in ("steps", "rejected", "rhs_calls", "events"):
        assert r_memo.stats[k] == r_pure.stats[k], k
    for a in ("peak_max", "peak_min", "t_max", "t_min", "x_final"):
        assert np.array_equal(_bits(getattr(r_memo, a)), _bits(getattr(r_pure, a))), a
    assert list(r_memo.event_log) == list(r_pure.event_log)


def test_the_memo_plan_takes_the_calls_of_one_history_state_and_the_parameters_only(won):
    """Which calls are memoised: pow/sqrt/exp of parameters and one internal state (through a CSE
    temporary too), never one that reads a coordinate, a velocity, two history states or the
    deformation D; products and small integer powers are not calls."""
    import sympy as sp
    from generator.emit.c_code import MemoPlan
    from generator.derive.ir import LOCAL_D
    ir = won("N-L").ir
    st = {e.name: e.sym for e in ir.states}
    pr = {e.name: e.sym for e in ir.params}
    xm1, xm2, u = st["backfill_A1.xm"], st["backfill_A2.xm"], st["u_A1"]
    n, kref = pr["backfill_exponent"], pr["zeta_A"]
    t0 = sp.Symbol("t0")
    ok = [sp.Pow(xm1, -n), sp.sqrt(kref * t0), sp.exp(kref), sp.Pow(n, kref)]
    bad = [sp.Pow(u, -n), sp.sqrt(xm1 * xm2), sp.Pow(LOCAL_D, kref), sp.exp(xm1 + u)]
    plan = MemoPlan(ir)
    sites = plan.sites([(t0, 3 * sp.Pow(xm1, -n))], ok + bad + [xm1 ** 2, kref * xm1])
    keys = {str(k): v[0] for k, v in sites.items()}
    assert set(keys) == {str(e) for e in ok} | {str(sp.Pow(xm1, -n))}, keys
    assert keys[str(sp.sqrt(kref * t0))] == "x[X_backfill_A1_xm]"      # through the temporary t0
    assert keys[str(sp.exp(kref))] == ""                             # parameters only: a constant key
    assert plan.nslot == len(sites)


def test_rhs_dynamic_is_the_rhs_without_the_energy_rates(won):
    """``<m>_rhs_dynamic`` (every energy-off run integrates with it) gives ``<m>_rhs``'s rates bit
    for bit on every state that is not an energy state, and 0 on those (review: nothing checked it)."""
    cm = won("N-L")
    nx = cm.dims["nx"]
    nmodes = [len(e.doc.split(",")) for e in cm.ir.modes]
    hist = [i for i, e in enumerate(cm.ir.states) if e.name.endswith(".xm")]
    energy = np.array([e.kind == "energy" for e in cm.ir.states])
    assert energy.sum() > 0
    p = cm.params()
    full, dyn = _fn(cm, "rhs"), _fn(cm, "rhs_dynamic")
    rng = np.random.default_rng(7)
    for n in range(3000):
        x = rng.normal(0.0, 0.05, nx)
        x[hist] = np.abs(x[hist]) + 1e-3
        d = np.array([rng.integers(0, k) for k in nmodes], dtype=float)
        u = np.array([rng.normal(0.0, 3.0)])
        a, b = np.full(nx, 7.0), np.full(nx, -7.0)
        assert full(0.0, _ptr(x), _ptr(d), _ptr(p), _ptr(u), _ptr(a)) == dyn(0.0, _ptr(x), _ptr(d), _ptr(p), _ptr(u),
                                                                           _ptr(b))
        assert np.array_equal(_bits(a[~energy]), _bits(b[~energy])), n
        assert np.all(b[energy] == 0.0), n


@pytest.mark.parametrize("topology, variant", [("won2008/bridge.toml", "N-L"), ("won2008_plan/bridge.toml", "skew30"),
                                               ("networks/block_stickslip.toml", None)])
def test_energy_states_are_read_by_no_rate(won, topology, variant):
    """The energy quadratures are integrals of the other states' power: no rate (of any state,
    the energies' own included) may read an energy state. The integrator relies on it: its stage
    loops stop before the trailing energy states (bg_integrator.c, nstg). At 200 random states and
    modes, the rhs with the energy states at random values equals, bit for bit, the rhs with them
    at 0."""
    from pathlib import Path
    from generator.build.model import load_model
    cm = won("N-L") if variant == "N-L" else load_model(Path(__file__).parents[1] / "examples" / topology, variant)
    energy = np.array([e.kind == "energy" for e in cm.ir.states])
    assert energy.sum() >= 3 and energy[-1]            # trailing energy states (the loops' premise)
    nx = cm.dims["nx"]
    nmodes = [len(e.doc.split(",")) for e in cm.ir.modes]
    p = cm.params()
    rhs = _fn(cm, "rhs")
    rng = np.random.default_rng(39)
    nu = max(cm.dims["nu"], 1)
    for n in range(200):
        x = rng.normal(0.0, 0.05, nx)
        x[energy] = 0.0
        d = np.array([rng.integers(0, k) for k in nmodes] or [0], dtype=float)
        u = rng.normal(0.0, 3.0, nu)
        a, b = np.zeros(nx), np.zeros(nx)
        rc_a = rhs(0.0, _ptr(x), _ptr(d), _ptr(p), _ptr(u), _ptr(a))
        x[energy] = rng.normal(0.0, 1e3, energy.sum())
        rc_b = rhs(0.0, _ptr(x), _ptr(d), _ptr(p), _ptr(u), _ptr(b))
        assert rc_a == rc_b, n
        assert np.array_equal(_bits(a), _bits(b)), (n, np.flatnonzero(_bits(a) != _bits(b)))
