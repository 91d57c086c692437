"""What the internal memo variants of the rhs do differently from the public rhs (issue 26, the
rhs's cost per call): they read parameter-only operands from a per-run block of the workspace,
check only the rates that are not affine in the state, and rhs_dynamic_memo leaves the energy
rates unwritten (generator/emit/c_code.py ConstPool, _shared_hits, affine_rates; templates/model.c.j2).
The bit-for-bit equality with the pure functions along random walks is in test_rhs_memo.py."""
import ctypes as C

import numpy as np
import pytest

from generator.emit import c_code
from generator.runtime import abi

DP = C.POINTER(C.c_double)


def _ptr(a):
    return a.ctypes.data_as(DP)


def _fn(cm, name, memo):
    f = getattr(cm.lib, f"{cm.ir.prefix}_{name}")
    f.argtypes = [C.c_double] + [DP] * (6 if memo else 5)
    f.restype = C.c_int
    return f


def _bits(a):
    return np.ascontiguousarray(a).view(np.int64)


def test_affine_rates_are_the_copies_and_the_history_states_rates(won):
    """The bridge N-L: x' = v of the 11 coordinates, z' = V or 0 of the two piers, xm' = +-V or 0
    of the two backfills are affine in the state in every mode; the 11 accelerations (forces of
    nonlinear laws) and the energy rates are not."""
    ir = won("N-L").ir
    got = {ir.states[i].name for i in c_code.affine_rates(ir)}
    coords = {ir.states[i].name for i, _ in ir.qdot}
    assert len(coords) == 11
    assert got == coords | {"pier_P1.z", "pier_P2.z", "backfill_A1.xm", "backfill_A2.xm"}, sorted(got)


def test_the_memo_variant_checks_the_rates_that_are_not_affine(won):
    """At rest with u_S1_dot non-finite, the bearing S1-P1 slipping and the joint A1-P1 open,
    u_S1_dot reaches no force: only its copy xdot[u_S1] is not finite. rhs_dynamic reports it
    (every rate checked), rhs_dynamic_memo does not (the integrator checks the states at every
    step end) and writes the same rates. A non-finite force (a negative backfill history state:
    Kref xm^-n is NaN) reaches the accelerations, which both report."""
    cm = won("N-L")
    nx = cm.dims["nx"]
    names = list(cm.state_names)
    modes = [e.name for e in cm.ir.modes]
    energy = np.array([e.kind == "energy" for e in cm.ir.states])
    p = cm.params()
    x0 = cm.init_state(p)
    d0 = cm.init_modes(0.0, x0, p, np.zeros(1))
    pure, memo = _fn(cm, "rhs_dynamic", False), _fn(cm, "rhs_dynamic_memo", True)
    nws = cm.model_struct.nws

    def both(x, d):
        a, b = np.full(nx, 7.0), np.full(nx, 7.0)
        ws = np.full(nws, np.nan)
        ra = pure(0.0, _ptr(x), _ptr(d), _ptr(p), _ptr(np.zeros(1)), _ptr(a))
        rb = memo(0.0, _ptr(x), _ptr(d), _ptr(p), _ptr(np.zeros(1)), _ptr(b), _ptr(ws))
        assert np.array_equal(_bits(a[~energy]), _bits(b[~energy]))
        return ra, rb, b
    d = d0.copy()
    d[modes.index("bearing_S1_P1")] = 1.0         # slip_pos: R = F, V not read
    d[modes.index("joint_A1_P1")] = 0.0           # open: R = 0
    for bad in (np.inf, -np.inf, np.nan):
        x = x0.copy()
        x[names.index("u_S1_dot")] = bad
        ra, rb, b = both(x, d)
        assert (ra, rb) == (1, 0), bad
        assert not np.isfinite(b[names.index("u_S1")])
        assert np.all(np.isfinite(b[~energy][np.arange(nx)[~energy] != names.index("u_S1")]))
    d[modes.index("bearing_S1_P1")] = 0.0         # band: R = c V, so V reaches the accelerations
    ra, rb, _ = both(x, d)
    assert (ra, rb) == (1, 1)
    x = x0.copy()
    x[names.index("backfill_A1.xm")] = -1e-3
    ra, rb, _ = both(x, d0.copy())
    assert (ra, rb) == (1, 1)
    assert np.all(np.isfinite(both(x0.copy(), d0.copy())[2][~energy]))       # and at rest 0 and 0
    assert both(x0.copy(), d0.copy())[:2] == (0, 0)


def test_the_parameter_block_is_filled_again_at_each_run(won, record):
    """Two runs of one compiled model with different parameters that the block holds (zeta_A,
    ratio_active, alpha_pier, the masses): each the run of the pure rhs (the model table
    stripped of its memo variants) step for step and bit for bit; a block kept from the first
    run would give the second the first's damping and stiffness."""
    cm = won("N-L")
    rec = record(0.4, 1)
    n = int(4.0 / rec.dt)
    stripped = abi.BGModel.from_buffer_copy(cm.model_struct)
    stripped.nws = 0
    runs = []
    for params in ({}, {"zeta_A": 0.12, "ratio_active": 0.3, "alpha_pier": 0.1, "m_span": 500.0}):
        r_memo = cm.simulate(rec.acc[:n], rec.dt, rtol=1e-6, energy=False, params=params)
        keep = cm.model_ptr
        try:
            cm.model_ptr = C.pointer(stripped)
            r_pure = cm.simulate(rec.acc[:n], rec.dt, rtol=1e-6, energy=False, params=params)
        finally:
            cm.model_ptr = keep
        for k in ("steps", "rejected", "rhs_calls", "events"):
            assert r_memo.stats[k] == r_pure.stats[k], (params, k)
        for a in ("peak_max", "peak_min", "x_final"):
            assert np.array_equal(_bits(getattr(r_memo, a)), _bits(getattr(r_pure, a))), (params, a)
        runs.append(r_memo)
    # the parameters matter: the second run is another run
    assert not np.array_equal(runs[0].x_final, runs[1].x_final)
    assert runs[0].stats["events"] > 20 and runs[1].stats["events"] > 20
