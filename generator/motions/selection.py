"""Record sets, selection and linear scaling to a target spectrum (issue 27).

A *record set* is a folder of AT2 (or two-column text) records with an optional
``metadata.csv`` (columns ``file, rsn, event, station, magnitude, distance_km, vs30_m_s,
component, pair``; blank cells are unknown). Records whose ``pair`` cells are equal are the
horizontal components of one station: they are selected together and get one scale factor
(a plan model needs both).

Selection (:func:`select`): on a grid of periods over [T1, T2] (log-spaced, s) every record's
5 % pseudo-spectral acceleration S_i(T) is computed once. A *unit* (one record, or one pair
by the geometric mean of its components) gets the scale factor that fits it to the target in
the least-squares sense on log scale, ln f = mean_T(ln S*(T) - ln S_i(T)), clipped to the
bounds [f_min, f_max]; its *misfit* is the RMS over the periods of ln(f S_i / S*). The set of
N records is then chosen greedily (add the unit that most lowers the objective) and improved
by single swaps until no swap lowers it. The objective is the RMS over the periods of
ln(m(T) / S*(T)), m the geometric mean of the selected scaled spectra; with a target
dispersion ``sigma`` (of ln Sa) it adds the RMS of (s(T) - sigma), s the standard deviation
of the selected ln spectra.

Units: accelerations m/s^2 inside, spectra reported in g (``G`` = 9.81 m/s^2), periods s.
"""
from __future__ import annotations

import csv
import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..common.constants import G, G_STANDARD, MAX_PGA
from ..common.errors import RecordError
from ..common.io import DIR_MODE
from ..common.lazy import available, lazy
from ..emit.escape import hash_comment
from . import spectra
from .records import read_record
from .spectra import response_spectrum

matplotlib = lazy("matplotlib")
plt = lazy("matplotlib.pyplot")

META_COLUMNS = ("file", "rsn", "event", "station", "magnitude", "distance_km", "vs30_m_s", "component", "pair")
NUMERIC = ("magnitude", "distance_km", "vs30_m_s")
RECORD_SUFFIXES = (".txt", ".at2")
"""The files a folder of records holds, by suffix (any case): text and PEER AT2 records, not the
checksums, READMEs or plots beside them. One list for ``records select`` and a folder-source
study (:func:`..ensemble.study.folder_records`)."""
N_PERIODS = 30
MAX_SWAPS = 2000


@dataclass
class SetRecord:
    """One record of a set: its file, accelerations (m/s^2), dt (s) and metadata (strings;
    magnitude, distance_km, vs30_m_s as floats or None)."""
    file: Path
    acc: np.ndarray
    dt: float
    meta: dict = field(default_factory=dict)


def read_metadata(path: Path) -> dict:
    """file name -> metadata row; one RecordError naming the file, row and column on bad data."""
    try:
        text = path.read_text(encoding="utf-8-sig")     # a spreadsheet's byte-order mark is no part of 'file'
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordError(f"{path}: cannot read the metadata table ({exc})") from None
    rows = list(csv.reader(text.splitlines()))
    head = [h.strip() for h in rows[0]] if rows else []
    if "file" not in head:
        raise RecordError(f"{path}: the first row must name the columns, 'file' among them")
    bad = [h for h in head if h not in META_COLUMNS]
    if bad:
        raise RecordError(f"{path}: unknown column '{bad[0]}' (columns: {', '.join(META_COLUMNS)})")
    twice = [h for i, h in enumerate(head) if h in head[:i]]
    if twice:
        raise RecordError(f"{path}: column '{twice[0]}' is given twice")
    out = {}
    for ln, r in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in r):
            continue
        if len(r) != len(head):
            raise RecordError(f"{path}: row {ln} has {len(r)} cells, the header {len(head)}")
        d = {h: c.strip() for h, c in zip(head, r)}
        for k in NUMERIC:
            v = d.get(k, "")
            if v == "":
                d[k] = None
                continue
            try:
                x = float(v)
            except ValueError:
                x = math.nan
            if not (math.isfinite(x) and x > 0):
                raise RecordError(f"{path}: row {ln}, column {k}: expected a positive number or a blank, got {v!r}")
            d[k] = x
        if d["file"] in out:
            raise RecordError(f"{path}: row {ln}: file '{d['file']}' is listed twice")
        out[d["file"]] = d
    return out


def load_set(folder: str | Path, allow_implausible: bool = False) -> list[SetRecord]:
    """The records of ``folder`` (sorted by name) with the metadata of its metadata.csv, if any."""
    folder = Path(folder)
    if not folder.is_dir():
        raise RecordError(f"{folder}: not a folder of records")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in RECORD_SUFFIXES and p.is_file())
    if not files:
        raise RecordError(f"{folder}: no record files (.AT2 or .txt) in the folder")
    meta = read_metadata(folder / "metadata.csv") if (folder / "metadata.csv").exists() else {}
    names = {p.name for p in files}
    outs: dict = {}
    for p in files:
        other = outs.setdefault(out_name(p), p)
        if other is not p:
            raise RecordError(f"{folder}: records '{other.name}' and '{p.name}' would both be written as "
                              f"'{out_name(p)}'; rename one")
    for f in meta:
        if f not in names:
            raise RecordError(f"{folder / 'metadata.csv'}: file '{f}' is not in the folder")
    out = []
    for p in files:
        r = read_record(p, allow_implausible=allow_implausible)
        if r.acc.ndim != 1 and r.acc.shape[1] != 1:
            raise RecordError(f"{p}: {r.acc.shape[1]} acceleration columns; a set takes one component per file "
                              "(pairs via metadata.csv 'pair')")
        acc = r.acc if r.acc.ndim == 1 else r.acc[:, 0]
        out.append(SetRecord(p, np.ascontiguousarray(acc, dtype=float), float(r.dt), meta.get(p.name, {"file": p.name})))
    pairs: dict = {}
    for i, r in enumerate(out):
        if r.meta.get("pair"):
            pairs.setdefault(r.meta["pair"], []).append(i)
    for k, v in pairs.items():
        if len(v) != 2:
            raise RecordError(f"{folder / 'metadata.csv'}: pair '{k}' has {len(v)} records; a pair is two components")
    return out


def out_name(path: Path) -> str:
    """The name ``records select`` writes a record of the set as: its stem, ``.AT2``."""
    return path.stem + ".AT2"


def units_of(recs: list[SetRecord]) -> list[list[int]]:
    """Selection units: each pair's two record indices together, every other record alone."""
    seen, units = {}, []
    for i, r in enumerate(recs):
        p = r.meta.get("pair")
        if p:
            if p in seen:
                units[seen[p]].append(i)
                continue
            seen[p] = len(units)
        units.append([i])
    return units


def spectra_matrix(recs: list[SetRecord], periods: np.ndarray, damping: float = 0.05) -> np.ndarray:
    """Pseudo-spectral accelerations (g), one row per record, one column per period."""
    return np.array([response_spectrum(r.acc, r.dt, periods, damping)["psa"] / G for r in recs])


def _objective(lnS: np.ndarray, ln_t: np.ndarray, sigma: float | None) -> float:
    mean = lnS.mean(axis=0)
    j = float(np.sqrt(np.mean((mean - ln_t) ** 2)))
    if sigma is not None and lnS.shape[0] > 1:
        j += float(np.sqrt(np.mean((lnS.std(axis=0, ddof=1) - sigma) ** 2)))
    return j


def select(S: np.ndarray, target_g: np.ndarray, units: list[list[int]], n: int,
           bounds: tuple[float, float] = (0.25, 4.0), sigma: float | None = None) -> dict:
    """Choose units totalling ``n`` records, their scale factors and misfits (see the module
    docstring). ``S``: record spectra (g), ``target_g``: target at the same periods (g)."""
    lo, hi = bounds
    lnS, ln_t = np.log(np.maximum(S, 1e-12)), np.log(target_g)
    ln_f, mis = [], []
    for u in units:
        g = lnS[u].mean(axis=0)                      # a pair: its geometric-mean spectrum
        lf = float(np.clip(np.mean(ln_t - g), math.log(lo), math.log(hi)))
        ln_f.append(lf)
        mis.append(float(np.sqrt(np.mean((g + lf - ln_t) ** 2))))
    size = [len(u) for u in units]
    if sum(size) < n:
        raise RecordError(f"the set has {sum(size)} records, fewer than the {n} asked for")

    def rows(chosen):
        return np.vstack([lnS[units[k]] + ln_f[k] for k in chosen])

    chosen: list[int] = []
    while sum(size[k] for k in chosen) < n:
        left = n - sum(size[k] for k in chosen)
        cand = [k for k in range(len(units)) if k not in chosen and size[k] <= left]
        if not cand:
            raise RecordError(f"cannot make up {n} records from the set's units (pairs count two)")
        best = min(cand, key=lambda k: (_objective(rows(chosen + [k]), ln_t, sigma), mis[k]))
        chosen.append(best)
    J = _objective(rows(chosen), ln_t, sigma)
    for _ in range(MAX_SWAPS):                      # single swaps of equal size while one helps
        improved = False
        for a in list(chosen):
            for b in range(len(units)):
                if b in chosen or size[b] != size[a]:
                    continue
                trial = [b if k == a else k for k in chosen]
                Jt = _objective(rows(trial), ln_t, sigma)
                if Jt < J - 1e-12:
                    chosen, J, improved = trial, Jt, True
                    break
            if improved:
                break
        if not improved:
            break
    chosen.sort()
    sel = rows(chosen)
    return {"units": chosen, "scale": {k: math.exp(ln_f[k]) for k in chosen}, "misfit": {k: mis[k] for k in chosen},
            "objective": J, "mean_g": np.exp(sel.mean(axis=0)),
            "dispersion": sel.std(axis=0, ddof=1) if sel.shape[0] > 1 else np.zeros(sel.shape[1]),
            "spectra_g": np.exp(sel), "records": [i for k in chosen for i in units[k]]}


def parse_periods(text: str) -> tuple[float, float]:
    """'T1:T2' (s) -> (T1, T2); ValueError naming the problem."""
    parts = str(text).split(":")
    try:
        a, b = (float(x) for x in parts)
    except ValueError:
        raise ValueError(f"--periods: expected T1:T2 in seconds, e.g. 0.2:2.0, got {text!r}") from None
    if not (0.01 <= a < b <= 10.0):
        raise ValueError(f"--periods: need 0.01 <= T1 < T2 <= 10 s, got {text!r}")
    return a, b


def _write_out(out: Path, files: dict, figure) -> None:
    """Write every file into a fresh temporary folder beside ``out``, then rename it to ``out``
    (an existing empty ``out`` is replaced): a failure leaves nothing half-written."""
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise RecordError(f"{out}: exists and is not an empty folder; give a new output folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        for name, data in files.items():
            (tmp / name).write_bytes(data if isinstance(data, bytes) else data.encode())
        if figure is not None:
            figure(tmp / "selection.png")
        os.chmod(tmp, DIR_MODE)
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _at2_text(acc: np.ndarray, dt: float, title: str) -> str:
    a = acc / G_STANDARD
    lines = ["PEER NGA STRONG MOTION DATABASE RECORD (scaled by bridgegen records select)", title,
             "ACCELERATION TIME SERIES IN UNITS OF G", f"NPTS= {len(a)}, DT= {float(dt)!r} SEC"]
    lines += ["  ".join(f"{v: .7E}" for v in a[i:i + 5]) for i in range(0, len(a), 5)]
    return "\n".join(lines) + "\n"


def run_select(a) -> int:
    """``bridgegen records select FOLDER --spectrum NAME [--soil S] --pga G --periods T1:T2 -n N -o OUT``."""
    try:
        t1, t2 = parse_periods(a.periods)
    except ValueError as exc:
        raise RecordError(str(exc)) from None
    lo, hi = a.scale_min, a.scale_max
    if not (0 < lo <= 1 <= hi) or not math.isfinite(hi):
        raise RecordError(f"--scale-min/--scale-max: need 0 < min <= 1 <= max, got {lo:g} and {hi:g}")
    if a.count < 1:
        raise RecordError(f"-n: expected a positive number of records, got {a.count}")
    if not (math.isfinite(a.pga) and 0 < a.pga <= MAX_PGA):
        raise RecordError(f"--pga: the target PGA is in g, 0 < PGA <= {MAX_PGA:g}, got {a.pga:g}")
    if not (math.isfinite(a.damping) and 0 < a.damping <= 0.5):
        raise RecordError(f"--damping: a damping ratio in (0, 0.5], got {a.damping:g}")
    if a.sigma is not None and not (math.isfinite(a.sigma) and 0 <= a.sigma <= 2):
        raise RecordError(f"--sigma: a dispersion of ln Sa in [0, 2], got {a.sigma:g}")
    try:
        spec = spectra.target(a.spectrum, a.pga, a.soil, a.damping)
    except ValueError as exc:
        raise RecordError(f"--spectrum/--soil: {exc}") from None
    recs = load_set(a.folder, getattr(a, "allow_implausible_record", False))
    T = np.geomspace(t1, t2, N_PERIODS)
    S = spectra_matrix(recs, T, a.damping)
    tgt = spec.sa(T) / G
    units = units_of(recs)
    res = select(S, tgt, units, a.count, (lo, hi), a.sigma)
    files, entries = {}, []
    allow = getattr(a, "allow_implausible_record", False)
    for k in res["units"]:
        for i in units[k]:
            r, f = recs[i], res["scale"][k]
            pk = float(np.max(np.abs(r.acc))) * f        # m/s^2, as written
            if not allow and pk > MAX_PGA * G:
                # a record bridgegen would refuse to read back as a unit mistake (red team P: CPM000 x 6.44,
                # 9.64 g, written, then refused with 'correct line 3 to CM/S^2': a bad edit of its own file)
                raise RecordError(f"{r.file}: scaled by {f:.4g} to fit --pga {a.pga:g} it peaks at "
                                  f"{pk / G:.3g} g, above any earthquake (at most {MAX_PGA:g} g; bridgegen "
                                  f"refuses such a record when it reads it): lower --scale-max (now {hi:g}) or "
                                  "--pga, or pass --allow-implausible-record")
            name = out_name(r.file)
            files[name] = _at2_text(r.acc * f, r.dt, f"{hash_comment(r.file.name)} x {f:.6g} (target {spec.name}, PGA {a.pga:g} g)")
            entries.append({"file": name, "source": str(r.file), "scale_factor": f, "misfit": res["misfit"][k],
                            **{m: r.meta.get(m) for m in ("event", "station", "component", "pair", "rsn",
                                                          "magnitude", "distance_km", "vs30_m_s") if r.meta.get(m)}})
    ratio = res["mean_g"] / tgt
    summary = {"spectrum": spec.name, "description": spec.description,
               "soil": spectra.applied_soil(a.spectrum, a.soil), "pga_g": a.pga,
               "damping": a.damping, "periods_s": T.tolist(), "target_g": tgt.tolist(),
               "count": len(entries), "scale_bounds": [lo, hi], "target_dispersion": a.sigma,
               "mean_g": res["mean_g"].tolist(), "dispersion_ln": res["dispersion"].tolist(),
               "mean_over_target": {"min": float(ratio.min()), "max": float(ratio.max()),
                                    "rms_ln": float(np.sqrt(np.mean(np.log(ratio) ** 2)))},
               "objective": res["objective"], "set": str(a.folder), "set_size": len(recs), "records": entries}
    files["selection.json"] = json.dumps(summary, indent=1) + "\n"
    fig = None if a.no_plot else _figure(T, tgt, res, spec)
    _write_out(Path(a.output), files, fig)
    print(f"selected {len(entries)} of {len(recs)} records into {a.output}/: geometric mean / target "
          f"{ratio.min():.3f}-{ratio.max():.3f} over {t1:g}-{t2:g} s (RMS ln error "
          f"{summary['mean_over_target']['rms_ln']:.3f}), scale factors "
          f"{min(e['scale_factor'] for e in entries):.3g}-{max(e['scale_factor'] for e in entries):.3g}")
    return 0


def _figure(T, tgt, res, spec):
    if not available("matplotlib"):
        print("matplotlib not installed: no figure (pip install 'bridgegen[plots]')")
        return None
    matplotlib.use("Agg")

    def draw(path):
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for s in res["spectra_g"]:
            ax.plot(T, s, color="0.7", lw=0.7)
        ax.plot(T, res["mean_g"], "b", lw=1.8, label="selection, geometric mean")
        ax.plot(T, tgt, "k--", lw=1.8, label=f"target {spec.name}")
        ax.set_xscale("log"); ax.set_yscale("log")
        ax.set_xlabel("period T (s)"); ax.set_ylabel("pseudo-spectral acceleration (g), 5 % damping")
        ax.legend(); ax.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return draw
