"""examples/cvode: the generated C driven by SUNDIALS CVODE agrees with the native integrator.

The driver is built with its Makefile against freshly generated model folders (the reference
bridge N-L, the hyperbolic-backfill network, two small networks, and random 1-6 span layouts
drawn by the differential test's strategy) and run on the closed-form
record of the golden test (8 s, 0.45 g); its peaks, event counts and final energies are compared
with the native DOPRI5 run at rtol 1e-10. Its parameters come from the emitted <model>.json.
Skipped where SUNDIALS (libsundials-dev: /usr/include/cvode/cvode.h), make or a C compiler is absent.
"""
import os
import shutil
import subprocess

import pytest
from hypothesis import HealthCheck, given, settings

from conftest import NETS, REPO, WON
from test_differential import bridges
from test_golden import golden_record

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(
    not os.path.exists("/usr/include/cvode/cvode.h") or CC is None or shutil.which("make") is None,
    reason="needs SUNDIALS CVODE (apt-get install libsundials-dev), make and a C compiler")

CASES = {"won2008_N_L": (WON, "N-L"), "abutment_hfd": (NETS / "abutment_hfd.toml", None),
         "two_masses_gap": (NETS / "two_masses_gap.toml", None), "sdof": (NETS / "sdof.toml", None)}
RTOL = 1e-10
# measured (CVODE BDF at rtol 1e-10 vs DOPRI5 at rtol 1e-10): worst peak 9.3e-7 of the output's
# absolute peak (won2008 N-L: footing sway force), 6.1e-8 (abutment_hfd); worst final dissipated or
# energy term 3.6e-8 (N-L joint A1-P1), 4.9e-8 (hfd strain energy); event counts identical
PEAK_TOL = 1e-5
FINAL_TOL = 5e-7


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """{model: (folder, executable)}: each model generated, the driver built by its Makefile."""
    from generator.cli import generate_files
    root = tmp_path_factory.mktemp("cvode")
    out = {}
    for name, (path, variant) in CASES.items():
        mname, files, _ = generate_files(str(path), variant, "c")
        assert mname == name
        d = root / name
        d.mkdir()
        for k, v in files.items():
            if "/" not in k:
                (d / k).write_text(v)
        exe = root / f"cvode_{name}"
        r = subprocess.run(["make", "-s", "-B", "-C", str(REPO / "examples/cvode"), f"MODEL={name}", f"GEN={d}",
                            f"OUT={exe}", f"CC={CC}", "CFLAGS=-O2 -std=c99 -Wall -Wextra -Werror"],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        out[name] = (d, exe)
    acc, dt = golden_record()
    rec = root / "rec.txt"
    rec.write_text("".join(f"{float(i * dt)!r} {float(a)!r}\n" for i, a in enumerate(acc)))
    return out, rec


def _run_cvode(built, name, *extra):
    out, rec = built
    d, exe = out[name]
    return subprocess.run([str(exe), str(rec), str(d / f"{name}.json"), "--rtol", repr(RTOL), *extra],
                          capture_output=True, text=True, cwd=d)


def _parse(cm, stdout):
    events, roots, peaks = {}, None, {}
    for ln in stdout.splitlines():
        f = ln.split()
        if ln.startswith("# roots"):
            roots = int(f[2])
        elif ln.startswith("# event"):
            nm = cm.event_names[(int(f[2]), int(f[3]))]
            events[nm] = events.get(nm, 0) + int(f[4])
        elif not ln.startswith("#"):
            peaks[f[0]] = tuple(float(v) for v in f[1:4])
    return events, roots, peaks


def _compare(name, params=None, extra=(), built=None):
    from generator.build.model import load_model
    from generator.runtime import Options
    path, variant = CASES[name]
    cm = load_model(path, variant)
    r = _run_cvode(built, name, *extra)
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    events, roots, peaks = _parse(cm, r.stdout)
    acc, dt = golden_record()
    nat = cm.simulate(acc, dt, Options(method="dopri5", rtol=RTOL, atol=1e-12), params=params)
    assert events == nat.events
    assert roots == sum(nat.events.values()) == nat.stats["events"]
    assert set(peaks) == set(cm.output_names)
    for n in cm.output_names:
        pk = nat.peak(n)
        scale = max(abs(pk["max"]), abs(pk["min"]))
        assert peaks[n][0] == pytest.approx(pk["max"], rel=PEAK_TOL, abs=PEAK_TOL * scale), n
        assert peaks[n][1] == pytest.approx(pk["min"], rel=PEAK_TOL, abs=PEAK_TOL * scale), n
        if n.endswith(".dissipated") or n.startswith("energy."):
            assert peaks[n][2] == pytest.approx(nat.final(n), rel=FINAL_TOL, abs=FINAL_TOL * scale), n
    return cm, nat, events, peaks


def test_reference_bridge_matches_the_native_integrator(built):
    cm, nat, events, peaks = _compare("won2008_N_L", built=built)
    assert sum(events.values()) == 461                 # every nonlinearity fires (the golden N-L run)
    # the friction bearings never exceed mu N (the old driver's parabola across a reversal gave 1.25 mu N)
    # (measured: CVODE 147.15000042 kN, the native 147.15000000 kN, mu N = 0.05 x 2943 kN = 147.15 kN)
    for b in ("bearing.S1.P1", "bearing.S2.P2", "bearing.S3.A2"):
        assert max(abs(v) for v in peaks[f"{b}.force"][:2]) == pytest.approx(147.15, rel=3e-8), b
    assert peaks["pier.P1.dissipated"][2] > 100.0 and peaks["backfill.A1.dissipated"][2] > 100.0


def test_hyperbolic_backfill_with_a_zero_start_guard_matches(built):
    """The HFD backfill's guard is exactly 0 when the gap closes: CVODE never reports it, the
    driver fires it at once; without that the backfill dissipates nothing (0 vs 286 kN m)."""
    cm, nat, events, peaks = _compare("abutment_hfd", built=built)
    assert nat.final("backfill.A2.dissipated") > 100.0            # measured 285.6 kN m
    assert events.get("backfill.A2.contact", 0) > 0 and sum(events.values()) == 12


def test_small_networks_match(built):
    _compare("two_masses_gap", built=built)
    _compare("sdof", built=built)


def test_parameters_come_from_the_metadata_and_overrides_reach_the_model(built):
    cm, nat, _, peaks = _compare("abutment_hfd", params={"K50": 1.3e5, "gap": 0.02}, extra=("K50=1.3e5", "gap=0.02"),
                                 built=built)
    # the overrides changed the run: the default run's deck peak is 8.6 % larger (measured), 12 vs 22 events
    from generator.build.model import load_model
    from generator.runtime import Options
    acc, dt = golden_record()
    base = load_model(NETS / "abutment_hfd.toml").simulate(acc, dt, Options(rtol=RTOL, atol=1e-12))
    assert abs(base.peak("unit.deck")["absmax"] / nat.peak("unit.deck")["absmax"] - 1) > 0.01
    assert sum(base.events.values()) == 12 and sum(nat.events.values()) == 22


def test_bad_input_is_one_line_with_exit_code_2(built, tmp_path):
    out, rec = built
    d, exe = out["abutment_hfd"]
    other = out["sdof"][0] / "sdof.json"
    cases = [([str(rec), str(other)], "model_hash"), ([str(rec), str(d / "abutment_hfd.json"), "nope=1"], "unknown user parameter"),
             ([str(rec), str(d / "abutment_hfd.json"), "K50=abc"], "not a finite number"),
             # red team: values outside the topology's domains ran to the end, exit 0 (<m>_check_params now)
             ([str(rec), str(d / "abutment_hfd.json"), "zeta=-0.05"], "= 2*zeta*sqrt(k_pier*m_deck) is -692.82"),
             ([str(rec), str(d / "abutment_hfd.json"), "K50=20000"], "K50 - F_ult/y_max"),
             ([str(tmp_path / "missing.txt"), str(d / "abutment_hfd.json")], "missing.txt"),
             ([str(rec), str(tmp_path / "none.json")], "none.json")]
    multi = tmp_path / "multi.json"     # the right model hash, another excitation
    multi.write_text((d / "abutment_hfd.json").read_text().replace('"excitation": "uniform"', '"excitation": "multi"'))
    assert multi.read_text() != (d / "abutment_hfd.json").read_text()
    cases.append(([str(rec), str(multi)], "excitation"))
    bad = tmp_path / "bad.json"
    bad.write_text('{"model_hash": "x", "params": [ {"name": "m_deck", ')
    cases.append(([str(rec), str(bad)], "bad.json"))
    for args, key in cases:
        r = subprocess.run([str(exe), *args], capture_output=True, text=True)
        assert r.returncode == 2 and key in r.stderr and len(r.stderr.strip().splitlines()) == 1, (args, r.stderr)
        assert r.stdout == ""


# --- random layouts (the differential test's strategy) ------------------------------------------
def _cvode_on_layout(d, root):
    """Generate the C of a random layout, build the CVODE driver on it, run both integrators on
    the golden record: (native result, CVODE events, CVODE peaks, compiled model)."""
    from generator.build import pipeline
    from generator.describe import topology
    from generator.build.model import compile_network
    from generator.runtime import Options
    net = topology.load_dict(d, "random.toml")
    _, model_ir = pipeline.lower(net)
    files, _ = pipeline.emit(model_ir, "c")
    name = model_ir.prefix
    folder = root / name
    folder.mkdir(parents=True, exist_ok=True)
    for k, v in files.items():
        (folder / k).write_text(v)
    exe = root / f"cvode_{name}"
    r = subprocess.run(["make", "-s", "-B", "-C", str(REPO / "examples/cvode"), f"MODEL={name}", f"GEN={folder}",
                        f"OUT={exe}", f"CC={CC}", "CFLAGS=-O2 -std=c99 -Wall -Wextra -Werror"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    acc, dt = golden_record()
    rec = root / "rec.txt"
    if not rec.exists():
        rec.write_text("".join(f"{float(i * dt)!r} {float(a)!r}\n" for i, a in enumerate(acc)))
    run = subprocess.run([str(exe), str(rec), str(folder / f"{name}.json"), "--rtol", repr(CVODE_RANDOM_RTOL)],
                         capture_output=True, text=True, cwd=folder)
    assert run.returncode == 0 and run.stderr == "", run.stderr
    cm = compile_network(net)
    events, roots, peaks = _parse(cm, run.stdout)
    nat = cm.simulate(acc, dt, Options(method="dopri5", rtol=RTOL, atol=1e-12))
    return nat, events, roots, peaks, cm


# measured on 34 random 1-6 span layouts (30-677 events each, event counts always identical):
# typical worst peak difference 1e-7..1e-6 of the output's peak; the worst 6.5e-5 (a unit
# displacement of a 6-span layout with 'approach' pounding, 618 events) and 1.7e-5 (a friction
# bearing's slip, which accumulates); CVODE BDF and DOPRI5 both at rtol 1e-10
RANDOM_TOL = 7e-4
# CVODE at 1e-11 on random layouts: at 1e-10 its root finding logged a zero-length
# unload/envelope/unload excursion of a hyperbolic backfill at a turning point
# (rnd4_hyperbolic_keep, 5 events for the native 4; the native count is 4 at every rtol
# 1e-8..1e-12, CVODE's is 4 from 1e-11 on)
CVODE_RANDOM_RTOL = 1e-11


def _check_layout(d, root):
    nat, events, roots, peaks, cm = _cvode_on_layout(d, root)
    assert events == nat.events and roots == sum(nat.events.values())
    assert set(peaks) == set(cm.output_names)
    for o in cm.ir.outputs:
        tol = RANDOM_TOL
        pk = nat.peak(o.name)
        scale = max(abs(pk["max"]), abs(pk["min"]))
        assert peaks[o.name][0] == pytest.approx(pk["max"], rel=tol, abs=tol * scale), o.name
        assert peaks[o.name][1] == pytest.approx(pk["min"], rel=tol, abs=tol * scale), o.name


@settings(max_examples=2, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture])
@given(d=bridges(max_spans=3))
def test_cvode_agrees_on_random_layouts(d, tmp_path):
    _check_layout(d, tmp_path)


@pytest.mark.slow
@settings(max_examples=12, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture])
@given(d=bridges(max_spans=6))
def test_cvode_agrees_on_many_random_layouts(d, tmp_path):
    _check_layout(d, tmp_path)
