"""Identification of a study's unknown parameters against published tables, with an honest
validation split: ``bridgegen calibrate STUDY.toml --fit NAME=LO:HI ... -o DIR``.

The fit adjusts only the named run-time parameters of the model (never the engine, never
the records), each inside its stated bounds [LO, HI] (the physically plausible range; the
ranges used for the reference bridge are justified in docs/reproduction.md). The objective
is the log-ratio least squares over the *fitted cells* (default: Table 2 means):

    J(theta) = sum_c (ln ours_c(theta) - ln paper_c)^2,

minimised by a bounded Nelder-Mead search on the unit cube of the log-parameters (SciPy's
``minimize(method="Nelder-Mead")`` if SciPy is installed, else the small implementation
below; both are deterministic). Every evaluation runs the study through the fingerprinted
store of OUT/runs, so a repeated point costs nothing and an interrupted calibration resumes.

Validation is on what was not fitted (default: Table 3 means, the Gumbel 90 % rows of both
tables) and, for won2008, the paper's qualitative conclusions; :func:`split_rows` refuses a
validation set that shares a cell with the fitted set. Uncertainty: a bootstrap over the
records, linearised at the optimum -- the per-record peaks of the optimum and of one
finite-difference point per parameter are resampled (records drawn with replacement per
level), and each resample's Gauss-Newton step from the optimum gives one bootstrap estimate;
the report gives their 5-95 % range. Files: OUT/calibration.{json,md}.

Units: the parameters' own (kN, m, s, t); table cells in cm; PGA in g.
"""
from __future__ import annotations

import copy
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from ..common import parallel
from ..common.errors import StudyError
from ..common.io import clean_temp, write_atomic
from ..common.lazy import lazy
from ..emit.escape import md_cell
from .stats import MIN_FIT_RECORDS, fractile_name, pct, summarize
from . import study as S

scipy_optimize = lazy("scipy.optimize")
won2008 = lazy("..reproductions.won2008", __package__)
cli = lazy("..cli", __package__)

FIT_DEFAULT = [{"table": 2, "statistic": "mean"}]
VALIDATE_DEFAULT = [{"table": 3, "statistic": "mean"}, {"table": 2, "statistic": "gumbel90"},
                    {"table": 3, "statistic": "gumbel90"}]


def parse_fit(text: str) -> tuple[str, float, float]:
    """``NAME=LO:HI`` -> (name, lo, hi) with 0 < lo < hi (StudyError otherwise)."""
    try:
        name, rng = text.split("=", 1)
        lo, hi = (float(x) for x in rng.split(":"))
    except ValueError:
        raise StudyError(f"--fit {text!r}: expected NAME=LO:HI (bounds of a positive parameter)") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise StudyError(f"--fit {text!r}: expected finite bounds 0 < LO < HI")
    return name.strip(), lo, hi


def _key(r: dict) -> tuple:
    return (r["table"], round(float(r["pga_g"]), 6), r["statistic"], r["output"], r["variant"])


def _match(r: dict, sel: list[dict]) -> bool:
    return any(all(r.get(k) == v for k, v in s.items()) for s in sel)


def split_rows(rows: list[dict], fit_sel: list[dict], val_sel: list[dict]) -> tuple[list, list]:
    """(fitted rows, validation rows) of the published table; a cell may not be in both
    (StudyError): the validation never scores a fitted cell."""
    fit = [r for r in rows if _match(r, fit_sel)]
    val = [r for r in rows if _match(r, val_sel)]
    both = {_key(r) for r in fit} & {_key(r) for r in val}
    if both:
        raise StudyError(f"the validation set shares {len(both)} cells with the fitted set (e.g. {sorted(both)[0]}); "
                         f"a fitted cell cannot validate the fit")
    if not fit:
        raise StudyError("no published cell matches the fitted set")
    idle = [r for r in rows if not (_match(r, fit_sel) or _match(r, val_sel))]
    if idle:        # red team: a row of table 7 was dropped from both without a word
        r = idle[0]
        raise StudyError(f"{len(idle)} published rows are in neither the fitted nor the validation set (e.g. table "
                         f"{r['table']!r}, statistic {r['statistic']!r}; the sets: {fit_sel} and {val_sel}): select "
                         "them, or leave them out of the file")
    return fit, val


def _cell_values(results: list[dict], rows: list[dict], probability: float, fit: str, idx=None) -> np.ndarray:
    """ours (cm) for each row from per-record peaks; ``idx``: {(variant, level): record indices}
    to resample (bootstrap), else every record."""
    groups: dict = {}
    for r in results:
        groups.setdefault((str(r["variant"]), round(r["level"], 6)), []).append(r)
    for g in groups.values():
        g.sort(key=lambda r: r["record"])
    out = []
    for row in rows:
        rs = groups.get((row["variant"], round(float(row["pga_g"]), 6)))
        if not rs:
            out.append(math.nan)
            continue
        x = np.array([r["peaks"][row["output"]]["absmax"] for r in rs])
        if idx is not None:
            x = x[idx[(row["variant"], round(float(row["pga_g"]), 6))]]
        if row["statistic"] == "mean":
            out.append(float(np.mean(x)) * 100)
        else:
            out.append(float(summarize(x, probability)[f"gumbel_{fit}"]) * 100)
    return np.array(out)


class Evaluator:
    """The study at a parameter point: per-record results from the shared store."""

    def __init__(self, base: S.StudySpec, out: Path, workers: int | None, executor=None):
        self.base, self.out, self.workers, self.ex = base, Path(out), workers, executor
        self.n = 0
        self.log: list = []

    def results(self, params: dict, strict: bool = True) -> tuple[list, dict]:
        """Stored results at ``params``; a failed analysis is refused (StudyError) when
        ``strict``, else the point is returned with ``summary["n_failed"] > 0``."""
        spec = copy.deepcopy(self.base)
        spec.params = {**spec.params, **params}
        summ = S.run_study(spec, self.out / "runs", self.workers, resume=True, quiet=True, executor=self.ex,
                           rk4_check=False)
        if summ["n_failed"] and strict:
            raise StudyError(f"{summ['n_failed']} analyses failed at {params} (see bridgegen study --status {self.out}/runs)")
        self.n += 1
        return S.load_results(self.out / "runs"), summ


def _nelder_mead(f, x0: np.ndarray, iters: int = 60, tol: float = 1e-4, step: float = 0.15
                 ) -> tuple[np.ndarray, float, bool]:
    """Bounded Nelder-Mead on [0, 1]^n (points clipped into the cube), deterministic; returns
    (best point, its value, whether the simplex met its tolerance within ``iters`` iterations)."""
    converged = False
    n = len(x0)
    pts = [np.clip(x0, 0, 1)]
    for i in range(n):
        e = np.zeros(n)
        e[i] = step if x0[i] + step <= 1 else -step
        pts.append(np.clip(x0 + e, 0, 1))
    vals = [f(p) for p in pts]
    for _ in range(iters):
        order = np.argsort(vals)
        pts = [pts[i] for i in order]
        vals = [vals[i] for i in order]
        if abs(vals[-1] - vals[0]) < tol * (1 + abs(vals[0])):
            converged = True
            break
        c = np.mean(pts[:-1], axis=0)
        xr = np.clip(c + (c - pts[-1]), 0, 1)
        fr = f(xr)
        if fr < vals[0]:
            xe = np.clip(c + 2 * (c - pts[-1]), 0, 1)
            fe = f(xe)
            pts[-1], vals[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < vals[-2]:
            pts[-1], vals[-1] = xr, fr
        else:
            xc = np.clip(c + 0.5 * (pts[-1] - c), 0, 1)
            fc = f(xc)
            if fc < vals[-1]:
                pts[-1], vals[-1] = xc, fc
            else:
                for i in range(1, n + 1):
                    pts[i] = pts[0] + 0.5 * (pts[i] - pts[0])
                    vals[i] = f(pts[i])
    i = int(np.argmin(vals))
    return pts[i], vals[i], converged


def _scores(rows: list[dict], ours: np.ndarray, band: float = 0.30) -> dict:
    ok = np.isfinite(ours) & (ours > 0)
    ratio = ours[ok] / np.array([r["value_cm"] for r, k in zip(rows, ok) if k])
    lr = np.log(ratio)
    return {"cells": int(ok.sum()), "within_30pct": int(np.sum(won2008.within_band(ratio, band))),
            "fraction_within_30pct": float(np.mean(won2008.within_band(ratio, band))) if ok.any() else math.nan,
            "rms_log_ratio": float(np.sqrt(np.mean(lr**2))) if ok.any() else math.nan,
            "median_ratio": float(np.exp(np.median(lr))) if ok.any() else math.nan}


def _read_paper(paper_file, spec: S.StudySpec | None = None) -> list[dict]:
    """The published rows of ``paper_file`` (table, pga_g, statistic, output, variant, value_cm),
    each checked (and against the outputs and variants of ``spec``, if given); StudyError naming
    the file and the row otherwise."""
    try:
        paper = json.loads(Path(paper_file).read_text())
        rows = paper["rows"]
        if paper.get("units", "cm") != "cm":     # red team: "units": "m" was ignored, the values read as cm
            raise ValueError(f"units: {paper['units']!r}; the published values are read in cm (value_cm): "
                             "convert them and say \"cm\"")
        for i, r in enumerate(rows):
            for k in ("table", "pga_g", "statistic", "output", "variant", "value_cm"):
                if k not in r:
                    raise KeyError(f"rows[{i}].{k}")
            if r["variant"] is None:             # JSON null: the study without variants ("None" as before)
                r["variant"] = "None"
            if not (isinstance(r["value_cm"], (int, float)) and math.isfinite(r["value_cm"]) and r["value_cm"] > 0):
                raise ValueError(f"rows[{i}].value_cm: {r['value_cm']!r} is not a positive number")
            # the key fields must be plain scalars: a list 'table' or a text 'pga_g' raised a bare
            # TypeError/ValueError in the row keys after this check
            if isinstance(r["pga_g"], bool) or not isinstance(r["pga_g"], (int, float)):
                raise ValueError(f"rows[{i}].pga_g: {r['pga_g']!r} is not a number (g)")
            for k in ("table", "statistic", "output", "variant"):
                if not isinstance(r[k], (int, str)) or isinstance(r[k], bool):
                    raise ValueError(f"rows[{i}].{k}: {r[k]!r} is not a name or a table number")
    except OSError as exc:
        raise StudyError(f"{paper_file}: cannot read the published rows ({exc.strerror})") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise StudyError(f"{paper_file}: not a table of published rows ({exc})") from None
    if spec is not None:        # a row the study cannot answer: a bare KeyError after a whole study, or NaN
        variants = [str(v) for v in spec.variants]
        for i, r in enumerate(rows):
            if r["output"] not in spec.outputs:
                raise StudyError(f"{paper_file}: rows[{i}].output: '{r['output']}' is not an output of the study "
                                 f"({', '.join(spec.outputs)})")
            if str(r["variant"]) not in variants:
                raise StudyError(f"{paper_file}: rows[{i}].variant: '{r['variant']}' is not a variant of the study "
                                 f"({', '.join(variants)})")
            # red team: a level the study does not run stopped the fit with a LinAlgError after every
            # analysis; a statistic it does not compute was scored as its Gumbel fractile, or dropped
            if not any(abs(float(r["pga_g"]) - float(lv)) <= 1e-9 * max(1.0, abs(float(lv))) for lv in spec.levels):
                raise StudyError(f"{paper_file}: rows[{i}].pga_g: {r['pga_g']!r} is not a level of the study "
                                 f"({', '.join(f'{float(lv):g}' for lv in spec.levels)} g)")
            # 'gumbel90' is the study's name of its Gumbel fractile column (tables, summary): a published
            # 90 % fractile is that column only at statistics.probability = 0.9
            if r["statistic"] != "mean" and not (r["statistic"] == "gumbel90" == fractile_name(spec.probability)):
                hint = (f"; the study's Gumbel fractile is at statistics.probability = {spec.probability:g}: set it "
                        "to 0.9 to score published 90 % values" if r["statistic"] == "gumbel90" else "")
                raise StudyError(f"{paper_file}: rows[{i}].statistic: {r['statistic']!r} is not a statistic the study "
                                 f"computes (mean, gumbel90: the mean, and the Gumbel fractile at its "
                                 f"statistics.probability 0.9){hint}")
    seen: dict = {}
    for i, r in enumerate(rows):             # red team: one cell three times (7, 7 and 70 cm) was fitted thrice
        k = _key(r)
        if k in seen:
            raise StudyError(f"{paper_file}: rows[{i}] is the cell of rows[{seen[k]}] again (table {r['table']}, "
                             f"{r['pga_g']} g, {r['statistic']}, {r['output']}, {r['variant']}): keep one")
        seen[k] = i
    return rows


def _optimise(J, u0: np.ndarray, iters: int, optimizer: str) -> tuple:
    """Minimise J over the unit cube from u0: (u, J(u), converged, message, optimizer used)."""
    used = optimizer
    if optimizer in ("auto", "scipy"):
        try:
            minimize = scipy_optimize.minimize
            used = "scipy Nelder-Mead"
        except ImportError:
            if optimizer == "scipy":
                raise StudyError("calibrate --optimizer scipy needs SciPy (pip install scipy)") from None
            used = "built-in Nelder-Mead"
    if used == "scipy Nelder-Mead":
        step = 0.15
        simplex = [u0] + [np.clip(u0 + step * np.eye(len(u0))[i] * (1 if u0[i] + step <= 1 else -1), 0, 1)
                          for i in range(len(u0))]
        r = minimize(J, u0, method="Nelder-Mead", bounds=[(0, 1)] * len(u0),
                     options={"maxfev": iters, "xatol": 1e-3, "fatol": 1e-4, "initial_simplex": np.array(simplex)})
        return np.clip(r.x, 0, 1), float(r.fun), bool(r.success), str(r.message), used
    ubest, jbest, converged = _nelder_mead(J, u0, iters=iters)
    msg = "simplex within tolerance" if converged else f"stopped at the iteration limit ({iters})"
    return ubest, jbest, converged, msg, "built-in Nelder-Mead"


def _uncertainty(ev, base, unk, best: dict, res: list, fit_rows: list, fit_ours, target, lo, hi,
                 bootstrap: int, seed: int) -> tuple[dict, np.ndarray]:
    """Bootstrap over records, linearised at the optimum: per unknown its value, bounds, the
    5/50/95 % bootstrap values and flags; and the singular values of the log-Jacobian."""
    names = [u[0] for u in unk]
    h = 0.05
    jac_res = []
    for n in names:
        p = dict(best)
        p[n] = best[n] * math.exp(h)
        jac_res.append(ev.results(p)[0])
    rng = np.random.default_rng(seed)
    groups: dict = {}
    for r in res:
        groups.setdefault((str(r["variant"]), round(r["level"], 6)), 0)
        groups[(str(r["variant"]), round(r["level"], 6))] += 1
    boots = []
    for _ in range(bootstrap):
        idx = {g: rng.integers(0, k, k) for g, k in groups.items()}
        y0 = np.log(np.maximum(_cell_values(res, fit_rows, base.probability, base.fit, idx), 1e-12))
        Jm = np.column_stack([(np.log(np.maximum(_cell_values(jr, fit_rows, base.probability, base.fit, idx),
                                                 1e-12)) - y0) / h for jr in jac_res])
        step, *_ = np.linalg.lstsq(Jm, -(y0 - target), rcond=None)
        boots.append(np.clip(np.log([best[n] for n in names]) + step, lo, hi))
    boots = np.array(boots)
    ident = {}
    for i, (n, a, b) in enumerate(unk):
        # bootstrap = 0 (the CLI's "0: none"): no band, not a band of nothing
        band = ([float(math.exp(v)) for v in np.percentile(boots[:, i], [5, 50, 95])] if bootstrap else None)
        ident[n] = {"value": best[n], "bounds": [a, b], "bootstrap_5_50_95": band,
                    "at_bound": bool(abs(math.log(best[n]) - lo[i]) < 0.01 * (hi[i] - lo[i]) or
                                     abs(math.log(best[n]) - hi[i]) < 0.01 * (hi[i] - lo[i]))}
    jac0 = np.column_stack([(np.log(np.maximum(_cell_values(jr, fit_rows, base.probability, base.fit), 1e-12))
                             - np.log(np.maximum(fit_ours, 1e-12))) / h for jr in jac_res])
    sv = np.linalg.svd(jac0, compute_uv=False)
    for n, u in ident.items():
        b = u["bootstrap_5_50_95"]
        # the linearised bootstrap steps from the optimum: a value outside its own band says the
        # optimum is not a minimum of the linearised problem (typically: not converged)
        u["outside_bootstrap_band"] = bool(b is not None and not b[0] <= u["value"] <= b[2])
    return ident, sv


def calibrate(study_path, unknowns: list, paper_file, out, fit_sel: list | None = None,
              val_sel: list | None = None, workers: int | None = None, iters: int = 40, bootstrap: int = 200,
              seed: int = 1, base_spec: S.StudySpec | None = None, optimizer: str = "auto",
              conclusions=None, x0: dict | None = None, dask: str | None = None) -> dict:
    """Fit ``unknowns`` ([(name, lo, hi)] or 'NAME=LO:HI') to the fitted cells of the
    published rows in ``paper_file`` (the format of examples/won2008/paper_tables.json:
    rows of table, pga_g, statistic, output, variant, value_cm); validate on the rest.
    ``conclusions``: a function summary -> {name: bool} scored at the optimum (won2008's
    conclusions for the reference study). Every study runs on one executor (``workers``
    processes, or the Dask cluster ``dask``). Returns the report (also OUT/calibration.json)."""
    t0 = time.perf_counter()
    out = Path(out)
    base = base_spec if base_spec is not None else S.load_study(study_path)
    unk = [parse_fit(u) if isinstance(u, str) else tuple(u) for u in unknowns]
    names = [u[0] for u in unk]
    if len(set(names)) != len(names):
        raise StudyError("--fit: a parameter is named twice")
    lock = None
    try:
        lo = np.log([u[1] for u in unk])
        hi = np.log([u[2] for u in unk])
        rows = _read_paper(paper_file, base)
        fit_rows, val_rows = split_rows(rows, fit_sel or FIT_DEFAULT, val_sel or VALIDATE_DEFAULT)
        n_rec = (int(base.records["count"]) if base.records.get("source") == "simqke"
                 else len(S.folder_records(base)))
        gum = [r for r in fit_rows + val_rows if r["statistic"] != "mean"]
        if gum and n_rec < MIN_FIT_RECORDS:     # issue 21: a Gumbel fit of 2 records is not a statistic
            raise StudyError(f"{paper_file}: {len(gum)} selected rows are Gumbel fractiles, but the study has "
                             f"{n_rec} records per level and a Gumbel fit needs at least {MIN_FIT_RECORDS}: select "
                             f"the means only, or more records")
        lock = S.FolderLock(out).acquire()      # the inputs are good: from here on OUT is written
        clean_temp(out / "figures")             # a killed run's figure temporaries
        clean_temp(out, recursive=False)
        target = np.log([r["value_cm"] for r in fit_rows])
        cache: dict = {}
        trace = []

        def theta(u):
            return {n: float(math.exp(a + (b - a) * x)) for n, a, b, x in zip(names, lo, hi, np.clip(u, 0, 1))}

        def J(u):
            key = tuple(np.round(np.clip(u, 0, 1), 12))
            if key not in cache:
                res, summ = ev.results(theta(u), strict=False)
                if summ["n_failed"]:        # a point where an analysis fails is not a candidate
                    cache[key] = 1e6
                    trace.append({"params": theta(u), "objective": None, "failed": summ["n_failed"]})
                    return cache[key]
                ours = _cell_values(res, fit_rows, base.probability, base.fit)
                r = np.log(np.maximum(ours, 1e-12)) - target
                cache[key] = float(np.sum(r**2))
                trace.append({"params": theta(u), "objective": cache[key]})
            return cache[key]
        u0 = np.array([(math.log(x0[n]) - a) / (b - a) if x0 and n in x0 else 0.5 for n, a, b in zip(names, lo, hi)])
        with parallel.open_executor(workers or os.cpu_count() or 1, dask) as ex:
            ev = Evaluator(base, out, workers, ex)
            ubest, jbest, converged, opt_msg, used = _optimise(J, u0, iters, optimizer)
            best = theta(ubest)
            res, summ = ev.results(best)
            fit_ours = _cell_values(res, fit_rows, base.probability, base.fit)
            val_ours = _cell_values(res, val_rows, base.probability, base.fit)
            ident, sv = _uncertainty(ev, base, unk, best, res, fit_rows, fit_ours, target, lo, hi, bootstrap, seed)
        report = {
            "study": base.name, "unknowns": ident, "optimizer": used, "evaluations": len(trace),
            "converged": converged, "optimizer_message": opt_msg,
            "failed_points": [t["params"] for t in trace if t.get("failed")],
            "objective": jbest, "fit": {"select": fit_sel or FIT_DEFAULT, **_scores(fit_rows, fit_ours)},
            "validation": {"select": val_sel or VALIDATE_DEFAULT, **_scores(val_rows, val_ours)},
            "validation_by_set": {json.dumps(s): _scores([r for r in val_rows if _match(r, [s])],
                                                         np.array([o for r, o in zip(val_rows, val_ours) if _match(r, [s])]))
                                  for s in (val_sel or VALIDATE_DEFAULT)},
            "residuals": [{**{k: r[k] for k in ("table", "pga_g", "statistic", "output", "variant", "value_cm")},
                           "ours_cm": float(o), "log_ratio": float(math.log(o / r["value_cm"])) if o > 0 else None,
                           "role": role}
                          for role, rows_, ours_ in (("fit", fit_rows, fit_ours), ("validation", val_rows, val_ours))
                          for r, o in zip(rows_, ours_)],
            "jacobian_singular_values": [float(s) for s in sv],
            "trace": trace, "wall_s": time.perf_counter() - t0, "bootstrap": bootstrap,
        }
        if conclusions is not None:
            report["conclusions"] = conclusions(summ)
        S._write_json(out / "calibration.json", report)
        write_report(report, out)
    finally:
        if lock is not None:
            lock.release()
    return report


def _convergence_line(rep: dict) -> str:
    """One line on whether the optimum and its bootstrap band can be trusted."""
    parts = []
    if not rep.get("converged", True):
        parts.append(f"NOT CONVERGED: {rep.get('optimizer_message', '')} (raise --iterations)")
    else:
        parts.append(f"converged: {rep.get('optimizer_message', '')}")
    outside = [n for n, u in rep["unknowns"].items() if u.get("outside_bootstrap_band")]
    if outside:
        parts.append(f"identified value outside its own bootstrap band: {', '.join(outside)} (not a minimum "
                     "of the linearised problem)")
    if rep.get("bootstrap", 200) == 0:
        parts.append("no bootstrap (--bootstrap 0): no uncertainty band")
    elif rep.get("bootstrap", 200) < 20:
        parts.append(f"only {rep['bootstrap']} bootstrap resamples: the 5-95 % band is rough (200 is the default)")
    return "; ".join(parts)


def write_report(rep: dict, out: Path) -> None:
    md = [f"# Calibration of study {rep['study']} ({rep['optimizer']}, {rep['evaluations']} evaluations, "
          f"{rep['wall_s']:.0f} s)", ""]
    md += [_convergence_line(rep), ""]
    md += ["| unknown | identified | bounds | bootstrap 5-50-95 % | at a bound |", "|---|---|---|---|---|"]
    for n, u in rep["unknowns"].items():
        b = u["bootstrap_5_50_95"]
        band = "-" if b is None else f"{b[0]:.4g} - {b[1]:.4g} - {b[2]:.4g}"
        md.append(f"| {md_cell(n)} | {u['value']:.4g} | {u['bounds'][0]:.4g} - {u['bounds'][1]:.4g} | "
                  f"{band} | {'yes' if u['at_bound'] else 'no'} |")
    md += ["", f"Jacobian singular values (d ln cell / d ln parameter): "
               f"{', '.join(f'{s:.3g}' for s in rep['jacobian_singular_values'])}", "",
           "| set | cells | within +-30 % | fraction | rms ln ratio | median ratio |", "|---|---|---|---|---|---|"]
    for label, s in [("fitted", rep["fit"]), ("validation (all)", rep["validation"])] + \
            [(f"validation {k}", v) for k, v in rep["validation_by_set"].items()]:
        md.append(f"| {label} | {s['cells']} | {s['within_30pct']} | {pct(s['fraction_within_30pct'])} | "
                  f"{s['rms_log_ratio']:.3f} | {s['median_ratio']:.3f} |")
    if rep.get("conclusions"):
        md += ["", "Qualitative conclusions at the optimum: " +
               "; ".join(f"{k}: {v}" for k, v in rep["conclusions"].items())]
    md += ["", "## Residuals", "", "| role | table | PGA | stat | output | variant | paper (cm) | ours (cm) | ln ratio |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rep["residuals"]:
        lr = "-" if r["log_ratio"] is None else f"{r['log_ratio']:+.3f}"
        md.append(f"| {r['role']} | {md_cell(r['table'])} | {r['pga_g']:g} | {md_cell(r['statistic'])} | "
                  f"{md_cell(r['output'])} | {md_cell(r['variant'])} | "
                  f"{r['value_cm']:.2f} | {r['ours_cm']:.2f} | {lr} |")
    write_atomic(Path(out) / "calibration.md", "\n".join(md) + "\n")


def add_cli(subparsers) -> None:
    p = subparsers.add_parser("calibrate", help="fit bounded unknown parameters to published tables (log-ratio least "
                              "squares), validate on the cells not fitted")
    p.add_argument("study", help="the study TOML file whose unknowns are fitted")
    p.add_argument("--fit", action="append", required=True, metavar="NAME=LO:HI",
                   help="an unknown run-time parameter and its physically plausible range")
    p.add_argument("--paper", help="published rows (JSON like examples/won2008/paper_tables.json); default: the "
                   "won2008 tables for the won2008 study")
    p.add_argument("--reading", help="a won2008 reading applied to the study first (readings.toml)")
    p.add_argument("-o", "--output", required=True, help="the output folder (calibration.md, store/)")
    p.add_argument("--workers", type=cli._count(1, cli.MAX_WORKERS), help="worker processes (default: the CPU count)")
    p.add_argument("--dask", metavar="ADDRESS", help="tcp://host:port of a Dask scheduler, a scheduler or Dask config "
                   "file, or 'local' (every study of the fit runs on it)")
    p.add_argument("--iterations", type=int, default=40, help="largest number of objective evaluations")
    p.add_argument("--bootstrap", type=cli._count(0, 100_000), default=200,
                   help="bootstrap resamples of the fitted values (0: none; default 200)")
    p.add_argument("--optimizer", choices=["auto", "scipy", "builtin"], default="auto",
                   help="Nelder-Mead of SciPy (auto: when installed) or the built-in one")
    p.set_defaults(fn=run_cli)


def _won2008_conclusions(summary: dict) -> dict:
    return won2008.conclusion_flags(won2008.conclusions(summary))


def run_cli(a) -> int:
    if a.workers is not None and a.workers < 1:
        raise StudyError(f"--workers: expected a positive integer, got {a.workers}")
    if a.iterations < 2 or a.bootstrap < 0:
        raise StudyError("--iterations must be >= 2 and --bootstrap >= 0")
    for f in a.fit:
        parse_fit(f)
    base = S.load_study(a.study)
    paper = a.paper
    concl = None
    if base.name == "won2008":
        paper = paper or str(won2008.example_dir() / "paper_tables.json")
        if a.reading:
            rs = won2008.readings()
            if a.reading not in rs:
                raise StudyError(f"--reading: '{a.reading}' is not one of {', '.join(rs)}")
            won2008.apply_reading(base, rs[a.reading], Path(a.output) / "topologies")
        concl = _won2008_conclusions
    elif a.reading:
        raise StudyError(f"--reading: readings belong to the won2008 reproduction, not to study '{base.name}'")
    if not paper:
        raise StudyError("--paper: the published rows to fit are needed for a study other than won2008")
    rep = calibrate(a.study, a.fit, paper, a.output, workers=a.workers, iters=a.iterations, bootstrap=a.bootstrap,
                    base_spec=base, optimizer=a.optimizer, conclusions=concl, dask=getattr(a, "dask", None))
    for n, u in rep["unknowns"].items():
        b = u["bootstrap_5_50_95"]
        band = " (no bootstrap)" if b is None else f" (bootstrap 5-95 %: {b[0]:.4g} - {b[2]:.4g})"
        print(f"{n} = {u['value']:.4g}{band}" + (" AT A BOUND" if u["at_bound"] else ""))
    print(f"fitted cells within +-30 %: {pct(rep['fit']['fraction_within_30pct'])} of {rep['fit']['cells']}; "
          f"validation: {pct(rep['validation']['fraction_within_30pct'])} of {rep['validation']['cells']}")
    print(_convergence_line(rep))
    print(f"report in {a.output}/calibration.md")
    return 0
