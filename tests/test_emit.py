"""Emission: determinism, strict compilation, three backends agreeing, builds and caching, generated/."""
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from conftest import NETS, REPO, WON

CC = shutil.which("cc") or shutil.which("gcc")
CXX = shutil.which("g++") or shutil.which("c++")


def _digest_script(seed):
    code = textwrap.dedent(f"""
        import hashlib, sys
        sys.path.insert(0, {str(REPO)!r})
        from generator.cli import generate_files
        h = hashlib.sha256()
        for path, variant in [({str(WON)!r}, "N-L"), ({str(REPO / 'examples/six_span/bridge.toml')!r}, None)]:
            name, files, _ = generate_files(path, variant, "both")
            for k in sorted(files):
                h.update(k.encode()); h.update(files[k].encode())
        print(h.hexdigest())
    """)
    env = dict(os.environ, PYTHONHASHSEED=str(seed))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout.strip()


def test_generation_is_byte_identical_across_hash_seeds():
    # two seeds (each a sympy derivation and rendering in a fresh interpreter, 7 s CPU): a third
    # comes from test_generated_folder_is_in_sync, whose `generate --check` (won2008 N-L among its
    # models, "both" backends) runs under the environment's random seed against files written
    # under another
    assert _digest_script(0) == _digest_script(12345)


def test_generated_folder_is_in_sync():
    r = subprocess.run([sys.executable, "-m", "generator", "generate", "--check"], capture_output=True, text=True,
                       cwd=REPO)
    assert r.returncode == 0, r.stdout[-4000:] + "\nrun: bridgegen generate --update"


@pytest.mark.skipif(CC is None, reason="no C compiler")
@pytest.mark.parametrize("model", ["won2008_N_L", "won2008_L_C1", "sdof", "two_masses_gap", "block_stickslip"])
def test_generated_c_compiles_strictly(model, tmp_path):
    d = REPO / "generated" / model
    for f in [f"{model}.c", f"{model}_bind.c", "bg_integrator.c", f"main_{model}.c", f"casadi/{model}_casadi.c"]:
        r = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c", str(d / f), "-I", str(d),
                            "-o", str(tmp_path / "o.o")], capture_output=True, text=True)
        assert r.returncode == 0, f + "\n" + r.stderr
    if CXX:
        r = subprocess.run([CXX, "-x", "c++", "-std=c++11", "-Wall", "-Wextra", "-Werror", "-fsyntax-only",
                            str(d / f"{model}.h")], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        r = subprocess.run([CXX, "-x", "c++", "-fsyntax-only", str(d / "bg_integrator.h")], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr


def _random_points(ir, n, rng):
    """Random states, parameters and inputs covering every mode of every element."""
    pts = []
    for k in range(n):
        x = np.zeros(len(ir.states))
        for i, e in enumerate(ir.states):
            if e.kind == "q":
                x[i] = rng.normal(0, 0.05) if e.unit == "m" else rng.normal(0, 2e-3)
            elif e.kind == "v":
                x[i] = rng.normal(0, 0.5)
            elif e.name.endswith(".xm"):
                x[i] = rng.uniform(0.001, 0.08)
            elif e.name.endswith(".z"):
                x[i] = rng.uniform(-0.05, 0.05)
            elif e.name.endswith(".s"):
                x[i] = rng.uniform(0.0, 0.05)
            elif e.name.endswith(".x0") or e.name.endswith(".xmax"):
                x[i] = rng.uniform(0.03, 0.2)
            elif e.name.endswith(".v0"):
                x[i] = rng.uniform(0.1, 1.0)
            else:
                x[i] = rng.uniform(0, 100)
        d = np.zeros(len(ir.modes))
        for b in ir.blocks:
            if b.mode_index is not None:
                nm = len(b.cases)
                d[b.mode_index] = k % nm if k < 8 else rng.integers(nm)
        scale = rng.uniform(0.8, 1.25, ir.n_user_params)
        u = rng.normal(0, 3.0, len(ir.inputs))
        pts.append((rng.uniform(0, 20), x, d, scale, u))
    return pts


def _close(a, b, what):
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.maximum(np.abs(a), np.abs(b))
    tol = 1e-12 * scale + 1e-12 * max(1.0, float(np.max(scale)) if scale.size else 1.0) * 1e-2
    bad = np.nonzero(np.abs(a - b) > tol)[0]
    assert not len(bad), f"{what}: {len(bad)} entries differ, first {bad[0]}: {a[bad[0]]!r} vs {b[bad[0]]!r}"


def _python_model(ir):
    """generator.derive.ir.PythonModel with its expressions lambdified over identifier-named
    symbols: one xreplace per expression instead of lambdify's substitution of each dotted
    state, mode and parameter name in turn (less than half the CPU: 2.3-2.8 s instead of
    6.6-6.8 s for 14 points of the reference bridge N-L). Its values differ from PythonModel's
    by summation order only: measured 4e-14 relative, below _close's 1e-12.

    Each function takes only the symbols its expression holds (the call still passes every
    state, mode, parameter and input; a wrapper picks them): lambdify's cost grows with its
    argument count (about 26 ms per expression over the six-span bridge's few hundred
    symbols), the printed body is the same, so the values are bit for bit those of a
    lambdify over every symbol."""
    import sympy as sp
    from generator.derive.ir import PythonModel

    class Fast(PythonModel):
        def _f(self, expr, extra=()):
            key = (expr, tuple(extra))
            if key not in self._cache:
                args = list(self.syms) + list(extra)
                e = sp.sympify(expr)
                free = e.free_symbols
                used = [i for i, a in enumerate(args) if a in free]
                safe = {args[i]: sp.Symbol(f"_a{i}") for i in used}
                fn = sp.lambdify([safe[args[i]] for i in used], e.xreplace(safe), modules="math", dummify=False)
                self._cache[key] = ((lambda *v, fn=fn, used=used: fn(*[v[i] for i in used])), args)
            return self._cache[key][0]
    return Fast(ir)


def backends_agree(cc, ck, n_points: int, seed: int) -> None:
    """C, CasADi and the lambdified IR agree on every function and jump at random states and
    parameter points covering every mode (shared with tests/test_differential.py)."""
    ir = cc.ir
    py = _python_model(ir)
    rng = np.random.default_rng(seed)
    defaults = np.array([e.default for e in ir.params[: ir.n_user_params]])
    # parameters in (0, 1] (ratios, exponents, restitution) are only scaled down: their domains end at 1
    unit = (defaults > 0) & (defaults <= 1)
    # parameters read only at load (e of a clip/approach impact law) keep their values: the model refuses others
    fixed = np.array([e.name in cc.ir.meta.get("frozen_params", {}) for e in ir.params[: ir.n_user_params]])
    for t, x, d, scale, u in _random_points(ir, n_points, rng):
        pu = np.where(fixed, defaults, defaults * np.where(unit, np.minimum(scale, 1.0), scale))
        over = dict(zip(cc.param_names, pu))
        pc, pk = cc.params(over), ck.params(over)
        _close(pc, pk, "derived parameters C/CasADi")
        _close(pc, py.derived(pu), "derived parameters C/Python")
        _close(cc.init_state(pc), ck.init_state(pc), "init_state")
        rc, rk, rp = cc.rhs(t, x, d, pc, u), ck.rhs(t, x, d, pc, u), py.rhs(t, x, d, pc, u)
        _close(rc, rk, "rhs C/CasADi")
        _close(rc, rp, "rhs C/Python")
        _close(cc.guards(t, x, d, pc, u), ck.guards(t, x, d, pc, u), "guards C/CasADi")
        _close(cc.guards(t, x, d, pc, u), py.guards(t, x, d, pc, u), "guards C/Python")
        yc = cc.outputs(t, x, d, pc, u)
        _close(yc, ck.outputs(t, x, d, pc, u), "outputs C/CasADi")
        _close(yc, py.outputs(t, x, d, pc, u), "outputs C/Python")
        _close(cc.init_modes(t, x, pc, u), ck.init_modes(t, x, pc, u), "init_modes")
        for g in ir.guards:
            okc, xc, dc = cc.jump(g.index, t, x, d, pc, u)
            okk, xk, dk = ck.jump(g.index, t, x, d, pc, u)
            okp, xp, dp = py.jump(g.index, t, x, d, pc, u)
            assert okc == okk == okp
            if okc == 0:
                _close(xc, xk, "jump x C/CasADi")
                _close(xc, xp, "jump x C/Python")
                assert list(dc) == list(dk) == list(dp[: len(dc)])


@pytest.mark.parametrize("path,variant", [(WON, "N-L"), (WON, "L-C2"), (REPO / "examples/six_span/bridge.toml", None),
                                          (NETS / "two_masses_gap.toml", None), (NETS / "abutment_hfd.toml", None),
                                          (NETS / "block_stickslip.toml", None)])
def test_c_casadi_and_python_agree(path, variant):
    from generator.build.model import load_model
    cc = load_model(path, variant, "c", cached=False)      # the full IR, not the cached view
    ck = load_model(path, variant, "casadi", cached=False)
    backends_agree(cc, ck, 14, 7)


def test_casadi_jacobians_match_finite_differences():
    import casadi as ca
    from generator.emit.casadi_code import jacobians
    from generator.build.model import load_model
    cm = load_model(WON, "L-C1", "c", cached=False)     # jacobians need the full IR
    J = jacobians(cm.ir)
    rng = np.random.default_rng(3)
    t, x, d, scale, u = _random_points(cm.ir, 1, rng)[0]
    p = cm.params()
    Jx = np.array(J["dfdx"](t, x, d, p, u))
    h = 1e-6
    for j in (0, 3, 15):
        e = np.zeros_like(x)
        e[j] = h
        fd = (cm.rhs(t, x + e, d, p, u) - cm.rhs(t, x - e, d, p, u)) / (2 * h)
        # measured worst 1.2e-10 of max |fd| (central differences at h = 1e-6: their round-off)
        np.testing.assert_allclose(Jx[:, j], fd, rtol=0, atol=2e-9 * np.abs(fd).max())
    Jp = np.array(J["dfdp"](t, x, d, p, u))
    assert Jp.shape == (len(x), len(p)) and np.isfinite(Jp).all()
    # d rhs / d p against a finite difference in one parameter (the abutment damping ratio)
    k = cm.param_names.index("zeta_A")
    pu = np.array([e.default for e in cm.ir.params[: cm.ir.n_user_params]])
    e = np.zeros_like(pu)
    e[k] = 1e-6
    fd = (cm.rhs(t, x, d, cm.params(dict(zip(cm.param_names, pu + e))), u)
          - cm.rhs(t, x, d, cm.params(dict(zip(cm.param_names, pu - e))), u)) / 2e-6
    # the user parameter enters through the derived constants: chain rule via the derived() function
    from generator.emit.casadi_code import build_functions
    fx = build_functions(cm.ir)
    pp = ca.SX.sym("pp", len(p))
    full = fx["derived"](pp)
    dfdu = ca.Function("g", [pp], [ca.jacobian(fx["rhs"](t, x, d, full, u), pp)])
    np.testing.assert_allclose(np.array(dfdu(p))[:, k], fd, rtol=0, atol=3e-11 * np.abs(fd).max())  # measured 2.8e-12


def test_casadi_functions_save_and_load(tmp_path):
    import casadi as ca
    from generator.emit.casadi_code import build_functions
    from generator.build.model import load_model
    cm = load_model(NETS / "two_masses_gap.toml", cached=False)
    fx = build_functions(cm.ir)
    fx["rhs"].save(str(tmp_path / "rhs.casadi"))
    g = ca.Function.load(str(tmp_path / "rhs.casadi"))
    rng = np.random.default_rng(1)
    x = rng.normal(0, 0.05, cm.dims["nx"])
    p = cm.params()
    for mode in (0.0, 1.0):
        d = np.array([mode])
        np.testing.assert_allclose(np.array(g(0.3, x, d, p, [1.5])).ravel(), cm.rhs(0.3, x, d, p, [1.5]), rtol=1e-13)


def test_build_cache_hit_miss_and_concurrency(tmp_path, monkeypatch):
    from generator.build import compile as build
    from generator.cli import generate_files
    monkeypatch.setenv("BRIDGEGEN_CACHE", str(tmp_path / "cache"))
    name, files, _ = generate_files(str(NETS / "sdof.toml"), None, "c")
    srcs = [f"{name}.c", f"{name}_bind.c", "bg_integrator.c"]
    cfiles = {k: v for k, v in files.items() if "/" not in k}
    r1 = build.build_library(name, cfiles, srcs)
    r2 = build.build_library(name, cfiles, srcs)
    assert not r1.hit and r2.hit and r1.path == r2.path
    changed = dict(cfiles)
    changed[f"{name}.c"] = changed[f"{name}.c"].replace("/* Right-hand side", "/* (changed) Right-hand side")
    r3 = build.build_library(name, changed, srcs)
    assert not r3.hit and r3.path != r1.path
    # two processes building the same new model at once both succeed with one library
    monkeypatch.setenv("BRIDGEGEN_CACHE", str(tmp_path / "cache2"))
    code = textwrap.dedent(f"""
        import sys; sys.path.insert(0, {str(REPO)!r})
        from generator.build.model import load_model
        cm = load_model({str(NETS / 'two_masses_gap.toml')!r})
        print(cm.path)
    """)
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=dict(os.environ)) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    paths = {o[0].strip() for o in outs}
    assert len(paths) == 1
    leftovers = [p for p in (tmp_path / "cache2").iterdir() if p.name.startswith(".build-")]
    assert not leftovers


def test_failed_compile_reports_compiler_message(tmp_path, monkeypatch):
    from generator.build import compile as build
    from generator.common.errors import BuildError
    monkeypatch.setenv("BRIDGEGEN_CACHE", str(tmp_path))
    with pytest.raises(BuildError) as ei:
        build.build_library("broken", {"broken.c": "int f(void) { return undefined_symbol; }\n"}, ["broken.c"])
    assert "undefined_symbol" in str(ei.value) and ei.value.build_dir and os.path.isdir(ei.value.build_dir)


def test_missing_compiler_is_said_plainly(monkeypatch):
    from generator.build import compile as build
    from generator.common.errors import BuildError
    monkeypatch.setenv("CC", "/nonexistent/cc")
    build.compiler_identity.cache_clear()
    with pytest.raises(BuildError) as ei:
        build.build_library("x", {"x.c": "int x;"}, ["x.c"])
    assert "cannot be run" in str(ei.value)
    build.compiler_identity.cache_clear()


@pytest.mark.skipif(shutil.which("cmake") is None or CC is None, reason="needs cmake and a C compiler")
def test_emitted_cmake_project_builds_outside_the_repo_and_matches_python(tmp_path, record):
    from generator.build.model import load_model
    from generator.motions.records import write_text
    from generator.runtime import Options
    src = REPO / "generated" / "won2008_L_C1"
    proj = tmp_path / "proj"
    shutil.copytree(src, proj, ignore=shutil.ignore_patterns("casadi"))
    rec = record(0.3, 2)
    write_text(tmp_path / "rec.txt", rec)
    subprocess.run(["cmake", "-S", str(proj), "-B", str(proj / "build"), "-DCMAKE_BUILD_TYPE=Release"],
                   check=True, capture_output=True)
    subprocess.run(["cmake", "--build", str(proj / "build")], check=True, capture_output=True)
    out = subprocess.run([str(proj / "build" / "main_won2008_L_C1"), str(tmp_path / "rec.txt")], capture_output=True,
                         text=True, check=True).stdout
    peaks = {ln.split()[0]: (float(ln.split()[1]), float(ln.split()[2])) for ln in out.splitlines()
             if ln and not ln.startswith("#")}
    from generator.motions.records import read_text
    rr = read_text(tmp_path / "rec.txt")
    res = load_model(WON, "L-C1").simulate(rr.acc, rr.dt, Options(method="dopri5"))
    assert set(peaks) == {"unit.A1", "unit.P1", "unit.P2", "unit.A2", "joint.A1-P1", "joint.P1-P2", "joint.P2-A2"}
    for k, (mx, mn) in peaks.items():   # measured <= 2.4e-13 (the driver prints 13 digits)
        pk = res.peak(k)
        assert mx == pytest.approx(pk["max"], rel=3e-12, abs=1e-15)
        assert mn == pytest.approx(pk["min"], rel=3e-12, abs=1e-15)


# --- issue 21 item 2: every constant reaches the generated code as its exact double ---------------
_K0, _M0, _Z0 = 3947.8417604357433, 100.0, 0.05          # examples/networks/sdof.toml


def _sdof_variant(tmp_path, name, k_value, k_expr, outputs=()):
    text = (NETS / "sdof.toml").read_text()
    text = text.replace('name = "sdof"', f'name = "{name}"')
    text = text.replace("k    = { value = 3947.8417604357433", f"k    = {{ value = {k_value!r}")
    text = text.replace('k = "k"', f'k = "{k_expr}"')
    assert name in text and repr(k_value) in text and k_expr in text
    for n, e in outputs:
        text += f'\n[[outputs]]\nname = "{n}"\nexpr = "{e}"\n'
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return p


def _step_peak():
    """min u(t) of m u'' + c u' + k u = -m a0 from rest (a constant record a0 = 1 m/s^2): the
    closed-form first overshoot -(a0/wn^2)(1 + exp(-zeta pi / sqrt(1 - zeta^2)))."""
    import math
    wn2 = _K0 / _M0
    return -(1.0 / wn2) * (1.0 + math.exp(-_Z0 * math.pi / math.sqrt(1.0 - _Z0 * _Z0)))


@pytest.mark.skipif(CC is None, reason="no C compiler")
def test_integer_and_symbolic_constants_are_exact_doubles_in_c_and_casadi(tmp_path):
    """k*10**20 (10^20 > 2^64 was printed as a C int literal and truncated: 12.9x softer),
    an output u*2**64 (was always 0) and k*exp(1) (M_E is not C99: did not compile) give the
    closed-form step response, the same as k*1e20, in C and CasADi."""
    import math
    from generator.build.model import load_model
    from generator.runtime import Options
    acc, dt, opts = np.full(301, 1.0), 0.01, Options(method="dopri5", rtol=1e-10)
    exact = _step_peak()                      # -0.0469742204865 m
    pow_model = _sdof_variant(tmp_path, "c_pow", _K0 * 1e-20, "k*10**20", [("big", "u*2**64"), ("ue", "u*exp(1)")])
    runs = {
        "k*10**20 (C)": load_model(pow_model, backend="c", cached=False),
        "k*10**20 (CasADi)": load_model(pow_model, backend="casadi", cached=False),
        "k*1e20": load_model(_sdof_variant(tmp_path, "c_ref", _K0 * 1e-20, "k*1e20"), cached=False),
        "k*exp(1)": load_model(_sdof_variant(tmp_path, "c_exp", _K0 / 2.718281828459045, "k*exp(1)"), cached=False),
    }
    peaks = {}
    for what, m in runs.items():
        r = m.simulate(acc, dt, opts)
        peaks[what] = r.peak("disp")["min"]
        assert peaks[what] == pytest.approx(exact, rel=2e-9), what        # measured 1.8e-10
        if "10**20" in what:
            # a linear output scaled by an exact double: the same peak times 2^64 and e, to rounding
            assert r.peak("big")["min"] == pytest.approx(2.0**64 * peaks[what], rel=1e-15)    # measured 0
            assert r.peak("ue")["min"] == pytest.approx(math.e * peaks[what], rel=1e-15)      # measured 0
            assert abs(r.peak("big")["min"]) > 8e17
    assert peaks["k*10**20 (C)"] == peaks["k*10**20 (CasADi)"] == peaks["k*1e20"]
    # run-time parameters: the domain checks evaluate the binding's text, where sympy writes exp(1) as E
    # (it raised "unknown name 'E'", exit 3 from the CLI)
    r = runs["k*exp(1)"].simulate(acc, dt, opts, params={"k": _K0 / 2.718281828459045})
    assert r.peak("disp")["min"] == peaks["k*exp(1)"]


def test_constants_print_as_double_literals_never_int_literals_or_macros():
    import sympy as sp
    from generator.emit.c_code import c
    k = sp.Symbol("k")
    assert c(k * sp.Integer(2) ** 64) == "1.8446744073709552e+19*k"
    assert c(k * sp.Integer(10) ** 20) == "1e+20*k"
    assert c(sp.E * k) == "2.718281828459045*k"
    assert c(sp.GoldenRatio * k) == "1.618033988749895*k"
    assert c(k - 1) == "k - 1.0"
    # a rational of big terms: its correctly rounded double, not p.0/q.0 of two rounded terms
    r = sp.Rational(2**80 + 1, 3**50)
    assert float(c(r).strip("()")) == (2**80 + 1) / 3**50


@pytest.mark.parametrize("expr,why", [
    ("k*10**300*10**300", "overflows a double"),       # each power passes a per-** guard; the product does not
    ("k*exp(400)*exp(400)", "overflows a double"),
    ("k*1.5**2000", "overflows a double"),
    ("k*10**-200*10**-200", "underflows a double"),
    ("k*exp(-800)", "underflows a double"),
    ("k*(-2)**(1/3)", "not a real number"),
])
def test_constants_are_bounded_by_their_value_naming_file_and_key(expr, why):
    from generator.describe import topology
    from generator.common.errors import TopologyError
    import tomllib
    d = tomllib.loads((NETS / "sdof.toml").read_text())
    d["laws"]["spring_damper"]["k"] = expr
    with pytest.raises(TopologyError) as ei:
        topology.load_dict(d, "consts.toml")
    msg = str(ei.value)
    assert "consts.toml" in msg and "laws.spring_damper.k" in msg and why in msg and "\n" not in msg, msg


def test_a_derived_constant_outside_a_double_is_refused_at_emission():
    """A constant the derivation could make out of range (the file's own are refused where
    they are read): a one-line TopologyError naming the model and the C target, not 'inf'
    or a truncated literal in the code. Injected into the IR: a file cannot reach it today
    (the mechanics' eigenvalue check refuses a stiffness of 1e200 on a mass of 1e-200 first)."""
    import dataclasses
    import sympy as sp
    from generator.build import pipeline
    from generator.common.errors import TopologyError
    _, ir = pipeline.lower(pipeline.load(NETS / "sdof.toml"))
    big = dataclasses.replace(ir.outputs[0], expr=ir.outputs[0].expr * sp.Integer(10) ** 400)
    ir = dataclasses.replace(ir, outputs=(big, *ir.outputs[1:]))     # the IR is frozen: a modified copy
    for backend in ("c", "casadi"):
        with pytest.raises(TopologyError) as ei:
            pipeline.emit(ir, backend)
        msg = str(ei.value)
        assert "model 'sdof'" in msg and "1.0e+400 overflows a double" in msg and "\n" not in msg, msg


# --- issue 21 item 8: the generated driver main_<model> checks its arguments and records -----------
def _build_driver(d, topology):
    """main_<model> built in ``d`` from the generator's current output with the strict flags."""
    if CC is None:
        pytest.skip("no C compiler")
    from generator.build import pipeline
    _, ir = pipeline.lower(pipeline.load(topology))
    files, _ = pipeline.emit(ir)
    for rel, text in files.items():
        (d / rel).write_text(text)
    P = ir.prefix
    exe = d / f"main_{P}"
    r = subprocess.run([CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", f"main_{P}.c", f"{P}.c",
                        f"{P}_bind.c", "bg_integrator.c", "-lm", "-o", str(exe)], cwd=d, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return exe


@pytest.fixture(scope="module")
def sdof_driver(tmp_path_factory):
    return _build_driver(tmp_path_factory.mktemp("driver"), NETS / "sdof.toml")


def _drive(exe, *args):
    r = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, timeout=120)
    peaks = {ln.split()[0]: (float(ln.split()[1]), float(ln.split()[2])) for ln in r.stdout.splitlines()
             if ln and not ln.startswith("#")}
    return r.returncode, r.stderr, peaks


def _sine_lines(n=200, dt=0.01):
    import math
    return [f"{dt * i:.2f} {math.sin(0.3 * i):.6f}" for i in range(n)]


def test_driver_reads_long_lines_and_matches_simulate(sdof_driver, tmp_path):
    """A comment line over 511 bytes (fgets cut it and its tail became a sample), a data line
    over 511 bytes, CRLF and an inline comment: the driver's peaks equal simulate's on the same
    record, unscaled, scaled to a PGA and with RK4."""
    from generator.build.model import load_model
    from generator.motions.records import read_record
    from generator.runtime import Options
    rows = _sine_lines()
    text = "# " + "1 2 " * 300 + "\n" + "\n".join(rows[:5]) + "\n"
    text += rows[5].replace(" ", " " * 700) + "   # an inline note\r\n" + "\n".join(rows[6:]) + "\n"
    rec_path = tmp_path / "long.txt"
    rec_path.write_text(text)
    rec = read_record(rec_path)
    assert len(rec.acc) == 200
    cm = load_model(NETS / "sdof.toml")
    cases = [((), rec, Options(method="dopri5")),
             ((0.3,), rec.scaled_to_pga(0.3), Options(method="dopri5")),
             (("-", "dopri5", 1e-9), rec, Options(method="dopri5", rtol=1e-9)),
             ((0.3, "rk4", 1e-3), rec.scaled_to_pga(0.3), Options(method="rk4", dt=1e-3))]
    for args, r, opts in cases:
        rc, err, peaks = _drive(sdof_driver, rec_path, *args)
        assert rc == 0 and set(peaks) == {"disp"}, (args, err)
        pk = cm.simulate(r.acc, r.dt, opts).peak("disp")
        # measured <= 1.9e-13 (the driver prints 13 digits)
        assert peaks["disp"][0] == pytest.approx(pk["max"], rel=3e-12), args
        assert peaks["disp"][1] == pytest.approx(pk["min"], rel=3e-12), args
        assert abs(pk["min"]) > 5e-3


DRIVER_BAD_ARGS = [  # (id, arguments after RECORD, fragment of the one-line message)
    ("pga-negative", ["-0.3"], "PGA_G: must be positive"),
    ("pga-zero", ["0"], "PGA_G: must be positive"),
    ("pga-text", ["abc"], "PGA_G: 'abc' is not a finite decimal number"),
    ("pga-nan", ["nan"], "PGA_G: 'nan'"),
    ("pga-hex", ["0x1p-2"], "PGA_G: '0x1p-2'"),
    ("pga-overflow", ["1e999"], "PGA_G: '1e999'"),
    ("pga-trailing-text", ["0.3g"], "PGA_G: '0.3g'"),
    ("pga-in-ms2", ["50"], "PGA_G: 50 g is above any earthquake"),
    ("method-upper-case", ["-", "RK4"], "METHOD: 'RK4' is not a method"),
    ("method-unknown", ["-", "euler"], "METHOD: 'euler'"),
    ("rtol-negative", ["-", "dopri5", "-1e-6"], "RTOL: must be positive"),
    ("rtol-one", ["-", "dopri5", "1"], "RTOL: a relative tolerance must be below 1"),
    ("rtol-text", ["-", "dopri5", "tight"], "RTOL: 'tight'"),
    ("dt-zero", ["-", "rk4", "0"], "DT: must be positive"),
    ("dt-negative", ["-", "rk4", "-1e-3"], "DT: must be positive"),
    ("dt-above-record-step", ["-", "rk4", "0.05"], "DT: the RK4 step 0.05 s is larger than the record's"),
    ("too-many-arguments", ["0.3", "rk4", "1e-3", "x"], "usage:"),
    ("unknown-option", ["--pga=0.3"], "unknown option '--pga=0.3'"),
]


@pytest.mark.parametrize("row", DRIVER_BAD_ARGS, ids=[r[0] for r in DRIVER_BAD_ARGS])
def test_driver_refuses_bad_arguments_in_one_line_exit_2(sdof_driver, tmp_path, row):
    _, args, fragment = row
    rec = tmp_path / "r.txt"
    rec.write_text("\n".join(_sine_lines()) + "\n")
    rc, err, peaks = _drive(sdof_driver, rec, *args)
    assert rc == 2 and not peaks, (rc, err)
    assert len(err.strip().splitlines()) == 1 and fragment in err, err


def _record_rows(edit):
    rows = _sine_lines()
    edit(rows)
    return "\n".join(rows) + "\n"


DRIVER_BAD_RECORDS = [  # (id, record text, PGA argument or None, fragment)
    ("step-changes", _record_rows(lambda r: r.__setitem__(50, "0.505 0.1")), None,
     "line 51: non-uniform time step (0.015000000000000013 s, expected 0.01 s)"),
    ("step-doubles-later", _record_rows(lambda r: r.__delitem__(120)), None, "line 121: non-uniform time step (0.020000000000000018 s"),
    ("duplicate-time", _record_rows(lambda r: r.__setitem__(50, "0.49 0.1")), None,
     "line 51: duplicate time 0.49 s (also on line 50)"),
    ("time-goes-back", _record_rows(lambda r: r.__setitem__(50, "0.3 0.1")), None, "line 51: time goes back"),
    ("non-finite", _record_rows(lambda r: r.__setitem__(3, "0.03 nan")), None, "line 4: non-finite value 'nan'"),
    ("overflowing-number", _record_rows(lambda r: r.__setitem__(3, "0.03 1e999")), None, "line 4: non-finite value"),
    ("text-in-data", _record_rows(lambda r: r.__setitem__(3, "0.03 abc")), None, "line 4: expected numbers"),
    ("three-columns", _record_rows(lambda r: r.__setitem__(3, "0.03 0.1 0.2")), None, "line 4: expected 2 columns"),
    ("one-column", _record_rows(lambda r: r.__setitem__(3, "0.03")), None, "line 4: expected 2 columns"),
    ("two-acceleration-columns", "".join(f"{0.01 * i:.2f} 0.1 0.2\n" for i in range(50)), None,
     "the record has 2 acceleration columns but the model has one ground motion"),
    ("one-sample", "0 1\n", None, "a record needs at least two samples, the file has 1"),
    ("header-of-two-over-one-column", "# t x y\n" + "".join(f"{0.01 * i:.2f} 0.1\n" for i in range(50)), None,
     "the header names 2 acceleration column(s), the data lines have 1"),
    ("all-zero-scaled", "".join(f"{0.01 * i:.2f} 0\n" for i in range(50)), "0.3", "every sample is zero"),
    ("nul-byte", "0 1\n0.01 \x002\n0.02 3\n", None, "line 2: expected numbers"),
    # the plausibility rules of every record read (a unit mistake), before any scaling
    ("cm-read-as-m", "".join(f"{0.01 * i:.2f} {300 * np.sin(0.3 * i):.6f}\n" for i in range(200)), "0.3",
     "peak acceleration 300 m/s^2 (30.6 g, read as m/s^2, the unit of a text record) is above any earthquake"),
    ("times-in-ms", "".join(f"{10 * i} {np.sin(0.3 * i):.6f}\n" for i in range(200)), None,
     "sampling interval 10 s is outside 0.0001-0.1 s"),
]


@pytest.mark.parametrize("row", DRIVER_BAD_RECORDS, ids=[r[0] for r in DRIVER_BAD_RECORDS])
def test_driver_refuses_bad_records_in_one_line_exit_2(sdof_driver, tmp_path, row):
    from generator.common.errors import RecordError
    from generator.motions.records import read_record
    _, text, pga, fragment = row
    rec = tmp_path / "bad.txt"
    rec.write_bytes(text.encode())
    rc, err, peaks = _drive(sdof_driver, rec, *([pga] if pga else []))
    assert rc == 2 and not peaks, (rc, err)
    assert len(err.strip().splitlines()) == 1 and "bad.txt" in err and fragment in err, err
    with pytest.raises(RecordError):           # the Python reader refuses it too
        r = read_record(rec).for_model(False, ["ground"])
        if pga:
            r.scaled_to_pga(float(pga))


def test_driver_and_python_reader_share_the_uniformity_tolerance(sdof_driver, tmp_path):
    """One step off by 5e-9 s at dt = 0.01 s (tolerance 1e-6 dt + 1e-9 s = 1.1e-8 s) is
    accepted by both, by 3e-8 s refused by both."""
    from generator.common.errors import RecordError
    from generator.motions.records import read_record
    for off, ok in ((5e-9, True), (3e-8, False)):
        rows = [[0.01 * i, float(np.sin(0.3 * i))] for i in range(200)]
        for row in rows[60:]:
            row[0] += off                         # the step from sample 59 to 60 is dt + off
        rec = tmp_path / f"off{off:g}.txt"
        rec.write_text("".join(f"{t!r} {a!r}\n" for t, a in rows))
        rc, err, _ = _drive(sdof_driver, rec)
        if ok:
            assert rc == 0, err
            read_record(rec)
        else:
            assert rc == 2 and "line 61: non-uniform time step" in err, err
            with pytest.raises(RecordError, match="line 61: non-uniform time step"):
                read_record(rec)


def test_driver_reads_an_implausible_record_when_told_and_matches_simulate(sdof_driver, tmp_path):
    """--allow-implausible-record is the driver's allow_implausible=True: a record of 30 g
    runs and gives simulate's peaks on the same record."""
    from generator.build.model import load_model
    from generator.motions.records import read_record
    from generator.runtime import Options
    rec = tmp_path / "big.txt"
    rec.write_text("".join(f"{0.01 * i:.2f} {300 * np.sin(0.3 * i):.6f}\n" for i in range(200)))
    rc, err, peaks = _drive(sdof_driver, "--allow-implausible-record", rec)
    assert rc == 0, err
    r = read_record(rec, allow_implausible=True)
    pk = load_model(NETS / "sdof.toml").simulate(r.acc, r.dt, Options(method="dopri5"),
                                                     allow_implausible=True).peak("disp")
    assert peaks["disp"][0] == pytest.approx(pk["max"], rel=3e-12)       # measured 2.8e-13
    assert peaks["disp"][1] == pytest.approx(pk["min"], rel=3e-12)
    assert abs(pk["min"]) > 1.0


def test_multi_support_driver_takes_a_column_per_support_matched_by_header_names(tmp_path):
    """A multi-support model: one column per support, reordered by the header's names as
    Record.for_supports does (the driver applied one column to every support and ignored the
    others); a header or column count that does not fit is refused as simulate refuses it."""
    from generator.common.errors import RecordError
    from generator.build.model import load_model
    from generator.motions.records import read_record
    from generator.runtime import Options
    topo = tmp_path / "multi.toml"
    topo.write_text((REPO / "examples/two_span/bridge.toml").read_text().replace(
        'excitation = "uniform"', 'excitation = "multi"'))
    exe = _build_driver(tmp_path, topo)
    cm = load_model(topo)
    assert list(cm.ir.supports) == ["A1", "P1", "A2"]
    t = 0.01 * np.arange(300)
    cols = {"A1": np.sin(30 * t), "P1": 0.5 * np.sin(20 * t + 1), "A2": 0.8 * np.cos(25 * t)}

    def write(name, order, header=True):
        lines = ([f"# t {' '.join(order)}"] if header else []) + [
            f"{ti:.2f} " + " ".join(f"{cols.get(s, cols['A1'])[i]:.6f}" for s in order) for i, ti in enumerate(t)]
        (tmp_path / name).write_text("\n".join(lines) + "\n")
        return tmp_path / name
    reference = None
    named = write("named.txt", ["P1", "A2", "A1"])
    timed = tmp_path / "timed.txt"      # another time label names the columns too (it was read by position)
    timed.write_text("# Time history of three supports, 300 samples\n"       # a comment first, then the header
                     + named.read_text().replace("# t ", "# Time(s) ", 1))
    for path in (write("pos.txt", ["A1", "P1", "A2"], header=False), named, timed):
        rc, err, peaks = _drive(exe, path)
        assert rc == 0, err
        rec = read_record(path).for_model(True, ["A1", "P1", "A2"])
        res = cm.simulate(rec.acc, rec.dt, Options(method="dopri5"))
        for k, (mx, mn) in peaks.items():        # measured <= 3.7e-13 (peaks above 1e-12 m)
            assert mx == pytest.approx(res.peak(k)["max"], rel=3e-12, abs=1e-15), k
            assert mn == pytest.approx(res.peak(k)["min"], rel=3e-12, abs=1e-15), k
        reference = reference or peaks
        assert peaks == reference                 # the same motions, by name or by position
    bad = [(write("x9.txt", ["P1", "A2", "X9"]), "the header names 'X9', not a support of the model"),
           (write("twice.txt", ["P1", "A2", "A2"]), "the header names support 'A2' twice"),
           (write("one.txt", ["A1"], header=False), "the record has 1 acceleration column but the model has 3 supports")]
    for path, fragment in bad:
        rc, err, peaks = _drive(exe, path)
        assert rc == 2 and not peaks and len(err.strip().splitlines()) == 1 and fragment in err, err
        with pytest.raises(RecordError):
            read_record(path).for_model(True, ["A1", "P1", "A2"])
