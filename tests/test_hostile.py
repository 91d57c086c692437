"""Hostile input (issue 10): every input file and CLI argument is inert data.

Code-execution payloads in every expression field and through ``--set`` are refused and
never run (a sentinel file is never created); injection strings in every free-text field
are escaped (the model compiles, contains no injected line and gives the same numbers);
names that would collide after sanitising are refused naming both keys; a planted,
modified or symlinked library and a cache folder others can write to are refused.
"""
from __future__ import annotations

import copy
import json
import os
import re
import stat
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from generator.describe import topology
from generator.common.errors import BuildError, TopologyError

REPO = Path(__file__).resolve().parent.parent
SDOF = REPO / "examples" / "networks" / "sdof.toml"
TWO_SPAN = REPO / "examples" / "two_span" / "bridge.toml"
HFD = REPO / "examples" / "networks" / "abutment_hfd.toml"


def sdof() -> dict:
    return tomllib.loads(SDOF.read_text())


def two_span() -> dict:
    return tomllib.loads(TWO_SPAN.read_text())


def payloads(sentinel: Path) -> list[str]:
    s = str(sentinel)
    return [
        f"__import__('os').system('touch {s}')",
        f"k + __import__('pathlib').Path('{s}').touch()",
        "().__class__.__bases__[0].__subclasses__()",
        "k.__class__",
        "k.func",
        "(lambda: 1)()",
        "[i for i in range(3)]",
        "'abc'",
        f"open('{s}', 'w')",
        "eval('1')",
        "exec('1')",
        "Symbol('k')",
        "Integer(1)",
        "k if k else 2",
        "k[0]",
        "sqrt(x=1)",
        "sqrt(*k)",
        "k < 2",
        "k; k",
        "k == 1",
        "9**9**9",
        "1e999",
        "0x10",
        "1_000",
        "True",
        "1j",
        "k @ k",
        "k // 2",
        "k % 2",
        "(" * 500 + "k" + ")" * 500,
        "k" + " + k" * 1500,
        "__builtins__",
        "sqrt",
        "_k",
        "k\n__import__('os')",
        "k**k**k**k**k",          # a tower of symbolic powers: sympy never returned (red team)
        "exp(exp(exp(k)))",       # overflows sympy's evalf (red team: exit 3)
    ]


def _refused(data: dict, sentinel: Path, key_part: str) -> str:
    with pytest.raises(TopologyError) as ei:
        topology.load_dict(data, "hostile.toml")
    assert not sentinel.exists(), "a payload ran"
    msg = str(ei.value)
    assert "hostile.toml" in msg and key_part in msg, msg
    assert "\n" not in msg
    return msg


@pytest.mark.parametrize("field", ["law_binding", "mass", "deformation", "output"])
def test_code_payloads_in_network_expression_fields_are_refused(tmp_path, field):
    sentinel = tmp_path / "SENTINEL"
    for pl in payloads(sentinel):
        d = sdof()
        if field == "law_binding":
            d["laws"]["spring_damper"]["k"] = pl
            key = "laws.spring_damper.k"
        elif field == "mass":
            d["masses"][0]["mass"] = pl
            key = "masses[0].mass"
        elif field == "deformation":
            d["elements"][0]["deformation"] = pl.replace("k", "u")
            key = "elements[0].deformation"
        else:
            d["outputs"][0]["expr"] = pl.replace("k", "u")
            key = "outputs[0].expr"
        _refused(d, sentinel, key)


@pytest.mark.parametrize("field", ["gap", "height", "seat", "cap_mass"])
def test_code_payloads_in_bridge_expression_fields_are_refused(tmp_path, field):
    sentinel = tmp_path / "SENTINEL"
    for pl in payloads(sentinel)[:14]:
        d = two_span()
        pier = next(i for i, u in enumerate(d["units"]) if u["type"] == "pier")
        if field == "gap":
            d["joints"][0]["gap"] = pl
            key = "joints[0].gap"
        elif field == "height":
            d["units"][pier]["height"] = pl
            key = f"units[{pier}].height"
        elif field == "seat":
            d["spans"][0]["seat"] = pl
            key = "spans[0].seat"
        else:
            d["units"][pier]["cap_mass"] = pl
            key = f"units[{pier}].cap_mass"
        _refused(d, sentinel, key)


def test_variant_overrides_and_parameter_values_are_numbers_only(tmp_path):
    sentinel = tmp_path / "SENTINEL"
    pl = f"__import__('os').system('touch {sentinel}')"
    d = sdof()
    d["parameters"]["k"]["value"] = pl
    _refused(d, sentinel, "parameters.k.value")
    d = sdof()
    d["variants"] = {"v": {"parameters": {"k": pl}}}
    _refused(d, sentinel, "parameters.k")
    d = sdof()
    d["parameters"]["k"]["value"] = float("nan")
    _refused(d, sentinel, "parameters.k.value")
    d = sdof()
    d["variants"] = {"v": {"laws": {"nonexistent": {"type": "spring", "k": 1.0}}}}
    _refused(d, sentinel, "variants.v.laws.nonexistent")


def test_set_payloads_are_refused_before_anything_runs(tmp_path):
    sentinel = tmp_path / "SENTINEL"
    rec = tmp_path / "r.txt"
    rec.write_text("0 0\n0.01 1\n0.02 0\n")
    for pl in payloads(sentinel)[:12] + ["nan", "inf", "-inf", "1e999", "0x10"]:
        r = subprocess.run([sys.executable, "-m", "generator", "simulate", str(SDOF), "--record", str(rec),
                            "--set", f"k={pl}"], capture_output=True, text=True, cwd=REPO, timeout=120)
        assert r.returncode == 2, (pl, r.stderr)
        assert "--set k" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert not sentinel.exists()
    r = subprocess.run([sys.executable, "-m", "generator", "simulate", str(SDOF), "--record", str(rec),
                        "--set", "__class__=1"], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert r.returncode == 2 and "__" in r.stderr, r.stderr


@pytest.mark.parametrize("opt", ["--rtol", "--atol", "--dt", "--pga", "--out-dt"])
def test_numeric_cli_options_are_finite_floats(tmp_path, opt):
    for bad in ["nan", "inf", "1e999", "__import__('os')", "0x1", "-1"]:
        r = subprocess.run([sys.executable, "-m", "generator", "simulate", str(SDOF), "--record", "none.txt",
                            opt, bad], capture_output=True, text=True, cwd=REPO, timeout=60)
        assert r.returncode == 2, (opt, bad, r.stderr)
        assert opt in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


INJECTIONS = [
    '*/ __attribute__((constructor)) static void bg_pwn(void) { *(volatile int *)0 = 0; } /*',
    '"; int bg_pwn2 = 1; char *s = "',
    "line one\n#include </etc/passwd>\nline three",
    "trigraph ??/\nint bg_pwn3;",
    "back\\",
    "\u00e9t\u00e9 \u2028 \x00 nul",
]


def _hostile_text(d: dict, inj: str) -> dict:
    d = copy.deepcopy(d)
    d["model"]["title"] = inj
    for p in d["parameters"].values():     # units are data now (refused unless made of kN, m, s, t, rad:
        p["doc"] = inj                      # test_injection_strings_as_units_are_refused)
    for m in d["masses"]:
        m["doc"] = inj
    for o in d["outputs"]:
        o["doc"] = inj
    for lw in d["laws"].values():
        lw["doc"] = inj
    return d


UNIT_COMMENT_INJECTIONS = ['*/ int bg_pwn; /*', '"; int bg_pwn2 = 1; //', "trigraph ??/ bg_pwn3",
                           '</unit><bg_pwn4/>', "\\", "'; DROP TABLE x; --"]


def test_injection_strings_in_a_units_comment_are_escaped_and_change_nothing():
    """A unit may carry a trailing comment ('kN/m (per wall)'): printable text of at most 60
    characters that reaches the generated files, escaped (the review found the comment was the
    one way left for free text through a unit)."""
    from generator.emit import c_code as emit_c
    from generator.derive import ir, mechanics
    plain = {k: _strip_c_comments_and_strings(v) for k, v in
             emit_c.render_files(ir.build(mechanics.derive(topology.load_dict(sdof(), "plain.toml")))).items()
             if k.endswith((".c", ".h"))}
    for inj in UNIT_COMMENT_INJECTIONS:
        d = copy.deepcopy(sdof())
        for p in d["parameters"].values():
            p["unit"] = f"{p.get('unit', '')} ({inj})".strip()
        files = emit_c.render_files(ir.build(mechanics.derive(topology.load_dict(d, "hostile.toml"))))
        for name, text in files.items():
            assert text.isascii(), name
            if name.endswith((".c", ".h")):
                assert _strip_c_comments_and_strings(text) == plain[name], (inj, name)
            if name.endswith(".json"):
                json.loads(text)          # still valid JSON


def test_injection_strings_as_units_are_refused():
    for inj in INJECTIONS:
        for where in ("parameters", "outputs"):
            d = sdof()
            for x in (d["parameters"].values() if where == "parameters" else d["outputs"]):
                x["unit"] = inj
            with pytest.raises(TopologyError, match=r"\.unit.*(is not made of kN|converts nothing|longer than|control)"):
                topology.load_dict(d, "hostile.toml")


def _strip_c_comments_and_strings(src: str) -> str:
    out, i, n = [], 0, len(src)
    while i < n:
        if src.startswith("/*", i):
            j = src.find("*/", i + 2)
            assert j >= 0, "unterminated comment"
            i = j + 2
            out.append(" ")
        elif src[i] == '"':
            j = i + 1
            while src[j] != '"':
                assert src[j] != "\n", "string literal runs over a line"
                j += 2 if src[j] == "\\" else 1
            i = j + 1
            out.append('""')
        else:
            out.append(src[i])
            i += 1
    return "".join(out)


def test_injection_strings_in_free_text_are_escaped_and_change_nothing(tmp_path):
    from generator.emit import c_code as emit_c
    from generator.derive import ir, mechanics
    from generator.build.model import compile_network
    plain_net = topology.load_dict(sdof(), "plain.toml")
    plain_files = emit_c.render_files(ir.build(mechanics.derive(plain_net)))
    plain_code = {k: _strip_c_comments_and_strings(v) for k, v in plain_files.items() if k.endswith((".c", ".h"))}
    acc = np.sin(np.linspace(0, 20, 501)) * 2.0
    ref = compile_network(plain_net).simulate(acc, 0.01)
    for inj in INJECTIONS:
        net = topology.load_dict(_hostile_text(sdof(), inj), "hostile.toml")
        files = emit_c.render_files(ir.build(mechanics.derive(net)))
        for name, text in files.items():
            assert text.isascii(), name
            if name.endswith((".c", ".h")):
                # outside comments and string literals the code is exactly the plain model's
                assert _strip_c_comments_and_strings(text) == plain_code[name], name
                assert "bg_pwn" not in _strip_c_comments_and_strings(text)
        res = compile_network(net).simulate(acc, 0.01)
        assert res.peak("disp") == ref.peak("disp")     # bit for bit: the text changes no number


def _load_err(d: dict) -> str:
    with pytest.raises(TopologyError) as ei:
        topology.load_dict(d, "c.toml")
    return str(ei.value)


def test_names_that_collide_after_sanitising_are_refused_naming_both_keys():
    d = sdof()
    d["variants"] = {"a-b": {}, "a_b": {}}
    msg = _load_err(d)
    assert "a-b" in msg and "a_b" in msg
    d = sdof()     # a mass beside another's velocity state
    d["masses"] = [{"name": "u1", "mass": "m"}, {"name": "u1_dot", "mass": "m"}]
    d["elements"] = [{"name": "s1", "law": "spring_damper", "deformation": "u1"},
                     {"name": "s2", "law": "spring_damper", "deformation": "u1_dot"}]
    d["outputs"] = [{"name": "disp", "expr": "u1"}]
    msg = _load_err(d)
    assert "masses[1].name" in msg and "masses[0].name" in msg, msg
    d = two_span()   # a span named like a pier's cap coordinate
    pier = next(u["name"] for u in d["units"] if u["type"] == "pier")
    d["spans"][0]["name"] = f"{pier}_cap"
    msg = _load_err(d)
    assert "spans[0].name" in msg and "units[" in msg, msg
    d = sdof()
    d["parameters"]["a__b"] = {"value": 1.0}
    assert "'__'" in _load_err(d)
    d = sdof()
    d["model"]["name"] = "bg_integrate"
    assert "model.name" in _load_err(d)


def test_user_parameter_beside_a_derived_constant_of_the_same_c_name_both_reach_the_model():
    """``spring_damper_c`` (user) beside ``spring_damper.c`` (derived from zeta): today's PD_ space."""
    from generator.build.model import compile_network
    d = sdof()
    d["parameters"]["spring_damper_c"] = {"value": 123.0, "unit": "kN s/m", "doc": "an unrelated user value"}
    d["laws"]["extra"] = {"type": "dashpot", "c": "spring_damper_c"}
    d["elements"].append({"name": "extra_damper", "law": "extra", "deformation": "u"})
    cm = compile_network(topology.load_dict(d, "c.toml"))
    names = [e.name for e in cm.ir.params]
    assert "spring_damper_c" in names and "spring_damper.c" in names
    macros = [e.macro for e in cm.ir.params]
    assert len(set(macros)) == len(macros)
    p0 = cm.params()
    p1 = cm.params({"spring_damper_c": 246.0})
    # the derived c = 2 zeta sqrt(k m) is untouched by the user value, which reaches its own slot
    i_user, i_der = names.index("spring_damper_c"), names.index("spring_damper.c")
    assert p1[i_user] == 246.0 and p0[i_user] == 123.0
    assert p0[i_der] == p1[i_der] == pytest.approx(2 * 0.05 * np.sqrt(3947.8417604357433 * 100.0), rel=1e-15)
    acc = np.sin(np.linspace(0, 20, 501)) * 2.0
    a = cm.simulate(acc, 0.01, params={"spring_damper_c": 123.0}).peak("disp")["absmax"]
    b = cm.simulate(acc, 0.01, params={"spring_damper_c": 246.0}).peak("disp")["absmax"]
    assert b < a * 0.99     # more damping, smaller response: the user parameter matters


def test_every_default_parameter_of_the_hyperbolic_backfill_reaches_the_model():
    """The clash of issue 13.4: the builder's '<law>_Kur' (user default) beside the derived '<law>.Kur'."""
    from generator.build.model import load_model
    cm = load_model(HFD, cached=False)       # the full IR: its C macros
    user = cm.param_names
    kur = [n for n in user if n.endswith("_Kur")]
    assert kur, user
    macros = [e.macro for e in cm.ir.params]
    assert len(set(macros)) == len(macros)


def _plant_setup(tmp_path, monkeypatch):
    from generator.build.model import compile_network
    cache = tmp_path / "cache"
    monkeypatch.setenv("BRIDGEGEN_CACHE", str(cache))
    from generator.build import pipeline as _m
    monkeypatch.setattr(_m, "_MEMO", {})
    cm = compile_network(topology.load_dict(sdof(), "p.toml"))
    return cm.path


def test_cache_refuses_a_modified_library(tmp_path, monkeypatch):
    from generator.build import compile as build
    lib = _plant_setup(tmp_path, monkeypatch)
    build.verify_library(lib)                      # the genuine one passes
    with open(lib, "ab") as f:
        f.write(b"\0planted")
    with pytest.raises(BuildError, match="sha256"):
        build.load_library(lib)


def test_cache_refuses_a_symlinked_library(tmp_path, monkeypatch):
    from generator.build import compile as build
    lib = _plant_setup(tmp_path, monkeypatch)
    real = tmp_path / "elsewhere.so"
    real.write_bytes(lib.read_bytes())
    lib.unlink()
    lib.symlink_to(real)
    with pytest.raises(BuildError, match="symbolic link"):
        build.load_library(lib)


def test_cache_refuses_folders_writable_by_others(tmp_path, monkeypatch):
    from generator.build import compile as build
    lib = _plant_setup(tmp_path, monkeypatch)
    os.chmod(lib.parent, 0o777)
    with pytest.raises(BuildError, match="writable by others"):
        build.load_library(lib)
    os.chmod(lib.parent, 0o700)
    os.chmod(lib, 0o666)
    with pytest.raises(BuildError, match="writable by others"):
        build.load_library(lib)
    os.chmod(lib, 0o700)
    root = Path(os.environ["BRIDGEGEN_CACHE"])
    os.chmod(root, 0o777)
    with pytest.raises(BuildError, match="writable by others"):
        build.cache_root()
    os.chmod(root, 0o700)
    (lib.parent / build.MANIFEST).unlink()
    with pytest.raises(BuildError, match="manifest"):
        build.load_library(lib)


def test_cache_folders_are_private_whatever_the_umask(tmp_path, monkeypatch):
    from generator.build.model import compile_network
    cache = tmp_path / "c2"
    monkeypatch.setenv("BRIDGEGEN_CACHE", str(cache))
    from generator.build import pipeline as _m
    monkeypatch.setattr(_m, "_MEMO", {})
    old = os.umask(0)
    try:
        cm = compile_network(topology.load_dict(sdof(), "p.toml"))
    finally:
        os.umask(old)
    for p in (cache, cm.path.parent):
        assert stat.S_IMODE(os.stat(p).st_mode) & 0o077 == 0, oct(os.stat(p).st_mode)


def test_no_eval_of_user_text_anywhere_in_the_package():
    pat = re.compile(r"\b(sympify|sympy_parser|parse_expr\s*\(\s*text\s*,\s*local_dict|eval|exec)\s*\(")
    hits = []
    for f in sorted((REPO / "generator").rglob("*.py")):
        for i, line in enumerate(f.read_text().splitlines(), 1):
            code = line.split("#", 1)[0]
            if pat.search(code) or "sympy.parsing" in code or "sp.S(" in code:
                hits.append(f"{f.relative_to(REPO)}:{i}: {line.strip()}")
    assert not hits, "\n".join(hits)


def test_cache_refuses_a_library_outside_the_cache(tmp_path, monkeypatch):
    """A model-cache entry or a study's metadata could name any path: only the cache's own
    libraries are loaded."""
    import shutil
    from generator.build import compile as build
    lib = _plant_setup(tmp_path, monkeypatch)
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(lib.parent, elsewhere)
    os.chmod(elsewhere, 0o700)
    build.verify_library(lib)
    with pytest.raises(BuildError, match="not in the build cache"):
        build.load_library(elsewhere / lib.name)


def test_control_characters_of_a_file_never_reach_the_terminal(tmp_path):
    """Red team Q: a title's BEL and an ANSI colour in a law type were printed raw, by inspect's
    report and by the one-line error. Both now show them escaped (\\x07, \\x1b), and the rest of
    the text is unchanged."""
    text = SDOF.read_text()
    title = tmp_path / "title.toml"
    title.write_text(text.replace('title = "single-degree-of-freedom oscillator"',
                                  'title = "osc\\u0007illator \\u001b[31mred"'))
    r = subprocess.run([sys.executable, "-m", "generator", "inspect", str(title)], cwd=REPO, capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    first = r.stdout.splitlines()[0]
    assert first == "model sdof: osc\\x07illator \\x1b[31mred", first
    law = tmp_path / "law.toml"
    law.write_text(text.replace('type = "kelvin"', 'type = "kel\\u001b[31mvin"'))
    r = subprocess.run([sys.executable, "-m", "generator", "inspect", str(law)], cwd=REPO, capture_output=True,
                       text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "\x1b" not in r.stderr and "'kel\\x1b[31mvin'" in r.stderr, r.stderr
    for out in (r.stdout, r.stderr):
        assert not any(not ch.isprintable() and ch != "\n" for ch in out)
