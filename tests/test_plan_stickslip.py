"""Exact stick/slip friction at the contact corners of a plan bridge (issue 25, docs/plan.md section 4):
the law ``contact_stick_slip`` (mu, k) against its analytic quasi-static response, the single oblique
impact of docs/plan.md section 3 (tests/plan_reference.py), the energy balance and mirror symmetry
under a record pair, the regularised law ``contact_friction`` in the limit, no events at an open
corner, and its refusals."""
import copy
import math
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import plan_reference as ref
from generator.build.model import compile_network, load_model
from generator.common.errors import TopologyError
from generator.derive.ir import PythonModel, build
from generator.derive.mechanics import derive
from generator.describe import topology
from generator.describe.elements import xi_from_restitution
from generator.motions.records import Record
from generator.runtime import Options, integrate

ROOT = Path(__file__).resolve().parent.parent
SINGLE = ROOT / "examples" / "skew_single" / "bridge.toml"
PLAN = ROOT / "examples" / "won2008_plan" / "bridge.toml"
SS, REG = "contact_stick_slip", "contact_friction"
M, J, L, W = 600.0, 65000.0, 35.0, 17.0          # t, t m^2, m, m (tests/test_plan.py's free deck)


def _deck(skew_deg: float, law: str, normal: dict, name: str, mA: float = 1e16) -> dict:
    """One free deck (bearings of negligible stiffness) between two rigid abutments; the right joint's
    corners have the normal law ``normal`` and the tangential law ``law`` (mu_c and k_c or eps_c)."""
    fric = {"type": law, "mu": "mu_c", **({"k": "k_c"} if law == SS else {"eps": "eps_c"})}
    return {
        "model": {"name": name, "level": "bridge", "plane": "plan", "free_masses": True},
        "parameters": {"m": {"value": M}, "L_s": {"value": L}, "W_d": {"value": W}, "skew": {"value": skew_deg},
                       "mA": {"value": mA}, "kA": {"value": 1e18}, "kb": {"value": 1e-6},
                       "kh": {"value": 2e9}, "e": {"value": 0.7}, "gap": {"value": 0.01},
                       "mu_c": {"value": 0.3}, "k_c": {"value": 1e9}, "eps_c": {"value": 1e-6}},
        "laws": {"soft": {"type": "spring", "k": "kb"},
                 "rigid": {"type": "abutment_linear", "k": "kA", "ratio_active": 1.0},
                 "hit": normal, "fric": fric},
        "units": [{"name": "A1", "type": "abutment", "mass": "mA", "backfill": "rigid"},
                  {"name": "A2", "type": "abutment", "mass": "mA", "backfill": "rigid"}],
        "spans": [{"name": "S1", "mass": "m", "length": "L_s", "left": "A1", "right": "A2",
                   "bearings": ["soft", "soft"]}],
        "joints": [{"between": ["S1", "A2"], "gap": "gap", "law": "hit"}],
        "plan": {"width": "W_d", "skew_deg": "skew", "corner_friction": "fric", "spans": {"S1": {"inertia": J}}},
    }


_MODELS: dict = {}


def _model(skew_deg, law, normal="hertzdamp", mA=1e16):
    key = (skew_deg, law, normal, mA)
    if key not in _MODELS:
        nlaw = ({"type": "hertzdamp", "kh": "kh", "e": "e"} if normal == "hertzdamp"
                else {"type": "pounding", "k": 2e8, "e": "e", "m1": M, "m2": M,
                      **({"variant": "clip"} if normal == "clip" else {})})
        nm = f"ss_{int(skew_deg)}_{law[8]}_{normal[:4]}_{int(math.log10(mA))}"
        _MODELS[key] = compile_network(topology.load_dict(_deck(skew_deg, law, nlaw, nm, mA)))
    return _MODELS[key]


# --- (a) a pressed corner pushed slowly along the face ----------------------------------------------

def test_a_pressed_corner_pushed_along_the_face_is_elastic_then_slips_at_mu_n_and_unloads_with_slope_k():
    """skew 0, the deck pressed into A2 by a constant ground acceleration along x (its two corners share
    N = m a / 2 each, Kelvin contacts), pushed along the face (y) by a slow triangular ground acceleration
    to 1.5 mu a and back: each corner's force is k s (s its slip from the start) while |k s| < mu N,
    mu N (N the corner's own contact force) while it slips, and on unloading k (s - s_u) + F_u from the
    point where it stuck again; the slip phase happened and ended."""
    mu, k, a = 0.3, 2e6, 2.0
    cm = _model(0.0, SS, normal="keep", mA=1e6)
    p = cm.params({"mu_c": mu, "k_c": k})
    x0 = cm.init_state(p)
    names = cm.state_names
    n = cm.ir.n_coords
    x0[names.index("u_S1")] = 0.01 + M * a / 2e8            # the static penetration m a / S (S/2 per corner)
    dt, T = 0.005, 6.0
    t = np.arange(0.0, T + dt / 2, dt)
    ay = 1.5 * mu * a * np.interp(t, [0, 0.5, 2.5, 4.5, T], [0, 0, 1, 0, 0])
    acc = np.column_stack([-a * np.ones_like(t), -ay])
    lab = next(b.label for b in cm.ir.blocks if b.name.startswith("friction_") and b.name.endswith("_N"))
    nlab = lab[: -len(".friction")]
    slab = nlab[:-2] + ".S"
    sample = [f"{lab}.force", f"{lab}.deformation", f"{nlab}.force", f"{slab}.force"]
    r = integrate(cm, acc, dt, p, Options(rtol=1e-11, atol=1e-13, out_dt=1e-3), sample=sample, x0=x0)
    F, s, N, NS = (r.series(nm) for nm in sample)
    ev = [e[2] for e in r.event_log if e[2].startswith(lab)]
    assert ev.count(f"{lab}.slip_pos") + ev.count(f"{lab}.slip_neg") == 1 and ev.count(f"{lab}.stick") == 1, ev
    assert np.all(N > 0)                                    # pressed throughout: no touch/open events
    Fy = mu * N
    slipping = np.abs(np.abs(F) - Fy) < 1e-9 * Fy
    i0 = int(np.argmax(slipping))                           # first slipping sample
    i1 = i0 + int(np.argmin(slipping[i0:]))                 # first sample after the slip
    assert 0 < i0 < i1 < len(F) - 100
    stick = np.abs(F[:i0] - k * s[:i0])
    assert stick.max() < 4e-13 * Fy.max()                   # measured 3.8e-14 of mu N
    assert np.abs(np.abs(F[i0:i1]) - Fy[i0:i1]).max() < 1e-14 * Fy.max()  # slip: mu N (measured 0: the same expression)
    unload = np.abs(F[i1:] - (F[i1] + k * (s[i1:] - s[i1])))
    assert unload.max() < 1.2e-9 * Fy.max()                 # measured 1.1e-10 of mu N (elastic, slope k)
    assert abs(F[-1]) < 0.9 * Fy[-1] and abs(F[-1] - F[i1]) > 0.5 * Fy[-1]   # it did unload
    # the two corners share the push m a (the friction's moment about the centroid makes them differ)
    assert np.abs(N + NS - M * a).max() < 3e-6 * M * a     # measured 2.7e-7 (the slow push's inertia)
    assert np.ptp(N) > 0.5 * M * a / 2                      # N varies: measured by 1.05 m a / 2


# --- (b) one oblique impact ---------------------------------------------------------------------

def _impact(skew_deg, law, V, omega, e, mu, stiff):
    """tests/test_plan.py's single impact of the north-east corner (south corner 0.1 m short)."""
    cm = _model(skew_deg, law)
    over = {"hit_xi": xi_from_restitution(e, "hertzdamp"), "mu_c": mu, ("k_c" if law == SS else "eps_c"): stiff}
    p = cm.params(over)
    x0 = cm.init_state(p)
    names = cm.state_names
    n = cm.ir.n_coords
    iu, ith = names.index("u_S1"), names.index("th_S1")
    blocks = [b for b in cm.ir.blocks if b.name.startswith("joint_")]
    jn = next(b.label for b in blocks if b.name.endswith("_N"))
    js = next(b.label for b in blocks if b.name.endswith("_S"))

    def coeff(lab, i):
        x = np.zeros(cm.dims["nx"])
        x[i] = 1.0
        y = cm.outputs(0.0, x, np.zeros(cm.dims["nd"]), p, np.zeros(cm.dims["nu"]))
        return float(y[cm.output_names.index(f"{lab}.deformation")])
    A = np.array([[coeff(jn, iu), coeff(jn, ith)], [coeff(js, iu), coeff(js, ith)]])
    x0[iu], x0[ith] = np.linalg.solve(A, [0.01 - 1e-5, 0.01 - 0.1])
    x0[n + iu], x0[n + names.index("v_S1")], x0[n + ith] = V[0], V[1], omega
    flab = f"{jn}.friction"
    r = integrate(cm, np.zeros((3, 2)), 0.01, p, Options(rtol=1e-10, atol=1e-13, max_steps=2_000_000, out_dt=1e-5),
                  x0=x0, sample=[f"{flab}.deformation", f"{jn}.force"])
    xf = r.x_final
    got = {"u": xf[n + iu], "v": xf[n + names.index("v_S1")], "th": xf[n + ith]}
    return got, [e[2] for e in r.event_log], r.series(f"{flab}.deformation"), r.series(f"{jn}.force")


def _err(got, want, V, omega, r):
    scale = math.hypot(*V) + abs(omega) * math.hypot(*r)
    return max(abs(got["u"] - want["u"]), abs(got["v"] - want["v"]), abs(got["th"] - want["th"]) * math.hypot(*r)) / scale


@pytest.mark.parametrize("skew", [0.0, 30.0])
def test_b_a_slipping_impact_equals_the_impulse_solution(skew):
    """The slip row of docs/plan.md section 3 with a stiff stick (k = 1e9 kN/m per corner): the corner
    sticks for a few microseconds at first touch (N rises from 0 as the Hertz approach^1.5), then slips to
    the end; u', v', theta' after the impact equal the rigid-body impulse solution."""
    a = math.radians(skew)
    V, mu = ref.slip_case(M, J, L, W, a)
    want = ref.impact(M, J, L, W, a, V, 0.0, 0.6, mu, "slip")
    got, ev, _, _ = _impact(skew, SS, V, 0.0, 0.6, mu, 1e9)
    assert [x for x in ev if x.endswith(".contact")] == [next(x for x in ev if x.endswith(".contact"))]
    assert any(x.endswith(".N.friction.slip_pos") or x.endswith(".N.friction.slip_neg") for x in ev), ev
    err = _err(got, want, V, 0.0, ref.corner(L, W, a))
    assert err < 1e-8          # measured 9.3e-10 (skew 0), 3.8e-10 (skew 30): Hertzdamp's calibrated e


def test_b_a_sticking_impact_moves_tangentially_within_mu_n_max_over_k_and_tends_to_the_stick_row():
    """The stick row (w_t- = 0, mu = 2 above |W_nt| / W_tt) at skew 30: while the corner touches, its
    tangential movement stays within mu N_max / k; it slips only at the end of the impact, where N falls
    to 0 under the spring's force (and the spring gives back its energy); as k grows the post-impact
    velocities tend to the rigid stick solution."""
    a = math.radians(30.0)
    rr = ref.corner(L, W, a)
    Vx, om = 1.0, 0.02
    Vy = math.tan(a) * (Vx - om * rr[1]) - om * rr[0]
    want = ref.impact(M, J, L, W, a, (Vx, Vy), om, 0.8, 2.0, "stick")
    errs = []
    for k in (1e8, 1e10):
        got, ev, s, N = _impact(30.0, SS, (Vx, Vy), om, 0.8, 2.0, k)
        slips = [x for x in ev if ".N.friction.slip" in x]
        assert len(slips) == 1 and ev[ev.index(slips[0]) + 1].endswith(".N.separation"), ev   # the last switch
        c = np.flatnonzero(N > 0)
        moved = np.abs(s[c] - s[c[0]]).max()
        bound = 2.0 * N.max() / k
        assert 1e-3 * bound < moved < 0.4 * bound      # measured 0.042 (k = 1e8), 0.024 (1e10) of the bound
        errs.append(_err(got, want, (Vx, Vy), om, rr))
    assert errs[1] < 1.3e-4 < errs[0]                  # measured 1.3e-2 (k = 1e8), 1.3e-5 (1e10)


# --- (d) against the regularised law on a case that only slips ------------------------------------

def test_d_stick_slip_and_regularised_laws_meet_where_the_compliant_stick_vanishes():
    """The slip impact at skew 15 (w_t- = 1.8 m/s): the regularised law (eps = 1e-4 m/s, saturated:
    tanh(w_t/eps) = 1) is the impulse solution to 1.4e-9. The stick/slip law slips from the first
    touch, but while N rises fast (mu N'/k above the slip rate) its yield force outruns the spring and
    the corner sticks mid-impact: a compliant stick that changes the result for soft k. As k grows that
    stick vanishes and the two laws give the same slip history."""
    a = math.radians(15.0)
    V, mu = ref.slip_case(M, J, L, W, a)
    rr = ref.corner(L, W, a)
    g2, _, _, _ = _impact(15.0, REG, V, 0.0, 0.6, mu, 1e-4)
    diffs, sticks = [], []
    for k in (1e7, 3e7, 1e9):
        g1, ev, _, _ = _impact(15.0, SS, V, 0.0, 0.6, mu, k)
        diffs.append(_err(g1, g2, V, 0.0, rr))
        sticks.append(sum(x.endswith(".N.friction.stick") for x in ev))
    assert sticks[0] > 0 and sticks[1] > 0 and sticks[2] == 0, sticks
    assert diffs[2] < 2.4e-10 < 1e-6 < diffs[1] < diffs[0]   # measured 0.24, 4.4e-5, 2.4e-11


# --- (c) the energy balance and mirror symmetry under a record pair ---------------------------------

def _pair(record, pga=0.5, ratio=0.7):
    rx, ry = record(pga, 1), record(pga, 2)
    return rx, np.column_stack([rx.acc, ratio * ry.acc[: rx.n]])


def test_c_energy_balance_on_skew_single_and_no_events_at_an_open_corner(record):
    """examples/skew_single variant skew30_stickslip under a record pair: input = kinetic + strain +
    dissipated; each corner's friction switches free <-> touching only with its contact's own events (one
    touch per contact, one open per separation) and logs nothing while open; the dissipation of a
    corner never decreases."""
    cm = load_model(SINGLE, "skew30_stickslip")
    rx, acc = _pair(record)
    labs = [o[: -len(".force")] for o in cm.output_names if o.endswith(".friction.force")]
    r = cm.simulate(acc, rx.dt, Options(rtol=1e-9, atol=1e-11, out_dt=1e-3),
                    sample=[f"{lb}.dissipated" for lb in labs])
    assert r.energy()["balance_error"] < 5e-8              # measured 5.4e-9
    slips = 0
    for lb in labs:
        c = lb[: -len(".friction")]
        assert r.events.get(f"{lb}.touch", 0) == r.events.get(f"{c}.contact", 0)
        assert r.events.get(f"{lb}.open", 0) == r.events.get(f"{c}.separation", 0)
        slips += r.events.get(f"{lb}.slip_pos", 0) + r.events.get(f"{lb}.slip_neg", 0)
        d = r.series(f"{lb}.dissipated")
        # measured -2.2e-7 kN m of 76 between samples (the dense output; -8.5e-9 while the energy
        # quadratures were in the error norm, out of it since they must not steer the response)
        assert np.diff(d).min() > -3e-8 * max(d.max(), 1.0)
    assert slips > 10                                       # measured 94 (47 per corner of the A2 joint)
    # replay the log: every friction event of a corner falls while its contact touches, its touch and open at
    # the instant of the contact's contact and separation; the A1 corners never touch and log nothing
    touching, last = {}, {}
    for t, _, name in ((e[0], None, e[2]) for e in r.event_log):
        corner, what = name.rsplit(".", 1)
        if not corner.endswith(".friction"):
            if what in ("contact", "separation"):
                touching[corner] = what == "contact"
                last[corner] = t
            continue
        c = corner[: -len(".friction")]
        if what in ("touch", "open"):
            assert last[c] == t and touching[c] == (what == "touch"), (t, name)
        else:
            assert touching.get(c), (t, name)
    assert {lb for lb in labs if r.events.get(f"{lb}.touch", 0)} == {lb for lb in labs if ".A1-S1." not in lb}


def _plan_stickslip(sign=1.0) -> dict:
    d = tomllib.loads(PLAN.read_text())
    d["model"]["name"] = f"won_plan_ss_{'m' if sign < 0 else 'p'}"
    d["model"]["default_variant"] = "skew30"
    fr = d["plan"]["corner_friction"]
    d["laws"][fr] = {"type": SS, "mu": d["laws"][fr]["mu"], "k": 5e5}
    return d


def test_c_energy_balance_on_won2008_plan_and_mirror_symmetry(record):
    """won2008_plan skew30 with stick/slip corners: the energy balance closes; +30 deg under (a_x, a_y)
    equals -30 deg under (a_x, -a_y): u equal, v and theta opposite, the north corner's friction force
    of one the south corner's of the other."""
    d = _plan_stickslip()
    cm = compile_network(topology.load_dict(d, "bridge.toml"))
    dm = copy.deepcopy(d)
    dm["model"]["name"] += "_mirror"
    dm["variants"]["skew30"]["parameters"] = {k: (-v if "skew" in k else v)
                                              for k, v in dm["variants"]["skew30"]["parameters"].items()}
    cmm = compile_network(topology.load_dict(dm, "bridge.toml"))
    rx, acc = _pair(record)
    accm = acc * np.array([1.0, -1.0])
    labs = [o[: -len(".force")] for o in cm.output_names if o.endswith(".friction.force")]
    sample = ["u_S1", "v_S1", "th_S1", "u_S3", "th_S3"] + [f"{lb}.force" for lb in labs]
    opts = Options(rtol=1e-10, atol=1e-12, out_dt=0.01)
    r = cm.simulate(acc, rx.dt, opts, sample=sample)
    rm = cmm.simulate(accm, rx.dt, opts, sample=sample)
    assert r.energy()["balance_error"] < 2e-9               # measured 1.6e-10
    assert sum(v for k, v in r.events.items() if ".friction.slip" in k) > 100     # measured 339
    scale = max(np.abs(r.series("u_S1")).max(), 1e-9)
    for nm, sgn in (("u_S1", 1), ("v_S1", -1), ("th_S1", -1), ("u_S3", 1), ("th_S3", -1)):
        dev = np.abs(r.series(nm) - sgn * rm.series(nm)).max()
        ref_ = max(np.abs(r.series(nm)).max(), 1e-12)
        assert dev < 4e-10 * ref_ + 1e-12 * scale, (nm, dev)   # measured <= 3.9e-11 of the peak
    for lb in labs:
        other = lb.replace(".N.", ".X.").replace(".S.", ".N.").replace(".X.", ".S.")
        f, fm = r.series(f"{lb}.force"), rm.series(f"{other}.force")
        assert np.abs(f + fm).max() < 5e-9 * max(np.abs(f).max(), 1.0)   # measured <= 4.3e-10 of the peak


# --- exact kinematics -----------------------------------------------------------------------------

def test_the_law_with_exact_kinematics_closes_its_energy_balance(record):
    """small_rotations = false: the law is no constraint law (its force is its own state's or mu N), so
    it runs on the exact slip of the rotated corner (the face turning with the right body); the energy
    balance closes as in the small-rotation model."""
    d = tomllib.loads(SINGLE.read_text())
    d["model"]["name"] = "skew_single_ss_exact"
    d["model"]["small_rotations"] = False
    cm = compile_network(topology.load_dict(d, "bridge.toml", "skew30_stickslip"))
    rx, acc = _pair(record)
    r = cm.simulate(acc, rx.dt, Options(rtol=1e-9, atol=1e-11), sample=["u_S1"])
    assert r.energy()["balance_error"] < 5e-8               # measured 5.4e-9
    assert sum(v for k, v in r.events.items() if ".friction.slip" in k) > 10     # measured 94


# --- refusals ------------------------------------------------------------------------------------

def _single_with(law: dict) -> dict:
    d = tomllib.loads(SINGLE.read_text())
    d["laws"]["joint_friction"] = law
    return d


@pytest.mark.parametrize("law, key, words", [
    ({"type": SS, "mu": -0.1, "k": 5e5}, "laws.joint_friction.mu", "-0.1"),
    ({"type": SS, "mu": 0.0, "k": 5e5}, "laws.joint_friction.mu", "0"),
    ({"type": SS, "mu": 0.2, "k": 0.0}, "laws.joint_friction.k", "0"),
    ({"type": SS, "mu": 0.2, "k": -5.0}, "laws.joint_friction.k", "-5"),
    ({"type": SS, "mu": 0.2}, "laws.joint_friction", "k"),
    ({"type": "friction", "mu": 0.2, "N": 10.0}, "plan.corner_friction", "contact_stick_slip"),
])
def test_bad_corner_friction_is_refused_in_one_line(law, key, words):
    with pytest.raises(TopologyError) as exc:
        topology.load_dict(_single_with(law), "bridge.toml")
    msg = str(exc.value)
    assert "\n" not in msg and "bridge.toml" in msg and key in msg and words in msg, msg


def test_bad_corner_friction_exits_2_from_the_cli(tmp_path):
    d = _single_with({"type": SS, "mu": 0.2, "k": -5.0})
    src = SINGLE.read_text().replace('type = "contact_friction"\nmu = "mu_joint"\neps = "eps_fric"',
                                     'type = "contact_stick_slip"\nmu = "mu_joint"\nk = -5.0')
    assert src != SINGLE.read_text() and d
    f = tmp_path / "bridge.toml"
    f.write_text(src)
    p = subprocess.run([sys.executable, "-m", "generator", "inspect", str(f)], capture_output=True, text=True,
                       cwd=ROOT)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    lines = [x for x in p.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "laws.joint_friction.k" in lines[0], p.stderr


# --- the backends -----------------------------------------------------------------------------------

def test_the_casadi_functions_and_the_python_evaluator_equal_the_c_library():
    """The law through the CasADi backend and the IR's Python evaluator: the right-hand side, outputs,
    guards (the plastic slip rate reads the normal force's rate through the accelerations) and jumps
    (the stick reset writes out the normal force) equal the C library's at random states in every
    combination of the contact's and the friction's modes."""
    pytest.importorskip("casadi")
    cm = _model(30.0, SS)
    F = cm.casadi()
    py = PythonModel(cm.ir)
    p = cm.params()
    names = cm.state_names
    n = cm.ir.n_coords
    modes = [e.name for e in cm.ir.modes]
    fr = [i for i, m in enumerate(modes) if m.startswith("friction_")]
    ct = [i for i, m in enumerate(modes) if m.startswith("joint_")]
    rng = np.random.default_rng(11)
    worst = {"casadi": 0.0, "python": 0.0}
    for i in range(40):
        x = np.zeros(cm.dims["nx"])
        x[:n] = rng.uniform(-0.02, 0.02, n)
        x[names.index("u_S1")] = 0.01 + rng.uniform(-1e-3, 2e-3)        # the corners near their contact
        x[n:2 * n] = rng.uniform(-1.0, 1.0, n)
        for nm in names:
            if nm.endswith(".z"):
                x[names.index(nm)] = rng.uniform(-1e-5, 1e-5)
            if nm.endswith(".v0"):
                x[names.index(nm)] = rng.uniform(0.1, 1.0)
        d = np.zeros(cm.dims["nd"])
        for j in fr:
            d[j] = float(rng.integers(0, 4))
        for j in ct:
            d[j] = float(rng.integers(0, 2))
        u = np.zeros(max(cm.dims["nu"], 1))
        for what in ("rhs", "outputs", "guards"):
            c_val = np.asarray(getattr(cm, what)(0.0, x, d, p, u), float).ravel()
            scale = max(1.0, np.max(np.abs(c_val)))
            a = np.asarray(F[what](0.0, x, d, p, u), float).ravel()
            b = np.asarray(getattr(py, what)(0.0, x, d, p, u), float).ravel()
            worst["casadi"] = max(worst["casadi"], float(np.max(np.abs(a - c_val)) / scale))
            worst["python"] = max(worst["python"], float(np.max(np.abs(b - c_val)) / scale))
        for k, g in enumerate(cm.ir.guards):
            if not g.element.startswith("friction_"):
                continue
            xn, dn, ok = F["jump"](k, 0.0, x, d, p, u)
            rc, xc, dc = cm.jump(k, 0.0, x, d, p, u)
            rp, xp, dp = py.jump(k, 0.0, x, d, p, u)
            assert (float(ok) == 1.0) == (rc == 0) == (rp == 0)
            if rc == 0:
                sx = max(1.0, np.max(np.abs(xc)))
                worst["casadi"] = max(worst["casadi"], float(np.max(np.abs(np.asarray(xn, float).ravel() - xc))) / sx)
                worst["python"] = max(worst["python"], float(np.max(np.abs(np.asarray(xp) - xc))) / sx)
                assert np.array_equal(np.asarray(dn, float).ravel(), np.asarray(dc, float))
    # measured 5.8e-16 (CasADi), 1.2e-14 (Python: math's operation order, relative to the largest entry)
    assert worst["casadi"] < 6e-15 and worst["python"] < 1.2e-13, worst


# --- the normal force's rate in the plastic slip rate ---------------------------------------------------

def _ms_single(tmp_path) -> Path:
    """examples/skew_single with multi-support excitation (every unit its own pair)."""
    text = SINGLE.read_text().replace('plane = "plan"', 'plane = "plan"\nexcitation = "multi"', 1)
    p = tmp_path / "skew_single_ms.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("which", ["uniform", "multi"])
def test_the_slip_guard_reads_the_rate_of_the_normal_force(tmp_path, which):
    """In slip the stick guard is Delta' - (mu/k) N': its N' (the chain rule through the state rates, the
    accelerations and, with multi-support excitation, the support motions) equals a central difference
    of the generated normal force along the generated rates, at random states of a pressed corner."""
    if which == "uniform":
        cm = _model(30.0, SS)
        mu, k = 0.3, 1e9
        p = cm.params()
    else:
        cm = compile_network(topology.load(_ms_single(tmp_path), "skew30_stickslip"))
        mu, k = 0.2, 5e5
        p = cm.params()
    names, n = cm.state_names, cm.ir.n_coords
    outs = cm.output_names
    modes = [e.name for e in cm.ir.modes]
    fr = [m for m in modes if m.startswith("friction_") and m.endswith("_N")][-1]    # at A2: its D reads u_g
    ct = fr[len("friction_"):]
    flab = next(o[: -len(".force")] for o in outs if o.endswith(".N.friction.force") and
                o.startswith(next(b.label for b in cm.ir.blocks if b.name == fr)))
    nlab = flab[: -len(".friction")]
    slot = next(g.index for g in cm.ir.guards if g.element == fr and any(c.event == "stick" for c in g.cases))
    rng = np.random.default_rng(2)
    worst, checked = 0.0, 0
    nu = max(cm.dims["nu"], 1)
    for _ in range(200):
        x = np.zeros(cm.dims["nx"])
        x[:n] = rng.uniform(-0.01, 0.01, n)
        x[n:2 * n] = rng.uniform(-0.3, 0.3, n)
        if which == "multi":
            x[names.index("u_S1")] += 0.06                          # the A2 corner near its gap of 5 cm
        for nm in names:
            if nm.endswith(".v0"):
                x[names.index(nm)] = rng.uniform(0.2, 1.0)
        u = rng.uniform(-0.02, 0.02, nu) if which == "multi" else rng.uniform(-2, 2, nu)
        d = np.zeros(cm.dims["nd"])
        d[modes.index(ct)] = 1.0
        d[modes.index(fr)] = 2.0                                   # slip_pos
        y = cm.outputs(0.0, x, d, p, u)
        N = y[outs.index(f"{nlab}.force")]
        if not N > 10.0:                                          # a corner pressed by at least 10 kN
            continue
        f = np.asarray(cm.rhs(0.0, x, d, p, u))
        h = 1e-7

        def at(s, what):
            us = u.copy()
            if which == "multi":               # u = [a_s..., v_s..., d_s...]: v += s a, d += s v
                m = nu // 3
                us[m:2 * m] = u[m:2 * m] + s * u[:m]
                us[2 * m:] = u[2 * m:] + s * u[m:2 * m]
            return cm.outputs(0.0, x + s * f, d, p, us)[outs.index(what)]
        # Delta is linear in q and the support displacements: Delta' is Delta of (q', the support velocities)
        xv, uv = np.zeros_like(x), np.zeros(nu)
        xv[:n] = x[n:2 * n]
        if which == "multi":
            uv[2 * (nu // 3):] = u[nu // 3: 2 * (nu // 3)]
        V = cm.outputs(0.0, xv, d, p, uv)[outs.index(f"{flab}.deformation")]
        g = cm.guards(0.0, x, d, p, u)[slot]
        Ndot = (V - g) * k / mu
        num = (at(h, f"{nlab}.force") - at(-h, f"{nlab}.force")) / (2 * h)
        worst = max(worst, abs(Ndot - num) / max(abs(num), 1.0))
        checked += 1
    assert checked > 20, checked
    # measured 1.5e-9 (uniform), 3.8e-10 (multi; 0.78 with the support motions' terms left out of the
    # difference): the central difference's own error
    assert worst < 1.5e-8, worst


def test_energy_balance_closes_with_different_support_motions(tmp_path, record):
    """skew_single skew30_stickslip with multi-support excitation (a different pair at each abutment,
    the A2 corners' approach moving with the supports' own motions): input = kinetic + strain +
    dissipated, and the corners slip."""
    cm = load_model(_ms_single(tmp_path), "skew30_stickslip")
    recs = [record(0.5, s) for s in (1, 2, 101, 102)]
    n = min(r.n for r in recs) - 1
    cols = np.column_stack([recs[0].acc[:n], 0.7 * recs[2].acc[:n], recs[1].acc[:n], 0.7 * recs[3].acc[:n]])
    r = cm.simulate(Record(cols, recs[0].dt, supports=list(cm.ir.supports)), options=Options(rtol=1e-9, atol=1e-11),
                    sample=["th_S1"])
    assert r.energy()["balance_error"] < 9e-9               # measured 9.0e-10
    assert sum(v for k, v in r.events.items() if ".friction.slip" in k) > 20     # measured 75


@pytest.mark.parametrize("law", [{"type": SS, "mu": "mu", "k": 1e5}, {"type": REG, "mu": "mu", "eps": 1e-3}])
def test_a_corner_law_without_a_contact_is_refused_in_one_line(law, tmp_path):
    """A contact point's tangential law as a chain bearing (no contact to read its force from) is refused
    naming the law's key, exit 2, nothing written (it generated C that read an undefined N_normal)."""
    d = tomllib.loads((ROOT / "examples" / "won2008" / "bridge.toml").read_text())
    d["laws"]["movable_bearing"] = law
    with pytest.raises(TopologyError) as exc:
        build(derive(topology.load_dict(d, "bridge.toml")))
    msg = str(exc.value)
    assert "\n" not in msg and "laws.movable_bearing" in msg and "has no contact" in msg, msg
    if law["type"] != SS:
        return
    src = (ROOT / "examples" / "won2008" / "bridge.toml").read_text()
    bad = re.sub(r'^type = "friction"$', 'type = "contact_stick_slip"\nk = 1e5', src, count=1, flags=re.M)
    bad = re.sub(r'^eps = "eps_fric"$', "", bad, count=1, flags=re.M)
    assert bad.count("contact_stick_slip") == 1
    f = tmp_path / "bridge.toml"
    f.write_text(bad)
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "generator", "generate", str(f), "-o", str(out), "--no-compile"],
                       capture_output=True, text=True, cwd=ROOT)
    lines = [x for x in p.stderr.splitlines() if x.strip()]
    assert p.returncode == 2 and len(lines) == 1 and "has no contact" in lines[0], p.stderr
    assert not out.exists()


def test_the_friction_is_free_in_every_force_free_mode_of_its_contact():
    """A clipped Kelvin contact has two force-free modes, open and detached (still overlapping, its force
    clipped at 0): the corner's friction leaves contact (its 'open' guard falls below 0) in both and
    enters it (its 'touch' guard) only in the touching mode."""
    cm = _model(0.0, SS, normal="clip", mA=1e6)
    p = cm.params()
    modes = [e.name for e in cm.ir.modes]
    fr = next(m for m in modes if m.startswith("friction_") and m.endswith("_N"))
    ct = modes.index(fr[len("friction_"):])
    slots = {c.event: g.index for g in cm.ir.guards if g.element == fr for c in g.cases}
    x = cm.init_state(p)
    u = np.zeros(max(cm.dims["nu"], 1))
    for cmode, touching in ((0, False), (1, True), (2, False)):
        d = np.zeros(cm.dims["nd"])
        d[ct] = cmode
        d[modes.index(fr)] = 0.0                                  # free
        g_touch = cm.guards(0.0, x, d, p, u)[slots["touch"]]
        d[modes.index(fr)] = 1.0                                  # stick
        g_open = cm.guards(0.0, x, d, p, u)[slots["open"]]
        assert (g_touch, g_open) == ((-1.0, 1.0) if touching else (1.0, -1.0)), (cmode, g_touch, g_open)
