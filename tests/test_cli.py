"""CLI contracts: simulate --json keys, output files, multi-support input, generate phases."""
import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO, WON, cli, write


def run(args):
    return subprocess.run([sys.executable, "-m", "generator", *args], capture_output=True, text=True, cwd=REPO)


def test_simulate_json_contract_and_files(tmp_path, record):
    from generator.motions.records import write_at2
    rec = record(0.3, 21)
    write_at2(tmp_path / "r.AT2", rec)
    out = tmp_path / "o"
    r = run(["simulate", str(WON), "--record", str(tmp_path / "r.AT2"), "--variant", "N-L", "--pga", "0.5",
             "--method", "dopri5", "--rtol", "1e-6", "--set", "mu=0.04", "-o", str(out), "--json"])
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert set(d) >= {"peaks", "events", "energy", "stats"}
    for n in ("unit.A1", "unit.P1", "unit.P2", "unit.A2", "joint.A1-P1", "joint.P1-P2", "joint.P2-A2"):
        assert set(d["peaks"][n]) >= {"max", "min", "absmax", "t_absmax"}
        assert d["peaks"][n]["absmax"] == max(abs(d["peaks"][n]["max"]), abs(d["peaks"][n]["min"]))
    assert set(d["energy"]) == {"input", "kinetic", "strain", "dissipated", "initial", "balance_error"}
    assert d["energy"]["initial"] == 0.0          # from rest
    assert d["energy"]["balance_error"] < 1e-5          # measured 7.0e-7 (rtol 1e-6)
    assert set(d["stats"]) >= {"steps", "rejected", "rhs_calls", "wall_s"}
    assert d["events"]["joint.A1-P1.contact"] == d["events"]["joint.A1-P1.separation"] > 0   # measured 20
    assert all(isinstance(v, int) and v > 0 for v in d["events"].values())
    assert d["record"]["pga"] == pytest.approx(0.5 * 9.81, rel=1e-9)
    # the same run from Python gives the same peaks
    from generator.build.model import load_model
    from generator.motions.records import read_record
    from generator.runtime import Options
    rr = read_record(tmp_path / "r.AT2").scaled_to_pga(0.5)
    res = load_model(WON, "N-L").simulate(rr.acc, rr.dt, Options(rtol=1e-6), params={"mu": 0.04})
    for n, pk in d["peaks"].items():     # measured identical (JSON keeps every digit)
        assert res.peak(n)["absmax"] == pytest.approx(pk["absmax"], rel=1e-12), n
    assert res.events == d["events"]
    # --set mu=0.04 reached the model: the default mu = 0.05 moves unit.A1 by 4.9 %
    res0 = load_model(WON, "N-L").simulate(rr.acc, rr.dt, Options(rtol=1e-6))
    assert abs(res0.peak("unit.A1")["absmax"] / d["peaks"]["unit.A1"]["absmax"] - 1) > 0.01
    js = json.loads((out / "result.json").read_text())
    assert js["peaks"] == d["peaks"]
    csv = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    assert len(csv) == rr.n and csv["t_s"][-1] == pytest.approx(rr.duration)        # header "t [s]"
    assert np.max(np.abs(csv["unitA1_m"])) <= d["peaks"]["unit.A1"]["absmax"] * (1 + 1e-12)   # "unit.A1 [m]"
    npz = np.load(out / "result.npz")
    assert npz["y"].shape[0] == rr.n


def test_simulate_rejects_bad_input_with_one_line(tmp_path):
    p = write(tmp_path, "r.txt", "0 0\n0.01 1\n")
    for args, key in ((["--set", "nope=1"], "unknown parameter 'nope'"), (["--set", "mu"], "NAME=VALUE"),
                      (["--variant", "X"], "unknown variant")):
        r = run(["simulate", str(WON), "--record", str(p), *args])
        assert r.returncode == 2 and key in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = run(["simulate", str(WON), "--record", str(tmp_path / "missing.txt")])
    assert r.returncode == 2 and "missing.txt" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_generate_reports_phases_and_writes_a_model_folder(tmp_path):
    r = run(["generate", str(REPO / "examples/two_span/bridge.toml"), "-o", str(tmp_path / "m"), "--backend", "both"])
    assert r.returncode == 0, r.stderr
    for ph in ("derive", "ir+cse", "render", "compile"):
        assert ph in r.stdout
    assert (tmp_path / "m" / "two_span.c").exists() and (tmp_path / "m" / "casadi" / "two_span_cg.c").exists()
    meta = json.loads((tmp_path / "m" / "two_span.json").read_text())
    assert len(meta["model_hash"]) == 64 and meta["dims"]["nx"] == len(meta["states"])
    r = run(["generate", "--check", str(WON)])
    assert r.returncode == 2
    # -q: nothing on stdout (red team: 'wrote ...' and the phases stayed)
    r = run(["generate", str(REPO / "examples/two_span/bridge.toml"), "-o", str(tmp_path / "q"), "--no-compile", "-q"])
    assert r.returncode == 0 and r.stdout == "" and (tmp_path / "q" / "two_span.c").exists(), r.stdout


def _multi(variant="L-C1"):
    from generator.describe import topology
    data, _ = topology.read_toml(WON)
    data["model"]["excitation"] = "multi"
    return topology.load_dict(data, variant=variant)


def test_multi_support_unit_relative_formulation():
    from generator.derive import mechanics
    from generator.describe.network import psym
    import sympy as sp
    sm = mechanics.derive(_multi())
    assert sm.supports == ["A1", "P1", "P2", "A2"]
    el = {e.name: e for e in sm.elements}
    # elements joining two units carry the support-displacement difference (paper Eq. 1)
    assert sp.simplify(el["joint_A1_P1"].ground - (sp.Symbol("u_g_A1", real=True) - sp.Symbol("u_g_P1", real=True))) == 0
    assert sp.simplify(el["bearing_S1_P1"].ground - (sp.Symbol("u_g_A1", real=True) - sp.Symbol("u_g_P1", real=True))) == 0
    assert el["pier_P1"].ground == 0 and el["footing_sway_P1"].ground == 0 and el["bearing_S2_P1"].ground == 0
    # each mass is loaded by its own unit's ground acceleration
    i = sm.coords.index("u_S2")
    assert sm.load["P1"][i] == psym("m_span") and sm.load["A1"][i] == 0


def test_multi_support_with_equal_motions_equals_uniform_and_differs_otherwise(record, won):
    from generator.build.model import compile_network
    from generator.runtime import Options
    cm = compile_network(_multi())
    rec = record(0.4, 22)
    acc4 = np.repeat(rec.acc[:, None], 4, axis=1)
    rm = cm.simulate(acc4, rec.dt, Options(rtol=1e-9))
    ru = won("L-C1").simulate(rec.acc, rec.dt, Options(rtol=1e-9))
    for n in ("unit.A1", "unit.P1", "joint.A1-P1", "joint.P2-A2"):     # measured <= 3.9e-14
        assert rm.peak(n)["absmax"] == pytest.approx(ru.peak(n)["absmax"], rel=5e-13), n
    assert rm.events == ru.events
    assert rm.energy()["balance_error"] < 4e-6          # measured 4.1e-7 (rtol 1e-9)
    # a 0.2 s delay of the motion from A1 to A2 (travelling wave) changes the joint responses
    lag = [0, 7, 13, 20]
    accw = np.stack([np.concatenate([np.zeros(k), rec.acc[: len(rec.acc) - k]]) for k in lag], axis=1)
    rw = cm.simulate(np.ascontiguousarray(accw), rec.dt, Options(rtol=1e-9))
    assert abs(rw.peak("joint.A1-P1")["absmax"] / ru.peak("joint.A1-P1")["absmax"] - 1) > 0.05   # measured 0.29
    assert rw.energy()["balance_error"] < 3e-6          # measured 3.1e-7


def test_simulate_notes_a_set_that_no_expression_reads(tmp_path, record):
    """--set of a parameter the chosen variant never reads (Ki_caltrans outside L-C2) runs and
    says so on stderr; the numbers equal the run without it."""
    from generator.motions.records import write_text
    rec = record(0.3, 21)
    write_text(tmp_path / "r.txt", rec)
    base = run(["simulate", str(WON), "--record", str(tmp_path / "r.txt"), "--variant", "L-C1", "--json"])
    r = run(["simulate", str(WON), "--record", str(tmp_path / "r.txt"), "--variant", "L-C1", "--json",
             "--set", "Ki_caltrans=2e4", "--set", "mu=0.05"])
    assert r.returncode == 0 and base.returncode == 0, r.stderr
    assert "note: Ki_caltrans not used by model won2008_L_C1" in r.stderr and "mu" not in r.stderr.split("note:")[1]
    assert json.loads(r.stdout)["peaks"] == json.loads(base.stdout)["peaks"]


def test_every_argument_of_every_command_has_help_text():
    """issue 21 item 22: topology, --variant, --backend (and, the red team found, a dozen more)
    had no help text."""
    import argparse
    from generator import cli
    missing = []
    for cmd in ["inspect", "generate", "simulate", "motions", "spectrum", "study", "reproduce", "fragility",
                "sensitivity", "calibrate", "export"]:
        ap = cli.parser([cmd])
        sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
        parsers = [(cmd, sub.choices[cmd])]
        for a in sub.choices[cmd]._actions:
            if isinstance(a, argparse._SubParsersAction):
                parsers += [(f"{cmd} {k}", v) for k, v in a.choices.items()]
        for name, p in parsers:
            missing += [f"{name}: {'/'.join(a.option_strings) or a.dest}" for a in p._actions
                        if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)) and not a.help]
    assert missing == []


def test_generate_into_a_folder_of_another_model_says_what_it_left(tmp_path):
    """Red team Q: generate sdof -o DIR over two_masses_gap's output left two_masses_gap.* beside
    sdof's files with no word. They are left (they may be the user's), and a note on stderr names
    them; a second generate of the same model into its own folder says nothing."""
    nets = REPO / "examples" / "networks"
    out = tmp_path / "g"
    for topo in ("two_masses_gap.toml", "sdof.toml"):
        r = cli("generate", str(nets / topo), "-o", str(out), "--no-compile", "-q")
        assert r.returncode == 0, r.stderr
    assert "note: " in r.stderr and "two_masses_gap.c" in r.stderr and "did not write" in r.stderr, r.stderr
    assert (out / "two_masses_gap.c").is_file() and (out / "sdof.c").is_file()
    own = tmp_path / "own"
    for _ in range(2):
        r = cli("generate", str(nets / "sdof.toml"), "-o", str(own), "--no-compile", "-q")
        assert r.returncode == 0 and r.stderr == "", r.stderr
