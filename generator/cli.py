"""The ``bridgegen`` command.

Subcommands: inspect, generate, simulate, motions, spectrum, records, study, reproduce, fragility,
sensitivity, calibrate. Every user
error is caught once here and printed as one line (exit code 2), with no traceback.
"""
from __future__ import annotations

import argparse
import difflib
import importlib
import os
import re
import shutil
import sys
import warnings
import time
from pathlib import Path

from .common import defaults, resources
from .common.constants import G, MAX_PGA, MAX_RECORD_COUNT
from .common.errors import BridgegenError, Interrupted, TopologyError, printable
from .describe.expr import ExprError, name_problem, parse_float
from .common.io import json_text, write_atomic
from .common.lazy import available, lazy
from .common.version import __version__
from .build import meta
from .emit import backends
from .ensemble import fragility_cli, store
from .motions import records_cli

# the stages a command needs, imported when it runs (``bridgegen --help`` imports none of them)
topology = lazy(".describe.topology", __package__)
mechanics = lazy(".derive.mechanics", __package__)
ir = lazy(".derive.ir", __package__)
equations_mod = lazy(".derive.equations", __package__)
pipeline = lazy(".build.pipeline", __package__)
build = lazy(".build.compile", __package__)
build_model = lazy(".build.model", __package__)
c_code = lazy(".emit.c_code", __package__)
runtime = lazy(".runtime", __package__)
records = lazy(".motions.records", __package__)
simqke = lazy(".motions.simqke", __package__)
spectra = lazy(".motions.spectra", __package__)
motions_cli = lazy(".motions.cli", __package__)
wave = lazy(".motions.wave", __package__)
study = lazy(".ensemble.study", __package__)
plan_figures = lazy(".ensemble.plan_figures", __package__)
won2008 = lazy(".reproductions.won2008", __package__)

REPO = Path(__file__).resolve().parent.parent
GENERATED = REPO / "generated"
# the reference layouts whose emitted code is committed under generated/
REFERENCE_LAYOUTS = [
    ("examples/won2008/bridge.toml", "N-L"),
    ("examples/won2008/bridge.toml", "L-C1"),
    ("examples/won2008/bridge.toml", "L-C2"),
    ("examples/networks/sdof.toml", None),
    ("examples/networks/two_masses_gap.toml", None),
    ("examples/networks/block_stickslip.toml", None),
]


def _sets(items: list[str] | None) -> dict[str, float]:
    """``--set NAME=VALUE`` pairs: NAME a parameter name, VALUE a finite decimal number (never evaluated)."""
    out = {}
    for it in items or []:
        if "=" not in it:
            raise TopologyError(f"'{it}' is not NAME=VALUE", None, "--set")
        k, v = (s.strip() for s in it.split("=", 1))
        why = name_problem(k)
        if why:
            raise TopologyError(why, None, f"--set {k}")
        if k in out:
            raise TopologyError(f"'{k}' is set twice", None, f"--set {k}")
        try:
            out[k] = parse_float(v)
        except ExprError as exc:
            raise TopologyError(str(exc), None, f"--set {k}") from None
    return out


def _number(kind: str):
    """An argparse type: a finite decimal number, ``kind`` 'any', 'positive' or 'nonneg'."""
    def conv(text: str) -> float:
        try:
            v = parse_float(text)
        except ExprError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        if kind == "positive" and not v > 0:
            raise argparse.ArgumentTypeError(f"must be positive, got {text}")
        if kind == "nonneg" and v < 0:
            raise argparse.ArgumentTypeError(f"must not be negative, got {text}")
        return v
    conv.__name__ = f"{kind} number"
    return conv


def _below_one(what: str):
    """An argparse type: a number in (0, 1), e.g. a damping ratio or a relative tolerance."""
    def conv(text: str) -> float:
        v = _number("positive")(text)
        if not v < 1:
            raise argparse.ArgumentTypeError(f"{what} must be below 1, got {text}")
        return v
    conv.__name__ = what
    return conv


def _pga(text: str) -> float:
    """An argparse type: a target PGA in g, in (0, constants.MAX_PGA]."""
    v = _number("positive")(text)
    if v > MAX_PGA:
        raise argparse.ArgumentTypeError(f"{text} g is above any earthquake (at most {MAX_PGA:g} g): the PGA is in g "
                                         f"(a value in m/s^2 is {v / G:.3g} g, in gal {v / (100 * G):.3g} g)")
    return v


# s: the periods of a response spectrum. Below 1 ms the oscillator is a rigid body (Sa = PGA)
# and its exact step needs ever finer substeps (1e-7 s took 70 s); far beyond the record the
# response is the ground displacement and the recursion loses it to round-off (1e7 s gave
# Sd = 4.8e5 m): engineering spectra span 0.01-10 s
PERIOD_RANGE = (1e-3, 100.0)


def _period(text: str) -> float:
    v = _number("positive")(text)
    if not PERIOD_RANGE[0] <= v <= PERIOD_RANGE[1]:
        raise argparse.ArgumentTypeError(f"a spectrum period must be within {PERIOD_RANGE[0]:g}-{PERIOD_RANGE[1]:g} s, "
                                         f"got {text}")
    return v


_fraction = _below_one("a relative tolerance")
_ratio = _below_one("a damping ratio")


def _target_damping(text: str) -> float:
    """The damping ratio of a target design spectrum: (0, 0.5] (design spectra are not defined
    beyond; at 0.99 SIMQKE divided by zero and printed NumPy warnings before its refusal)."""
    v = _ratio(text)
    if v > 0.5:
        raise argparse.ArgumentTypeError(f"a target spectrum's damping ratio must be at most 0.5, got {text}")
    return v


MAX_WORKERS = 4096      # worker processes any command may start


def _count(minimum: int, maximum: int | None = None):
    def conv(text: str) -> int:
        if not re.fullmatch(r"\s*[+-]?[0-9]+\s*", text):      # ASCII digits only (int() reads '٣')
            raise argparse.ArgumentTypeError(f"'{text}' is not a whole number")
        v = int(text)
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {v}")
        if maximum is not None and v > maximum:
            raise argparse.ArgumentTypeError(f"must be at most {maximum}, got {v}")
        return v
    conv.__name__ = "whole number"
    return conv


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2, no usage dump)."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {printable(message)} (see {self.prog.split()[0]} --help)\n")


# ---------------------------------------------------------------------------------------

def cmd_inspect(a) -> int:
    sets = _sets(a.set)
    net = topology.load(a.topology, a.variant)
    names = [p.name for p in net.params]
    for k in sets:
        if k not in names:
            raise TopologyError(f"unknown parameter '{k}'; parameters: {', '.join(names)}", a.topology, f"--set {k}")
    if sets and a.format != "json":
        raise TopologyError("--set applies to the numbers of --format json only", a.topology, "--set")
    if sets:        # the run-time checks of simulate --set: a geometry read at load, a law parameter's domain
        defaults_ = net.param_values()
        build_model.check_run_values(str(a.topology), {**defaults_, **sets}, defaults_, dict(net.frozen),
                                     ir.param_checks(net), "--set")
    sm = mechanics.derive(net)
    # the model's tables as generate and simulate build them (0.4-0.5 s on the reference layouts): a file
    # they refuse (an output named like a coordinate or 'energy.input': one C identifier) is refused here too
    note = meta.period_note(ir.build(sm).meta.get("period_span_s"), net.name)
    if a.format != "json":
        # the printed equations name their symbols, as bridgegen.equations does: a parameter named like
        # a force placeholder (R_<element>) or a mode (d_<element>) would read as one symbol, so it is
        # refused here as equations() refuses it (red team: inspect printed them ambiguous, exit 0)
        equations_mod.check_names(sm)
    if note and a.format != "json":
        print(f"bridgegen inspect: note: {note}", file=sys.stderr)
    if a.format == "json":
        sys.stdout.write(mechanics.inspect_json(sm, sets))
    elif a.format == "latex":
        sys.stdout.write(mechanics.inspect_latex(sm, standalone=a.standalone))
    else:
        sys.stdout.write(mechanics.inspect_text(sm))
    return 0


def generate_files(topology_path: str, variant: str | None, backend: str) -> tuple[str, dict[str, str], dict]:
    """(model name, {relative path: text}, phase timings) of one layout, through the pipeline."""
    tm: dict = {}
    t0 = time.perf_counter()
    net = pipeline.load(topology_path, variant)
    tm["load_s"] = time.perf_counter() - t0
    _, model = pipeline.lower(net, True, tm)
    files: dict[str, str] = {}
    if backend in ("c", "both"):
        files.update(pipeline.emit(model, "c", tm)[0])
    if backend in ("casadi", "both"):
        cf, _ = pipeline.emit(model, "casadi", tm)
        files.update({f"casadi/{k}": v for k, v in cf.items()})
    return model.name, files, tm


def _reference_files() -> dict[str, str]:
    out = {}
    for path, variant in REFERENCE_LAYOUTS:
        name, files, _ = generate_files(str(REPO / path), variant, "both")
        out.update({f"{name}/{k}": v for k, v in files.items()})
    return out


def check_generated() -> tuple[bool, str, int]:
    """Compare generated/ with what the generator produces now: (in sync, unified diff, file count)."""
    want = _reference_files()
    have = {}
    if GENERATED.exists():
        for p in sorted(GENERATED.rglob("*")):
            if p.is_file() and p.name != "README.md":
                have[str(p.relative_to(GENERATED))] = p.read_text()
    diff = []
    for rel in sorted(set(want) | set(have)):
        a, b = have.get(rel, ""), want.get(rel, "")
        if a != b:
            diff.extend(difflib.unified_diff(a.splitlines(True), b.splitlines(True), f"generated/{rel} (committed)",
                                             f"generated/{rel} (generator now)", n=2))
            if rel not in want:
                diff.append(f"generated/{rel}: not produced by the generator any more\n")
    return not diff, "".join(diff), len(want)


def cmd_generate(a) -> int:
    if a.check or a.update:
        if a.topology:
            raise TopologyError("--check and --update take no topology argument", None, "generate")
        if resources.checkout() is None:
            raise TopologyError("--check and --update work in a source checkout (generated/ is not installed "
                                "with the package)", None, "generate")
        if a.check:
            ok, diff, nfiles = check_generated()
            if ok:
                print(f"generated/ is in sync ({nfiles} files)")
                return 0
            sys.stdout.write(diff)
            print("generated/ is out of date: run 'bridgegen generate --update'")
            return 1
        files = _reference_files()
        for p in sorted(GENERATED.glob("*")):
            if p.is_dir() and not any(k.startswith(p.name + "/") for k in files):
                shutil.rmtree(p)
        c_code.write_folder(files, GENERATED)
        if not a.quiet:
            print(f"wrote {len(files)} files under generated/")
        return 0
    if not a.topology:
        raise TopologyError("missing TOPOLOGY (or use --check / --update)", None, "generate")
    name, files, tm = generate_files(a.topology, a.variant, a.backend)
    out = Path(a.output or name)
    c_code.write_folder(files, out)
    # files of an earlier generate into this folder (another model, the other backend) are left as
    # they are, but said (red team Q: two_masses_gap.* and an old casadi/ stayed beside sdof's files)
    # the folder's own files and its casadi/ (where generate writes), not a walk of whatever tree -o names
    # (a careless -o ~ would read the whole home folder)
    near = [f for f in out.iterdir() if f.is_file()] + \
        ([f for f in (out / "casadi").rglob("*") if f.is_file()] if (out / "casadi").is_dir() else [])
    others = sorted(str(f.relative_to(out)) for f in near if f.relative_to(out).as_posix() not in files)
    if others:
        print(f"bridgegen generate: note: {out}/ also holds {len(others)} file(s) this run did not write ("
              f"{', '.join(printable(o) for o in others[:4])}{', ...' if len(others) > 4 else ''}): an earlier "
              "generate's; remove them or use another -o", file=sys.stderr)
    if not a.no_compile and a.backend in ("c", "both"):
        t0 = time.perf_counter()
        P = name
        res = build.build_library(P, {k: v for k, v in files.items() if "/" not in k},
                                  [f"{P}.c", f"{P}_bind.c", "bg_integrator.c"])
        tm["compile"] = time.perf_counter() - t0
        tm["cache"] = "hit" if res.hit else "miss"
    if a.quiet:            # the report below is generate's output (its phases: a contract); -q silences it
        return 0
    print(f"wrote {len(files)} files to {out}/")
    shown = {"load_s": "load", "derive_s": "derive", "ir_s": "ir+cse", "render_s": "render"}
    print("phases: " + ", ".join(f"{shown.get(k, k)} {v:.3f} s" if isinstance(v, float) else f"{k} {v}"
                                 for k, v in tm.items()))
    return 0


def _plan_record(a, rec, cm):
    """A plan model's pair of components (docs/plan.md): --record X --record-y Y, a file with the
    header '# t x y', or one component alone, which excites x only (and says so). Returns the record
    and the components a uniform plan model was given (["x"]: y is 0; None for other models), which
    result.json names."""
    plan = cm.ir.meta.get("plane") == "plan"
    if plan and records.is_plan_multi(cm.ir.supports):     # docs/plan.md section 12: one file, its columns named
        if a.record_y is not None:
            raise TopologyError(f"model {cm.name} has multi-support excitation in plan: give one record whose header "
                                f"names each support's x and y columns ('# t {' '.join(cm.ir.supports)}')",
                                a.topology, "--record-y")
        return rec, None
    if a.record_y is not None:
        if not plan:
            raise TopologyError(f"model {cm.name} is not a plan model ([model] plane = \"plan\"): it takes one "
                                "ground motion", a.topology, "--record-y")
        ry = records.read_record(a.record_y, allow_implausible=a.allow_implausible_record)
        pair = records.pair_xy(rec, ry)
        _weak_component_note(a, pair)
        return pair, ["x", "y"]
    if plan and (rec.acc.ndim == 1 or rec.acc.shape[1] == 1):
        if rec.component == "y":
            raise TopologyError(f"{a.record}: its header names its one column 'y', but a record given alone excites "
                                "x: give it as --record-y with the x component as --record", None, "--record")
        why = records.support_column_alone(rec, cm.name)
        if why:
            raise TopologyError(f"{a.record}: {why}", None, "--record")
        if not a.quiet:
            print(f"bridgegen simulate: note: {a.record} is one component: it excites x only (give --record-y "
                  "for the y component, or one file '# t x y')", file=sys.stderr)
        return records.x_only(rec), ["x"]     # result.json says so too (red team: only stderr did)
    if not plan and (rec.acc.ndim == 1 or rec.acc.shape[1] == 1) and rec.component == "y" and not a.quiet:
        print(f"bridgegen simulate: note: {a.record}: its header names its column 'y' (transverse), but model "
              f"{cm.name} is a longitudinal chain: it runs as the motion along the bridge", file=sys.stderr)
    if plan and rec.acc.ndim == 2 and rec.acc.shape[1] == 2:
        _weak_component_note(a, rec)
    return rec, (["x", "y"] if plan else None)


#: a pair whose weaker component's peak is below this fraction of the stronger's is said: the two
#: horizontal components of one event rarely differ by a factor 5, and one component in g beside
#: the other in m/s^2 differs by about 10 (red team M: such a pair ran silently)
WEAK_COMPONENT_RATIO = 0.2


def _weak_component_note(a, pair) -> None:
    px, py = (float(abs(pair.acc[:, j]).max()) for j in (0, 1))
    lo, hi = sorted((px, py))
    if lo > 0.0 and lo < WEAK_COMPONENT_RATIO * hi and not a.quiet:      # a zero component is deliberate
        weak = "y" if py < px else "x"
        print(f"bridgegen simulate: note: the {weak} component's peak is {lo / hi:.3g} of the other's "
              f"(x {px:.4g}, y {py:.4g} m/s^2): is one of them in g or cm/s^2? bridgegen reads both in m/s^2",
              file=sys.stderr)


def _plan_plots(a, cm) -> list | None:
    """The spans of a plan model when --plot-plan / --plot-rotation ask for its figures (None
    when neither does), checked before the run: a .png name, a plan model, matplotlib."""
    asked = [(f, v) for f, v in (("--plot-plan", a.plot_plan), ("--plot-rotation", a.plot_rotation)) if v]
    if a.plot_scale is not None and not a.plot_plan:     # an option that would change nothing: refused
        raise TopologyError("--plot-scale magnifies the displacements of --plot-plan, which is not given", None,
                            "--plot-scale")
    if not asked:
        return None
    if a.plot_plan and a.plot_rotation and Path(a.plot_plan).resolve() == Path(a.plot_rotation).resolve():
        raise TopologyError(f"--plot-plan and --plot-rotation name the same file '{a.plot_plan}' (the second "
                            "figure would replace the first)", None, "--plot-rotation")
    if a.plot_scale is not None and not a.plot_scale <= 1e6:
        raise TopologyError(f"--plot-scale {a.plot_scale:g} magnifies the displacements beyond any drawing (at most "
                            "1e6)", None, "--plot-scale")
    for flag, v in asked:
        if Path(v).parent.exists() and not Path(v).parent.is_dir():
            raise TopologyError(f"'{v}': '{Path(v).parent}' is not a folder", None, flag)
        if Path(v).suffix.lower() != ".png":
            raise TopologyError(f"'{v}' is not a .png file name (refusing to overwrite it with a figure)", None, flag)
        if cm.ir.meta.get("plane") != "plan":
            raise TopologyError(f"model {cm.name} is not a plan model ([model] plane = \"plan\"): it has no deck in "
                                "plan to draw", a.topology, flag)
    if not available("matplotlib"):
        raise TopologyError("matplotlib is not installed (pip install 'bridgegen[plots]')", None, asked[0][0])
    return plan_figures.plan_spans(cm)


def _draw_plan_plots(a, cm, res, spans) -> None:
    if a.plot_plan:
        plan_figures.plot_plan_view(plan_figures.plan_view_data(res, spans, a.plot_scale), Path(a.plot_plan), cm.name)
    if a.plot_rotation:
        plan_figures.plot_rotation(plan_figures.rotation_data(res, spans), Path(a.plot_rotation), cm.name)


def cmd_simulate(a) -> int:
    sets = _sets(a.set)          # checked before anything is read or built
    rec = records.read_record(a.record, allow_implausible=a.allow_implausible_record)
    cm = build_model.load_model(a.topology, a.variant, a.backend)
    rec, components = _plan_record(a, rec, cm)     # the pair of a plan model, as given
    if a.pga is not None:
        # one factor for every column: the stronger component (the largest peak |a| over the
        # columns) to the PGA, as for a '# t x y' file (red team: a pair given as two files was
        # scaled by x's peak, 0.48 g where 0.30 g was asked)
        rec = rec.scaled_to_pga(a.pga)
    rec = rec.for_model(cm.ir.multi, list(cm.ir.supports))     # columns by the header's support names
    # an option of the other method would change nothing: refused, not ignored
    if a.method == "dopri5" and a.dt is not None:
        raise TopologyError("--dt is the RK4 step; dopri5 chooses its own steps (set --rtol, or --method rk4)",
                            None, "--dt")
    if a.method == "rk4":
        given = [o for o, v in (("--rtol", a.rtol), ("--atol", a.atol)) if v is not None]
        if given:
            raise TopologyError(f"{given[0]} is a dopri5 tolerance; rk4 takes a fixed step (set --dt, or --method "
                                "dopri5)", None, given[0])
    a.dt = defaults.RK4_DT if a.dt is None else a.dt
    a.rtol = defaults.RTOL if a.rtol is None else a.rtol
    opts = runtime.Options(method=a.method, dt=a.dt, rtol=a.rtol, atol=a.atol, out_dt=a.out_dt or rec.dt,
                   max_steps=a.max_steps, max_wall=a.max_wall, max_output_bytes=int(a.max_output_gib * 2**30))
    named = [n for n, e in zip(cm.output_names, cm.ir.outputs) if e.kind == "named"]

    def output_list(text: str, option: str) -> list[str]:
        names = [s.strip() for s in text.split(",") if s.strip()]
        unknown = [s for s in names if s not in cm.output_names]
        if unknown or not names:
            raise TopologyError(f"unknown output '{unknown[0] if unknown else text}'; outputs: "
                                f"{', '.join(cm.output_names)}", a.topology, option)
        return names
    if a.sample:
        sample = output_list(a.sample, "--sample")
    else:
        sample = named + [n for n in cm.output_names if n.startswith("energy.")]
    kw = {}
    if a.outputs is not None:
        outs = output_list(a.outputs, "--outputs")
        kw["outputs"] = outs
        if not a.sample:         # the histories of what was asked for (the named ones among them held none
            sample = list(outs)  # of a plan deck's u_S1, th_S1: timeseries.csv had only its t column)
    if a.energy:
        kw["energy"] = True
    spans = _plan_plots(a, cm)
    if spans is not None:            # the figures' histories are sampled besides the asked ones
        sample = list(dict.fromkeys(sample + plan_figures.needed_outputs(spans)))
    if a.output:
        out = Path(a.output)
        if out.exists() and not out.is_dir():
            raise TopologyError("exists and is not a folder", str(out), "-o")
    if sets:
        cm.params(sets, key="--set")     # refused as the --set it is (simulate's own check says params[...])
    note = meta.period_note(cm.ir.meta.get("period_span_s"), cm.name) if not sets else None
    if note and not a.quiet:       # red team: masses in kg ran (T1 40 s for 1.27), k = 1e300 too, without a word
        print(f"bridgegen simulate: note: {note}", file=sys.stderr)
    idle = [k for k in (sets or {}) if k in cm.ir.meta.get("unused_params", [])]
    if idle and not a.quiet:
        print(f"bridgegen simulate: note: {', '.join(idle)} not used by model {cm.name} (a run-time value changes "
              "nothing)", file=sys.stderr)
    # a multi-support plan record goes as the Record its header named (an array would be refused);
    # the API's warnings (a drift between supports) are notes on one line each
    named_rec = records.is_plan_multi(cm.ir.supports)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = cm.simulate(rec if named_rec else rec.acc, None if named_rec else rec.dt, opts, params=sets,
                          sample=sample, t0=rec.t0, allow_implausible=a.allow_implausible_record, **kw)
    for w in caught:
        if not a.quiet:
            print(f"bridgegen simulate: note: {w.message}", file=sys.stderr)
    summary = res.summary()
    summary["model"] = cm.name
    summary["record"] = {"file": str(a.record), "dt": rec.dt, "duration": rec.duration, "pga": rec.pga,
                         "pga_g": rec.pga / G}
    if getattr(a, "record_y", None) is not None:      # a plan model's pair: both files are the provenance
        summary["record"]["file_y"] = str(a.record_y)
    if components:          # a uniform plan model: ["x"] (y was 0) or ["x", "y"]
        summary["record"]["components"] = components
    if a.verbose:
        print("phases: " + ", ".join(f"{k[:-2] if k.endswith('_s') else k} {v:.3f} s"
                                     for k, v in cm.timings.items() if isinstance(v, float)), file=sys.stderr)
    if spans is not None:
        _draw_plan_plots(a, cm, res, spans)
    if a.output:
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(out / "result.json", json_text(summary, indent=2))
        res.to_csv(out / "timeseries.csv", {e.name: e.unit for e in cm.ir.outputs})
        res.to_npz(out / "result.npz")
    if a.json:
        print(json_text(summary, indent=2), end="")
        return 0
    print(f"{cm.name}: {a.method}, {res.stats['steps']} steps ({res.stats['rejected']} rejected), "
          f"{res.stats['rhs_calls']} rhs calls, {res.stats['events']} events, {res.stats['wall_s'] * 1e3:.1f} ms")
    print(f"{'output':<24}{'max':>12}{'min':>12}{'|max|':>12}{'t(|max|) s':>12}")
    for n in (named if a.outputs is None else kw["outputs"]):
        pk = res.peak(n)
        print(f"{n:<24}{pk['max']:12.5g}{pk['min']:12.5g}{pk['absmax']:12.5g}{pk['t_absmax']:12.4f}")
    e = res.energy()
    if e:
        print("energy (kN m): " + ", ".join(f"{k} {v:.6g}" for k, v in e.items()))
    ev = res.events
    if ev:
        print("events: " + ", ".join(f"{k} {v}" for k, v in sorted(ev.items())))
    if a.output:
        print(f"wrote {a.output}/result.json, timeseries.csv, result.npz")
    return 0


def cmd_motions(a) -> int:
    if a.ratio_y is not None:
        if a.components != 2:
            raise TopologyError("a ratio of the y component's intensity needs pairs (--components 2)", None,
                                "--ratio-y")
        why = simqke.check_ratio(a.ratio_y)
        if why:
            raise TopologyError(why, None, "--ratio-y")
    why = simqke.check_options(a.duration, a.dt)
    if why:
        raise TopologyError(why, None, "--dt" if why.startswith("dt ") else "--duration/--dt")
    try:
        spectra.target(a.spectrum, a.pga, a.soil, a.damping)
    except ValueError as exc:
        raise TopologyError(str(exc), None, "--soil") from None
    _wave_options(a)         # before anything is generated or written
    return motions_cli.run_motions(a)


def _wave_options(a) -> None:
    """``motions --wave-speed C`` (m/s) with ``--topology FILE [--variant V]`` or ``--positions``:
    sets ``a.wave_positions`` {unit: m}; every misuse is one line naming the option."""
    speed, topo, pos = getattr(a, "wave_speed", None), getattr(a, "topology", None), getattr(a, "positions", None)
    a.wave_positions = None
    if speed is None:
        for given, key in ((topo, "--topology"), (pos, "--positions"), (getattr(a, "variant", None), "--variant")):
            if given is not None:
                raise TopologyError("gives the supports' positions for wave passage: needs --wave-speed", None, key)
        return
    if a.components != 2:
        raise TopologyError("wave passage delays a record pair at every support of a plan model: needs "
                            "--components 2", None, "--wave-speed")
    if (topo is None) == (pos is None):
        raise TopologyError("the supports' positions come from --topology FILE (its span lengths) or --positions "
                            "A1=0,P1=30,...: give one of them", None, "--wave-speed")
    if getattr(a, "variant", None) is not None and topo is None:
        raise TopologyError("a variant of a topology: needs --topology", None, "--variant")
    if pos is not None:
        a.wave_positions, a.wave_positions_from = wave.parse_positions(pos), "--positions"
    else:
        a.wave_positions, a.wave_positions_from = wave.topology_positions(topo, a.variant), str(topo)
    why = wave.length_problem(a.wave_positions, speed, a.duration, a.dt)
    if why:
        raise TopologyError(why, None, "--wave-speed")


def _wave_speed(text: str) -> float:
    """An argparse type: an apparent wave speed, m/s, positive (inf: no delay)."""
    if text.strip().lower() in ("inf", "+inf", "infinity"):
        return float("inf")
    try:
        v = parse_float(text)          # a plain ASCII decimal (no '1_000', no hexadecimal)
    except ExprError:
        v = float("nan")
    if not v > 0:
        raise argparse.ArgumentTypeError(f"an apparent wave speed is a positive number of m/s (inf: no delay), "
                                         f"got {text}")
    return v


def cmd_spectrum(a) -> int:
    if not a.tmin < a.tmax:
        raise TopologyError(f"--tmin {a.tmin:g} s must be below --tmax {a.tmax:g} s", None, "--tmin")
    if a.plot and Path(a.plot).suffix.lower() != ".png":
        raise TopologyError(f"'{a.plot}' is not a .png file name (refusing to overwrite it with a figure)", None,
                            "--plot")
    return motions_cli.run_spectrum(a)


def cmd_study(a) -> int:
    return study.run_study_cli(a)


def cmd_reproduce(a) -> int:
    return won2008.run_reproduce_cli(a)


DASK_HELP = ("a Dask scheduler: its address (tcp://host:port), its scheduler file (the JSON of dask scheduler "
             "--scheduler-file), a Dask configuration file (YAML with scheduler-address; only how to connect is "
             "taken from it), or 'local'")

# commands whose output folder, when they created it, is removed again if they fail with a
# BridgegenError (studies, reproduce and fragility keep their resumable stores instead)
NOTHING_HALF_WRITTEN = {"simulate", "generate", "motions", "sensitivity", "calibrate"}

# subcommands whose modules are heavier to import: their full parsers are built only when the
# command line asks for them (or for help), so that a cached simulate stays light
TOPOLOGY_HELP = "the bridge's topology TOML file (a path, or /dev/stdin)"
VARIANT_HELP = "a variant defined in the topology's [variants] (default: [model] default_variant, else the first variant in the file; the base model only when there are no variants)"

HEAVY = {"sensitivity": ("ensemble.sensitivity", "effect of parameters, law options, law replacements and record seeds on a "
                         "study's tables"),
         "calibrate": ("ensemble.calibrate", "fit bounded unknowns to published tables, validate on the cells not fitted"),
         "export": ("emit.exporters", "write the model for another tool: an FMU (FMI 2/3) or an OpenSeesPy script")}


def _motions_parser(sub) -> None:
    """The ``motions`` subcommand's arguments."""
    p = sub.add_parser("motions", help="generate spectrum-compatible artificial records (SIMQKE type)")
    p.add_argument("--spectrum", default="moct2005", choices=["moct2005", "ec8-1", "ec8-2", "asce7"],
                   help="the target design spectrum (Korean MOCT 2005, Eurocode 8 type 1 or 2, ASCE 7)")
    p.add_argument("--soil", default="I", help="site class of the spectrum (MOCT 2005: I-IV; EC8: A-E; ASCE 7 takes none)")
    p.add_argument("--pga", type=_pga, required=True, help="peak ground acceleration (g)")
    p.add_argument("--count", type=_count(1, MAX_RECORD_COUNT), default=10,
                   help=f"number of records (at most {MAX_RECORD_COUNT})")
    p.add_argument("--seed", type=_count(0), default=1, help="random seed")
    p.add_argument("--duration", type=_number("positive"), default=20.0, help="record duration (s)")
    p.add_argument("--dt", type=_number("positive"), default=0.01, help="record time step (s)")
    p.add_argument("--damping", type=_target_damping, default=0.05,
                   help="damping ratio of the target spectrum (0-0.5)")
    p.add_argument("--envelope", default="compound", choices=["compound", "trapezoidal", "exponential"],
                   help="the intensity envelope of the stationary motion (default: compound, Jennings' shape)")
    p.add_argument("--iterations", type=_count(1), default=30, help="SIMQKE correction iterations")
    p.add_argument("--components", type=int, choices=[1, 2], default=1,
                   help="1: one component per record; 2: pairs '# t x y' for a plan model (the y component from an "
                        "independent seed, simqke.y_seed)")
    p.add_argument("--ratio-y", type=float, default=None, metavar="R",
                   help="with --components 2: the y component's intensity (spectrum and PGA) / the x component's, "
                        "in (0, 1] (default 1)")
    p.add_argument("--wave-speed", type=_wave_speed, default=None, metavar="C",
                   help="with --components 2: multi-support records '# t A1.x A1.y ...' for a plan model, the same "
                        "pair at every support delayed by its position along the bridge / C (apparent wave speed, "
                        "m/s; inf: no delay). Wave passage only: no loss of coherency, no site effects")
    p.add_argument("--topology", default=None, metavar="FILE",
                   help="with --wave-speed: the plan topology whose span lengths place the supports")
    p.add_argument("--variant", default=None, help="with --topology: " + VARIANT_HELP)
    p.add_argument("--positions", default=None, metavar="U=m,...",
                   help="with --wave-speed: the supports' positions along the bridge (m), e.g. A1=0,P1=35,A2=70")
    p.add_argument("--no-plot", action="store_true", help="do not draw spectra.png (needs matplotlib)")
    p.add_argument("-o", "--output", required=True, help="folder for the records and summary.json")
    p.set_defaults(fn=cmd_motions)


def parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    ap = _Parser(prog="bridgegen", description="Symbolic-to-code model generator for the seismic "
                                 "analysis of multi-span bridges (units: kN, m, s, t).")
    ap.add_argument("--version", action="version", version=f"bridgegen {__version__}")
    sub = ap.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    common.add_argument("-v", "--verbose", action="store_true", help="phase timings and more detail on stderr")
    _add = sub.add_parser

    def add_parser(name, **kw):
        return _add(name, parents=[common], **kw)
    sub.add_parser = add_parser

    p = sub.add_parser("inspect", help="print coordinates, matrices, equations of motion and periods")
    p.add_argument("topology", help=TOPOLOGY_HELP)
    p.add_argument("--variant", help=VARIANT_HELP)
    p.add_argument("--format", choices=["text", "latex", "json"], default="text",
                   help="text (readable), latex (the equations and matrices), json (numbers for other tools)")
    p.add_argument("--standalone", action="store_true", help="with --format latex: a compilable document")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="parameter values for --format json")
    p.set_defaults(fn=cmd_inspect)

    p = sub.add_parser("generate", help="emit C (and CasADi) code of a layout; --check/--update generated/")
    p.add_argument("topology", nargs="?", help=TOPOLOGY_HELP + " (not with --check / --update)")
    p.add_argument("--variant", help=VARIANT_HELP)
    p.add_argument("-o", "--output", help="folder to write (default: the model's name)")
    p.add_argument("--backend", choices=["c", "casadi", "both"], default="c",
                   help="c: dependency-free C (default); casadi: CasADi-generated C; both")
    p.add_argument("--check", action="store_true", help="verify that generated/ is in sync (exit 1 with a diff)")
    p.add_argument("--update", action="store_true", help="rewrite generated/")
    p.add_argument("--no-compile", action="store_true", help="write the files only; do not build the library")
    p.set_defaults(fn=cmd_generate)

    p = sub.add_parser("simulate", help="integrate a layout under a ground-motion record")
    p.add_argument("topology", help=TOPOLOGY_HELP)
    p.add_argument("--record", required=True, help="text (t s, then a m/s^2: one column, a pair '# t x y', or one "
                                                   "per support named by its header) or PEER .AT2 (g)")
    p.add_argument("--record-y", help="plan models: the y component (same interval and length as --record)")
    p.add_argument("--variant", help=VARIANT_HELP)
    p.add_argument("--pga", type=_pga, help="scale the record to this PGA (g)")
    p.add_argument("--allow-implausible-record", action="store_true",
                   help="read a record whose peak is above 5 g or whose interval is outside 1e-4-0.1 s (refused "
                        "by default as a unit mistake)")
    p.add_argument("--method", choices=["rk4", "dopri5"], default=defaults.METHOD,
                   help=f"rk4: fixed step --dt (the reference paper's); dopri5: adaptive with located events "
                        f"(default {defaults.METHOD})")
    p.add_argument("--dt", type=_number("positive"), default=None,
                   help=f"RK4 step (s; default {defaults.RK4_DT:g})")
    p.add_argument("--rtol", type=_fraction, default=None,
                   help=f"DOPRI5 relative tolerance (0-1; default {defaults.RTOL:g})")
    p.add_argument("--atol", type=_number("positive"), default=None,
                   help=f"DOPRI5 absolute tolerance (state units; default {defaults.ATOL_PER_RTOL:g} x rtol, i.e. "
                        f"{defaults.atol_for(defaults.RTOL):g} at rtol {defaults.RTOL:g})")
    p.add_argument("--out-dt", type=_number("nonneg"), default=0.0, help="output sampling interval (s); default: record dt")
    p.add_argument("--backend", choices=backends.names(), default="c",
                   help="the generated code to run: c (default), casadi (the same model through CasADi's C) or "
                        "another registered backend")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="a run-time parameter (never recompiles)")
    p.add_argument("--max-steps", type=_count(0), default=0, metavar="N",
                   help="step budget (accepted + rejected steps; 0: from the duration, see README)")
    p.add_argument("--max-wall", type=_number("nonneg"), default=0.0, metavar="SECONDS",
                   help="wall-clock limit of the integration (0: none)")
    p.add_argument("--max-output-gib", type=_number("positive"), default=2.0, metavar="GIB",
                   help="largest buffer of sampled outputs (GiB); a larger run is refused before it starts")
    p.add_argument("--outputs", metavar="NAME,...", help="track the peaks of these outputs only (faster; the "
                   "energy balance then only with --energy); default: every output")
    p.add_argument("--energy", action="store_true", help="track the energy balance (the default when --outputs "
                   "is not given)")
    p.add_argument("--sample", metavar="NAME,...", help="outputs whose time histories timeseries.csv holds "
                   "(e.g. pier.P1.deformation,pier.P1.force for a hysteresis loop; default: those of --outputs, "
                   "else the named outputs and the energies)")
    p.add_argument("-o", "--output", help="folder for result.json, timeseries.csv, result.npz")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--plot-plan", metavar="PNG", help="plan models: draw the decks in plan with the paths of their "
                   "corners (displacements magnified, see --plot-scale) to this PNG file")
    p.add_argument("--plot-rotation", metavar="PNG", help="plan models: draw the rotation in plan of every span "
                   "against time (mrad) to this PNG file")
    p.add_argument("--plot-scale", type=_number("positive"), default=None, metavar="X",
                   help="magnification of the displacements in --plot-plan (default: 1, 2 or 5 x 10^k drawing the "
                        "largest at 5 %% of the bridge's length)")
    p.set_defaults(fn=cmd_simulate)

    _motions_parser(sub)

    p = sub.add_parser("spectrum", help="response spectrum of a record")
    p.add_argument("record", help="two-column text (t s, a m/s^2) or PEER .AT2 (g)")
    p.add_argument("--damping", type=_ratio, default=0.05, help="damping ratio (0-1)")
    p.add_argument("--column", metavar="NAME", help="the column of a record of several (its header's name, "
                   "e.g. x or y of '# t x y', or its number from 1); required for such a record")
    p.add_argument("--periods", type=_count(2, 10000), default=50, help="number of periods (at most 10000)")
    p.add_argument("--tmin", type=_period, default=0.02,
                   help=f"shortest period (s; {PERIOD_RANGE[0]:g}-{PERIOD_RANGE[1]:g})")
    p.add_argument("--tmax", type=_period, default=5.0,
                   help=f"longest period (s; {PERIOD_RANGE[0]:g}-{PERIOD_RANGE[1]:g})")
    p.add_argument("--plot", metavar="PNG", help="draw the pseudo-acceleration spectrum to this PNG file")
    p.add_argument("--json", action="store_true", help="print periods, PSA (m/s^2), Sd (m) and Sv (m/s) as JSON")
    p.add_argument("--allow-implausible-record", action="store_true",
                   help="read a record whose peak is above 5 g or whose interval is outside 1e-4-0.1 s (refused "
                        "by default as a unit mistake)")
    p.set_defaults(fn=cmd_spectrum)

    p = sub.add_parser("study", help="run a probabilistic study described in a TOML file")
    p.add_argument("study", nargs="?", help="the study TOML file (not with --status)")
    p.add_argument("-o", "--output", help="the study folder: tables/, figures/, summary.json, store/")
    p.add_argument("--workers", type=_count(1), help="worker processes (default: the CPU count)")
    p.add_argument("--dask", metavar="ADDRESS", help=DASK_HELP)
    p.add_argument("--resume", action="store_true", help="continue the study in -o: only missing, failed or "
                   "changed analyses run")
    p.add_argument("--force", action="store_true", help="discard an existing store in -o and start fresh")
    p.add_argument("--status", metavar="DIR", help="print what is done, missing, failed and stale in a study "
                   "folder (exit 1 unless complete; alone: not with STUDY, -o, --resume...)")
    p.set_defaults(fn=cmd_study)

    p = sub.add_parser("reproduce", help="reproduce a reference study end to end (won2008)")
    p.add_argument("case", choices=["won2008"], help="the reference study: won2008 (Won et al. 2008)")
    p.add_argument("-o", "--output", help="the output folder (default: out_<case>)")
    p.add_argument("--quick", action="store_true", help="3 records per PGA level instead of 10")
    p.add_argument("--workers", type=_count(1), help="worker processes (default: the CPU count)")
    p.add_argument("--dask", metavar="ADDRESS", help=DASK_HELP)
    p.add_argument("--resume", action="store_true", help="continue the run in -o: only missing or changed analyses "
                   "run")
    p.add_argument("--force", action="store_true", help="discard an existing store in -o and start fresh")
    p.add_argument("--method", choices=["rk4", "dopri5"], default=defaults.METHOD,
                   help="the integrator of every analysis: rk4 at dt = 2e-5 s as the paper, or dopri5 (default) at "
                        "the study file's rtol")
    p.add_argument("--reading", help="reading of what the paper leaves unstated (examples/won2008/readings.toml; "
                   "default: the best-supported one, docs/reproduction.md; 'literal': the parameter file as written)")
    p.add_argument("--seeds", metavar="S1,S2", help="cross-validation: the same reading on the records of these "
                   "SIMQKE seeds too, reported beside the run in comparison.md (OUT/cross/seed_N; one run each; "
                   "seeds whose records overlap the run's or each other's are refused)")
    p.set_defaults(fn=cmd_reproduce)
    fragility_cli.add_cli(sub)
    records_cli.add_cli(sub)          # issue 27: records select
    first = next((x for x in (sys.argv[1:] if argv is None else argv) if not x.startswith("-")), None)
    for name, (module, help_) in HEAVY.items():
        if first == name:
            importlib.import_module(f".{module}", __package__).add_cli(sub)
        else:
            sub.add_parser(name, help=help_)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Run one command; every failure ends in one line on stderr and an exit code:
    2 bad input (file, key, problem), 130 interrupted, 141 closed pipe, 3 internal error.
    Ctrl-C at any moment (while the parser and its modules load, too) ends in exit 130 with
    one line, and a folder that the interrupted command created for its output is removed."""
    state: dict = {}
    try:
        return _main(argv, state)
    except KeyboardInterrupt:
        _remove_fresh(state.get("fresh_out"))
        print(f"bridgegen {state.get('cmd') or ''}: interrupted".replace("  ", " "), file=sys.stderr)
        return 130


def _remove_fresh(fresh_out) -> None:
    """Remove an output folder that the failed or interrupted command created itself."""
    if fresh_out is not None and fresh_out.is_dir() and not fresh_out.is_symlink():
        shutil.rmtree(fresh_out, ignore_errors=True)


def _main(argv: list[str] | None, state: dict) -> int:
    try:
        args = parser(argv).parse_args(argv)
    except SystemExit as exc:        # --help, --version, or a one-line usage error (exit 2)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    fresh_out = None
    for attr in ("output", "out"):
        v = getattr(args, attr, None)
        if isinstance(v, str) and v and Path(v).resolve() == Path(Path(v).resolve().anchor):
            print(f"bridgegen {args.cmd}: error: -o {v}: refusing to write into the root of the file system",
                  file=sys.stderr)
            return 2
        if isinstance(v, str) and v and not os.path.lexists(v) and args.cmd in NOTHING_HALF_WRITTEN:
            fresh_out = Path(v)
    state.update(cmd=args.cmd, fresh_out=fresh_out)
    try:
        return int(args.fn(args) or 0)
    except Interrupted as exc:
        if not (fresh_out is not None and store.any_results(fresh_out)):
            _remove_fresh(fresh_out)
        print(f"bridgegen {args.cmd}: {exc}", file=sys.stderr)
        return 130
    except BridgegenError as exc:
        kept = ""
        if fresh_out is not None and fresh_out.is_dir() and not fresh_out.is_symlink():
            if not isinstance(exc, TopologyError) and store.any_results(fresh_out):
                # not bad input but a failure after analyses were computed (calibrate, sensitivity):
                # their store is resumable work, and its failures are what the message points at
                kept = f" (the analyses computed so far are kept in {fresh_out}: the same command resumes them)"
            else:
                shutil.rmtree(fresh_out, ignore_errors=True)
        msg = [printable(line) for line in str(exc).splitlines()]
        print(f"bridgegen {args.cmd}: error: {msg[0] if msg else exc.__class__.__name__}{kept}", file=sys.stderr)
        if len(msg) > 1 and getattr(exc, "compiler_output", ""):
            print("\n".join(msg[1:]), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if not (fresh_out is not None and store.any_results(fresh_out)):
            _remove_fresh(fresh_out)       # resumable analyses (sensitivity, calibrate) are kept
        print(f"bridgegen {args.cmd}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (| head): no traceback, no second error while flushing
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except OSError:
            pass
        return 141
    except OSError as exc:      # disk full, permissions, a file where a folder is wanted, ...
        _remove_fresh(fresh_out)         # a refused command leaves nothing in the folder it created
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"bridgegen {args.cmd}: error: {printable(where)}{printable(exc.strerror or exc)}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - the last line of defence: one line, not a traceback
        if os.environ.get("BRIDGEGEN_DEBUG"):
            raise
        print(f"bridgegen {args.cmd}: internal error ({exc.__class__.__name__}: {printable(exc)}); please report it "
              "(BRIDGEGEN_DEBUG=1 shows the traceback)", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
