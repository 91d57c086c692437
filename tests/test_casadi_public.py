"""CasADi, public (issue 24 item 2): CompiledModel.casadi() Functions against the C library,
the serialized Functions and the CMake build of the CasADi C (Jacobians without enable_fd),
and the docs/linking.md CasADi example (cvodes forward sensitivities == finite differences,
the trajectory == native simulate)."""
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

ca = pytest.importorskip("casadi", reason="casadi is not installed")

from conftest import NETS, REPO, WON  # noqa: E402
import generator  # noqa: E402

LAYOUTS = [(NETS / "sdof.toml", None), (NETS / "two_masses_gap.toml", None), (NETS / "block_stickslip.toml", None),
           (NETS / "abutment_hfd.toml", None), (WON, "N-L")]
IDS = ["sdof", "two_masses_gap", "block_stickslip", "abutment_hfd", "won_N-L"]


def _random_state(cm, rng):
    x = np.array([rng.uniform(0.0, 0.05) if e.kind == "internal" else rng.uniform(-0.05, 0.05)
                  for e in cm.ir.states])
    d = np.array([float(rng.integers(0, len(e.doc.split(",")))) for e in cm.ir.modes])
    return x, d, rng.uniform(-3, 3, cm.dims["nu"])


def _rel(a, b):
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    return float(np.abs(a - b).max() / max(1.0, np.abs(b).max())) if b.size else 0.0


@pytest.mark.parametrize("path,variant", LAYOUTS, ids=IDS)
def test_casadi_functions_equal_the_c_library(path, variant):
    cm = generator.load(path, variant)
    F = cm.casadi()
    assert {"rhs", "outputs", "guards", "jump", "init_modes", "derived", "init_state"} <= set(F)
    assert F["rhs"].name_in() == ["t", "x", "d", "p", "u"] and F["jump"].name_in()[0] == "k"
    p = cm.params()
    assert _rel(F["derived"](np.r_[p[:len(cm.param_names)], np.zeros(len(p) - len(cm.param_names))]), p) == 0.0
    assert _rel(F["init_state"](p), cm.init_state(p)) <= 1e-15
    rng = np.random.default_rng(7)
    worst = {"rhs": 0.0, "outputs": 0.0, "guards": 0.0, "jump": 0.0}
    compared = 0
    for _ in range(60):
        x, d, u = _random_state(cm, rng)
        t = float(rng.uniform(0, 10))
        if np.abs(cm.rhs(t, x, d, p, u)).max() > 1e5:
            # a random state beyond a law's pole (the backfill hyperbola on its unloading side in its
            # loading mode, unreachable in a run): ill-conditioned, the two operation orders differ by
            # rounding amplified ~1e8 times; not a point to compare at
            continue
        compared += 1
        worst["rhs"] = max(worst["rhs"], _rel(F["rhs"](t, x, d, p, u), cm.rhs(t, x, d, p, u)))
        worst["outputs"] = max(worst["outputs"], _rel(F["outputs"](t, x, d, p, u), cm.outputs(t, x, d, p, u)))
        if cm.dims["ng"]:
            worst["guards"] = max(worst["guards"], _rel(F["guards"](t, x, d, p, u), cm.guards(t, x, d, p, u)))
            k = int(rng.integers(0, cm.dims["ng"]))
            xn, dn, ok = F["jump"](k, t, x, d, p, u)
            rc, xc, dc = cm.jump(k, t, x, d, p, u)
            assert (float(ok) == 1.0) == (rc == 0)
            if rc == 0:
                worst["jump"] = max(worst["jump"], _rel(xn, xc), _rel(dn, dc))
    # measured: rhs <= 2.7e-16 (sdof, gap, stickslip, won N-L), 1.5e-13 (abutment_hfd: random states near its
    # hyperbola's pole), outputs, guards, jump <= 5e-16 (the same doubles, another operation order)
    assert compared >= 40 and all(v <= 1e-12 for v in worst.values()), (compared, worst)


def test_a_mode_value_no_law_has_is_nan_in_casadi_and_refused_in_c():
    """Red team 5: d = 0.5, 1.5 or 7 ran CasADi's last branch (876 m/s^2 from C's answer at
    the same point); it is NaN now, and the API refuses it before C truncates it."""
    cm = generator.load(NETS / "two_masses_gap.toml")
    F = cm.casadi()
    p = cm.params()
    x, d, u = _random_state(cm, np.random.default_rng(3))
    assert np.all(np.isfinite(np.asarray(F["rhs"](0.0, x, d, p, u))))
    for bad in (0.5, 0.999, 1.5, 7.0, -1.0):
        db = np.full_like(d, bad)
        xd = np.asarray(F["rhs"](0.0, x, db, p, u)).ravel()
        n = len(cm.state_names) // 2
        assert np.isnan(xd[n:]).any(), (bad, xd)
        with pytest.raises(ValueError, match="whole numbers"):
            cm.rhs(0.0, x, db, p, u)


def _build_cmake(src, build):
    subprocess.run(["cmake", "-S", str(src), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release"], check=True,
                   capture_output=True, text=True)
    subprocess.run(["cmake", "--build", str(build)], check=True, capture_output=True, text=True)


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake is not installed")
def test_generate_casadi_writes_serialized_functions_and_a_cmake_build_with_jacobians(tmp_path):
    out = tmp_path / "gen"
    r = subprocess.run([sys.executable, "-m", "generator", "generate", str(NETS / "two_masses_gap.toml"),
                        "--backend", "casadi", "-o", str(out), "--no-compile"], cwd=REPO, capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    src = out / "casadi"
    cm = generator.load(NETS / "two_masses_gap.toml")
    F = cm.casadi()
    rng = np.random.default_rng(3)
    p = cm.params()
    x, d, u = _random_state(cm, rng)
    # the serialized Functions load in plain CasADi and give the same numbers as the C library
    for name in ("rhs", "outputs", "guards", "jump", "init_modes", "derived", "init_state"):
        assert (src / "two_masses_gap_casadi" / f"{name}.casadi").is_file(), name
    G = {n: ca.Function.load(str(src / "two_masses_gap_casadi" / f"{n}.casadi")) for n in ("rhs", "guards", "jump")}
    assert _rel(G["rhs"](0.0, x, d, p, u), cm.rhs(0.0, x, d, p, u)) <= 1e-15
    assert _rel(G["guards"](0.0, x, d, p, u), cm.guards(0.0, x, d, p, u)) <= 1e-15
    # the CMake build: the ABI library and the CasADi C alone, whose Jacobians casadi.external finds
    _build_cmake(src, tmp_path / "build")
    libs = {p.name for p in (tmp_path / "build").glob("lib*.so")}
    assert {"libtwo_masses_gap_casadi.so", "libtwo_masses_gap_cg.so"} <= libs, libs
    ext = ca.external("two_masses_gap_cg_rhs", str(tmp_path / "build" / "libtwo_masses_gap_cg.so"))
    J = ext.jacobian()                       # no enable_fd: the jac_ function is in the library
    assert "jac_two_masses_gap_cg_rhs" in J.name()
    Jx_ext = np.array(J(0.0, x, d, p, u, 0)[1])
    Jx_sx = np.array(F["rhs"].jacobian()(0.0, x, d, p, u, 0)[1])
    assert Jx_ext.shape == (cm.dims["nx"], cm.dims["nx"]) and np.abs(Jx_ext).max() > 0
    assert _rel(Jx_ext, Jx_sx) <= 1e-14      # measured: 0
    # and the Jacobian is the derivative: a central difference of the C rhs in the first coordinate
    h = 1e-6
    e0 = np.zeros_like(x)
    e0[0] = h
    fd = (cm.rhs(0.0, x + e0, d, p, u) - cm.rhs(0.0, x - e0, d, p, u)) / (2 * h)
    assert _rel(Jx_ext[:, 0], fd) <= 1e-6   # measured: ~1e-9 (the central difference's truncation)
    for name in ("outputs", "guards"):
        e = ca.external(f"two_masses_gap_cg_{name}", str(tmp_path / "build" / "libtwo_masses_gap_cg.so"))
        e.jacobian()


def _doc_block(section: str) -> str:
    text = (REPO / "docs" / "linking.md").read_text(encoding="utf-8")
    m = re.search(rf"^## {re.escape(section)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert m, f"docs/linking.md has no '## {section}' section"
    blocks = re.findall(r"```python\n(.*?)```", m.group(1), re.S)
    assert blocks, f"no python block in '## {section}'"
    return blocks[0]


def test_docs_casadi_example_holds(tmp_path):
    """The worked example of docs/linking.md (CasADi): cvodes forward sensitivities of a peak
    equal central finite differences; the cvodes trajectory equals native simulate."""
    code = _doc_block("CasADi")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                       env={**__import__("os").environ, "PYTHONPATH": str(REPO / "tests") + ":" + str(REPO)})
    assert r.returncode == 0, r.stdout + r.stderr
    assert "finite difference" in r.stdout


def test_casadi_of_a_model_opened_from_the_cache(tmp_path, monkeypatch):
    """A model opened from the input-keyed cache carries its IR as metadata only: casadi()
    lowers its topology again (same model hash) and the Functions equal its C library. A cache
    of its own: in the shared one a parallel test's build of the same file could replace the
    entry between the fill and the subprocess's open (seen once in a full run)."""
    monkeypatch.setenv("BRIDGEGEN_CACHE", str(tmp_path / "cache"))
    generator.load(NETS / "two_masses_gap.toml", energy=False)       # fills the cache entry
    code = ("import sys; sys.path.insert(0, %r); import numpy as np, generator\n"
            "cm = generator.load(%r, energy=False)\n"
            "assert cm.symbolic is None and not hasattr(cm.ir, 'blocks')\n"
            "F = cm.casadi(); p = cm.params(); rng = np.random.default_rng(1)\n"
            "x = rng.uniform(-0.05, 0.05, cm.dims['nx']); d = np.array([1.0]); u = np.array([2.0])\n"
            "a = np.array(F['rhs'](0.0, x, d, p, u)).ravel(); b = cm.rhs(0.0, x, d, p, u)\n"
            "print(np.abs(a - b).max() / np.abs(b).max())\n" % (str(REPO), str(NETS / "two_masses_gap.toml")))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert float(out.stdout.strip()) <= 1e-12          # measured: 0


def test_guards_of_a_mode_value_outside_the_elements_modes_are_refused_in_c_and_nan_in_casadi():
    """Red team Q: with d[pier] = 3 (a pier has modes 0..2) <m>_rhs, _outputs and _jump returned
    -1 but <m>_guards returned 0 with the pier's slots at 1.0 (inactive: a hand-written driver that
    checks the codes saw a pier that could never yield), and CasADi gave 1 there, not NaN. Now -1
    and NaN; in every valid mode the C and CasADi guards are unchanged (1 where inactive)."""
    import ctypes as C
    cm = generator.load(REPO / "examples" / "two_span" / "bridge.toml")
    F = cm.casadi()
    DP = C.POINTER(C.c_double)
    fn = getattr(cm.lib, f"{cm.ir.prefix}_guards")
    p = cm.params()
    x, d, u = _random_state(cm, np.random.default_rng(7))
    pier = next(i for i, m in enumerate(cm.ir.modes) if m.name.startswith("pier"))
    nmodes = len(cm.ir.modes[pier].doc.split(","))
    gmode = getattr(cm.lib, f"{cm.ir.prefix}_guard_mode")
    slots = [k for k in range(cm.dims["ng"]) if gmode(k) == pier]
    assert nmodes == 3 and slots
    ptr = lambda a: np.ascontiguousarray(a, dtype=float).ctypes.data_as(DP)   # noqa: E731
    seen_inactive = 0
    for mv in range(nmodes):                       # valid modes: C and CasADi agree, 1 where inactive
        dv = d.copy(); dv[pier] = mv
        g = np.zeros(cm.dims["ng"])
        assert fn(0.0, ptr(x), ptr(dv), ptr(p), ptr(u), g.ctypes.data_as(DP)) == 0
        gc = np.asarray(F["guards"](0.0, x, dv, p, u)).ravel()
        assert np.allclose(g, gc, rtol=1e-12, atol=1e-12), (mv, g, gc)
        seen_inactive += int(np.sum(g[slots] == 1.0))
    assert seen_inactive > 0                       # some slot is inactive in some mode (measured 2)
    for bad in (3.0, -1.0, 7.0):
        dv = d.copy(); dv[pier] = bad
        g = np.zeros(cm.dims["ng"])
        assert fn(0.0, ptr(x), ptr(dv), ptr(p), ptr(u), g.ctypes.data_as(DP)) == -1, bad
        gc = np.asarray(F["guards"](0.0, x, dv, p, u)).ravel()
        assert np.all(np.isnan(gc[slots])), (bad, gc[slots])
    # the CasADi backend's library, the same ABI (review R: its guards returned 0 with NaN, its rhs 1)
    ck = generator.load(REPO / "examples" / "two_span" / "bridge.toml", backend="casadi")
    for what, n in (("guards", cm.dims["ng"]), ("rhs", cm.dims["nx"]), ("outputs", cm.dims["ny"])):
        f = getattr(ck.lib, f"{ck.ir.prefix}_{what}")
        for mv, want in ((1.0, 0), (3.0, -1), (-1.0, -1)):
            dv = d.copy(); dv[pier] = mv
            out = np.zeros(n)
            assert f(0.0, ptr(x), ptr(dv), ptr(p), ptr(u), out.ctypes.data_as(DP)) == want, (what, mv)
