"""Sensitivity of a study's tables (and, for a reference reproduction, of the paper's
conclusions) to the choices it rests on: ``bridgegen sensitivity STUDY.toml --vary NAME=v1,v2``.

A *factor* is one of

* a model parameter (``K_pier=30000,46000``): a run-time value, the compiled model is reused;
* a law option or binding (``laws.backfill.history=common,separate``): a derived topology
  (:func:`.study.derived_topology`), built once per distinct content, from the build cache;
* a law replacement (``laws.backfill=@backfill_hfd``, the table of another law instance of
  the topology, or ``@none`` for no change);
* a record seed (``records.seed=100,200``) or another ``records.KEY``.

Designs: ``oat`` (one at a time: the baseline and every other value of one factor with the
rest at the baseline; the baseline is the study as written), ``factorial`` (every
combination) and ``lhs`` (Latin hypercube, ``samples`` points; two numeric values are a
range, log-uniform when both are positive; other factors are levels). Every setting runs
the whole study through the fingerprinted store of OUT/runs (shared by all settings: records
and analyses that coincide are computed once, a rerun recomputes nothing).

Reported per factor and table cell (variant, level, output; the mean over records): the
ratio to the baseline, the elasticity d ln cell / d ln factor (numeric factors: the secant
between the baseline and each value, or the least-squares slope of ln cell on ln factor for
a design), the tornado (smallest and largest ratio over the factor's values), and, when a
comparison is attached (``paper="won2008"``), the fraction of the paper's cells within
+-30 % and which qualitative conclusions flip. Files: OUT/sensitivity.{json,md},
OUT/tornado.csv, OUT/elasticities.csv, OUT/figures/tornado.png, OUT/settings/<id>.json.

Units: cells in m (tables in cm), PGA in g.
"""
from __future__ import annotations

import copy
import csv
import io
import itertools
import math
import os
import re
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..common import parallel
from ..common.errors import BridgegenError, StudyError, TopologyError
from ..common.io import clean_temp, write_atomic
from ..common.lazy import lazy
from ..describe.source import Source, sha256_hex
from .stats import pct
from . import engine
from . import study as S

elements = lazy("..describe.elements", __package__)
won2008 = lazy("..reproductions.won2008", __package__)
build_model = lazy("..build.model", __package__)
derive_ir = lazy("..derive.ir", __package__)
build_compile = lazy("..build.compile", __package__)
matplotlib = lazy("matplotlib")
plt = lazy("matplotlib.pyplot")
cli = lazy("..cli", __package__)


MAX_SETTINGS = 500      # a design larger than this is refused (each setting is a whole study)


@dataclass
class Factor:
    name: str
    kind: str            # "param", "edit", "records"
    values: list
    baseline: object = None
    numeric: bool = False

    def label(self, v) -> str:
        return f"{self.name}={v}"


def _value(text: str):
    t = text.strip()
    try:
        return float(t) if any(c in t for c in ".eE") or not t.lstrip("+-").isdigit() else int(t)
    except ValueError:
        return t


def parse_vary(text: str) -> Factor:
    """``NAME=v1,v2,...`` -> Factor (StudyError naming the flag on a bad one)."""
    if "=" not in text:
        raise StudyError(f"--vary {text!r}: expected NAME=v1,v2,...")
    name, vals = text.split("=", 1)
    name = name.strip()
    values = [_value(v) for v in vals.split(",") if v.strip()]
    if not name or not values:
        raise StudyError(f"--vary {text!r}: expected NAME=v1,v2,... with at least one value")
    if len(set(map(str, values))) != len(values):
        raise StudyError(f"--vary {text!r}: a value is repeated")
    if name.startswith("records."):
        kind = "records"
    elif name.startswith(("laws.", "units.")):
        kind = "edit"
    elif "." in name:
        raise StudyError(f"--vary {text!r}: '{name}' is not a parameter, laws.NAME[.KEY], units.UNIT.KEY or "
                         f"records.KEY")
    else:
        kind = "param"
        bad = [v for v in values if not isinstance(v, (int, float)) or not math.isfinite(v)]
        if bad:
            raise StudyError(f"--vary {text!r}: parameter values must be finite numbers ({bad[0]!r})")
    numeric = name != "records.seed" and all(isinstance(v, (int, float)) for v in values)   # a seed has no scale
    return Factor(name, kind, values, numeric=numeric)


def _baseline(spec: S.StudySpec, f: Factor, models: dict | None):
    """The factor's value in the study as written."""
    if f.kind == "records":
        return spec.records.get(f.name.split(".", 1)[1])
    if f.kind == "param":
        if f.name in spec.params:
            return spec.params[f.name]
        for m in (models or {}).values():
            if f.name in m:
                return m[f.name]
        raise StudyError(f"--vary {f.name}: no parameter named '{f.name}' in {spec.topology}")
    data = S.topology_toml(spec)        # the bytes the study read (once)
    parts = f.name.split(".")
    if parts[0] == "laws":
        law = (data.get("laws") or {}).get(parts[1])
        if law is None:
            raise StudyError(f"--vary {f.name}: the topology defines no law '{parts[1]}'")
        if len(parts) == 2:
            return "@" + parts[1]
        lt = elements.LAWS.get(law.get("type"))
        if parts[2] in law:
            return law[parts[2]]
        opts = dict(lt.options) if lt else {}
        if parts[2] in opts:
            return opts[parts[2]][0]
        spec_ = next((p for p in lt.params if p.name == parts[2]), None) if lt else None
        return spec_.default if spec_ else None
    u = next((u for u in data.get("units", []) if u.get("name") == parts[1]), {})
    return u.get(parts[2])


def _edit_value(f: Factor, v, data: dict):
    """A law replacement '@NAME' -> a copy of that law instance's table."""
    if f.kind == "edit" and len(f.name.split(".")) == 2 and f.name.startswith("laws."):
        if not (isinstance(v, str) and v.startswith("@")):
            raise StudyError(f"--vary {f.name}: a law replacement is '@NAME' (a law instance of the topology)")
        name = v[1:]
        if name not in (data.get("laws") or {}):
            raise StudyError(f"--vary {f.name}: '@{name}': the topology defines no law '{name}' "
                             f"({', '.join(data.get('laws') or {})})")
        return copy.deepcopy(data["laws"][name])
    return v


def _records_value(name: str, v):
    """The ``records.KEY`` value of one setting: an angle of incidence varied one at a time is
    the list of that one angle (``records.incidence_deg`` is a list)."""
    return [v] if name == "records.incidence_deg" and not isinstance(v, list) else v


def setting_spec(base: S.StudySpec, setting: dict, factors: dict, folder: Path) -> S.StudySpec:
    """The study with one setting {factor name: value} applied."""
    spec = copy.deepcopy(base)
    edits = {}
    data = None
    for name, v in setting.items():
        f = factors[name]
        if f.kind == "param":
            spec.params = {**spec.params, name: float(v)}
        elif f.kind == "records":
            spec.records[name.split(".", 1)[1]] = _records_value(name, v)
            if spec.records.get("source") == "simqke":     # the study file's own rules, on the varied table
                S.check_simqke_records(Source(f"--vary {name}={v!r}"), spec.records)
            else:
                S.check_incidence(Source(f"--vary {name}={v!r}"), spec.records)
        else:
            if data is None:
                data = S.topology_toml(base)
            if v != f.baseline:
                edits[name] = _edit_value(f, v, data)
    if edits:
        spec.topology = S.derived_topology(base.topology, edits, folder, S.topology_bytes(base))
    return spec


def design(factors: list[Factor], kind: str = "oat", samples: int = 8, seed: int = 1) -> list[dict]:
    """The settings to run: a list of {factor: value} (the factors left out are at the
    baseline). The first setting is always the baseline ({})."""
    out = [{}]
    if kind == "oat":
        for f in factors:
            out += [{f.name: v} for v in f.values if v != f.baseline]
    elif kind == "factorial":
        levels = [[f.baseline] + [v for v in f.values if v != f.baseline] for f in factors]
        out += [dict(zip([f.name for f in factors], combo)) for combo in itertools.product(*levels)
                if any(c != f.baseline for c, f in zip(combo, factors))]
    elif kind == "lhs":
        rng = np.random.default_rng(seed)
        cols = []
        for f in factors:
            strata = (rng.permutation(samples) + rng.random(samples)) / samples
            if f.numeric and len(f.values) == 2:
                lo, hi = sorted(float(v) for v in f.values)
                if lo > 0:
                    col = [float(math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))) for u in strata]
                else:
                    col = [float(lo + u * (hi - lo)) for u in strata]
            else:
                vals = [f.baseline] + [v for v in f.values if v != f.baseline]
                col = [vals[min(int(u * len(vals)), len(vals) - 1)] for u in strata]
            cols.append(col)
        out += [{f.name: cols[j][i] for j, f in enumerate(factors)} for i in range(samples)]
    else:
        raise StudyError(f"--design: '{kind}' is not oat, factorial or lhs")
    return out


def _label(setting: dict) -> str:
    return "baseline" if not setting else ", ".join(f"{k}={v}" for k, v in setting.items())


def _cell_name(variant, level: float, output: str) -> str:
    """'VARIANT LEVELg OUTPUT', or 'LEVELg OUTPUT' for a study without variants (issue 21: the
    labels read 'None 0.2g disp')."""
    return f"{level:g}g {output}" if variant is None else f"{variant} {level:g}g {output}"


def _cells_of(summary: dict) -> dict:
    """cell name (:func:`_cell_name`) -> mean over records (m)."""
    return {_cell_name(s["variant"], s["level"], s["output"]): s["mean"] for s in summary["statistics"]}


def _user_error(exc, spec: S.StudySpec, user_topology: str, setting: dict):
    """An error of a setting's study that names the edited copy of the topology (a file the
    user never wrote, in OUT/topologies) or refuses a parameter value of the setting, as one
    naming the user's file and the --vary values; None otherwise."""
    tp = str(spec.topology)
    given = re.fullmatch(r"params\[(.+)\]", exc.key or "") if isinstance(exc, TopologyError) else None
    if given and set(given.group(1).split(",")) & set(setting):
        # a run-time value of the setting refused by the model's checks: it came from --vary (a
        # TopologyError still: the refused command keeps nothing of its folder)
        return TopologyError(exc.problem, str(user_topology), f"--vary {_label(setting)}")
    if tp == str(user_topology) or tp not in str(exc):
        return None
    if isinstance(exc, TopologyError) and exc.problem:
        key = re.sub(r"\s*\(line \d+\)", "", exc.key or "")      # a line of the copy, not of the user's file
        what = (f"key '{key}': " if key else "") + exc.problem.replace(tp, "the edited topology")
    else:
        what = str(exc).replace(tp, "the edited topology")
    return StudyError(f"{user_topology} with --vary {_label(setting)}: {what}")


def run_sensitivity(study_path, factors: list, out, design_kind: str = "oat", workers: int | None = None,
                    samples: int = 8, seed: int = 1, paper: str | None = "auto", quiet: bool = True,
                    base_spec: S.StudySpec | None = None, reading: str | None = None,
                    dask: str | None = None) -> dict:
    """Run every setting of the design and report each factor's effect (see the module doc).

    ``factors``: Factor objects or ``NAME=v1,v2`` strings. ``paper``: "won2008" attaches the
    paper comparison (cells within +-30 %, conclusions), "auto" does so for a study named
    won2008, None never. ``reading``: a won2008 reading applied to the base study first."""
    t0 = time.perf_counter()
    out = Path(out)
    # everything that can be checked without writing is checked before the folder is made
    base = base_spec if base_spec is not None else S.load_study(study_path)
    if paper == "auto":
        paper = "won2008" if base.name == "won2008" else None
    rs = None
    if reading is not None:
        if base.name != "won2008":   # as calibrate (red team P: won2008's K_pier, K_fb, S_imp went onto two_span)
            raise StudyError(f"--reading: readings belong to the won2008 reproduction, not to study '{base.name}'")
        rs = won2008.readings()
        if reading not in rs:
            raise StudyError(f"--reading: '{reading}' is not one of {', '.join(rs)}")
    fs = [parse_vary(f) if isinstance(f, str) else f for f in factors]
    if len({f.name for f in fs}) != len(fs):
        raise StudyError("--vary: a factor is named twice")
    tparams = set((S.topology_toml(base).get("parameters") or {}))
    if rs is not None:
        tparams |= {k.split(".", 1)[1] for k in rs[reading]["edits"] if k.startswith("parameters.")}
    for f in fs:
        if f.kind == "param" and f.name not in tparams:
            raise StudyError(f"--vary {f.name}: no parameter named '{f.name}' in {base.topology} "
                             f"(parameters: {', '.join(sorted(tparams))})")
        if f.kind == "records":                    # the study file's rules, before the folder is made
            for v in f.values:
                rec = {**base.records, f.name.split(".", 1)[1]: _records_value(f.name, v)}
                if base.records.get("source") == "simqke":
                    S.check_simqke_records(Source(f"--vary {f.name}={v!r}"), rec)
                else:
                    S.check_incidence(Source(f"--vary {f.name}={v!r}"), rec)
        if f.name == "records.seed" and base.records.get("source") == "simqke":
            # a seed's effect is measured on new records: suites that share records understate it
            # (red team P: seed 12 against 11 re-ran 6 of the 7 records per level, 'span 0.012')
            # one at a time, a seed's setting runs at the base count; a design crosses it with every count
            counts = [int(base.records.get("count", 10))] + ([] if design_kind == "oat" else [
                int(v) for g in fs if g.name == "records.count" for v in g.values])
            seeds = list(dict.fromkeys([int(base.records.get("seed", 1))] + [int(v) for v in f.values]))
            why = engine.shared_records(seeds, max(counts), len(base.levels))
            if why:
                raise StudyError(f"--vary records.seed: the settings would re-run records of each other: {why}")
    user_topology = base.topology          # a reading below replaces it by an edited copy
    lock = S.FolderLock(out).acquire()
    try:
        clean_temp(out / "figures")          # a killed run's figure temporaries (the runs/ clean their own)
        clean_temp(out, recursive=False)
        if rs is not None:
            won2008.apply_reading(base, rs[reading], out / "topologies")
        defaults = _defaults(base, fs)
        for f in fs:
            f.baseline = _baseline(base, f, defaults)
        settings = design(fs, design_kind, samples, seed)
        if len(settings) > MAX_SETTINGS:
            raise StudyError(f"--design {design_kind}: {len(settings)} settings (more than {MAX_SETTINGS}); use fewer "
                             f"values, oat, or lhs with --samples")
        fmap = {f.name: f for f in fs}
        _check_settings(base, settings, fmap, user_topology)
        # the settings of an earlier run into this folder go: settings/*.json are this run's only (red
        # team P: 002-005.json of a 6-setting run stayed beside a 2-setting report, and rescoring
        # OUT/settings/*.json, as docs/reproduction.md does, mixed the two runs)
        for old in sorted((out / "settings").glob("*.json")) if (out / "settings").is_dir() else []:
            old.unlink()           # each is written again from the store (a kept analysis costs nothing)
        with parallel.open_executor(workers or os.cpu_count() or 1, dask) as ex:   # one for every setting
            results = _run_settings(ex, base, settings, fmap, out, user_topology, paper, quiet)
        report = analyse(fs, results, design_kind)
        report.update(study=base.name, design=design_kind, n_settings=len(settings),
                      wall_s=time.perf_counter() - t0, paper=paper, reading=reading,
                      failed=failed_settings(results))
        write_report(report, results, out)
    finally:
        lock.release()
    return report


def _check_settings(base: S.StudySpec, settings: list, fmap: dict, user_topology: str) -> None:
    """Every setting's edited topology read with the topology's checks, for each variant, before any
    setting runs (red team: '--vary laws.pier.variant=keep', an option the law lacks, was refused only
    when its setting came, after the earlier ones had run and written runs/ and settings/). The copies
    go to a temporary folder; the runs write their own into OUT/topologies."""
    with tempfile.TemporaryDirectory(prefix="bridgegen-vary-") as td:
        for st in settings:
            spec = setting_spec(base, st, fmap, Path(td))
            if str(spec.topology) == str(base.topology) and not any(fmap[n].kind == "param" for n in st):
                continue
            try:
                for v in spec.variants:
                    net = S.topology.load(spec.topology, v)
                    # a varied parameter's value through the run-time checks (review: 'zeta=-0.5' was refused
                    # only when its setting ran, after the earlier ones)
                    dflt = net.param_values()
                    vals = {**dflt, **{k: float(x) for k, x in spec.params.items() if k in dflt}}
                    build_model.check_run_values(str(spec.topology), vals, dflt, dict(net.frozen),
                                                 derive_ir.param_checks(net), "params")
            except BridgegenError as exc:
                mine = _user_error(exc, spec, user_topology, st)
                if mine is None:
                    raise
                raise mine from None


def _run_settings(ex, base: S.StudySpec, settings: list, fmap: dict, out: Path, user_topology: str,
                  paper: str | None, quiet: bool) -> list:
    """Run every setting's study on the executor ``ex`` (one shared store in OUT/runs)."""
    results = []
    runs = out / "runs"
    for k, st in enumerate(settings):
        spec = setting_spec(base, st, fmap, out / "topologies")
        t1 = time.perf_counter()
        try:
            summ = S.run_study(spec, runs, resume=True, quiet=quiet, executor=ex, rk4_check=False)
        except BridgegenError as exc:
            mine = _user_error(exc, spec, user_topology, st)
            if mine is None:
                raise
            raise mine from None
        rec = {"id": k, "setting": st, "label": _label(st), "cells": _cells_of(summ),
               "n_failed": summ["n_failed"], "store": summ["store"].get("message"),
               "wall_s": time.perf_counter() - t1, "topology": spec.topology, "params": spec.params}
        if paper == "won2008":
            cmp = won2008.compare_with_paper(summ)
            rec["scores"] = cmp["scores"]
            rec["conclusions"] = won2008.conclusion_flags(cmp["conclusions"])
            rec["all_hold"] = cmp["conclusions"].get("all hold")
        results.append(rec)
        S._write_json(out / "settings" / f"{k:03d}.json", rec)
        if not quiet:
            print(f"[{k + 1}/{len(settings)}] {rec['label']}: {rec['store']} ({rec['wall_s']:.1f} s)", flush=True)
    return results


def _defaults(spec: S.StudySpec, fs: list[Factor]) -> dict | None:
    if not any(f.kind == "param" for f in fs):
        return None
    d = {}
    for v in spec.variants:
        data = S.topology_bytes(spec)       # once: the memo key and the model from the same bytes
        key = (sha256_hex(data), str(v), str(build_compile.cache_root()))
        cm = S._BUILT.get(key) or build_model.load_model(spec.topology, v, data=data)
        S._BUILT[key] = cm
        d[str(v)] = cm.defaults()
    return d


def analyse(fs: list[Factor], results: list[dict], design_kind: str) -> dict:
    """Per factor: ratio to the baseline per cell per value, elasticities, tornado, flips."""
    base = results[0]
    cells = sorted(base["cells"])
    factors = {}
    for f in fs:
        rows = [r for r in results[1:] if f.name in r["setting"]]
        if design_kind == "oat":
            per_value = {}
            for r in rows:
                v = r["setting"][f.name]
                ratio = {c: _ratio(r["cells"].get(c), base["cells"][c]) for c in cells}
                el = {}
                if f.numeric and isinstance(f.baseline, (int, float)) and f.baseline and v > 0 and f.baseline > 0 \
                        and v != f.baseline:
                    el = {c: (math.log(x) / math.log(v / f.baseline) if x and x > 0 else None)
                          for c, x in ratio.items()}
                pv = {"value": v, "ratio": ratio, "elasticity": el}
                if "scores" in r:
                    pv["scores"] = r["scores"]
                    pv["conclusions"] = r["conclusions"]
                    pv["flips"] = [k for k, b in r["conclusions"].items() if b != base["conclusions"].get(k)]
                per_value[str(v)] = pv
            tornado = {c: _bar([pv["ratio"][c] for pv in per_value.values() if pv["ratio"][c] is not None])
                       for c in cells}
            tornado = {c: b for c, b in tornado.items() if b is not None}
            factors[f.name] = {"baseline": f.baseline, "values": f.values, "per_value": per_value,
                               "tornado": tornado, "span": _span(tornado)}
        else:
            factors[f.name] = _regress(f, results, cells)
    out = {"baseline": {"cells": base["cells"], "scores": base.get("scores"), "conclusions": base.get("conclusions")},
           "factors": factors, "cells": cells}
    return out


def failed_settings(results: list[dict]) -> list[dict]:
    """The settings with failed analyses (label, number failed): their cells are means over the
    records that ran, so their ratios compare other sets of records, and a setting whose every
    analysis failed has no cells and no effect at all (red team P: 'mu: span 0.000', exit 0, for
    35 of 35 analyses failed)."""
    return [{"id": r["id"], "label": r["label"], "n_failed": int(r["n_failed"]),
             "all": not any(v is not None for v in (r.get("cells") or {}).values())}
            for r in results if r.get("n_failed")]


def _bar(rs: list) -> list | None:
    """A tornado bar: the smallest and largest ratio over the factor's varied values (red team:
    the baseline's 1.0 was always in, so mu=0.03,0.07 read 1.0000-1.0534 where the ratios were
    1.0038 and 1.0534); a single varied value runs from the baseline (1) to its ratio."""
    if not rs:
        return None
    if len(rs) == 1:
        rs = rs + [1.0]
    return [min(rs), max(rs)]


def _ratio(a, b):
    return (a / b) if a is not None and b else None


def _span(tornado: dict) -> float:
    """Size of a factor's effect: the median over cells of ln(max ratio / min ratio)."""
    v = [math.log(hi / lo) for lo, hi in tornado.values() if lo > 0 and hi > 0]
    return float(np.median(v)) if v else 0.0


def _regress(f: Factor, results: list, cells: list) -> dict:
    """Main effect of a factor over a design: numeric -> slope of ln cell on ln value
    (elasticity) by least squares over all settings; other -> geometric-mean ratio of each
    level to the baseline level."""
    val = [r["setting"].get(f.name, f.baseline) for r in results]
    out = {"baseline": f.baseline, "values": f.values}
    if f.numeric and all(isinstance(v, (int, float)) and v > 0 for v in val):
        x = np.log(np.asarray(val, float))
        el = {}
        for c in cells:
            y = np.array([math.log(r["cells"][c]) if r["cells"].get(c, 0) > 0 else np.nan for r in results])
            ok = np.isfinite(y)
            if ok.sum() >= 3 and np.ptp(x[ok]) > 0:
                el[c] = float(np.polyfit(x[ok], y[ok], 1)[0])
        out["elasticity"] = el
        out["span"] = float(np.median([abs(e) for e in el.values()]) * np.ptp(x)) if el else 0.0
        xv = np.log([v for v in f.values if isinstance(v, (int, float)) and v > 0] or [math.exp(x.min()), math.exp(x.max())])
        tornado = {c: sorted([math.exp(e * (xv.min() - math.log(f.baseline))), math.exp(e * (xv.max() - math.log(f.baseline)))])
                   for c, e in el.items()} if isinstance(f.baseline, (int, float)) and f.baseline > 0 else {}
        out["tornado"] = tornado
    else:
        levels = {}
        for lv in {str(v) for v in val}:
            sel = [r for r, v in zip(results, val) if str(v) == lv]
            logs = {c: [math.log(r["cells"][c]) for r in sel if (r["cells"].get(c) or 0) > 0] for c in cells}
            # a cell with no positive value has no geometric mean (None, not NumPy's empty-mean warning and NaN)
            levels[lv] = {c: float(np.exp(np.mean(v))) if v else None for c, v in logs.items()}
        b = levels.get(str(f.baseline)) or next(iter(levels.values()))
        per = {lv: {c: _ratio(m[c], b[c]) for c in cells} for lv, m in levels.items()}
        out["level_ratio"] = per
        varied = {str(v) for v in f.values} & set(per) or set(per)     # the varied levels, not the baseline's
        rs = {c: [p[c] for lv, p in per.items() if lv in varied and p[c] is not None] for c in cells}
        out["tornado"] = {c: b for c, b in ((c, _bar(v)) for c, v in rs.items()) if b is not None}
        out["span"] = _span(out["tornado"])
    return out


def write_report(report: dict, results: list, out: Path) -> None:
    out = Path(out)
    S._write_json(out / "sensitivity.json", report)
    fs = sorted(report["factors"].items(), key=lambda kv: -kv[1].get("span", 0))
    cells = report["cells"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["factor", "cell", "ratio_min", "ratio_max"])
    for name, f in fs:
        for c in cells:
            if c in f.get("tornado", {}):
                lo, hi = f["tornado"][c]
                w.writerow([name, c, f"{lo:.4f}", f"{hi:.4f}"])
    write_atomic(out / "tornado.csv", buf.getvalue())
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["factor", "value", "cell", "elasticity"])
    for name, f in fs:
        for v, pv in (f.get("per_value") or {}).items():
            for c, e in pv.get("elasticity", {}).items():
                w.writerow([name, v, c, "" if e is None else f"{e:.4f}"])
        for c, e in (f.get("elasticity") or {}).items():
            w.writerow([name, "design", c, f"{e:.4f}"])
    write_atomic(out / "elasticities.csv", buf.getvalue())
    md = [f"# Sensitivity of study {report['study']} ({report['design']}, {report['n_settings']} settings, "
          f"{report['wall_s']:.0f} s)", ""]
    if report.get("reading"):
        md += [f"Base reading: {report['reading']}", ""]
    md += ["Tornado: per factor, the smallest and largest ratio to the baseline over its varied values (one value: from",
           "the baseline's 1 to its ratio), median and extremes over all table cells (means over records); span = median",
           "over cells of ln(max/min).", "",
           "| factor | baseline | values | span | median low | median high | most affected cell (low - high) |",
           "|---|---|---|---|---|---|---|"]
    for name, f in fs:
        t = f.get("tornado", {})
        if not t:
            continue
        lows = [lo for lo, _ in t.values()]
        highs = [hi for _, hi in t.values()]
        worst = max(t, key=lambda c: math.log(t[c][1] / t[c][0]) if t[c][0] > 0 else 0)
        md.append(f"| {name} | {'(not set)' if f['baseline'] is None else f['baseline']} | {', '.join(map(str, f['values']))} | {f.get('span', 0):.3f} | "
                  f"{np.median(lows):.3f} | {np.median(highs):.3f} | {worst} ({t[worst][0]:.2f} - {t[worst][1]:.2f}) |")
    md.append("")
    base = report["baseline"]
    if base.get("scores"):
        keys = list(base["scores"])
        md += ["## Agreement with the paper (cells within +-30 %) and conclusions", "",
               "| setting | " + " | ".join(keys) + " | conclusions that hold | flips |",
               "|---|" + "---|" * (len(keys) + 2)]
        for r in results:
            sc = r.get("scores") or {}
            held = sum(1 for b in (r.get("conclusions") or {}).values() if b)
            flips = [k for k, b in (r.get("conclusions") or {}).items() if b != base["conclusions"].get(k)]
            md.append(f"| {r['label']} | " + " | ".join(f"{pct(sc[k]['fraction'])}" for k in keys) +
                      f" | {held}/{len(r.get('conclusions') or {})} | {'; '.join(flips) or '-'} |")
        md.append("")
    md += ["## Elasticities d ln cell / d ln factor (numeric factors; median and range over cells)", "",
           "| factor | value | median | min | max |", "|---|---|---|---|---|"]
    for name, f in fs:
        for v, pv in (f.get("per_value") or {}).items():
            e = [x for x in pv.get("elasticity", {}).values() if x is not None]
            if e:
                md.append(f"| {name} | {v} | {np.median(e):.3f} | {min(e):.3f} | {max(e):.3f} |")
        e = list((f.get("elasticity") or {}).values())
        if e:
            md.append(f"| {name} | design | {np.median(e):.3f} | {min(e):.3f} | {max(e):.3f} |")
    md.append("")
    if report.get("failed"):
        md += ["## Failed analyses", "",
               "These settings' cells are means over the records that ran (another set than the baseline's); a",
               "setting whose every analysis failed has no cells, and its factor's span does not measure it:", ""]
        md += [f"* {x['label']}: {x['n_failed']} failed" + (" (every analysis)" if x["all"] else "")
               for x in report["failed"]]
        md.append("")
    md += ["## Settings", "", "| # | setting | store | failed | wall (s) |", "|---|---|---|---|---|"]
    for r in results:
        md.append(f"| {r['id']} | {r['label']} | {r['store']} | {r['n_failed']} | {r['wall_s']:.1f} |")
    write_atomic(out / "sensitivity.md", "\n".join(md) + "\n")
    try:
        _tornado_figure(fs, out / "figures" / "tornado.png")
    except ImportError:
        pass


def _tornado_figure(fs: list, path: Path) -> None:
    matplotlib.use("Agg")
    fs = [(n, f) for n, f in fs if f.get("tornado")][::-1]
    if not fs:
        return
    fig, ax = plt.subplots(figsize=(7, 0.5 * len(fs) + 1.5))
    for i, (name, f) in enumerate(fs):
        lows = [lo for lo, _ in f["tornado"].values()]
        highs = [hi for _, hi in f["tornado"].values()]
        ax.barh(i, np.log(np.median(highs)) - np.log(np.median(lows)), left=np.log(np.median(lows)),
                color="tab:blue", alpha=0.8)
        ax.plot([np.log(min(lows)), np.log(max(highs))], [i, i], color="k", lw=1)
    ax.set_yticks(range(len(fs)), [n for n, _ in fs], fontsize=8)
    ax.axvline(0, color="k", lw=0.5)
    ax.set_xlabel("ln(cell / baseline): bar = median over cells, line = extremes")
    ax.set_title("sensitivity (tornado)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_atomic(path, buf.getvalue())


# ---------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------

def add_cli(subparsers) -> None:
    p = subparsers.add_parser("sensitivity", help="effect of parameters, law options, law replacements and record "
                              "seeds on a study's tables (tornado, elasticities, conclusions that flip)")
    p.add_argument("study", help="the base study TOML file whose tables the factors change")
    p.add_argument("--vary", action="append", required=True, metavar="NAME=v1,v2,...",
                   help="a parameter, laws.LAW.OPTION, laws.LAW=@OTHER, units.UNIT.KEY or records.KEY")
    p.add_argument("-o", "--output", required=True, help="the output folder (sensitivity.md, store/)")
    p.add_argument("--design", choices=["oat", "factorial", "lhs"], default="oat",
                   help="one factor at a time (default), full factorial, or Latin hypercube")
    p.add_argument("--samples", type=int, default=8, help="points of a Latin-hypercube design")
    p.add_argument("--seed", type=int, default=1, help="seed of the Latin-hypercube design")
    p.add_argument("--workers", type=cli._count(1, cli.MAX_WORKERS), help="worker processes (default: the CPU count)")
    p.add_argument("--dask", metavar="ADDRESS", help="tcp://host:port of a Dask scheduler, a scheduler or Dask config "
                   "file, or 'local' (every setting's study runs on it)")
    p.add_argument("--reading", help="a won2008 reading applied to the base study (readings.toml)")
    p.add_argument("--no-paper", action="store_true", help="no comparison with the paper even for won2008")
    p.set_defaults(fn=run_cli)


def run_cli(a) -> int:
    if a.workers is not None and a.workers < 1:
        raise StudyError(f"--workers: expected a positive integer, got {a.workers}")
    if a.samples < 2:
        raise StudyError(f"--samples: a Latin hypercube needs at least 2 points, got {a.samples}")
    rep = run_sensitivity(a.study, a.vary, a.output, a.design, a.workers, a.samples, a.seed,
                          None if a.no_paper else "auto", quiet=getattr(a, "quiet", False), reading=a.reading,
                          dask=getattr(a, "dask", None))
    print(f"{rep['n_settings']} settings in {rep['wall_s']:.0f} s; report in {a.output}/sensitivity.md "
          f"(tornado.csv, elasticities.csv, figures/tornado.png)")
    for name, f in sorted(rep["factors"].items(), key=lambda kv: -kv[1].get("span", 0)):
        print(f"  {name}: span {f.get('span', 0):.3f}")
    if rep.get("failed"):
        # as a study with failed analyses: exit 1, the settings named (their store keeps the reasons)
        for x in rep["failed"]:
            print(f"bridgegen sensitivity: {x['label']}: {x['n_failed']} analyses failed"
                  + (" (every one: the span above does not measure this value)" if x["all"] else
                     " (its cells are means over the records that ran)"), file=sys.stderr)
        return 1
    return 0
