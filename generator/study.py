"""Probabilistic studies: many records x intensity levels x model variants.

Every (variant, level, record) analysis is one task. Results go to a store in the output
folder, one JSON file per task, written atomically as each task finishes, so a study
interrupted at any point resumes (``--resume``) without recomputing or losing a finished
task; every computation is also appended to ``store/computed.log`` (one line per task run),
which is how tests check that nothing was computed twice. A task that fails is written to
``store/failed/`` with its inputs and error, and the others go on.

Execution: serial, a local process pool (``--workers N``, default all cores) or a Dask
cluster (``--dask tcp://host:port`` or ``--dask local``). Models are built once per worker
process from the build cache, never per task.

Units: peaks in m (tables in cm), PGA in g.
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .emit_c import write_atomic
from .errors import StudyError, TopologyError
from .topology import Source, check_keys

REPO = Path(__file__).resolve().parent.parent


@dataclass
class StudySpec:
    name: str
    topology: str
    variants: list
    levels: list
    scaling: str
    outputs: list
    records: dict
    integrator: dict
    fit: str = "moments"
    probability: float = 0.9
    limits: list = field(default_factory=list)
    histories: list = field(default_factory=list)
    file: str = ""
    models: dict = field(default_factory=dict)      # variant -> {"lib": path, "metadata": dict}, set by the runner

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def load_study(path: str | Path, overrides: dict | None = None) -> StudySpec:
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise TopologyError(f"cannot read study file: {exc.strerror}", str(path)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TopologyError(f"TOML syntax error: {exc}", str(path)) from None
    src = Source(str(path), text)
    check_keys(src, data, {"study", "records", "integrator", "statistics", "limits", "histories"}, "",
               required=("study", "records"))
    st = data["study"]
    check_keys(src, st, {"name", "topology", "variants", "levels", "scaling", "outputs", "doc"}, "study",
               required=("name", "topology", "levels", "outputs"))
    topo = (p.parent / st["topology"]).resolve()
    if not topo.exists():
        raise src.error("study.topology", f"topology file '{st['topology']}' not found")
    levels = st["levels"]
    if not (isinstance(levels, list) and levels and all(isinstance(v, (int, float)) and v > 0 for v in levels)):
        raise src.error("study.levels", "expected a non-empty list of positive PGA values (g)")
    scaling = st.get("scaling", "pga")
    if scaling not in ("pga", "none"):
        raise src.error("study.scaling", f"'{scaling}' is not 'pga' or 'none'")
    rec = data["records"]
    source = rec.get("source")
    if source == "simqke":
        check_keys(src, rec, {"source", "spectrum", "soil", "count", "seed", "duration", "dt", "damping",
                              "envelope", "iterations"}, "records", required=("count",))
    elif source == "folder":
        check_keys(src, rec, {"source", "path", "pattern"}, "records", required=("path",))
        if not (p.parent / rec["path"]).is_dir():
            raise src.error("records.path", f"record folder '{rec['path']}' not found")
    else:
        raise src.error("records.source", f"'{source}' is not 'simqke' or 'folder'")
    integ = data.get("integrator", {})
    check_keys(src, integ, {"method", "rtol", "atol", "dt", "hmax"}, "integrator")
    if integ.get("method", "dopri5") not in ("rk4", "dopri5"):
        raise src.error("integrator.method", f"'{integ.get('method')}' is not 'rk4' or 'dopri5'")
    stt = data.get("statistics", {})
    check_keys(src, stt, {"fit", "probability"}, "statistics")
    from .stats import FITS
    if stt.get("fit", "moments") not in FITS:
        raise src.error("statistics.fit", f"'{stt.get('fit')}' is not one of {', '.join(FITS)}")
    limits = data.get("limits", [])
    for i, lim in enumerate(limits):
        check_keys(src, lim, {"name", "output", "value"}, f"limits[{i}]", required=("name", "output", "value"))
    hist = data.get("histories", [])
    for i, h in enumerate(hist):
        check_keys(src, h, {"variant", "level", "record"}, f"histories[{i}]", required=("level", "record"))
    from . import topology
    tdata, _ = topology.read_toml(topo)
    known = topology.variants_of(tdata)
    variants = st.get("variants") or [None]
    for v in variants:
        if v is not None and v not in known:
            raise src.error("study.variants", f"variant '{v}' is not defined in {topo.name} ({', '.join(known)})")
    spec = StudySpec(name=str(st["name"]), topology=str(topo), variants=variants, levels=[float(v) for v in levels],
                     scaling=scaling, outputs=list(st["outputs"]), records=dict(rec), integrator=dict(integ),
                     fit=stt.get("fit", "moments"), probability=float(stt.get("probability", 0.9)), limits=limits,
                     histories=hist, file=str(p.resolve()))
    if rec.get("source") == "folder":
        spec.records["path"] = str((p.parent / rec["path"]).resolve())
    for k, v in (overrides or {}).items():
        if k == "count":
            spec.records["count"] = v
        elif k in ("method", "rtol", "dt"):
            spec.integrator[k] = v
    return spec


# ---------------------------------------------------------------------------------------
# records
# ---------------------------------------------------------------------------------------

def record_path(out: Path, level_index: int, i: int) -> Path:
    return out / "records" / f"L{level_index}_R{i + 1:02d}.txt"


def record_seed(spec: StudySpec, level_index: int, i: int) -> int:
    return int(spec.records.get("seed", 1)) + 1000 * level_index + i


def make_record(spec_d: dict, out: str, level_index: int, i: int) -> str:
    """Generate (or reuse) one record of the study; returns its path. Safe to run in a worker."""
    from .motions import simqke, spectra
    from .motions.records import write_text
    spec = StudySpec(**spec_d)
    path = record_path(Path(out), level_index, i)
    if path.exists():
        return str(path)
    r = spec.records
    pga = spec.levels[level_index]
    target = spectra.target(r.get("spectrum", "moct2005"), pga, r.get("soil", "I"), r.get("damping", 0.05))
    o = simqke.SimqkeOptions(duration=float(r.get("duration", 20.0)), dt=float(r.get("dt", 0.01)),
                             damping=float(r.get("damping", 0.05)), envelope=r.get("envelope", "compound"),
                             iterations=int(r.get("iterations", 30)))
    rec, info = simqke.generate(target, record_seed(spec, level_index, i), o, path.stem)
    write_text(path, rec, f"study {spec.name}, level {pga} g, record {i + 1}, seed {info['seed']}, "
                          f"{info['iterations']} iterations")
    return str(path)


def folder_records(spec: StudySpec) -> list[str]:
    folder = Path(spec.records["path"])
    pat = spec.records.get("pattern", "*")
    return [str(p) for p in sorted(folder.glob(pat)) if p.is_file()]


# ---------------------------------------------------------------------------------------
# tasks
# ---------------------------------------------------------------------------------------

_MODELS: dict = {}


def _model(topology: str, variant, models: dict | None = None):
    """The compiled model of a variant, once per process: from the library the runner built
    (no derivation in the worker) when it is reachable, else derived and built here."""
    key = (topology, variant)
    if key not in _MODELS:
        from .model import load_model, load_prebuilt
        pre = (models or {}).get(str(variant))
        if pre and Path(pre["lib"]).exists() and Path(pre["metadata_file"]).exists():
            _MODELS[key] = load_prebuilt(pre["lib"], json.loads(Path(pre["metadata_file"]).read_text()))
        else:
            _MODELS[key] = load_model(topology, variant)
    return _MODELS[key]


def task_id(variant, level: float, rec: int) -> str:
    return f"{variant or 'default'}__{level:g}g__R{rec + 1:02d}"


def wants_history(spec: StudySpec, variant, level: float, rec: int) -> bool:
    for h in spec.histories:
        if (h.get("variant", "*") in ("*", variant)) and abs(float(h["level"]) - level) < 1e-12 and int(h["record"]) == rec + 1:
            return True
    return False


def run_task(spec_d: dict, out: str, variant, level_index: int, rec: int, record_file: str, run_id: str) -> dict:
    """One analysis. Returns a dict (also written to the store by the caller)."""
    from .motions.records import read_record
    from .runtime import Options
    spec = StudySpec(**spec_d)
    level = spec.levels[level_index]
    tid = task_id(variant, level, rec)
    t0 = time.perf_counter()
    try:
        r = read_record(record_file)
        if spec.scaling == "pga":
            r = r.scaled_to_pga(level)
        cm = _model(spec.topology, variant, spec.models)
        it = spec.integrator
        opts = Options(method=it.get("method", "dopri5"), rtol=float(it.get("rtol", 1e-6)),
                       atol=float(it.get("atol", 1e-8)), dt=float(it.get("dt", 2e-5)), hmax=float(it.get("hmax", 0.0)))
        hist = wants_history(spec, variant, level, rec)
        if hist:
            opts.out_dt = r.dt
        res = cm.simulate(r.acc, r.dt, opts, sample=spec.outputs if hist else None, t0=r.t0)
        peaks = {o: res.peak(o) for o in spec.outputs}
        out_d = {"task": tid, "variant": variant, "level": level, "record": rec + 1, "record_file": record_file,
                 "peaks": peaks, "events": res.events, "energy": res.energy(), "stats": res.stats,
                 "wall_s": time.perf_counter() - t0}
        if hist:
            hp = Path(out) / "store" / "histories" / f"{tid}.npz"
            hp.parent.mkdir(parents=True, exist_ok=True)
            import tempfile
            fd, tmp = tempfile.mkstemp(dir=hp.parent, suffix=".npz")
            os.close(fd)
            np.savez(tmp, t=res.t, y=res.y, names=np.array(res.sampled))
            os.replace(tmp, hp)
            out_d["history"] = str(hp.relative_to(out))
    except Exception as exc:  # noqa: BLE001 - a failed task is reported, the study goes on
        return {"task": tid, "variant": variant, "level": level, "record": rec + 1, "record_file": record_file,
                "error": f"{type(exc).__name__}: {exc}"}
    log = Path(out) / "store" / "computed.log"
    with open(log, "a") as f:
        f.write(f"{tid} {run_id}\n")
    return out_d


class Progress:
    def __init__(self, total: int, label: str, quiet: bool = False):
        self.total, self.label, self.n, self.t0, self.quiet = total, label, 0, time.perf_counter(), quiet

    def step(self, k: int = 1):
        self.n += k
        if self.quiet:
            return
        tty = sys.stderr.isatty()
        if not tty and self.n < self.total and self.n % max(1, self.total // 10):
            return          # a log file gets a line every 10 %, a terminal a live bar
        el = time.perf_counter() - self.t0
        rate = self.n / el if el > 0 else 0.0
        eta = (self.total - self.n) / rate if rate > 0 else 0.0
        msg = f"{self.label}: {self.n}/{self.total} ({rate:.1f}/s, {eta:.0f} s left)"
        sys.stderr.write(f"\r{msg}   " if tty else msg + "\n")
        if tty and self.n >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _executor(workers: int, dask: str | None):
    if dask:
        from dask.distributed import Client, LocalCluster
        if dask == "local":
            cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client = Client(cluster)
        else:
            client = Client(dask)
        return "dask", client
    if workers <= 1:
        return "serial", None
    from concurrent.futures import ProcessPoolExecutor
    import multiprocessing as mp
    return "pool", ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))


def _map(kind, ex, fn, argsets, on_done):
    """Run fn(*args) for every args; call on_done(result) as each finishes."""
    if kind == "serial":
        for a in argsets:
            on_done(fn(*a))
        return
    if kind == "pool":
        from concurrent.futures import as_completed
        futs = [ex.submit(fn, *a) for a in argsets]
        for f in as_completed(futs):
            on_done(f.result())
        return
    from dask.distributed import as_completed as das
    futs = [ex.submit(fn, *a, pure=False) for a in argsets]
    for f in das(futs):
        on_done(f.result())


def run_study(spec: StudySpec, out: str | Path, workers: int | None = None, dask: str | None = None,
              resume: bool = False, quiet: bool = False, max_tasks: int | None = None) -> dict:
    """Run (or resume) a study and write its store, statistics and reports."""
    out = Path(out)
    store = out / "store"
    results_dir = store / "results"
    failed_dir = store / "failed"
    if out.exists() and any(results_dir.glob("*.json")) and not resume:
        raise StudyError(f"{out}: a study store exists already; use --resume to continue it or choose another -o")
    for d in (results_dir, failed_dir, out / "records"):
        d.mkdir(parents=True, exist_ok=True)
    write_atomic(store / "study.json", json.dumps({k: v for k, v in spec.to_dict().items() if k != "models"},
                                                  indent=1) + "\n")
    workers = workers or os.cpu_count() or 1
    run_id = f"{os.getpid()}-{time.time_ns()}"
    # build every model once here; workers load the libraries without deriving
    t0 = time.perf_counter()
    from .model import load_model
    for v in spec.variants:
        cm = load_model(spec.topology, v)
        mf = store / "models" / f"{cm.name}.json"
        mf.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(mf, json.dumps(cm.ir.metadata()) + "\n")
        spec.models[str(v)] = {"lib": str(cm.path), "metadata_file": str(mf)}
    build_s = time.perf_counter() - t0
    spec_d = spec.to_dict()
    timings = {"models_s": build_s}
    kind, ex = _executor(workers, dask)
    try:
        # records
        t0 = time.perf_counter()
        n_rec = int(spec.records.get("count", 10)) if spec.records["source"] == "simqke" else None
        rec_files: dict[tuple[int, int], str] = {}
        if spec.records["source"] == "simqke":
            need = [(li, i) for li in range(len(spec.levels)) for i in range(n_rec)]
            todo = [(spec_d, str(out), li, i) for li, i in need if not record_path(out, li, i).exists()]
            pr = Progress(len(todo), "records", quiet)
            _map(kind, ex, make_record, todo, lambda _: pr.step())
            for li, i in need:
                rec_files[(li, i)] = str(record_path(out, li, i))
        else:
            files = folder_records(spec)
            if not files:
                raise StudyError(f"{spec.records['path']}: no record files")
            n_rec = len(files)
            for li in range(len(spec.levels)):
                for i, f in enumerate(files):
                    rec_files[(li, i)] = f
        timings["records_s"] = time.perf_counter() - t0
        # analyses
        t0 = time.perf_counter()
        tasks = []
        for v in spec.variants:
            for li, lev in enumerate(spec.levels):
                for i in range(n_rec):
                    tid = task_id(v, lev, i)
                    if (results_dir / f"{tid}.json").exists():
                        continue
                    tasks.append((spec_d, str(out), v, li, i, rec_files[(li, i)], run_id))
        if max_tasks is not None:
            tasks = tasks[:max_tasks]
        pr = Progress(len(tasks), "analyses", quiet)
        n_failed = 0

        def done(res):
            nonlocal n_failed
            tid = res["task"]
            if "error" in res:
                n_failed += 1
                write_atomic(failed_dir / f"{tid}.json", json.dumps(res, indent=1) + "\n")
                if not quiet:
                    sys.stderr.write(f"\ntask {tid} failed: {res['error']} (record {res['record_file']})\n")
            else:
                write_atomic(results_dir / f"{tid}.json", json.dumps(res, indent=1) + "\n")
                fp = failed_dir / f"{tid}.json"
                if fp.exists():
                    fp.unlink()
            pr.step()
        _map(kind, ex, run_task, tasks, done)
        timings["analyses_s"] = time.perf_counter() - t0
    finally:
        if kind == "pool":
            ex.shutdown()
        elif kind == "dask":
            ex.close()
    t0 = time.perf_counter()
    summary = aggregate(spec, out)
    summary["timings"] = timings
    summary["workers"] = workers if kind != "serial" else 1
    summary["executor"] = kind
    write_atomic(out / "summary.json", json.dumps(summary, indent=1) + "\n")
    write_tables(spec, summary, out)
    timings["aggregate_s"] = time.perf_counter() - t0
    return summary


def load_results(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((Path(out) / "store" / "results").glob("*.json"))]


def aggregate(spec: StudySpec, out: Path) -> dict:
    """Statistics per (variant, level, output) over the records; limits and fragility."""
    from .stats import lognormal_fragility, summarize
    res = load_results(out)
    failed = [json.loads(p.read_text()) for p in sorted((Path(out) / "store" / "failed").glob("*.json"))]
    table = []
    groups: dict = {}
    for r in res:
        groups.setdefault((r["variant"], r["level"]), []).append(r)
    for (v, lev), rs in sorted(groups.items(), key=lambda k: (str(k[0][0]), k[0][1])):
        for o in spec.outputs:
            x = [r["peaks"][o]["absmax"] for r in rs]
            s = summarize(x, spec.probability)
            s.update(variant=v, level=lev, output=o, fit=spec.fit, gumbel90=s[f"gumbel_{spec.fit}"])
            table.append(s)
    limits = []
    for lim in spec.limits:
        for v in spec.variants:
            lv, k, n = [], [], []
            for lev in spec.levels:
                rs = groups.get((v, lev), [])
                if not rs:
                    continue
                lv.append(lev)
                n.append(len(rs))
                k.append(sum(1 for r in rs if r["peaks"][lim["output"]]["absmax"] > float(lim["value"])))
            if lv:
                limits.append({"limit": lim["name"], "output": lim["output"], "value": lim["value"], "variant": v,
                               "levels": lv, "exceedances": k, "totals": n,
                               "probability": [a / b for a, b in zip(k, n)],
                               "fragility_lognormal": lognormal_fragility(lv, k, n)})
    return {"study": spec.name, "n_results": len(res), "n_failed": len(failed),
            "failed": [{"task": f["task"], "record_file": f["record_file"], "error": f["error"]} for f in failed],
            "fit": spec.fit, "probability": spec.probability,
            "fit_note": "the 90 % value of each cell is the Gumbel type-I fit named in 'fit'; all three fits "
                        "(moments, gumbel1958, mle) are listed per cell. With 10 records the fits differ by more "
                        "than many model differences.",
            "statistics": table, "limits": limits}


def write_tables(spec: StudySpec, summary: dict, out: Path) -> None:
    """Generic CSV of every statistic, plus paper-layout tables (cm) of unit and joint peaks."""
    import csv
    import io
    tdir = out / "tables"
    tdir.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    cols = ["variant", "level", "output", "n", "mean", "std", "min", "max", "fit", "gumbel90", "gumbel_moments",
            "gumbel_gumbel1958", "gumbel_mle"]
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for s in summary["statistics"]:
        w.writerow([s[c] if not isinstance(s[c], float) else f"{s[c]:.6g}" for c in cols])
    write_atomic(tdir / "statistics.csv", buf.getvalue())
    cell = {(s["variant"], s["level"], s["output"]): s for s in summary["statistics"]}
    for tname, outs in (("units", [o for o in spec.outputs if o.startswith("unit.")]),
                        ("joints", [o for o in spec.outputs if o.startswith("joint.")])):
        if not outs:
            continue
        def head(o, v):
            return o if v is None else f"{o} {v}"
        md = [f"| PGA | statistic | " + " | ".join(head(o, v) for o in outs for v in spec.variants) + " |",
              "|---|---|" + "---|" * (len(outs) * len(spec.variants))]
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["pga_g", "statistic"] + [head(o, v) for o in outs for v in spec.variants])
        for lev in spec.levels:
            for stat in ("mean", "gumbel90"):
                vals = [cell.get((v, lev, o), {}).get(stat, math.nan) * 100 for o in outs for v in spec.variants]
                label = stat if stat == "mean" else f"gumbel90 ({spec.fit})"
                md.append(f"| {lev:g} g | {label} | " + " | ".join(f"{x:.2f}" for x in vals) + " |")
                w.writerow([lev, stat] + [f"{x:.4f}" for x in vals])
        write_atomic(tdir / f"{tname}.csv", buf.getvalue())
        write_atomic(tdir / f"{tname}.md", f"Peak {tname} (cm)\n\n" + "\n".join(md) + "\n")


def figures(spec: StudySpec, summary: dict, out: Path) -> list[str]:
    """Figures of a study (matplotlib): peaks against PGA, chosen time histories."""
    from . import report
    fdir = out / "figures"
    made = []
    cell = {(s["variant"], s["level"], s["output"]): s for s in summary["statistics"]}
    units = [o for o in spec.outputs if o.startswith("unit.")]
    joints = [o for o in spec.outputs if o.startswith("joint.")]
    if units:
        report.plot_peaks_vs_pga(cell, units, fdir / "peaks_units.png")
        made.append("peaks_units.png")
    if joints:
        report.plot_peaks_vs_pga(cell, joints, fdir / "peaks_joints.png")
        made.append("peaks_joints.png")
    for h in spec.histories:
        lev, rec = float(h["level"]), int(h["record"]) - 1
        for o in spec.outputs:
            series = {}
            for v in spec.variants:
                if h.get("variant", "*") not in ("*", v):
                    continue
                p = out / "store" / "histories" / f"{task_id(v, lev, rec)}.npz"
                if p.exists():
                    d = np.load(p)
                    names = list(d["names"])
                    series[str(v)] = (d["t"], d["y"][:, names.index(o)])
            if series:
                fn = f"history_{o.replace('.', '_')}_{lev:g}g_R{rec + 1:02d}.png"
                report.plot_histories(series, fdir / fn, f"{o}, PGA {lev:g} g, record {rec + 1}",
                                      "relative distance (cm)" if o.startswith("joint") else "displacement (cm)")
                made.append(fn)
    return made


# ---------------------------------------------------------------------------------------
# the reference reproduction
# ---------------------------------------------------------------------------------------

def compare_with_paper(summary: dict, paper_file: Path) -> dict:
    paper = json.loads(Path(paper_file).read_text())
    cell = {(s["variant"], round(s["level"], 6), s["output"]): s for s in summary["statistics"]}
    rows = []
    for r in paper["rows"]:
        s = cell.get((r["variant"], round(r["pga_g"], 6), r["output"]))
        ours = s[r["statistic"]] * 100 if s else None
        rows.append({**r, "ours_cm": ours, "ratio": (ours / r["value_cm"]) if ours is not None and r["value_cm"] else None})
    # the paper's qualitative conclusions
    def mean(v, lev, o):
        s = cell.get((v, round(lev, 6), o))
        return s["mean"] if s else None
    checks = {}
    high = [lev for lev in (0.4, 0.5, 0.6) if mean("N-L", lev, "unit.A1") is not None]
    if high:
        checks["N-L larger than both linear models above 0.3 g (mean, every unit and joint)"] = {
            f"{o} {lev:g}g": bool(mean("N-L", lev, o) > max(mean("L-C1", lev, o), mean("L-C2", lev, o)))
            for lev in high for o in ("unit.A1", "unit.P1", "unit.P2", "unit.A2", "joint.A1-P1", "joint.P1-P2",
                                      "joint.P2-A2")}
        ratios = {o: float(np.mean([mean("N-L", lev, o) / max(mean("L-C1", lev, o), mean("L-C2", lev, o))
                                    for lev in high])) for o in ("unit.A1", "unit.P1", "unit.P2", "unit.A2",
                                                                  "joint.A1-P1", "joint.P1-P2", "joint.P2-A2")}
        checks["N-L / max(linear) mean ratio above 0.3 g"] = ratios
        units = {o: ratios[o] for o in ("unit.P1", "unit.P2", "unit.A2")}
        checks["largest effect at A1 among units"] = bool(ratios["unit.A1"] >= max(units.values()))
        checks["largest effect between the piers among joints"] = bool(
            ratios["joint.P1-P2"] >= max(ratios["joint.A1-P1"], ratios["joint.P2-A2"]))
        low = [lev for lev in (0.1, 0.2) if mean("N-L", lev, "unit.P1") is not None]
        also = {}
        also["similar pier-unit responses below 0.3 g (N-L within 10 % of L-C1)"] = {
            f"{o} {lev:g}g": bool(abs(mean("N-L", lev, o) / mean("L-C1", lev, o) - 1) < 0.1)
            for lev in low for o in ("unit.P1", "unit.P2")}
        flat = []
        for k, v in list(checks.items()):
            if isinstance(v, dict) and all(isinstance(b, bool) for b in v.values()):
                flat.append(all(v.values()))
            elif isinstance(v, bool):
                flat.append(v)
        checks["all hold"] = bool(all(flat))
        checks["additional (not part of 'all hold')"] = also
    return {"rows": rows, "conclusions": checks, "source": paper["source"]}


def write_comparison(cmp: dict, out: Path) -> None:
    import csv
    import io
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["table", "pga_g", "statistic", "output", "variant", "paper_cm", "ours_cm", "ratio"])
    for r in cmp["rows"]:
        w.writerow([r["table"], r["pga_g"], r["statistic"], r["output"], r["variant"], r["value_cm"],
                    "" if r["ours_cm"] is None else f"{r['ours_cm']:.3f}", "" if r["ratio"] is None else f"{r['ratio']:.3f}"])
    write_atomic(out / "comparison.csv", buf.getvalue())
    md = ["# Comparison with Won et al. (2008), Tables 2 and 3", "",
          "Each cell: ours / paper (cm), and the ratio. Our bridge uses the documented parameter estimates of",
          "won2008-parameters.md where the paper is silent, and our own artificial records, so agreement is",
          "expected in trends and magnitudes, not digit for digit.", ""]
    for t in (2, 3):
        rows = [r for r in cmp["rows"] if r["table"] == t]
        outs = sorted({r["output"] for r in rows}, key=lambda o: [r["output"] for r in rows].index(o))
        md.append(f"## Table {t}")
        md.append("| PGA | stat | " + " | ".join(f"{o} {v}" for o in outs for v in ("L-C1", "L-C2", "N-L")) + " |")
        md.append("|---|---|" + "---|" * (3 * len(outs)))
        for lev in sorted({r["pga_g"] for r in rows}):
            for stat in ("mean", "gumbel90"):
                cells = []
                for o in outs:
                    for v in ("L-C1", "L-C2", "N-L"):
                        r = next(x for x in rows if x["pga_g"] == lev and x["statistic"] == stat and x["output"] == o
                                 and x["variant"] == v)
                        cells.append("-" if r["ours_cm"] is None else f"{r['ours_cm']:.2f} / {r['value_cm']:.2f} ({r['ratio']:.2f})")
                md.append(f"| {lev:g} | {stat} | " + " | ".join(cells) + " |")
        md.append("")
    md.append("## The paper's conclusions")
    md.append("```")
    md.append(json.dumps(cmp["conclusions"], indent=1))
    md.append("```")
    write_atomic(out / "comparison.md", "\n".join(md) + "\n")


def reproduce(out: str | Path, quick: bool = False, workers: int | None = None, dask: str | None = None,
              resume: bool = False, method: str = "dopri5", quiet: bool = False) -> dict:
    t0 = time.perf_counter()
    ov = {"method": method}
    if quick:
        ov["count"] = 3
    spec = load_study(REPO / "examples" / "won2008" / "study.toml", ov)
    out = Path(out)
    summary = run_study(spec, out, workers, dask, resume, quiet)
    cmp = compare_with_paper(summary, REPO / "examples" / "won2008" / "paper_tables.json")
    write_comparison(cmp, out)
    made = []
    try:
        from . import report
        from .motions import spectra
        from .motions.records import read_record
        made = figures(spec, summary, out)
        report.plot_abutment_curves(out / "figures" / "fig06_abutment_stiffness.png")
        r = read_record(record_path(out, 2, 0))
        report.plot_record(r, spectra.moct2005(spec.levels[2], "I"), out / "figures" / "fig07_record_spectrum.png")
        made += ["fig06_abutment_stiffness.png", "fig07_record_spectrum.png"]
    except ImportError:
        pass
    summary["comparison_conclusions"] = cmp["conclusions"]
    summary["figures"] = made
    summary["timings"]["total_s"] = time.perf_counter() - t0
    write_atomic(out / "summary.json", json.dumps(summary, indent=1) + "\n")
    return summary


def _print_summary(summary: dict, out: Path) -> None:
    t = summary.get("timings", {})
    print(f"{summary['study']}: {summary['n_results']} analyses, {summary['n_failed']} failed, "
          f"executor {summary.get('executor')} ({summary.get('workers')} workers); "
          + ", ".join(f"{k} {v:.1f} s" for k, v in t.items()))
    for f in summary.get("failed", []):
        print(f"  failed: {f['task']}: {f['error']}")
    print(f"results in {out}/ (summary.json, tables/, figures/)")


def run_study_cli(a) -> int:
    spec = load_study(a.study)
    out = Path(a.output or f"out_{spec.name}")
    summary = run_study(spec, out, a.workers, a.dask, a.resume)
    try:
        summary["figures"] = figures(spec, summary, out)
    except ImportError:
        pass
    _print_summary(summary, out)
    return 0 if summary["n_failed"] == 0 else 1


def run_reproduce_cli(a) -> int:
    out = Path(a.output or "out_won2008")
    summary = reproduce(out, a.quick, a.workers, a.dask, a.resume, a.method)
    _print_summary(summary, out)
    c = summary.get("comparison_conclusions", {})
    if c:
        print(f"paper's qualitative conclusions hold: {c.get('all hold')} (details in {out}/comparison.md)")
    return 0
