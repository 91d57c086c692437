"""Bad inputs, table-driven (issue 11): each row is an input a careless or new user could
give, the exit code bridgegen must return and a fragment the one-line message must name
(the key, the file or the offending value). No row may end in a traceback, and nothing may
be written where a refused command was told to write.
"""
from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import pytest

from generator.cli import main

REPO = Path(__file__).resolve().parent.parent
TWO_SPAN = REPO / "examples" / "two_span" / "bridge.toml"
SDOF = REPO / "examples" / "networks" / "sdof.toml"
SDOF_TEXT = SDOF.read_text()
TWO_TEXT = TWO_SPAN.read_text()


def _toml(obj) -> str:
    """A tiny TOML writer for the dicts of these rows (tables, arrays of tables, scalars)."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, float):
            return "nan" if math.isnan(v) else ("inf" if v == math.inf else ("-inf" if v == -math.inf else repr(v)))
        if isinstance(v, int):
            return str(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f'"{k}" = {val(x)}' for k, x in v.items()) + "}"
        raise TypeError(v)

    lines = []

    def table(prefix, d):
        scalars = {k: v for k, v in d.items() if not (isinstance(v, dict) and not _inline(v))
                   and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))}
        if prefix:
            lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f'"{k}" = {val(v)}')
        for k, v in d.items():
            if k in scalars:
                continue
            key = f'{prefix}."{k}"' if prefix else f'"{k}"'
            if isinstance(v, dict):
                table(key, v)
            else:
                for item in v:
                    lines.append(f"[[{key}]]")
                    for ik, iv in item.items():
                        lines.append(f'"{ik}" = {val(iv)}')
    table("", obj)
    return "\n".join(lines) + "\n"


def _inline(d: dict) -> bool:
    return all(not isinstance(v, (dict, list)) or (isinstance(v, list) and not any(isinstance(x, dict) for x in v))
               for v in d.values()) and set(d) <= {"value", "unit", "doc"}


def two(edit):
    d = tomllib.loads(TWO_TEXT)
    edit(d)
    return _toml(d)


def net(edit):
    d = tomllib.loads(SDOF_TEXT)
    edit(d)
    return _toml(d)


def pier_index(d):
    return next(i for i, u in enumerate(d["units"]) if u["type"] == "pier")


def setp(name, value, field="value"):
    def f(d):
        d["parameters"][name][field] = value
    return f


# (id, topology text or None for the default two-span file, extra CLI args, fragment the message names)
TOPO_ROWS = [
    ("mu-negative", two(setp("mu", -0.05)), [], "parameters.mu.value"),
    ("e-above-one", two(setp("e_imp", 1.5)), [], "parameters.e_imp.value"),
    ("gap-nan", two(setp("gap", float("nan"))), [], "parameters.gap.value"),
    ("gap-negative", two(setp("gap", -0.01)), [], "gap"),
    ("span-mass-zero", two(setp("m_span", 0.0)), [], "parameters.m_span.value"),
    ("span-mass-inf", two(setp("m_span", float("inf"))), [], "parameters.m_span.value"),
    ("alpha-above-one", two(setp("alpha_pier", 1.2)), [], "parameters.alpha_pier.value"),
    ("zeta-ratio-1.5", two(setp("zeta_str", 1.5)), [], "parameters.zeta_str.value"),
    ("pier-k-zero", two(setp("K_pier", 0.0)), [], "parameters.K_pier.value"),
    ("yield-negative", two(setp("Fy_pier", -5.0)), [], "parameters.Fy_pier.value"),
    ("unit-kg", two(setp("m_span", "kg", "unit")), [], "parameters.m_span.unit"),
    ("unit-mm", two(setp("gap", "mm", "unit")), [], "parameters.gap.unit"),
    ("unit-not-string", two(setp("gap", 5, "unit")), [], "parameters.gap.unit"),
    ("value-string", two(setp("mu", "0.05")), [], "parameters.mu.value"),
    ("law-unknown-type", two(lambda d: d["laws"]["pier"].update(type="pier_trilinear")), [], "laws.pier.type"),
    ("law-unknown-key", two(lambda d: d["laws"]["pier"].update(kk=1.0)), [], "laws.pier.kk"),
    ("law-binding-bool", two(lambda d: d["laws"]["pier"].update(k=True)), [], "laws.pier.k"),
    ("law-binding-unknown-name", two(lambda d: d["laws"]["pier"].update(k="K_pir")), [], "laws.pier.k"),
    ("law-binding-payload", two(lambda d: d["laws"]["pier"].update(k="K_pier.__class__")), [], "laws.pier.k"),
    ("law-binding-division-by-zero", two(lambda d: d["laws"]["pier"].update(k="K_pier/0")), [], "laws.pier.k"),
    ("unit-unknown-key", two(lambda d: d["units"][0].update(colour="red")), [], "units[0].colour"),
    ("unit-unknown-type", two(lambda d: d["units"][0].update(type="tower")), [], "units[0].type"),
    ("unit-bad-identifier", two(lambda d: d["units"][0].update(name="1A")), [], "units[0].name"),
    ("unit-name-dunder", two(lambda d: d["units"][0].update(name="A__1")), [], "units[0].name"),
    ("unit-duplicate", two(lambda d: d["units"][1].update(name=d["units"][0]["name"])), [], "units[1].name"),
    ("abutment-bad-side", two(lambda d: d["units"][0].update(side="up")), [], "units[0].side"),
    ("pier-no-height", two(lambda d: d["units"][pier_index(d)].pop("height")), [], "height"),
    ("span-unknown-unit", two(lambda d: d["spans"][0].update(left="Q9")), [], "spans[0].left"),
    ("span-same-unit-twice", two(lambda d: d["spans"][0].update(right=d["spans"][0]["left"])), [], "spans[0].right"),
    ("span-bearings-not-pair", two(lambda d: d["spans"][0].update(bearings=["fixed_bearing"])), [], "spans[0].bearings"),
    ("span-both-friction", two(lambda d: d["spans"][0].update(bearings=["movable_bearing", "movable_bearing"])), [],
     "spans[0].bearings"),
    ("span-bearing-unknown-law", two(lambda d: d["spans"][0]["bearings"].__setitem__(0, "nope")), [],
     "spans[0].bearings[0]"),
    ("span-seat-negative", two(lambda d: d["spans"][0].update(seat=-0.3)), [], "spans[0].seat"),
    ("span-named-like-a-cap", two(lambda d: d["spans"][0].update(name=d["units"][pier_index(d)]["name"] + "_cap")), [],
     "spans[0].name"),
    # layouts the red team got accepted: non-neighbours, a joint with itself, swapped sides, idle units
    ("span-skips-a-unit", two(lambda d: d["spans"][0].update(right=d["units"][-1]["name"])), [], "spans[0].right"),
    ("joint-with-itself", two(lambda d: d["joints"][0].update(between=["S1", "S1"])), [], "joints[0].between"),
    # a reversed pair moved the pounding to the other side and flipped the joint output's sign
    ("joint-right-to-left", two(lambda d: d["joints"][0].update(between=["S1", "A1"])), [],
     "joints[0].between (line 96)': 'S1' lies right of 'A1'"),
    # review: a footing law without B_trans and an embedded one without D raised a bare KeyError; a
    # seat of no real value passed. (A parameter named like a coordinate, a velocity or a force is
    # no error since issue 22: it is a symbol of its own kind, test_topology.py checks the equations.)
    ("footing-soil-missing-B_trans", two(lambda d: d["laws"].update(footing_sway={
        "type": "footing_soil", "L_long": 6.0, "G": 1e5, "nu": 0.3, "zeta": "zeta_str"})), [],
     "missing parameter 'B_trans'"),
    ("footing-soil-embedded-without-D", two(lambda d: d["laws"].update(footing_sway={
        "type": "footing_soil", "L_long": 6.0, "B_trans": 14.0, "embedded": "yes", "G": 1e5, "nu": 0.3,
        "zeta": "zeta_str"})), [], "an embedded footing needs its embedment depth D > 0"),
    ("seat-of-no-real-value", two(lambda d: d["spans"][0].update(seat="sqrt(L_span**2 - 10000)")), [],
     "seat length must be positive"),
    ("span-length-negative", two(lambda d: d["parameters"]["L_span"].update(value=-35.0) or
                                 d["spans"][0].update(length="L_span")), [],
     "span length must be positive (m)"),
    ("span-length-a-negative-number", two(lambda d: d["spans"][0].update(length=-35.0)), [],
     "spans[0].length (line 89)': span length must be positive (m)"),
    ("span-length-infinite", two(lambda d: d["spans"][0].update(length=float("inf"))), [],
     "spans[0].length (line 89)': span length must be positive (m)"),
    ("seat-adding-a-length-and-a-stiffness", two(lambda d: d["spans"][0].update(seat="L_span + K_pier")), [],
     "spans[0].seat (line 89)': 'K_pier + L_span' adds terms of different units"),
    ("joint-gap-given-twice", two(lambda d: d["joints"][0].update(gap=0.5) or d["laws"]["pounding"].update(gap="gap")),
     [], "joints[0].gap (line 98)': the joint gives a gap and its law 'pounding' binds one too"),
    ("restrainer-right-to-left", two(lambda d: d.setdefault("restrainers", []).append(
        {"between": ["S2", "S1"], "law": "cable"}) or d["laws"].update(
        cable={"type": "restrainer", "k": 1e5, "slack": 0.02, "Fy": 500.0})), [], "restrainers[0].between"),
    ("joint-between-non-neighbours", two(lambda d: d["joints"][0].update(between=["A1", d["spans"][-1]["name"]])),
     [], "joints[0].between"),
    ("abutment-wrong-side", two(lambda d: d["units"][-1].update(side="left")), [], "side"),
    ("pier-height-zero", two(lambda d: d["units"][pier_index(d)].update(height=0.0)), [], "height"),
    ("joint-gap-unused-by-law", two(lambda d: (d["laws"].update(stiff={"type": "spring", "k": 1.0}),
                                                d["joints"][0].update(law="stiff", gap=0.05))), [], "joints[0].gap"),
    ("joint-between-unknown", two(lambda d: d["joints"][0].update(between=["A1", "XX"])), [], "joints[0].between[1]"),
    ("joint-duplicate", two(lambda d: d["joints"].append(dict(d["joints"][0]))), [], "joints["),
    ("none-law-on-a-bearing", two(lambda d: (d["laws"].update(nothing={"type": "none"}),
                                             d["spans"][0]["bearings"].__setitem__(0, "nothing"))), [],
     "spans[0].bearings[0]"),
    ("clip-pounding-unreachable-e", two(lambda d: (d["laws"]["pounding"].update(variant="approach"),
                                                    d["parameters"]["e_imp"].update(value=0.05))), [],
     "laws.pounding.e"),
    ("model-level-unknown", two(lambda d: d["model"].update(level="deck")), [], "model.level"),
    ("model-excitation-unknown", two(lambda d: d["model"].update(excitation="vertical")), [], "model.excitation"),
    ("model-name-reserved", two(lambda d: d["model"].update(name="bg_model")), [], "model.name"),
    ("model-title-not-string", two(lambda d: d["model"].update(title=3)), [], "model.title"),
    ("variant-unknown-parameter", two(lambda d: d.update(variants={"v": {"parameters": {"nope": 1.0}}})),
     ["--variant", "v"], "variants.v.parameters.nope"),
    ("variant-unknown-law", two(lambda d: d.update(variants={"v": {"laws": {"nope": {"type": "spring", "k": 1}}}})),
     ["--variant", "v"], "variants.v.laws.nope"),
    ("variant-law-error-names-the-variant", two(lambda d: d.update(variants={"v": {"laws": {"backfill": {
        "k": -5.0}}}})), ["--variant", "v"], "variants.v.laws.backfill.k"),
    # restating a law's type without a key the base binds fell back to the law's default (a damper of 0)
    ("variant-restates-a-law-without-its-keys", two(lambda d: d.update(variants={"v": {"laws": {"pier": {
        "type": "pier_bilinear", "k": "K_pier", "Fy": "Fy_pier", "alpha": "alpha_pier"}}}})), ["--variant", "v"],
     "variants.v.laws.pier (line 110)': restates law 'pier' (type 'pier_bilinear') without zeta"),
    ("variants-collide", two(lambda d: d.update(variants={"a-b": {}, "a_b": {}})), [], "variants.a_b"),
    ("variant-selected-unknown", None, ["--variant", "nope"], "variants"),
    ("toml-syntax", "[model\nname = 1\n", [], "TOML syntax error"),
    ("unknown-top-level-key", two(lambda d: d.update(decks=[{"a": 1}])), [], "decks"),
    ("net-nonlinear-deformation", net(lambda d: d["elements"][0].update(deformation="u*u")), [],
     "elements[0].deformation"),
    ("net-constant-term", net(lambda d: d["elements"][0].update(deformation="u + 1")), [], "elements[0].deformation"),
    ("net-output-constant", net(lambda d: d["outputs"][0].update(expr="u + 1")), [], "outputs[0].expr"),
    ("net-output-duplicate", net(lambda d: d["outputs"].append(dict(d["outputs"][0]))), [], "outputs[1].name"),
    ("net-label-hostile", net(lambda d: d["elements"][0].update(label="a */ b")), [], "elements[0].label"),
    ("net-unsupported-mass", net(lambda d: (d["laws"].update(visc={"type": "dashpot", "c": 10.0}),
                                            d["elements"][0].update(law="visc"))), [], "not supported"),
    ("net-mass-kind", net(lambda d: d["masses"][0].update(kind="spin")), [], "masses[0].kind"),
    # names that are bridgegen's own symbols (found by the red team: a mass named a_g changed the EOM)
    ("net-mass-named-a_g", net(lambda d: (d["masses"][0].update(name="a_g"), d["elements"][0].update(deformation="a_g"),
                                          d["outputs"][0].update(expr="a_g"))), [], "masses[0].name"),
    ("net-param-named-Delta", net(lambda d: d["parameters"].update(Delta={"value": 1.0})), [], "parameters.Delta"),
    ("net-element-named-a_g", net(lambda d: d["elements"][0].update(name="a_g")), [], "elements[0].name"),
    ("net-mass-negative-number", net(lambda d: d["masses"][0].update(mass=-3.0)), [], "masses[0].mass"),
    # issue 21 item 2: constants are bounded by their value, not operator by operator
    ("net-output-constant-product-overflows", net(lambda d: d["outputs"][0].update(expr="u*10**300*10**300")), [],
     "outputs[0].expr"),
    ("net-mass-constant-underflows", net(lambda d: d["masses"][0].update(mass="m*10**-200*10**-200")), [],
     "masses[0].mass"),
    ("net-law-constant-exp-overflows", net(lambda d: d["laws"]["spring_damper"].update(k="k*exp(400)*exp(400)")), [],
     "laws.spring_damper.k"),
    # issue 21 item 13: an HFD unloading stiffness between 0 and the initial tangent 2 K50 - F_ult/y_max
    # (here 173,333 kN/m) ran into an event cascade; a K50 at or below F_ult/y_max is no softening hyperbola
    ("hfd-Kur-below-the-tangent", two(lambda d: d["laws"].update(backfill={
        "type": "abutment_hyperbolic", "F_ult": 8000.0, "y_max": 0.3, "K50": 1.0e5, "gap": 0.01, "Kur": 1.0e5})), [],
     "laws.backfill.Kur (line"),
    ("hfd-K50-not-softening", two(lambda d: d["laws"].update(backfill={
        "type": "abutment_hyperbolic", "F_ult": 8000.0, "y_max": 0.3, "K50": 2.0e4, "gap": 0.01})), [],
     "laws.backfill.K50 (line"),
    # issue 21 item 22: a compression-only backfill holds nothing at rest: the refusal names the foundation key
    ("hfd-abutment-without-foundation", two(lambda d: d["laws"].update(backfill={
        "type": "abutment_hyperbolic", "F_ult": 8000.0, "y_max": 0.3, "K50": 1.0e5, "gap": 0.01})), [],
     "give unit 'A1' a `foundation` law"),
]

RUNS = [  # (id, CLI args after 'simulate TOPO --record REC', fragment)
    ("set-unknown", ["--set", "nope=1"], "unknown parameter"),
    ("set-nan", ["--set", "mu=nan"], "--set mu"),
    ("set-inf", ["--set", "mu=1e999"], "--set mu"),
    ("set-no-equals", ["--set", "mu"], "--set"),
    ("set-twice", ["--set", "mu=0.1", "--set", "mu=0.2"], "--set mu"),
    ("set-out-of-domain", ["--set", "mu=-0.1"], "--set mu"),
    ("set-mass-negative", ["--set", "m_span=-600"], "--set m_span"),
    ("rtol-zero", ["--rtol", "0"], "--rtol"),
    ("atol-negative", ["--atol=-1e-8"], "--atol"),
    ("dt-negative", ["--dt=-2e-5"], "--dt"),
    ("pga-zero", ["--pga", "0"], "--pga"),
    # ctypes wraps it: 2^64 + 5 became a budget of 5 steps
    ("max-steps-beyond-a-c-long", ["--max-steps", "18446744073709551621"], "integrator option 'max_steps' must be"),
    ("pga-in-gal-or-ms2", ["--pga", "50"], "--pga: 50 g is above any earthquake"),
    # issue 21 (red team): Python's float() and int() read these; they are no plain decimals
    ("pga-arabic-indic-digits", ["--pga", "\u0660.\u0663"], "--pga"),
    ("set-fullwidth-digits", ["--set", "mu=\uff10.\uff11"], "--set mu"),
    ("max-steps-arabic-indic-digits", ["--max-steps", "\u0663\u0660"], "--max-steps"),
    # an option of the other method changed nothing
    ("dt-with-dopri5", ["--dt", "0.001"], "--dt is the RK4 step"),
    ("rtol-with-rk4", ["--method", "rk4", "--rtol", "1e-3"], "--rtol is a dopri5 tolerance"),
    ("atol-with-rk4", ["--method", "rk4", "--atol", "1e-3"], "--atol is a dopri5 tolerance"),
    ("rtol-below-rounding", ["--rtol", "1e-300"], "'rtol' must be at least 1e-13"),
    ("out-dt-nan", ["--out-dt", "nan"], "--out-dt"),
    ("method-unknown", ["--method", "euler"], "--method"),
    ("backend-unknown", ["--backend", "fortran"], "--backend"),
]


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    p = tmp_path_factory.mktemp("rec") / "r.txt"
    p.write_text("".join(f"{0.01 * i:.2f} {math.sin(0.3 * i):.6f}\n" for i in range(200)))
    return p


def _run(argv, capsys):
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err.strip()
    return rc, err


def _one_line_error(rc, err, fragment):
    assert rc == 2, (rc, err)
    assert err and len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    assert fragment in err, err


@pytest.mark.parametrize("row", TOPO_ROWS, ids=[r[0] for r in TOPO_ROWS])
def test_bad_topology_is_one_line_exit_2(row, tmp_path, record, capsys):
    _, text, extra, fragment = row
    topo = tmp_path / "bad.toml"
    topo.write_text(text if text is not None else TWO_TEXT)
    out = tmp_path / "out"
    rc, err = _run(["simulate", topo, "--record", record, "-o", out, *extra], capsys)
    _one_line_error(rc, err, fragment)
    if "TOML" not in fragment:
        assert "bad.toml" in err or "not supported" in err, err
    assert not out.exists(), "a refused run wrote its output folder"


def test_periods_no_bridge_has_are_said(tmp_path, record, capsys):
    """Red team: two_span with its masses in kg ran (T1 40.1 s for 1.27; here the spans alone: 37.4 s), and
    k = 1e300 kN/m gave T = 0.0000 s, exit 0, without a word. A note names the period span and the
    likely slip; the reference files give none (their periods 0.031-0.955 s)."""
    from conftest import REPO
    two = (REPO / "examples" / "two_span" / "bridge.toml").read_text()
    assert "value = 600.0," in two
    kg = tmp_path / "kg.toml"
    kg.write_text(two.replace("value = 600.0,", "value = 600000.0,"))
    for argv in (["simulate", kg, "--record", record], ["inspect", kg]):
        rc, err = _run(argv, capsys)
        assert rc == 0 and "periods span 0.031-37.4 s, outside the 0.001-20 s" in err and "masses in t, not kg" in err, err
    rc, err = _run(["simulate", REPO / "examples" / "two_span" / "bridge.toml", "--record", record], capsys)
    assert rc == 0 and "periods span" not in err, err


@pytest.mark.parametrize("name,clash", [("u", "key 'outputs[1].name (line 31)': 'u' is the name of a coordinate"),
                                        ("energy.input", "would both be the C identifier Y_energy_input")])
def test_inspect_refuses_what_generate_and_simulate_refuse(tmp_path, record, capsys, name, clash):
    """Red team: an output named like a coordinate or like a generated output gave exit 0 from
    inspect (text and JSON) and exit 2 from simulate and generate (one C identifier for both).
    An output named like a coordinate is refused naming its key and line (red team Q)."""
    from conftest import NETS
    topo = tmp_path / "clash.toml"
    topo.write_text((NETS / "sdof.toml").read_text() + f'\n[[outputs]]\nname = "{name}"\nexpr = "2*u"\n')
    for argv in (["inspect", topo], ["inspect", topo, "--format", "json"], ["generate", topo, "-o", tmp_path / "g"],
                 ["simulate", topo, "--record", record]):
        rc, err = _run(argv, capsys)
        _one_line_error(rc, err, clash)
    assert not (tmp_path / "g").exists()


@pytest.mark.parametrize("row", RUNS, ids=[r[0] for r in RUNS])
def test_bad_run_options_are_one_line_exit_2(row, tmp_path, record, capsys):
    _, extra, fragment = row
    out = tmp_path / "out"
    rc, err = _run(["simulate", TWO_SPAN, "--record", record, "-o", out, *extra], capsys)
    _one_line_error(rc, err, fragment)
    assert not out.exists()


FILE_ROWS = [  # (id, argv builder(tmp, record), fragment)
    ("topology-missing", lambda t, r: ["simulate", t / "missing.toml", "--record", r], "missing.toml"),
    ("record-missing", lambda t, r: ["simulate", SDOF, "--record", t / "none.txt"], "none.txt"),
    ("record-not-numbers", lambda t, r: ["simulate", SDOF, "--record", _w(t / "x.txt", "0 0\nabc def\n")], "x.txt"),
    ("record-time-backwards", lambda t, r: ["simulate", SDOF, "--record",
                                            _w(t / "b.txt", "0 0\n0.02 1\n0.01 0\n0.03 1\n")], "b.txt"),
    ("record-nan", lambda t, r: ["simulate", SDOF, "--record", _w(t / "n.txt", "0 0\n0.01 nan\n0.02 0\n")], "n.txt"),
    ("record-python-only-number",
     lambda t, r: ["simulate", SDOF, "--record", _w(t / "u.txt", "0 0\n0.01 4_0\n0.02 0\n")],
     "u.txt: line 2: expected numbers (time s, acceleration m/s^2), got '4_0'"),
    ("output-is-a-file", lambda t, r: ["simulate", SDOF, "--record", r, "-o", _w(t / "f", "")], "f"),
    ("motions-count-zero", lambda t, r: ["motions", "--pga", "0.3", "--count", "0", "-o", t / "m"], "--count"),
    ("motions-damping-beyond-a-spectrum", lambda t, r: ["motions", "--pga", "0.3", "--damping", "0.99", "-o", t / "m"],
     "--damping: a target spectrum's damping ratio must be at most 0.5"),
    ("motions-pga-negative", lambda t, r: ["motions", "--pga", "-0.3", "-o", t / "m"], "--pga"),
    ("motions-spectrum-unknown", lambda t, r: ["motions", "--pga", "0.3", "--spectrum", "nz", "-o", t / "m"],
     "--spectrum"),
    ("spectrum-periods-one", lambda t, r: ["spectrum", r, "--periods", "1"], "--periods"),
    ("spectrum-tmin-zero", lambda t, r: ["spectrum", r, "--tmin", "0"], "--tmin"),
    # issue 21 (red team): 1e7 s gave Sd = 4.8e5 m with exit 0; 1e-7 s ran for 70 s
    ("spectrum-tmax-beyond-the-range", lambda t, r: ["spectrum", r, "--tmax", "1e7"], "--tmax: a spectrum period"),
    ("spectrum-tmin-below-the-range", lambda t, r: ["spectrum", r, "--tmin", "1e-7"], "--tmin: a spectrum period"),
    ("spectrum-plot-is-a-folder", lambda t, r: ["spectrum", r, "--plot", _d(t / "p.png")], "p.png: Is a directory"),
    ("study-missing", lambda t, r: ["study", t / "nope.toml", "-o", t / "s"], "nope.toml"),
    ("study-workers-zero", lambda t, r: ["study", t / "nope.toml", "--workers", "0"], "--workers"),
    ("inspect-set-payload", lambda t, r: ["inspect", SDOF, "--set", "k=().__class__"], "--set k"),
    # issue 21 items 4, 16, 19, 20: implausible, endless and mislabelled records, every message naming the file
    ("record-cm-read-as-m", lambda t, r: ["simulate", SDOF, "--record", _w(t / "cm.txt", "".join(
        f"{0.01 * i:.2f} {300 * math.sin(0.3 * i):.6f}\n" for i in range(200)))], "cm.txt: peak acceleration"),
    ("record-time-in-ms", lambda t, r: ["simulate", SDOF, "--record", _w(t / "ms.txt", "".join(
        f"{10 * i} {math.sin(0.3 * i):.6f}\n" for i in range(200)))], "ms.txt: sampling interval 10 s"),
    ("record-at2-g-holding-cm", lambda t, r: ["spectrum", _w(t / "g.AT2", "PEER\nEV\nACCELERATION TIME SERIES IN "
                                              "UNITS OF G\nNPTS= 200, DT= 0.01 SEC\n" + "\n".join(
        f"{300 * math.sin(0.3 * i):.6f}" for i in range(200)) + "\n")], "g.AT2: peak acceleration"),
    ("record-at2-without-header", lambda t, r: ["simulate", SDOF, "--record", _w(t / "h.AT2", "0 0\n0.01 1\n")],
     "h.AT2: line 1"),
    ("record-three-columns-uniform-model", lambda t, r: ["simulate", SDOF, "--record", _w(t / "c3.txt", "".join(
        f"{0.01 * i:.2f} 0.1 0.2 0.3\n" for i in range(200)))], "c3.txt: the record has 3 acceleration columns"),
    ("record-huge", lambda t, r: ["simulate", SDOF, "--record", _huge(t / "huge.txt")], "huge.txt: larger than 256 MiB"),
    # issue 24 item 1: export fmu
    ("export-fmu-not-a-fmu", lambda t, r: ["export", "fmu", SDOF, "-o", t / "m.zip"], "-o"),
    ("export-fmu-topology-missing", lambda t, r: ["export", "fmu", t / "none.toml", "-o", t / "m.fmu"], "none.toml"),
    ("export-fmu-multi-support", lambda t, r: ["export", "fmu", _w(t / "multi.toml", (SDOF.parent.parent / "two_span" /
     "bridge.toml").read_text().replace('excitation = "uniform"', 'excitation = "multi"')), "-o", t / "m.fmu"],
     "multi.toml: key 'model.excitation': model two_span: only uniform excitation"),
    # issue 24 item 5: export opensees refuses a law without an OpenSees equivalent, naming element and law
    ("export-opensees-siddharthan", lambda t, r: ["export", "opensees", REPO / "examples" / "won2008" / "bridge.toml",
                                                  "--variant", "N-L", "-o", t / "m.py"],
     "element 'backfill.A1': law abutment_siddharthan cannot be exported to OpenSees"),
    ("export-opensees-topology-missing", lambda t, r: ["export", "opensees", t / "none.toml", "-o", t / "m.py"],
     "none.toml"),
    # issue 21 (fragility): unbounded counts ran into MemoryError (exit 3); a tiny law-set group was fitted
    ("fragility-analyses-above-max", lambda t, r: ["fragility", CLASS, "-o", t / "fa", "--analyses", "1000000000000"],
     "--analyses: at most 1,000,000"),
    ("fragility-mc-above-max", lambda t, r: ["fragility", _w(t / "c.toml", CLASS.read_text().replace(
        "mc = 20000", "mc = 100000000000")), "-o", t / "fa"], "key 'statistics.mc (line"),
    ("fragility-duplicate-state", lambda t, r: ["fragility", _w(t / "c.toml", CLASS.read_text().replace(
        'names = ["slight", "moderate"', 'names = ["slight", "slight"')), "-o", t / "fa"], "key 'damage_states.names (line"),
    ("fragility-lawset-group-too-small", lambda t, r: ["fragility", _w(t / "c.toml", CLASS.read_text().replace(
        'movable = "elast_exp"\nweight = 1.0', 'movable = "elast_exp"\nweight = 0.08')), "-o", t / "fa", "--analyses", "20"],
     "key 'lawsets.elastomeric.weight (line"),
    ("fragility-class-count-below-min", lambda t, r: ["fragility", _w(t / "c.toml", CLASS.read_text().replace(
        "count = 2000", "count = 5")), "-o", t / "fa"], "c.toml: key 'analysis.count': at least 10 analyses"),
]
CLASS = REPO / "examples" / "class_msss" / "class.toml"


def _d(path: Path) -> Path:
    path.mkdir()
    return path


def _w(p: Path, text: str) -> Path:
    p.write_text(text)
    return p


def _huge(p: Path) -> Path:
    """A sparse file one byte above the record limit (refused from its size, nothing read)."""
    with open(p, "wb") as f:
        f.truncate(256 * 2**20 + 1)
    return p


@pytest.mark.parametrize("row", FILE_ROWS, ids=[r[0] for r in FILE_ROWS])
def test_bad_files_and_commands_are_one_line_exit_2(row, tmp_path, record, capsys):
    _, build, fragment = row
    rc, err = _run(build(tmp_path, record), capsys)
    _one_line_error(rc, err, fragment)


def test_the_table_is_large_enough():
    assert len(TOPO_ROWS) + len(RUNS) + len(FILE_ROWS) >= 60


def test_a_valid_run_of_the_same_files_passes(tmp_path, record, capsys):
    """The rows fail for their edit, not for the base files."""
    rc, err = _run(["simulate", TWO_SPAN, "--record", record, "--json"], capsys)
    assert rc == 0, err
    topo = tmp_path / "ok.toml"
    topo.write_text(two(lambda d: None))
    rc, err = _run(["simulate", topo, "--record", record], capsys)
    assert rc == 0, err


STUDY = (REPO / "examples" / "two_span" / "study.toml").read_text().replace(
    'topology = "bridge.toml"', f'topology = "{(REPO / "examples" / "two_span" / "bridge.toml").as_posix()}"')
STUDY_ROWS = [  # (id, edit of the study text, fragment) -- found by the red team (exit 3 or silently accepted)
    ("seed-negative", lambda s: re.sub(r"(?m)^seed = .*$", "seed = -3", s), "records.seed"),
    ("probability-above-one", lambda s: s.replace("[statistics]", "[statistics]\nprobability = 1.5"),
     "statistics.probability"),
    ("level-huge", lambda s: re.sub(r"(?m)^levels = .*$", "levels = [1e308]", s), "study.levels"),
    ("count-huge", lambda s: re.sub(r"(?m)^count = .*$", "count = 100000000", s), "records.count"),
    ("unknown-output", lambda s: re.sub(r"(?m)^outputs = \[", 'outputs = ["nope", ', s), "nope"),
    # issue 21 item 14: the rules of `bridgegen motions` (simqke.check_options) for study files too
    ("simqke-duration-huge", lambda s: re.sub(r"(?m)^duration = .*$", "duration = 1e6", s), "records.duration"),
    ("simqke-dt-coarse", lambda s: re.sub(r"(?m)^dt = 0.01$", "dt = 0.5", s), "records.dt"),
    # issue 21 follow-up: a level of no earthquake; records.count above the 10000 of `motions --count`
    ("level-tiny", lambda s: re.sub(r"(?m)^levels = .*$", "levels = [1e-9]", s), "study.levels"),
    ("count-above-motions", lambda s: re.sub(r"(?m)^count = .*$", "count = 10001", s), "records.count"),
]


@pytest.mark.parametrize("row", STUDY_ROWS, ids=[r[0] for r in STUDY_ROWS])
def test_bad_study_files_are_one_line_exit_2(row, tmp_path, capsys):
    _, edit, fragment = row
    text = edit(STUDY)
    assert text != STUDY
    f = tmp_path / "s.toml"
    f.write_text(text)
    rc, err = _run(["study", f, "-o", tmp_path / "out", "-q"], capsys)
    _one_line_error(rc, err, fragment)


def test_a_store_never_resumes_another_study(tmp_path, capsys):
    a = tmp_path / "a.toml"
    a.write_text(re.sub(r"(?m)^count = .*$", "count = 1", STUDY))
    rc, err = _run(["study", a, "-o", tmp_path / "out", "-q", "--workers", "1"], capsys)
    assert rc == 0, err
    b = tmp_path / "b.toml"
    b.write_text(re.sub(r'(?m)^name = "two_span"$', 'name = "another"', a.read_text()))
    rc, err = _run(["study", b, "-o", tmp_path / "out", "-q", "--resume"], capsys)
    _one_line_error(rc, err, "holds the store of study 'two_span', not 'another'")


def test_a_refused_sensitivity_leaves_no_folder_behind(tmp_path, capsys):
    """Found by the red team: a value refused by the domain checks after the settings were written
    left settings/ and runs/ behind. A refused command removes the folder it created."""
    out = tmp_path / "se"
    rc, err = _run(["sensitivity", str(REPO / "examples" / "two_span" / "study.toml"), "--vary", "mu=-1,0.1",
                    "-o", out, "-q"], capsys)
    _one_line_error(rc, err, "key '--vary mu=-1': mu (friction coefficient)")    # not "--set mu" (red team H)
    assert not out.exists()


def test_a_calibration_failing_after_analyses_keeps_its_store(tmp_path, capsys, monkeypatch):
    """Found this session: a calibration whose analysis failed at its best point deleted the folder
    it had created, store and failed/ included (4 minutes of analyses, and the folder the message
    points at). Refused before anything ran, the folder goes; failing after analyses, it stays."""
    from generator.ensemble import calibrate
    from generator.common.errors import StudyError
    out = tmp_path / "cal"

    def fails_after_work(a):
        res = Path(a.output) / "runs" / "store" / "results"
        res.mkdir(parents=True)
        (res / "abc.json").write_text("{}\n")
        raise StudyError("an analysis failed (see runs/store/failed)")
    monkeypatch.setattr(calibrate, "run_cli", fails_after_work)
    rc, err = _run(["calibrate", str(REPO / "examples" / "two_span" / "study.toml"), "--fit", "mu=0.01:0.1",
                    "-o", out, "-q"], capsys)
    _one_line_error(rc, err, "an analysis failed (see runs/store/failed) (the analyses computed so far are kept in")
    assert (out / "runs" / "store" / "results" / "abc.json").exists()


@pytest.mark.parametrize("override, line_key", [('{ value = 38000.0, unit = "t" }', "variants.soft.parameters.K_pier.unit"),
                                                ("38000.0", "parameters.K_pier.unit")])
def test_a_unit_fault_names_the_line_that_states_the_unit(tmp_path, override, line_key, capsys):
    """A variant that gives a parameter a unit of the wrong dimension is named by its own line (red
    team J: the base table's line was named); a variant that overrides the value only, under a base
    unit of the wrong dimension, names the base's line."""
    text = TWO_TEXT + f"\n[variants.soft.parameters]\nK_pier = {override}\n"
    if override == "38000.0":
        text = text.replace('K_pier       = { value = 38000.0, unit = "kN/m"', 'K_pier       = { value = 38000.0, unit = "t"')
    f = tmp_path / "bad.toml"
    f.write_text(text)
    said = "K_pier = { value = 38000.0, unit" if override != "38000.0" else 'K_pier       = { value = 38000.0, unit = "t"'
    want = text[: text.index(said)].count("\n") + 1            # the line that says "t"
    rc, err = _run(["inspect", str(f), "--variant", "soft"], capsys)
    assert rc == 2 and "Traceback" not in err
    assert f"key '{line_key} (line {want})'" in err and "its unit 't' is not a unit of 'kN/m'" in err, err
