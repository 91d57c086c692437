"""Backends as objects (a new one plugs in through the registry and runs through the pipeline)
and the one ABI table (header prototypes, ctypes bindings, struct mirrors checked at load)."""
import ctypes as C
import re

import numpy as np
import pytest

from conftest import NETS, REPO


def _record():
    t = np.arange(0.0, 3.0 + 1e-12, 0.01)
    return 2.0 * np.sin(2 * np.pi * 1.3 * t) * np.exp(-0.3 * t)


def test_a_registered_backend_runs_through_the_pipeline(tmp_path, monkeypatch):
    """The worked example of generator/emit/backends.py (docs/architecture.md): a backend that
    adds a file to the C backend's is registered, the pipeline renders its files, builds its
    library under its own suffix and opens it; the same sources give bit-identical peaks."""
    from generator.build import model, pipeline
    from generator.emit import backends
    monkeypatch.setattr(backends, "BACKENDS", dict(backends.BACKENDS))   # registered for this test only

    class Annotated(backends.CBackend):
        """The C backend with a file of notes beside the sources (compiled the same)."""
        name = "c-notes"
        library_suffix = "_notes"

        def render(self, model_ir):
            out = super().render(model_ir)
            return backends.Emitted({**out.files, "NOTES.txt": f"{model_ir.name}: C99\n"}, out.sources)

    backends.register(Annotated())
    _, ir = pipeline.lower(pipeline.load(NETS / "sdof.toml"))
    files, sources = pipeline.emit(ir, "c-notes")
    c_files, c_sources = pipeline.emit(ir, "c")
    assert files == {**c_files, "NOTES.txt": "sdof: C99\n"} and sources == c_sources
    toy = model.load_model(NETS / "sdof.toml", backend="c-notes", cached=False)
    ref = model.load_model(NETS / "sdof.toml", backend="c", cached=False)
    assert toy.backend == "c-notes" and toy.path.name == "libsdof_notes.so" and toy.path != ref.path
    acc = _record()
    a, b = toy.simulate(acc, 0.01), ref.simulate(acc, 0.01)
    assert a.peak("disp")["absmax"] > 1e-3                       # it moved (measured 0.024 m)
    assert np.array_equal(a.peak_max, b.peak_max) and np.array_equal(a.peak_min, b.peak_min)


def test_an_unknown_backend_is_refused_naming_the_known_ones():
    from generator.build import model
    from generator.common.errors import TopologyError
    with pytest.raises(TopologyError, match=r"unknown backend 'fortran' \(c or casadi\)"):
        model.load_model(NETS / "sdof.toml", backend="fortran")


def test_the_header_prototypes_are_the_abi_table():
    """Every prototype of a generated header is a row of runtime/abi.py (and only those), and
    the rows of the integrator's functions are bg_integrator.h's own declarations."""
    from generator.runtime import abi
    header = (REPO / "generated" / "sdof" / "sdof.h").read_text()
    declared = [ln for ln in header.splitlines() if re.match(r"^(int|void|const char \*)\s*sdof_\w+\(", ln)]
    assert declared == abi.prototypes("sdof")
    bind = (REPO / "generated" / "sdof" / "sdof_bind.c").read_text()
    assert abi.prototypes("sdof", abi.BIND_FUNCTIONS)[0] in bind
    rt = " ".join((REPO / "generator" / "runtime" / "bg_integrator.h").read_text().split())
    for f in abi.RUNTIME_FUNCTIONS:
        assert " ".join(f.prototype(f.name).split()) in rt, f.name


def test_the_struct_mirrors_are_checked_against_the_compiled_layout():
    """bg_abi.c reports sizeof, offsetof and field sizes as compiled; the mirrors match them.
    A header that drifts from the mirrors (a field appended, a long narrowed to an int, two
    fields of one type swapped: bg_abi.c takes the offsets by name) builds, but its library is
    refused at load naming the struct and the field."""
    from generator.build import model, pipeline
    from generator.common.errors import BuildError
    from generator.runtime import abi
    cm = model.load_model(NETS / "sdof.toml")
    assert abi.check_layout(cm.lib, cm.path) is True               # checked, and it agrees
    _, ir = pipeline.lower(pipeline.load(NETS / "sdof.toml"))
    files, sources = pipeline.emit(ir, "c")
    header = files["bg_integrator.h"]
    drifts = [("    int energy_err;", "    int energy_err;\n    double spare;", r"sizeof\(bg_options\) is \d+ in C"),
              ("long out_cap;", "int out_cap;", r"bg_result\.out_cap is 4 bytes in C, 8 in"),   # padding hides offsets
              ("double t0, t1;", "double t1, t0;", r"bg_options\.t0 at offset 16 in C, 8 in")]   # two swapped
    for old, new, why in drifts:
        assert old in header
        res = pipeline.build(ir, {**files, "bg_integrator.h": header.replace(old, new, 1)}, sources)
        lib = C.CDLL(str(res.path))
        with pytest.raises(BuildError, match="the C structs differ from the binding's mirrors.*" + why):
            abi.check_layout(lib, res.path)
        with pytest.raises(BuildError, match=why):
            model.open_library(ir, res)


def test_the_event_counts_buffer_has_the_headers_long():
    """ev_count is `long *` in bg_result: the NumPy buffer is C long wide, not np.int_ (which is
    not long on every platform), and the counts read back are the events of the run."""
    from generator.build import model
    from generator.runtime import abi
    cm = model.load_model(NETS / "two_masses_gap.toml")
    res = cm.simulate(_record() * 5.0, 0.01)
    assert sum(res.events.values()) == len(res.event_log) > 0      # counts by kind = the logged events


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_check_params_of_the_abi_refuses_what_simulate_set_refuses(backend):
    """<m>_check_params (red team: a C program such as the CVODE driver ran mu = -0.04 and
    e_imp = 1.5 to the end, exit 0, where --set refuses them): for every user parameter of the
    reference bridge set to -1, 0, 0.5, 1.5 and 2x its default, the C function refuses exactly
    the vectors the Python check refuses, and names the same quantity."""
    from generator.build.model import load_model
    from generator.common.errors import TopologyError
    cm = load_model(REPO / "examples" / "won2008" / "bridge.toml", "L-C1", backend=backend)
    f = getattr(cm.lib, f"{cm.ir.prefix}_check_params")
    dflt = cm.defaults()
    names = list(dflt)
    buf = C.create_string_buffer(400)
    n_refused = n_cases = 0
    for k, name in enumerate(names):
        for v in (-1.0, 0.0, 0.5, 1.5, 2.0 * dflt[name], float("nan")):
            p = np.array([dflt[n] for n in names], dtype=float)
            p[k] = v
            try:
                cm.check_params(p)
                py = None
            except TopologyError as e:
                py = e.problem
            rc = f(p.ctypes.data_as(C.POINTER(C.c_double)), buf, len(buf))
            n_cases += 1
            assert rc == (py is not None), (name, v, py, buf.value)
            if rc:
                n_refused += 1
                what = buf.value.decode().split(" = ")[0]
                assert what in py or name in buf.value.decode(), (name, v, py, buf.value)
    # the defaults pass; a good share of the cases are refusals (measured: 79 of 168 on L-C1)
    p = np.array([dflt[n] for n in names], dtype=float)
    assert f(p.ctypes.data_as(C.POINTER(C.c_double)), buf, len(buf)) == 0
    assert 0.2 * n_cases < n_refused < n_cases


FUNCS = """[model]
name = "funcs_checks"
title = "checks with pi, exp(1), sqrt, log, max, abs and a parameter named E"
level = "network"

[parameters]
E   = { value = 3.0e7, unit = "kPa" }
d   = { value = 0.5, unit = "m" }
L   = { value = 5.0, unit = "m" }
rho = { value = 2.5, unit = "t/m^3" }
z0  = { value = 0.02, unit = "-" }
T0  = { value = 1.0, unit = "s" }
a   = { value = 1.0, unit = "-" }
e0  = { value = 0.24, unit = "-" }
S   = { value = 1.0e6, unit = "kN/m" }
gap = { value = 0.02, unit = "m" }

[laws.col]
type = "kelvin"
k = "max(3*E*pi*d**4/64/L**3, 1000)"
zeta = "max(z0, 0.01*log(T0))"

[laws.col2]
type = "kelvin"
k = "1000*exp(1)*sqrt(abs(a))"
zeta = "exp(1)*z0/(pi*sqrt(a))"

[laws.impact]
type = "pounding"
k = "S"
e = "e0*exp(1)"
gap = "gap"

[[masses]]
name = "u1"
mass = "rho*pi*d**2/4*L*100"

[[masses]]
name = "u2"
mass = "100*sqrt(a)"

[[elements]]
name = "c1"
law = "col"
deformation = "u1"

[[elements]]
name = "c2"
law = "col2"
deformation = "u2"

[[elements]]
name = "joint"
law = "impact"
deformation = "u1 - u2"
"""


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_checks_with_max_abs_and_exp1_beside_a_parameter_named_e(tmp_path, backend):
    """Review: the check texts were sympy's ('Max(...)', 'Abs(...)', 'E' for exp(1)), which the C
    check's reader refused, so a model with max or abs no longer built, and a parameter named E took
    exp(1)'s place (the FMU refused its own defaults: 'E*e0 is 4800000.0'). The texts are the
    language's now: the model builds in both backends, its defaults pass in Python and C, and each
    out-of-domain value is refused by both (e0 = 0.5: e = 1.36 > 1; a = -1: the mass; z0 = -1)."""
    from generator.build.model import load_model
    from generator.common.errors import TopologyError
    topo = tmp_path / "funcs.toml"
    topo.write_text(FUNCS)
    cm = load_model(topo, backend=backend, cached=False)
    assert any("exp(1)" in c["expr"] for c in cm.ir.meta["param_checks"])
    assert not any(w in c["expr"] for c in cm.ir.meta["param_checks"] for w in ("Max(", "Abs("))
    f = getattr(cm.lib, f"{cm.ir.prefix}_check_params")
    dflt = cm.defaults()
    names = list(dflt)
    buf = C.create_string_buffer(400)
    for change in ({}, {"e0": 0.5}, {"a": -1.0}, {"z0": -1.0}, {"e0": 0.3}, {"E": 1.0}):
        p = np.array([change.get(n, dflt[n]) for n in names], dtype=float)
        try:
            cm.check_params(p)
            py = None
        except TopologyError as e:
            py = e.problem
        rc = f(p.ctypes.data_as(C.POINTER(C.c_double)), buf, len(buf))
        assert rc == (py is not None), (change, py, buf.value)
        assert (py is None) == (change in ({}, {"e0": 0.3}, {"E": 1.0})), (change, py)
    r = cm.simulate(_record(), 0.01)
    assert r.energy()["balance_error"] < 3e-5      # measured 2.4e-6 in both backends (6 events)
