"""`bridgegen export opensees` (issue 24 item 5): the OpenSeesPy twin against native `simulate`.

(a) periods of OpenSees's eigenvalue analysis equal `inspect --format json` on the reference
bridge (L-C1) and the two-span example; (b) a linear variant of the reference bridge (bearings
elastic, piers Kelvin, ratio_active = 1, no pounding) gives the native peaks at a small step;
(c) a pounding model (elastic impacts, the law OpenSees's ElasticPPGap reproduces exactly)
converges towards bridgegen as the step shrinks; refusals and determinism.
"""
from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

try:     # openseespy raises RuntimeError, not ImportError, when its shared libraries (libblas.so.3) are absent
    import openseespy.opensees  # noqa: F401
except (ImportError, RuntimeError) as e:
    pytest.skip(f"openseespy is not usable ({e}; pip install bridgegen[opensees], apt-get install libblas3 "
                "liblapack3)", allow_module_level=True)

import generator as bg  # noqa: E402
from conftest import cli  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
WON = ROOT / "examples" / "won2008" / "bridge.toml"
TWO = ROOT / "examples" / "two_span" / "bridge.toml"
GAP = ROOT / "examples" / "networks" / "two_masses_gap.toml"


def _cli(*args, cwd=ROOT):
    # in this process (conftest.cli): the models it derives are this run's; the exit-code checks of a
    # real `python -m generator` are test_cli.py's and test_bad_inputs.py's
    return cli(*args, cwd=cwd)


def _export(top, out, variant=None):
    r = _cli("export", "opensees", top, *(["--variant", variant] if variant else []), "-o", out, "-q")
    assert r.returncode == 0, r.stderr
    return out


def _script(script, *args):
    r = subprocess.run([sys.executable, str(script), *map(str, args)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout)


def _record(path, duration=4.0, dt=0.01):
    t = np.arange(0.0, duration + 1e-9, dt)
    env = np.sin(np.pi * t / duration)
    a = 3.0 * np.sin(2 * np.pi * 1.1 * t) * env + 1.5 * np.sin(2 * np.pi * 3.7 * t) * env
    np.savetxt(path, np.column_stack([t, a]), fmt="%.17g")
    return path


def _linear_won(tmp_path) -> Path:
    """The reference bridge made linear: movable bearings elastic (1e5 kN/m), piers Kelvin,
    ratio_active = 1 (the abutment is one spring and one dashpot), no pounding elements."""
    s = WON.read_text()
    for old, new in [('type = "friction"\nmu = "mu"\neps = "eps_fric"', 'type = "spring"\nk = "1.0e5"'),
                     ('type = "pier_bilinear"\nk = "K_pier"\nFy = "Fy_pier"\nalpha = "alpha_pier"',
                      'type = "kelvin"\nk = "K_pier"'),
                     ('[laws.pounding]\ntype = "pounding"\nk = "S_imp"\ne = "e_imp"', '[laws.pounding]\ntype = "none"'),
                     ("ratio_active = { value = 0.1,", "ratio_active = { value = 1.0,"),
                     ('name = "won2008"', 'name = "won2008_linear"')]:
        assert old in s, old
        s = s.replace(old, new)
    p = tmp_path / "linear.toml"
    p.write_text(s)
    return p


@pytest.mark.parametrize("top,variant", [(WON, "L-C1"), (TWO, None)])
def test_periods_equal_inspect(tmp_path, top, variant):
    script = _export(top, tmp_path / "model.py", variant)
    got = _script(script, "--periods")["periods"]
    r = _cli("inspect", top, *(["--variant", variant] if variant else []), "--format", "json")
    assert r.returncode == 0, r.stderr
    want = json.loads(r.stdout)["periods"]
    assert len(got) == len(want)
    # measured: 6e-14 relative (won2008 L-C1), the eigen solver's rounding
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=0)


def test_a_rigid_body_mode_has_no_period_and_the_twin_runs(tmp_path):
    """A block held only by exact friction (mu_s = mu, exportable) is free in the linearised model:
    its period is null, as inspect gives it, and the time history still runs (red team: the
    script stopped in periods() with ZeroDivisionError before any record)."""
    s = (ROOT / "examples" / "networks" / "block_stickslip.toml").read_text()
    assert "mus = { value = 0.15" in s
    top = tmp_path / "block.toml"
    top.write_text(s.replace("mus = { value = 0.15", "mus = { value = 0.1"))
    script = _export(top, tmp_path / "model.py")
    got = _script(script, "--periods")["periods"]
    r = _cli("inspect", top, "--format", "json")
    assert r.returncode == 0, r.stderr
    want = json.loads(r.stdout)["periods"]
    assert got[0] is None and want[0] is None
    np.testing.assert_allclose(got[1:], want[1:], rtol=1e-10, atol=0)     # measured: 0.8112 s, equal to 1e-15
    out = _script(script, str(_record(tmp_path / "rec.txt", duration=2.0)), "--dt", "1e-3")
    assert out["periods"][0] is None and out["steps"] > 0


def test_linear_peaks_equal_native(tmp_path):
    top = _linear_won(tmp_path)
    rec = _record(tmp_path / "rec.txt")
    script = _export(top, tmp_path / "model.py", "L-C1")
    out = _script(script, rec, "--dt", "5e-4")
    res = bg.load(str(top), variant="L-C1").simulate(str(rec), rtol=1e-10)
    worst = 0.0
    names = list(out["nodes"]) + [n for n in out["elements"]]
    assert len(out["nodes"]) == 11 and "pier.P1.force" in out["elements"]
    for name in names:
        p = out["nodes"].get(name) or out["elements"][name]
        want = res.peak(name)["absmax"]
        worst = max(worst, abs(p["absmax"] - want) / want)
    # Newmark average acceleration at dt = 5e-4 s against DOPRI5 at rtol 1e-10, over the 11
    # coordinates and every element's deformation and force: measured 1.65e-5 (6.8e-5 at
    # dt = 1e-3 s: second order)
    assert worst < 1.65e-4, worst


def test_pounding_converges_to_native(tmp_path):
    """Two oscillators pounding across a 2 cm gap with elastic impacts (e = 1): the ElasticPPGap
    contact is the same law, so the difference is Newmark's step error and shrinks with it."""
    s = GAP.read_text().replace("e   = { value = 0.65,", "e   = { value = 1.0, ")
    top = tmp_path / "gap.toml"
    top.write_text(s)
    rec = _record(tmp_path / "rec.txt")
    script = _export(top, tmp_path / "model.py")
    res = bg.load(str(top)).simulate(str(rec), rtol=1e-10)
    assert res.events.get("joint.1-2.contact", 0) > 0, res.events      # the bodies do pound
    errs = []
    for dt in (1e-3, 5e-4, 2.5e-4):
        out = _script(script, rec, "--dt", dt)
        e = max(abs(out["nodes"][q]["absmax"] - res.peak(q)["absmax"]) / res.peak(q)["absmax"] for q in ("u1", "u2"))
        errs.append(e)
    # measured: 1.2e-4, 2.2e-5, 6.6e-6 (2.9e-4 at 2e-3 s)
    assert errs[0] > errs[1] > errs[2], errs
    assert errs[2] < 6.6e-5, errs


def test_refusal_names_element_and_law(tmp_path):
    out = tmp_path / "nl.py"
    r = _cli("export", "opensees", WON, "--variant", "N-L", "-o", out)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert "backfill.A1" in lines[0] and "abutment_siddharthan" in lines[0]
    assert not out.exists()


def test_deterministic_and_escaped(tmp_path):
    s = GAP.read_text().replace('title = "two oscillators with a pounding gap"',
                                'title = "evil \\" title\\nimport os; os.system(\'x\') \\u2028 \\\\"')
    top = tmp_path / "gap.toml"
    top.write_text(s)
    a = _export(top, tmp_path / "a.py").read_bytes()
    b = _export(top, tmp_path / "b.py").read_bytes()
    assert a == b
    text = a.decode("ascii")                      # ASCII only
    tree = ast.parse(text)
    # the title stays inside one comment line: no statement imports os
    assert not any(isinstance(n, ast.Import) and any(al.name == "os" for al in n.names) for n in ast.walk(tree))
    assert any(line.startswith("# evil \" title import os") for line in text.splitlines())


def test_python_string_round_trips():
    from generator.emit.escape import python_string
    for t in ['a"b\\c', "x\n\u2028\x00\xe9\U0001f600", "'''", "\\"]:
        lit = python_string(t)
        assert lit.isascii() and "\n" not in lit
        assert ast.literal_eval(lit) == t


MULTI_TOPO = """[model]
name = "two_supports_coupled"
level = "network"
excitation = "multi"
[parameters]
m = { value = 100.0, unit = "t" }
k = { value = 3947.8417604357433, unit = "kN/m" }
kc = { value = 2000.0, unit = "kN/m" }
[laws.s]
type = "kelvin"
k = "k"
zeta = 0.05
[laws.c]
type = "kelvin"
k = "kc"
c = 30.0
[[masses]]
name = "uB"
mass = "m"
support = "B"
[[masses]]
name = "uA"
mass = "m"
support = "A"
[[elements]]
name = "eB"
law = "s"
deformation = "uB"
[[elements]]
name = "eA"
law = "s"
deformation = "uA"
[[elements]]
name = "eAB"
law = "c"
deformation = "uA - uB"
"""


def test_multi_support_peaks_equal_native(tmp_path):
    """Two oscillators on supports A and B, coupled by a Kelvin element that feels the differential
    motion: MultipleSupport with imposed displacements (absolute coordinates) reported relative to
    each support equals bridgegen's unit-relative formulation. The record's columns are matched
    by the header's names (B before A here), as bridgegen matches them."""
    top = tmp_path / "multi.toml"
    top.write_text(MULTI_TOPO)
    t = np.arange(0.0, 4.0 + 1e-9, 0.01)
    env = np.sin(np.pi * t / 4.0)
    a, b = 2.0 * np.sin(2 * np.pi * 1.3 * t) * env, np.sin(2 * np.pi * 0.7 * t + 0.5) * env
    rec = tmp_path / "rec.txt"
    rec.write_text("# t B A\n" + "".join(f"{float(x)!r} {float(y)!r} {float(z)!r}\n" for x, y, z in zip(t, b, a)))
    script = _export(top, tmp_path / "model.py")
    out = _script(script, rec, "--dt", "5e-4")
    res = bg.load(str(top)).simulate(str(rec), rtol=1e-10)
    worst = 0.0
    for name in ("uA", "uB", "eA.deformation", "eA.force", "eB.deformation", "eB.force", "eAB.deformation",
                 "eAB.force"):
        p = out["nodes"].get(name) or out["elements"][name]
        want = res.peak(name)["absmax"]
        worst = max(worst, abs(p["absmax"] - want) / want)
    # Newmark at dt = 5e-4 s against DOPRI5 at rtol 1e-10: measured 2.8e-6
    assert worst < 2.8e-5, worst


@pytest.mark.slow
def test_friction_maxwell_nearer_than_slider(tmp_path):
    """The regularised friction bearings of the reference bridge (piers Kelvin, no pounding): the
    BilinearOilDamper mapping (the same saturated-viscous law behind a stiff Maxwell spring) is an
    order of magnitude nearer to bridgegen than the ElasticPP flat slider."""
    s = _linear_won(tmp_path).read_text().replace(
        '[laws.movable_bearing]   # normal force N = half the span weight, derived by the builder\ntype = "spring"\n'
        'k = "1.0e5"', '[laws.movable_bearing]\ntype = "friction"\nmu = "mu"\neps = "eps_fric"')
    assert 'type = "friction"' in s
    top = tmp_path / "friction.toml"
    top.write_text(s.replace('name = "won2008_linear"', 'name = "won2008_friction"'))
    rec = _record(tmp_path / "rec.txt")
    script = _export(top, tmp_path / "model.py", "L-C1")
    res = bg.load(str(top), variant="L-C1").simulate(str(rec), rtol=1e-9)
    worst = {}
    for model in ("maxwell", "slider"):
        out = _script(script, rec, "--dt", "1e-3", "--friction", model)
        worst[model] = max(abs(p["absmax"] - res.peak(q)["absmax"]) / res.peak(q)["absmax"]
                           for q, p in out["nodes"].items())
    # measured: maxwell 6.1e-4, slider 5.8e-3
    assert worst["maxwell"] < 6.1e-3 and worst["slider"] < 5.8e-2 and worst["maxwell"] < worst["slider"] / 3, worst


def _pier_yield_won(tmp_path) -> Path:
    """The linear reference bridge with bilinear piers yielding at Fy/4 (the Steel01 mapping)."""
    s = _linear_won(tmp_path).read_text()
    a = '[laws.pier]\ntype = "kelvin"\nk = "K_pier"'
    assert a in s
    p = tmp_path / "pier.toml"
    p.write_text(s.replace(a, '[laws.pier]\ntype = "pier_bilinear"\nk = "K_pier"\nFy = "Fy_pier/4"\nalpha = "alpha_pier"')
                 .replace('name = "won2008_linear"', 'name = "won2008_pier_yield"'))
    return p


@pytest.mark.slow
@pytest.mark.parametrize("case", ["pier_bilinear", "abutment_hyperbolic", "pier_boucwen"])
def test_nonlinear_exact_laws_converge(tmp_path, case):
    """Laws whose OpenSees material is the same law (Steel01 for the bilinear pier, HyperbolicGap
    for the hyperbolic backfill): the difference is Newmark's step error and shrinks with dt."""
    if case in ("pier_bilinear", "pier_boucwen"):
        top, variant, event = _pier_yield_won(tmp_path), "L-C1", "pier.P1.yield_pos"
        names = ("u_S2", "u_P1_cap", "pier.P1.deformation", "pier.P1.force")
        if case == "pier_boucwen":          # smooth: no events; the same Fy/4, alpha, n = 2
            top.write_text(top.read_text().replace('type = "pier_bilinear"', 'type = "pier_boucwen"')
                           .replace('name = "won2008_pier_yield"', 'name = "won2008_pier_boucwen"'))
            event = None
    else:
        top, variant, names, event = ROOT / "examples" / "networks" / "abutment_hfd.toml", None, \
            ("u_deck", "u_abut"), "backfill.A2.contact"
    rec = _record(tmp_path / "rec.txt")
    script = _export(top, tmp_path / "model.py", variant)
    res = bg.load(str(top), variant=variant).simulate(str(rec), rtol=1e-10)
    assert event is None or res.events.get(event, 0) > 0, res.events          # the nonlinear branch is reached
    errs = []
    for dt in (1e-3, 5e-4, 2.5e-4):
        out = _script(script, rec, "--dt", dt)
        got = {**out["nodes"], **out["elements"]}
        errs.append(max(abs(got[q]["absmax"] - res.peak(q)["absmax"]) / res.peak(q)["absmax"] for q in names))
    # measured: pier (coordinates, drift and force) 8.5e-5, 2.2e-5, 5.0e-6; backfill 1.0e-4, 2.6e-5, 4.9e-6;
    # Bouc-Wen (first order: OpenSees's own implicit step for z) 1.5e-4, 7.7e-5, 3.9e-5
    assert errs[0] > errs[1] > errs[2] and errs[2] < (3.9e-4 if case == "pier_boucwen" else 5.0e-5), errs


def test_the_twin_reads_records_by_bridgegens_rules(tmp_path):
    # red team: the twin ran a '# t x y' pair on a uniform model from column x alone, and a record in cm/s^2
    # read as m/s^2 (peak 294 m/s^2), both of which `simulate` refuses; a header 'time A1 ...' was not read
    script = _export(GAP, tmp_path / "gap.py")
    rec = _record(tmp_path / "r.txt", duration=1.0)
    t, a = np.loadtxt(rec).T

    def refused(path, words):
        r = subprocess.run([sys.executable, str(script), str(path)], capture_output=True, text=True, timeout=600)
        assert r.returncode != 0 and words in r.stderr and "Traceback" not in r.stderr, r.stderr[-500:]

    pair = tmp_path / "pair.txt"
    np.savetxt(pair, np.column_stack([t, a, -a]), fmt="%.17g", header="t x y")
    refused(pair, "2 acceleration columns; the model takes one")
    big = tmp_path / "cm.txt"
    np.savetxt(big, np.column_stack([t, 100 * a]), fmt="%.17g")
    refused(big, "not plausible as a ground motion")
    wrong = tmp_path / "h.txt"
    np.savetxt(wrong, np.column_stack([t, a]), fmt="%.17g", header="t x y")
    refused(wrong, "the header names 2 column(s), the data lines have 1")
    # and a plausible one-column record with another time label runs, with the peaks of the plain file
    named = tmp_path / "named.txt"
    np.savetxt(named, np.column_stack([t, a]), fmt="%.17g", header="time(s) acc")
    assert _script(script, named)["nodes"] == _script(script, rec)["nodes"]
    bom = tmp_path / "bom.txt"        # a byte-order mark and a word in the data: one line, no traceback
    bom.write_bytes(b"\xef\xbb\xbf" + rec.read_bytes())
    assert _script(script, bom)["nodes"] == _script(script, rec)["nodes"]
    word = tmp_path / "word.txt"
    word.write_text(rec.read_text() + "1.01 abc\n")
    refused(word, "expected numbers")
    note = tmp_path / "note.txt"      # a comment after the time label, as records.py reads it: no header
    np.savetxt(note, np.column_stack([t, a]), fmt="%.17g", header="t = 0.01 s, 101 points")
    assert _script(script, note)["nodes"] == _script(script, rec)["nodes"]
    # review: a column line in another unit ran as m/s^2 in the twin, refused by simulate; a unit that is
    # not a column's stays a comment in both
    in_g = tmp_path / "g.txt"
    np.savetxt(in_g, np.column_stack([t, a / 9.80665]), fmt="%.17g", header="time (s)  acceleration (g)")
    refused(in_g, "states the accelerations in 'g'")
    pga = tmp_path / "pga.txt"
    np.savetxt(pga, np.column_stack([t, a]), fmt="%.17g", header="t (s) a (m/s^2), scaled to PGA 0.3 (g)")
    assert _script(script, pga)["nodes"] == _script(script, rec)["nodes"]
    comma = tmp_path / "comma.txt"          # review: the twin split the label at white space only
    np.savetxt(comma, np.column_stack([t, a / 9.80665]), fmt="%.17g", header="time, acc (g)")
    refused(comma, "states the accelerations in 'g'")
    latin = tmp_path / "latin.txt"          # review: a traceback (UnicodeDecodeError); bridgegen refuses it too
    latin.write_bytes(b"# t acc (cm/s\xb2)\n" + rec.read_bytes())
    refused(latin, "not UTF-8 text")
