"""The reproduction of Won et al. (2008): readings of what the paper leaves unstated, the
comparison with its Tables 2 and 3, its qualitative statements scored one by one, the
cross-validation on other records, ``bridgegen reproduce won2008``.

The generic study runner (:mod:`.study`) knows no paper; this module holds everything that
is about this one. A *reading* (examples/won2008/readings.toml) is a set of choices where
the paper is silent or ambiguous: run-time parameter values (``params``) and edits of the
topology's laws (``edits``, see :func:`.study.edit_topology_data`). ``literal`` is the
parameter file as written (examples/won2008/bridge.toml unchanged); the default reading of
``reproduce`` is the one docs/reproduction.md finds best supported by the measurements.

Units: tables in cm, PGA in g.
"""
from __future__ import annotations

import csv
import io
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..common.errors import StudyError
from ..common.io import clean_temp, write_atomic
from ..common.resources import reference_example
from ..describe.source import check_keys, read_toml
from ..emit.escape import md_cell
from ..ensemble import engine, report
from ..ensemble import study as S
from ..ensemble.stats import pct
from ..motions import spectra
from ..motions.records import read_record

UNITS = ("unit.A1", "unit.P1", "unit.P2", "unit.A2")
JOINTS = ("joint.A1-P1", "joint.P1-P2", "joint.P2-A2")
GROUPS = {"abutment units": ("unit.A1", "unit.A2"), "pier units": ("unit.P1", "unit.P2"),
          "joints at abutments": ("joint.A1-P1", "joint.P2-A2"), "joint between the piers": ("joint.P1-P2",)}
BAND = 0.30          # a cell agrees when ours / paper is within 1 +- BAND (the one home of the rule)


def within_band(ratio, band: float = BAND):
    """Whether ours / paper lies in [1 - band, 1 + band] (scalar or array; 0.7 and 1.3 are
    within: the 1e-12 absorbs the rounding of a ratio of two-digit values)."""
    return np.abs(np.asarray(ratio, dtype=float) - 1) <= band + 1e-12


def example_dir() -> Path:
    return reference_example("won2008")


def readings(path: Path | None = None) -> dict:
    """name -> {"doc", "params", "edits", "default", "contradicts", "fitted"} of the readings
    file; the first one marked ``default = true`` is the default of ``reproduce``.
    ``contradicts``: what in the reading goes against the paper's text (said on the reading
    line of comparison.md and of the console); ``fitted``: which values were identified on
    which cells (then Table 2's means are the fitted set and the rest is held out)."""
    p = Path(path) if path else example_dir() / "readings.toml"
    data, src = read_toml(p)
    check_keys(src, data, {"readings"}, "")
    out = {}
    for name, r in (data.get("readings") or {}).items():
        key = f"readings.{name}"
        if not isinstance(r, dict):
            raise src.error(key, "expected a table")
        # a misspelt key (parms) made that reading run as the literal one without a word
        check_keys(src, r, {"doc", "params", "edits", "default", "contradicts", "fitted"}, key)
        params = r.get("params") or {}
        if not isinstance(params, dict):
            raise src.error(f"{key}.params", "expected a table of parameter values")
        for k, v in params.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise src.error(f"{key}.params.{k}", f"expected a finite number, got {v!r}")
        for k in ("doc", "contradicts", "fitted"):
            if not isinstance(r.get(k, ""), str):
                raise src.error(f"{key}.{k}", f"expected a string, got {r[k]!r}")
        out[name] = {"doc": r.get("doc", ""), "params": dict(params), "edits": dict(r.get("edits") or {}),
                     "default": bool(r.get("default", False)), "contradicts": r.get("contradicts", ""),
                     "fitted": r.get("fitted", "")}
    return out


def default_reading(rs: dict | None = None) -> str:
    rs = rs or readings()
    return next((n for n, r in rs.items() if r["default"]), "literal")


def apply_reading(spec: S.StudySpec, reading: dict, folder: Path) -> S.StudySpec:
    """The study with the reading's parameters and topology edits (a derived topology file in
    ``folder``, named by content)."""
    spec.params = {**spec.params, **reading.get("params", {})}
    if reading.get("edits"):
        spec.topology = S.derived_topology(spec.topology, reading["edits"], folder, S.topology_bytes(spec))
    return spec


# ---------------------------------------------------------------------------------------
# the comparison with the paper
# ---------------------------------------------------------------------------------------

def _cells(summary: dict) -> dict:
    return {(s["variant"], round(s["level"], 6), s["output"]): s for s in summary["statistics"]}


def compare_rows(summary: dict, paper_file: Path | None = None) -> list[dict]:
    """Every cell of the paper's Tables 2 and 3 with ours beside it (cm) and the ratio."""
    paper = json.loads(Path(paper_file or example_dir() / "paper_tables.json").read_text())
    cell = _cells(summary)
    rows = []
    for r in paper["rows"]:
        s = cell.get((r["variant"], round(r["pga_g"], 6), r["output"]))
        v = s.get(r["statistic"]) if s else None
        ours = v * 100 if v is not None and math.isfinite(v) else None     # a fit of too few records has none
        rows.append({**r, "ours_cm": ours,
                     "ratio": (ours / r["value_cm"]) if ours is not None and r["value_cm"] else None})
    return rows


# ---------------------------------------------------------------------------------------
# the paper's qualitative statements, written once, and the test each one implies
# ---------------------------------------------------------------------------------------

LINEAR = ("L-C1", "L-C2")
MODELS = ("L-C1", "L-C2", "N-L")
LOW = (0.1, 0.2)                 # "PGA less than 0.3 g", "weak earthquakes (PGA < 0.3 g)"
HIGH = (0.4, 0.5, 0.6)           # "PGA above / over 0.3 g": the levels of the study above 0.3 g
ALL = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
ALIKE = 0.10                     # "similar": max / min of the three models <= 1.10 (see the statements)
A_LITTLE = 1.30                  # "a little larger": N-L / max(linear) <= 1.30 (see "P2-A2 alike")


@dataclass(frozen=True)
class Statement:
    """One qualitative statement of the paper and the test it implies on the mean tables.

    ``checks``: (kind, arguments) pairs, kind one of :data:`CHECKS`; the statement holds when
    every cell of every check holds. ``threshold``: why the test reads the paper's words so."""
    id: str
    where: str
    sentence: str
    test: str
    threshold: str
    checks: tuple


STATEMENTS = (
    Statement(
        "A2 small below 0.3 g", "section 4.1",
        "Under earthquakes with PGA less than 0.3 g the displacement of A2 is quite small: the linear model L-C1 "
        "and the nonlinear model show similar trends, while L-C2 shows the biggest responses.",
        "unit A2 at 0.1 and 0.2 g: L-C2 the largest of the three models, and N-L nearer L-C1 than L-C2 on a log "
        "scale (|ln N-L/L-C1| < |ln N-L/L-C2|)",
        "'similar' set against 'the biggest' reads as nearer; a fixed band would fail on the paper's own table "
        "(N-L / L-C1 = 0.17 / 0.13 = 1.31 at 0.2 g, two-digit values)",
        (("largest", dict(outputs=("unit.A2",), levels=LOW, variant="L-C2")),
         ("nearer", dict(outputs=("unit.A2",), levels=LOW, variant="N-L", ref="L-C1", other="L-C2")))),
    Statement(
        "abutments at 0.3 g", "section 4.1 (Figs. 9, 10)",
        "At a PGA of 0.3 g the A1 unit shows the increment of displacement in the nonlinear model, while the A2 "
        "unit shows the bigger displacements in L-C2.",
        "at 0.3 g: N-L the largest of the three models at unit A1, L-C2 the largest at unit A2 (means)",
        "the paper says it of one time history; its Table 2 means show the same order (A1: 2.70 > 1.51, 0.38; "
        "A2: 1.00 > 0.67, 0.25 cm)",
        (("largest", dict(outputs=("unit.A1",), levels=(0.3,), variant="N-L")),
         ("largest", dict(outputs=("unit.A2",), levels=(0.3,), variant="L-C2")))),
    Statement(
        "effect clearer at A1", "section 4.1",
        "The effect of the stiffness degradation can be seen more clearly in the results from the A1 unit "
        "(abutment and superstructure): the difference between the linear and nonlinear results becomes larger.",
        "at 0.4, 0.5 and 0.6 g: N-L - max(L-C1, L-C2) larger at unit A1 than at unit A2 (cm)",
        "the paper's word is 'difference'; above 0.3 g, where A2 starts to degrade (below it A2's N-L is "
        "smaller than L-C2 and there is no effect to compare)",
        (("effect_exceeds", dict(output="unit.A1", over=("unit.A2",), levels=HIGH, measure="difference")),)),
    Statement(
        "pier units alike below 0.3 g", "section 4.1",
        "Under weak earthquakes (PGA < 0.3 g) the P1 and P2 units give similar results regardless of the type "
        "of abutment model.",
        f"units P1 and P2 at 0.1 and 0.2 g: largest / smallest of the three models <= {1 + ALIKE:.2f}",
        f"'similar regardless of the model': within {ALIKE:.0%}; the paper's own spread there is 2.5-6.7 %, "
        "and above 0.3 g, where it calls them different, 3-14 %",
        (("alike", dict(outputs=("unit.P1", "unit.P2"), levels=LOW, tol=ALIKE)),)),
    Statement(
        "N-L larger above 0.3 g", "conclusion (1); sections 4.1, 4.2",
        "The relative motions to the ground and between adjacent units are larger with the stiffness degradation "
        "than without it under moderate and strong excitations with PGA over 0.3 g.",
        "at 0.4, 0.5 and 0.6 g: N-L larger than both linear models at every unit and joint (21 cells)",
        "'larger' is strict; 'over 0.3 g' excludes 0.3 g (at 0.3 g the paper's own P1 N-L is below L-C2)",
        (("largest", dict(outputs=UNITS + JOINTS, levels=HIGH, variant="N-L")),)),
    Statement(
        "largest distances at the abutment joints", "section 4.2",
        "The maximum relative distances occur between the abutment and pier units.",
        "at every level and model: A1-P1 and P2-A2 both larger than P1-P2",
        "strict order of the means, every cell",
        (("exceeds", dict(outputs=("joint.A1-P1", "joint.P2-A2"), over=("joint.P1-P2",), levels=ALL)),)),
    Statement(
        "A1-P1 largest", "section 4.2",
        "The largest maximum relative distances occur at the location between the A1 and P1 units.",
        "at every level and model: A1-P1 larger than P2-A2",
        "strict order of the means, every cell",
        (("exceeds", dict(outputs=("joint.A1-P1",), over=("joint.P2-A2",), levels=ALL)),)),
    Statement(
        "A1-P1 N-L largest, clearer with PGA", "section 4.2",
        "Between A1 and P1 the nonlinear case shows the largest relative distances among the three models; as "
        "PGA increases this trend becomes clearer.",
        "joint A1-P1 at 0.3-0.6 g: N-L the largest of the three models; N-L / max(linear) larger at 0.6 g than "
        "at 0.3 g",
        "from 0.3 g, where the paper's table starts to show it (at 0.1 and 0.2 g its L-C2 is larger); 'clearer' "
        "compares the ends of that range, since the paper's own ratio is not monotonic (1.03, 1.12, 1.08, 1.07)",
        (("largest", dict(outputs=("joint.A1-P1",), levels=(0.3,) + HIGH, variant="N-L")),
         ("effect_grows", dict(output="joint.A1-P1", levels=(0.3, 0.6))))),
    Statement(
        "P2-A2 alike, N-L a little larger", "section 4.2",
        "The relative distances between P2 and A2 are similar to each other for most PGAs, but the nonlinear "
        "case shows a little larger distances than the linear cases under PGA over 0.3 g.",
        f"joint P2-A2: largest / smallest of the three models <= {1 + ALIKE:.2f} at 0.1-0.3 g; "
        f"1 < N-L / max(linear) <= {A_LITTLE:.2f} at 0.4-0.6 g",
        f"'similar' as for the pier units ({ALIKE:.0%}; the paper: 2.5-6.2 %); 'a little larger' below "
        f"{A_LITTLE:.2f}, under the 1.37 that the paper calls the biggest difference (joint P1-P2 at 0.4 g; "
        "the paper's P2-A2 ratios are 1.04-1.16)",
        (("alike", dict(outputs=("joint.P2-A2",), levels=(0.1, 0.2, 0.3), tol=ALIKE)),
         ("effect_within", dict(outputs=("joint.P2-A2",), levels=HIGH, lo=1.0, hi=A_LITTLE)))),
    Statement(
        "largest effect between the piers", "section 4.2; conclusion (2)",
        "The biggest difference between the relative distances of the linear and the nonlinear cases is found "
        "between the pier units (the paper's headline conclusion).",
        "at 0.4, 0.5 and 0.6 g: N-L / max(L-C1, L-C2) larger at joint P1-P2 than at A1-P1 and at P2-A2",
        "the ratio, not the difference in cm: the distances at the abutment joints are 2-3 times those between "
        "the piers; on the paper's table both hold (ratio 1.37-1.78 against at most 1.16)",
        (("effect_exceeds", dict(output="joint.P1-P2", over=("joint.A1-P1", "joint.P2-A2"), levels=HIGH,
                                 measure="ratio")),)),
    Statement(
        "effect between the piers grows with PGA", "conclusion (2)",
        "The effect of the stiffness degradation on the relative distance between the pier units becomes more "
        "noticeable as PGA increases.",
        "joint P1-P2: N-L / max(L-C1, L-C2) increases from 0.4 to 0.5 g and from 0.5 to 0.6 g, and is above 1 at the higher level",
        "strictly increasing over the levels where the paper finds the effect (1.37, 1.45, 1.78)",
        (("effect_grows", dict(output="joint.P1-P2", levels=HIGH)),)),
)


def _short(o: str) -> str:
    return o.split(".", 1)[1]


def _cell(label: str, holds: bool, text: str) -> dict:
    return {"cell": label, "holds": bool(holds), "numbers": text}


def _missing(label: str) -> dict:
    return {"cell": label, "holds": False, "numbers": "no value (missing cell)"}


def _effect(t: dict, o: str, lev: float, measure: str = "ratio"):
    """N-L against the larger linear model: ratio or difference (cm); None where a cell is missing."""
    nl, lin = t.get(("N-L", lev, o)), [t.get((v, lev, o)) for v in LINEAR]
    if nl is None or None in lin:
        return None
    return nl / max(lin) if measure == "ratio" else nl - max(lin)


def _largest(t, outputs, levels, variant):
    out = []
    for o in outputs:
        for lev in levels:
            label = f"{_short(o)} {lev:g} g"
            vals = {v: t.get((v, lev, o)) for v in MODELS}
            if None in vals.values():
                out.append(_missing(label))
                continue
            rest = sorted((v for v in MODELS if v != variant), key=lambda v: -vals[v])
            holds = vals[variant] > vals[rest[0]]
            out.append(_cell(label, holds, f"{variant} {vals[variant]:.2f} {'>' if holds else '<='} "
                                          f"{rest[0]} {vals[rest[0]]:.2f}, {rest[1]} {vals[rest[1]]:.2f}"))
    return out


def _nearer(t, outputs, levels, variant, ref, other):
    out = []
    for o in outputs:
        for lev in levels:
            label = f"{_short(o)} {lev:g} g"
            x, a, b = (t.get((v, lev, o)) for v in (variant, ref, other))
            if None in (x, a, b) or min(x, a, b) <= 0:
                out.append(_missing(label))
                continue
            da, db = abs(math.log(x / a)), abs(math.log(x / b))
            out.append(_cell(label, da < db, f"{variant} {x:.2f}: {ref} {a:.2f} (x{x / a:.2f}), "
                                             f"{other} {b:.2f} (x{x / b:.2f})"))
    return out


def _alike(t, outputs, levels, tol):
    out = []
    for o in outputs:
        for lev in levels:
            label = f"{_short(o)} {lev:g} g"
            vals = [t.get((v, lev, o)) for v in MODELS]
            if None in vals or min(vals) <= 0:
                out.append(_missing(label))
                continue
            spread = max(vals) / min(vals)
            out.append(_cell(label, spread <= 1 + tol + 1e-12, f"largest / smallest {spread:.3f} ("
                             + ", ".join(f"{v} {x:.2f}" for v, x in zip(MODELS, vals)) + ")"))
    return out


def _exceeds(t, outputs, over, levels):
    out = []
    for v in MODELS:
        for lev in levels:
            label = f"{v} {lev:g} g"
            a = {o: t.get((v, lev, o)) for o in outputs}
            b = {o: t.get((v, lev, o)) for o in over}
            if None in a.values() or None in b.values():
                out.append(_missing(label))
                continue
            holds = min(a.values()) > max(b.values())
            out.append(_cell(label, holds, ", ".join(f"{_short(o)} {x:.2f}" for o, x in {**a, **b}.items())))
    return out


def _effect_exceeds(t, output, over, levels, measure):
    out = []
    unit = "" if measure == "ratio" else " cm"
    for lev in levels:
        label = f"{lev:g} g"
        e = {o: _effect(t, o, lev, measure) for o in (output,) + tuple(over)}
        if None in e.values():
            out.append(_missing(label))
            continue
        holds = e[output] > max(e[o] for o in over)
        out.append(_cell(label, holds, ", ".join(f"{_short(o)} {x:.2f}{unit}" for o, x in e.items())))
    return out


def _effect_grows(t, output, levels):
    out = []
    for a, b in zip(levels, levels[1:]):
        label = f"{_short(output)} {a:g} -> {b:g} g"
        ea, eb = _effect(t, output, a), _effect(t, output, b)
        if ea is None or eb is None:
            out.append(_missing(label))
            continue
        # an effect that grows is an effect: N-L above both linear models at the higher level too
        # (0.94 -> 0.98 is an effect against the paper's direction that shrinks, not one that grows)
        out.append(_cell(label, eb > ea and eb > 1, f"N-L / max(linear) {ea:.2f} -> {eb:.2f}"))
    return out


def _effect_within(t, outputs, levels, lo, hi):
    out = []
    for o in outputs:
        for lev in levels:
            label = f"{_short(o)} {lev:g} g"
            e = _effect(t, o, lev)
            if e is None:
                out.append(_missing(label))
                continue
            out.append(_cell(label, lo < e <= hi + 1e-12, f"N-L / max(linear) {e:.2f}"))
    return out


CHECKS = {"largest": _largest, "nearer": _nearer, "alike": _alike, "exceeds": _exceeds,
          "effect_exceeds": _effect_exceeds, "effect_grows": _effect_grows, "effect_within": _effect_within}


def mean_table(summary: dict) -> dict:
    """(variant, PGA in g, output) -> mean over the records (cm) of a study summary."""
    return {(s["variant"], round(s["level"], 6), s["output"]): s["mean"] * 100
            for s in summary["statistics"] if s.get("mean") is not None and math.isfinite(s["mean"])}


def paper_mean_table(paper_file: Path | None = None) -> dict:
    """The paper's Tables 2 and 3 means in the layout of :func:`mean_table` (cm)."""
    paper = json.loads(Path(paper_file or example_dir() / "paper_tables.json").read_text())
    return {(r["variant"], round(r["pga_g"], 6), r["output"]): r["value_cm"]
            for r in paper["rows"] if r["statistic"] == "mean"}


def score_statements(table: dict, statements: tuple = STATEMENTS) -> list[dict]:
    """Each statement scored on a mean table (:func:`mean_table`): its sentence, test, threshold,
    every cell with the numbers behind it, and whether it holds (all cells hold)."""
    out = []
    for st in statements:
        cells = []
        for kind, args in st.checks:
            cells += CHECKS[kind](table, **args)
        out.append({"id": st.id, "where": st.where, "sentence": st.sentence, "test": st.test,
                    "threshold": st.threshold, "cells": cells, "held_cells": sum(c["holds"] for c in cells),
                    "n_cells": len(cells), "holds": bool(cells) and all(c["holds"] for c in cells)})
    return out


def conclusions(summary: dict) -> dict:
    """The paper's qualitative statements (:data:`STATEMENTS`) scored on our means:
    {"statements": [...], "held": k, "of": n, "all hold": bool}."""
    sc = score_statements(mean_table(summary))
    return {"statements": sc, "held": sum(s["holds"] for s in sc), "of": len(sc),
            "all hold": all(s["holds"] for s in sc)}


def conclusion_flags(checks: dict) -> dict:
    """statement id -> whether it holds (the form sensitivity and calibrate compare)."""
    return {s["id"]: s["holds"] for s in checks.get("statements", [])}


def statement_lines(checks: dict, width: int = 4) -> list[str]:
    """The scored statements as printed lines: verdict, cells, sentence, and the numbers of the
    failing cells (up to ``width``) or of the tightest holding one."""
    lines = []
    for s in checks.get("statements", []):
        verdict = "holds" if s["holds"] else "FAILS"
        lines.append(f"  [{verdict} {s['held_cells']}/{s['n_cells']}] {s['id']}: {s['sentence']}")
        bad = [c for c in s["cells"] if not c["holds"]]
        shown = bad[:width] if bad else s["cells"][:1]
        more = f"; ... {len(bad) - width} more" if len(bad) > width else ""
        lines.append("      " + ("fails at " if bad else "e.g. ") +
                     "; ".join(f"{c['cell']}: {c['numbers']}" for c in shown) + more)
    return lines


def statements_markdown(checks: dict) -> list[str]:
    """The scored statements as a comparison.md section: a summary table, then per statement the
    sentence, the test and its threshold, the verdict and the numbers of every cell."""
    sts = checks.get("statements", [])
    md = ["## The paper's qualitative statements, scored on our means", "",
          f"{checks.get('held', 0)} of {checks.get('of', 0)} hold. Each statement is the paper's sentence "
          "(paraphrased where it runs over several), the test it implies on the mean tables (cm) and why the "
          "test reads the words so; it holds when every cell of its test holds. On the paper's own tables all "
          "of them hold (tests/test_conclusions.py).", "",
          "| # | statement | where | verdict | cells that hold |", "|---|---|---|---|---|"]
    for i, s in enumerate(sts, 1):
        md.append(f"| {i} | {md_cell(s['id'])} | {md_cell(s['where'])} | {'holds' if s['holds'] else '**fails**'} | "
                  f"{s['held_cells']}/{s['n_cells']} |")
    md.append("")
    for i, s in enumerate(sts, 1):
        md += [f"### {i}. {s['id']}: {'holds' if s['holds'] else 'fails'} ({s['held_cells']}/{s['n_cells']})", "",
               f"> {s['sentence']} ({s['where']})", "",
               f"Test: {s['test']}. Why so: {s['threshold']}.", "",
               "; ".join(("**fails** " if not c["holds"] else "") + f"{c['cell']}: {c['numbers']}"
                         for c in s["cells"]) + ".", ""]
    return md


def scores(rows: list[dict], band: float = BAND) -> dict:
    """Fraction of the paper's cells within +-band (ratio in [1 - band, 1 + band]) per table
    and statistic, and per unit group (means), with the counts."""
    def frac(sel):
        sel = [r for r in sel if r["ratio"] is not None]
        k = int(np.sum(within_band([r["ratio"] for r in sel], band))) if sel else 0
        return {"within": k, "cells": len(sel), "fraction": (k / len(sel)) if sel else math.nan}
    out = {}
    for t in (2, 3):
        for stat in ("mean", "gumbel90"):
            out[f"table {t} {stat}"] = frac([r for r in rows if r["table"] == t and r["statistic"] == stat])
    for g, outs in GROUPS.items():
        out[f"{g} (mean)"] = frac([r for r in rows if r["output"] in outs and r["statistic"] == "mean"])
    return out


def compare_with_paper(summary: dict, paper_file: Path | None = None) -> dict:
    rows = compare_rows(summary, paper_file)
    paper = json.loads(Path(paper_file or example_dir() / "paper_tables.json").read_text())
    return {"rows": rows, "conclusions": conclusions(summary), "scores": scores(rows), "source": paper["source"]}


FITTED_SETS = ("table 2 mean", "abutment units (mean)", "pier units (mean)")   # calibrate fits the Table 2 means


def score_role(key: str, fitted: bool) -> str:
    """'fitted' or 'held out' for a score set of :func:`scores` under a reading that identified
    values on the Table 2 means (``fitted``), '-' under one that fitted nothing."""
    if not fitted:
        return "-"
    return "fitted" if key in FITTED_SETS else "held out"


def _score_text(s: dict) -> str:
    return f"{s['within']}/{s['cells']} ({pct(s['fraction'])})"


def reading_lines(name: str, info: dict | None) -> list[str]:
    """What comparison.md and the console say of the reading: its doc, what in it contradicts the
    paper's text, what was fitted."""
    info = info or {}
    lines = [f"Reading: **{name}** -- {info.get('doc', '')} (docs/reproduction.md; `--reading literal` is the "
             "parameter file as written)."]
    if info.get("contradicts"):
        lines.append(f"**Against the paper's text:** {info['contradicts']}")
    if info.get("fitted"):
        lines.append(f"**Fitted:** {info['fitted']}. Table 2's means are therefore the fitted set: their agreement "
                     "is a fit, not a validation. Table 3, the Gumbel 90 % rows and the statements are held out.")
    else:
        lines.append("No value of this reading was fitted to the paper's tables: every cell is a prediction.")
    return lines


def cross_markdown(cmp: dict, cross: list[dict], seed) -> list[str]:
    """The cross-validation section: the same reading on records of other seeds beside this run."""
    heads = [f"seed {seed} (this run)"] + [f"seed {c['seed']}" for c in cross]
    md = ["## Cross-validation on new records", "",
          "The same reading on the records of other SIMQKE seeds (same spectrum, levels and count). The values "
          "a reading fitted were identified on this run's records, so on these new records every cell is held "
          f"out, Table 2 included; the spread across seeds is the noise floor of every score above.", "",
          "| cells | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    for k, s in cmp["scores"].items():
        md.append(f"| {k} | {_score_text(s)} | " + " | ".join(_score_text(c["scores"][k]) for c in cross) + " |")
    md.append(f"| statements that hold | {cmp['conclusions']['held']}/{cmp['conclusions']['of']} | "
              + " | ".join(f"{c['conclusions']['held']}/{c['conclusions']['of']}" for c in cross) + " |")
    for i, st in enumerate(cmp["conclusions"]["statements"]):
        row = [st] + [c["conclusions"]["statements"][i] for c in cross]
        md.append(f"| {st['id']} | " + " | ".join(f"{'holds' if r['holds'] else 'fails'} "
                                                 f"{r['held_cells']}/{r['n_cells']}" for r in row) + " |")
    md.append("")
    return md


def write_comparison(cmp: dict, out: Path, reading: str = "", info: dict | None = None,
                     cross: list[dict] | None = None, seed=None) -> None:
    """OUT/comparison.csv (every cell) and OUT/comparison.md (the reading and what it fitted, the
    scores, the statements, the cross-validation when ``cross`` is given, the two tables)."""
    out = Path(out)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["table", "pga_g", "statistic", "output", "variant", "paper_cm", "ours_cm", "ratio", "within"])
    for r in cmp["rows"]:     # 'within': the score's own test of the unrounded ratio (0.69999 shows as 0.700)
        w.writerow([r["table"], r["pga_g"], r["statistic"], r["output"], r["variant"], r["value_cm"],
                    "" if r["ours_cm"] is None else f"{r['ours_cm']:.3f}", "" if r["ratio"] is None else f"{r['ratio']:.3f}",
                    "" if r["ratio"] is None else ("yes" if bool(within_band(r["ratio"])) else "no")])
    fitted = bool((info or {}).get("fitted"))
    md = ["# Comparison with Won et al. (2008), Tables 2 and 3", "",
          "Each cell: ours / paper (cm), and the ratio. Our bridge uses the documented parameter estimates of",
          "won2008-parameters.md where the paper is silent, and our own artificial records, so agreement is",
          "expected in trends and magnitudes, not digit for digit.", ""]
    if reading:
        md += [ln + "\n" for ln in reading_lines(reading, info)]
    md += [f"## Cells within +-{BAND:.0%} of the paper", "", "| cells | role | within | of | fraction |",
           "|---|---|---|---|---|"]
    for k, s in cmp.get("scores", {}).items():
        md.append(f"| {k} | {score_role(k, fitted)} | {s['within']} | {s['cells']} | {pct(s['fraction'])} |")
    md.append("")
    md += statements_markdown(cmp["conclusions"])
    if cross:
        md += cross_markdown(cmp, cross, seed)
    role = {2: " (the fitted set: its means)" if fitted else "", 3: " (held out)" if fitted else ""}
    for t in (2, 3):
        md += _table_markdown([r for r in cmp["rows"] if r["table"] == t], f"Table {t}{role[t]}")
    write_atomic(out / "comparison.csv", buf.getvalue())
    write_atomic(out / "comparison.md", "\n".join(md) + "\n")


def _table_markdown(rows: list[dict], title: str) -> list[str]:
    outs = list(dict.fromkeys(r["output"] for r in rows))
    md = [f"## {title}", "| PGA | stat | " + " | ".join(f"{o} {v}" for o in outs for v in MODELS) + " |",
          "|---|---|" + "---|" * (3 * len(outs))]
    cell = {(r["pga_g"], r["statistic"], r["output"], r["variant"]): r for r in rows}
    for lev in sorted({r["pga_g"] for r in rows}):
        for stat in ("mean", "gumbel90"):
            cells = []
            for o in outs:
                for v in MODELS:
                    r = cell[(lev, stat, o, v)]
                    cells.append("-" if r["ours_cm"] is None else f"{r['ours_cm']:.2f} / {r['value_cm']:.2f} ({r['ratio']:.2f})")
            md.append(f"| {lev:g} | {stat} | " + " | ".join(cells) + " |")
    md.append("")
    return md


# ---------------------------------------------------------------------------------------
# the reproduction
# ---------------------------------------------------------------------------------------

def reference_spec(out: Path, reading: str | None = None, quick: bool = False, method: str = "dopri5",
                   rs: dict | None = None) -> tuple[S.StudySpec, str]:
    """The reference study under a reading (default: the best-supported one); returns (spec,
    reading name)."""
    rs = rs or readings()
    name = reading or default_reading(rs)
    if name not in rs:
        raise StudyError(f"--reading: '{name}' is not one of {', '.join(rs)} (examples/won2008/readings.toml)")
    ov = {"method": method}
    if quick:
        ov["count"] = 3
    spec = S.load_study(example_dir() / "study.toml", ov)
    apply_reading(spec, rs[name], Path(out) / "topologies")
    return spec, name


def parse_seeds(text: str | None, own_seed, count: int | None = None, n_levels: int = 1) -> list[int]:
    """``--seeds 1,7,11`` -> [1, 7, 11]; refuses what is not a list of distinct integers other
    than the study's own seed, and (given the study's ``count`` records at ``n_levels`` levels)
    seeds whose record suites share a record with each other or with the own seed's: the
    cross-validation is on new records (one line, StudyError)."""
    if not text:
        return []
    try:
        seeds = [int(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise StudyError(f"--seeds: expected comma-separated integers (record seeds), got {text!r}") from None
    if not seeds or len(set(seeds)) != len(seeds) or any(s < 0 for s in seeds):
        raise StudyError(f"--seeds: expected distinct non-negative integers, got {text!r}")
    if own_seed in seeds:
        raise StudyError(f"--seeds: {own_seed} is the seed of the reference run itself (examples/won2008/study.toml)")
    if count is not None:
        why = engine.shared_records([own_seed, *seeds], count, n_levels)
        if why:
            raise StudyError(f"--seeds: the cross-validation would not be on new records: {why}")
    return seeds


def cross_validate(out: Path, seeds: list[int], reading: str, quick: bool, method: str, rs: dict,
                   workers=None, dask=None, resume=False, quiet=False, force=False) -> list[dict]:
    """The reference study under ``reading`` on the records of each seed (OUT/cross/seed_N, each
    its own store); per seed: the scores, the statements and the failed analyses."""
    rows = []
    for seed in seeds:
        spec, _ = reference_spec(out, reading, quick, method, rs)
        spec.records["seed"] = int(seed)
        summ = S.run_study(spec, out / "cross" / f"seed_{seed}", workers, dask, resume, quiet, force=force)
        cmp = compare_with_paper(summ)
        rows.append({"seed": int(seed), "scores": cmp["scores"], "conclusions": cmp["conclusions"],
                     "n_failed": summ["n_failed"], "folder": str(out / "cross" / f"seed_{seed}")})
    return rows


def _reproduction_figures(spec: S.StudySpec, summary: dict, out: Path) -> list[str]:
    try:
        made = S.figures(spec, summary, out)
        report.plot_abutment_curves(out / "figures" / "fig06_abutment_stiffness.png")
        r = read_record(S.record_path(out, spec, 2, 0))
        report.plot_record(r, spectra.moct2005(spec.levels[2], "I"), out / "figures" / "fig07_record_spectrum.png")
        return made + ["fig06_abutment_stiffness.png", "fig07_record_spectrum.png"]
    except ImportError:          # no matplotlib: the tables and the comparison are complete without figures
        return []


def reproduce(out: str | Path, quick: bool = False, workers: int | None = None, dask: str | None = None,
              resume: bool = False, method: str = "dopri5", quiet: bool = False, force: bool = False,
              reading: str | None = None, seeds: str | list | None = None) -> dict:
    """The reference study under a reading, compared with the paper (OUT/comparison.{md,csv}),
    with the figures; ``seeds`` (``"1,7"``): the same on the records of other seeds, reported
    beside it (cross-validation; each seed costs about one more run)."""
    t0 = time.perf_counter()
    out = Path(out)
    rs = readings()
    if reading is not None and reading not in rs:      # before anything is written
        raise StudyError(f"--reading: '{reading}' is not one of {', '.join(rs)} (examples/won2008/readings.toml)")
    own_spec = S.load_study(example_dir() / "study.toml", {"count": 3} if quick else None)   # writes nothing
    own_seed = own_spec.records.get("seed")
    n_rec, n_lev = int(own_spec.records.get("count", 10)), len(own_spec.levels)
    seed_list = parse_seeds(",".join(str(x) for x in seeds) if isinstance(seeds, list) else seeds, own_seed,
                            n_rec, n_lev)
    lock = S.FolderLock(out).acquire()       # held over the study, the comparison and the figures
    try:
        spec, name = reference_spec(out, reading, quick, method, rs)
        summary = S.run_study(spec, out, workers, dask, resume, quiet, force=force, keep_mark=True)
        cross = cross_validate(out, seed_list, name, quick, method, rs, workers, dask, resume, quiet, force)
        t1 = time.perf_counter()
        clean_temp(out / "figures")
        cmp = compare_with_paper(summary)
        write_comparison(cmp, out, name, rs[name], cross, spec.records.get("seed"))
        made = _reproduction_figures(spec, summary, out)
        summary["reading"] = {"name": name, **rs[name]}
        summary["comparison_conclusions"] = cmp["conclusions"]
        summary["comparison_scores"] = cmp["scores"]
        summary["cross_validation"] = [{k: c[k] for k in ("seed", "scores", "n_failed", "folder")} |
                                       {"statements": conclusion_flags(c["conclusions"])} for c in cross]
        summary["figures"] = made
        summary["timings"]["comparison_figures_s"] = time.perf_counter() - t1
        summary["timings"]["total_s"] = time.perf_counter() - t0
        S._write_json(out / "summary.json", summary)
        S.done_writing(out)     # the comparison, figures and summary.json written (the mark of run_study)
    finally:
        lock.release()
    return summary


def run_reproduce_cli(a) -> int:
    out = Path(a.output or "out_won2008")
    with S._disk_full(out):
        summary = reproduce(out, a.quick, a.workers, a.dask, a.resume, a.method, force=getattr(a, "force", False),
                            reading=getattr(a, "reading", None), quiet=getattr(a, "quiet", False),
                            seeds=getattr(a, "seeds", None))
    S._print_summary(summary, out)
    r = summary.get("reading", {})
    print(f"reading: {r.get('name')}" + (" (the best-supported reading, docs/reproduction.md; --reading literal "
                                          "for the parameter file as written)" if r.get("default") else "")
          + f": {r.get('doc', '')}")
    if r.get("contradicts"):
        print(f"  against the paper's text: {r['contradicts']}")
    fitted = bool(r.get("fitted"))
    if fitted:
        print(f"  fitted: {r['fitted']} (so Table 2's means are the fitted set; the rest is held out)")
    for k, s in summary.get("comparison_scores", {}).items():
        role = score_role(k, fitted)
        print(f"  {k}: {s['within']}/{s['cells']} cells within +-30 % ({pct(s['fraction'])})"
              + ("" if role == "-" else f" [{role}]"))
    c = summary.get("comparison_conclusions", {})
    if c:
        print(f"the paper's qualitative statements: {c['held']} of {c['of']} hold (details in {out}/comparison.md)")
        for line in statement_lines(c):
            print(line)
    for x in summary.get("cross_validation", []):
        held = sum(x["statements"].values())
        print(f"cross-validation, seed {x['seed']} ({x['n_failed']} failed): "
              + ", ".join(f"{k} {s['within']}/{s['cells']}" for k, s in x["scores"].items() if "mean" in k
                          and k.startswith("table")) + f"; statements {held}/{len(x['statements'])}")
    return 0
