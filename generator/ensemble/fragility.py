"""Fragility of a bridge class (issue 17): generated bridges x records -> component and system
fragility curves.

A *class description* (TOML, :func:`load_class`) holds a layout template (span-count range,
the unit templates, the bearing law sets with their fixed/movable ends), the bridge-level
``[parameters]`` and ``[laws]`` of :mod:`generator.describe.topology`, distributions of some of those
parameters (uniform, normal, lognormal, each optionally truncated; a rank-correlation matrix,
imposed by Iman-Conover), the records (a suite of files: cloud analysis; or SIMQKE suites at
chosen PGA levels), the intensity measures (PGA in g, PGV in m/s, Sa(T1) of each sample's own
linearised first period in g, Sa at a fixed period in g, 5 % damping unless set), the
component demands and the damage states with capacity medians and dispersions per component
(each with its source).

Runner (:func:`run_class`): Latin-hypercube samples of every distribution and of the discrete
choices (span count, law set); one compiled model per distinct layout (span count, law set),
every other sample a run-time parameter vector (nothing recompiled); records paired with the
samples by a Latin permutation (each record used N / n_records times, +-1). Analyses are run in
chunks; each chunk is one JSON file in ``OUT/store/chunks/<fingerprint>.json`` (with a
checksum; written atomically), its fingerprint the sha256 of the analyses' fingerprints (model
hash, parameter vector, record bytes, integrator, demand definitions, :data:`NUMBERS_VERSION`).
``--resume`` keeps every stored chunk whose fingerprint is still planned. Serial, a process pool
(default) or Dask.

Statistics (:func:`analyse`): per component and IM the PSDM ln D = a + b ln IM with the
dispersion beta_D|IM and confidence bands of the median line; the correlation matrix of the
log residuals (joint demand model); component fragilities per damage state (lognormal, median
exp((ln S_c - a) / b), dispersion sqrt(beta_D^2 + beta_c^2) / b); the series-system fragility
by Monte Carlo over the joint demand and independent lognormal capacities, its lognormal fit,
bootstrap confidence bands over the analyses, and the medians against the number of analyses.

Units: demands in m (displacements) or - (ductility, drift ratio); PGA and Sa in g, PGV in m/s.
"""
from __future__ import annotations

import hashlib
import importlib
import io
import json
import math
import os
import re
import sys
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from statistics import NormalDist

import numpy as np

from ..common import parallel
from ..common.constants import G, MAX_PGA  # m/s^2 per g, as Record.scaled_to_pga
from ..common.defaults import fingerprinted_settings, integrator_settings
from ..common.errors import Interrupted, RecordError, StudyError, TopologyError
from ..common.io import clean_temp, fsync_dir, json_text, write_atomic
from ..common.lazy import lazy
from ..common.parallel import check_parent
from ..describe.source import Source, check_ident, check_keys, read_toml
from ..emit.escape import md_cell
from . import engine
from .stats import DEMAND_FLOOR, residuals
from .store import LOCK_NAME, FolderLock, fingerprint, log, read_checked, sha, with_checksum

build_model = lazy("..build.model", __package__)
records_mod = lazy("..motions.records", __package__)
simqke = lazy("..motions.simqke", __package__)
selection = lazy("..motions.selection", __package__)
study = lazy(".study", __package__)
intensity = lazy("..motions.intensity", __package__)
im_compare = lazy(".im_compare", __package__)
tornado = lazy(".tornado", __package__)
topology = lazy("..describe.topology", __package__)
runtime = lazy("..runtime", __package__)
matplotlib = lazy("matplotlib")
plt = lazy("matplotlib.pyplot")

NUMBERS_VERSION = 3      # 3: peaks across kinks checked on the interpolant; 2: the integrator of issue 22 (one input formula, Hairer's first step)
DEFAULT_STATES = ["slight", "moderate", "extensive", "complete"]
DEMANDS = {
    "pier_ductility": ("pier", "-", "peak pier deformation / yield displacement Fy/k (largest pier)"),
    "pier_drift": ("pier", "-", "peak pier deformation / pier height (largest pier)"),
    "bearing_fixed": ("bearing", "m", "peak deformation of the fixed bearings (largest)"),
    "bearing_movable": ("bearing", "m", "peak deformation of the movable bearings (largest)"),
    "abutment_passive": ("abutment", "m", "peak abutment displacement into the backfill (largest)"),
    "abutment_active": ("abutment", "m", "peak abutment displacement away from the backfill (largest)"),
    "joint_closing": ("joint", "m", "peak closing of the joints (largest; positive approaching)"),
    "joint_opening": ("joint", "m", "peak opening of the joints (largest), against the seat"),
}
CAPACITY_MAX = {"pier_ductility": 30.0, "pier_drift": 0.3, "bearing_fixed": 2.0, "bearing_movable": 2.0,
                "abutment_passive": 2.0, "abutment_active": 2.0, "joint_closing": 2.0, "joint_opening": 2.0}
"""The largest capacity median a component of a bridge can have, in its demand's unit (m, or a
ratio): a deformation beyond 2 m, a displacement ductility beyond 30, a drift beyond 0.3 is a unit
slip (mm for m, percent for a ratio), refused naming the key."""
DIST_TYPES = {"uniform": ("low", "high"), "normal": ("mean", "std"), "lognormal": ("median", "beta")}
_ND = NormalDist()


# ---------------------------------------------------------------------------------------
# the class description
# ---------------------------------------------------------------------------------------

@dataclass
class Dist:
    """One sampled parameter: ``type`` uniform (low, high), normal (mean, std), lognormal
    (median, beta = std of ln); optional truncation [lo, hi] (parameter units)."""
    name: str
    type: str
    a: float
    b: float
    truncate: tuple | None = None
    source: str = ""

    def _cdf(self, x: float) -> float:
        if self.type == "uniform":
            return min(1.0, max(0.0, (x - self.a) / (self.b - self.a))) if self.b > self.a else (0.0 if x < self.a else 1.0)
        if self.type == "normal":
            return _ND.cdf((x - self.a) / self.b)
        return _ND.cdf(math.log(x / self.a) / self.b) if x > 0 else 0.0

    def _ppf(self, u: np.ndarray) -> np.ndarray:
        if self.type == "uniform":
            return self.a + u * (self.b - self.a)
        z = np.array([_ND.inv_cdf(float(min(max(x, 1e-15), 1 - 1e-15))) for x in np.ravel(u)]).reshape(np.shape(u))
        if self.type == "normal":
            return self.a + self.b * z
        return self.a * np.exp(self.b * z)

    def ppf(self, u) -> np.ndarray:
        """Inverse CDF of the (truncated) distribution at probabilities ``u`` in (0, 1)."""
        u = np.asarray(u, dtype=float)
        if self.truncate:
            lo, hi = self._cdf(self.truncate[0]), self._cdf(self.truncate[1])
            u = lo + u * (hi - lo)
        x = self._ppf(u)
        if self.truncate:
            x = np.clip(x, self.truncate[0], self.truncate[1])
        return x


@dataclass
class Component:
    """A component: its demand kind, unit and the capacity of each damage state
    (median in the demand's unit, lognormal dispersion), with the source named; capacities
    and sources by law set ('*': every law set without its own table)."""
    name: str
    demand: str
    caps: dict                  # lawset or '*' -> {state: (median, beta)}
    sources: dict               # lawset or '*' -> source
    unit: str = ""
    provenance: dict = None     # lawset or '*' -> {state: {"median"|"beta": ("source"|"assumed", text)}}

    def capacities_for(self, lawset: str | None) -> dict:
        return self.caps.get(lawset, self.caps["*"]) if lawset else self.caps["*"]

    def source_for(self, lawset: str | None) -> str:
        return self.sources.get(lawset, self.sources["*"]) if lawset else self.sources["*"]


@dataclass
class FragilityClass:
    name: str
    file: str
    data: dict                          # the raw description
    span_counts: list
    span_weights: list
    lawsets: dict                       # name -> {"fixed": law, "movable": law, "weight": w}
    pattern: str
    dists: list
    corr: np.ndarray | None
    records: dict
    measures: list                      # [(name, kind, period)]
    primary: str
    damping: float
    components: list
    states: list
    count: int
    quick_count: int
    seed: int
    chunk: int
    integrator: dict
    stats: dict
    text: str = ""
    sha256: str = ""

    def layouts(self) -> list[tuple[int, str]]:
        return [(n, ls) for n in self.span_counts for ls in self.lawsets]


def _num(src: Source, key: str, v, kind: str = "any") -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise src.error(key, f"expected a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise src.error(key, f"expected a finite number, got {v!r}")
    if kind == "pos" and not x > 0:
        raise src.error(key, f"must be positive, got {v!r}")
    if kind == "nonneg" and x < 0:
        raise src.error(key, f"must not be negative, got {v!r}")
    if kind == "prob" and not 0 < x < 1:
        raise src.error(key, f"must lie in (0, 1), got {v!r}")
    return x


# stated maxima of the counts (issue 21: mc = 1e11 ran 80 s, then MemoryError, exit 3): the
# system Monte Carlo holds several (mc x components) float arrays, the plan one dict per analysis
MAX_MC = 1_000_000              # statistics.mc: system Monte Carlo samples
MAX_BOOTSTRAP = 100_000         # statistics.bootstrap: resamples
MAX_ANALYSES = 1_000_000        # analysis.count, analysis.quick, --analyses
MAX_CHUNK = 10_000              # analysis.chunk: analyses per stored chunk file
MAX_RECORDS = 10_000            # records.count: SIMQKE records per level
MIN_ANALYSES = 10               # analyses each demand-model fit (each group) needs


def _int(src: Source, key: str, v, lo: int = 1, hi: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise src.error(key, f"expected an integer >= {lo}, got {v!r}")
    if hi is not None and v > hi:
        raise src.error(key, f"at most {hi:,} (the stated maximum), got {v:,}")
    return int(v)


def _str(src: Source, key: str, v) -> str:
    if not isinstance(v, str):
        raise src.error(key, f"expected a string, got {v!r}")
    return v


TOP_KEYS = {"class", "layout", "lawsets", "parameters", "laws", "distributions", "correlations", "records",
            "intensity", "components", "damage_states", "analysis", "integrator", "statistics"}
_SA_RE = re.compile(r"^Sa\(([0-9]*\.?[0-9]+)\)$")


def parse_measure(src: Source, key: str, m) -> tuple[str, str, float]:
    """'PGA' (g), 'PGV' (m/s), 'Sa(T1)' (g, each sample's own first period) or 'Sa(1.0)' (g, period s)."""
    m = _str(src, key, m)
    if m in ("PGA", "PGV", "CAV", "Arias"):      # CAV, Arias: issue 27
        return (m, m.lower(), 0.0)
    if m == "Sa(T1)":
        return (m, "sa_t1", 0.0)
    g = _SA_RE.match(m)
    if g:
        T = float(g.group(1))
        if not 0.01 <= T <= 10:
            raise src.error(key, f"period {T} s of '{m}' is outside 0.01-10 s")
        return (m, "sa", T)
    raise src.error(key, f"unknown intensity measure '{m}'; use PGA, PGV, CAV, Arias, Sa(T1) or Sa(<period s>)")


PROV_KEYS = {"source", "assumed", "reason", "beta_source", "beta_assumed", "beta_reason"}


def _prov(src: Source, key: str, tbl: dict, pre: str, inherit=None):
    """('source', citation) or ('assumed', reason) of a capacity table's medians (pre '') or
    dispersions (pre 'beta_'), from ``tbl`` or else ``inherit``; a table with neither, an
    empty citation, ``assumed`` without a reason or both at once is one TopologyError (issue 27)."""
    has_s, has_a = f"{pre}source" in tbl, f"{pre}assumed" in tbl
    what = "capacity medians" if not pre else "capacity dispersions"
    if has_s and has_a:
        raise src.error(f"{key}.{pre}source", f"the {what} carry both {pre}source and {pre}assumed: give one")
    if has_s:
        t = _str(src, f"{key}.{pre}source", tbl[f"{pre}source"])
        if not t.strip():
            raise src.error(f"{key}.{pre}source", f"an empty citation: name the paper with its table or page")
        return ("source", t)
    if has_a:
        if tbl[f"{pre}assumed"] is not True:
            raise src.error(f"{key}.{pre}assumed", "expected true (or give a citation in source)")
        r = _str(src, f"{key}.{pre}reason", tbl.get(f"{pre}reason", ""))
        if not r.strip():
            raise src.error(f"{key}.{pre}reason", f"{pre}assumed = true needs {pre}reason = \"why no source\"")
        return ("assumed", r)
    if f"{pre}reason" in tbl:
        raise src.error(f"{key}.{pre}reason", f"a {pre}reason without {pre}assumed = true")
    if inherit is not None:
        return inherit
    raise src.error(key, f"the {what} carry no provenance: give {pre}source = \"citation, table/page\" or "
                    f"{pre}assumed = true with {pre}reason = \"...\"")


def _prov_in(v: dict, pre: str) -> bool:
    return f"{pre}source" in v or f"{pre}assumed" in v


def _component_provenance(src: Source, key: str, c: dict, per: dict, caps: dict, sources: dict) -> dict:
    """lawset or '*' -> {state: {"median"|"beta": (kind, text)}} of one component: every median
    and dispersion cited or assumed (a state's own keys, else its table's); fills ``sources``
    of tables without a ``source`` from their provenance."""
    prov = {}
    for ln, cp in caps.items():
        tbl, k2 = (c, key) if ln == "*" else (per[ln], f"{key}.lawsets.{ln}")
        if not cp:
            continue
        # the table's provenance, unless every state gives its own
        base = {kind: None if all(_prov_in(tbl[s_], pre) for s_ in cp) else _prov(src, k2, tbl, pre)
                for kind, pre in (("median", ""), ("beta", "beta_"))}
        prov[ln] = {s_: {kind: _prov(src, f"{k2}.{s_}", tbl[s_], pre, base[kind])
                         for kind, pre in (("median", ""), ("beta", "beta_"))} for s_ in cp}
        if not sources.get(ln):
            sources[ln] = "; ".join(sorted({f"{v['median'][0]}: {v['median'][1]}" for v in prov[ln].values()}))
    return prov


def assumed_share(fc) -> tuple[int, int]:
    """(assumed values, all values) over every capacity median and dispersion of the class."""
    n = a = 0
    for c in fc.components:
        for ls, st in (c.provenance or {}).items():
            for v in st.values():
                for kind in ("median", "beta"):
                    n += 1
                    a += v[kind][0] == "assumed"
    return a, n


def load_class(path: str | Path, data: dict | None = None, text: str = "") -> FragilityClass:
    """Read and validate a class description (every problem one TopologyError naming file, key, line)."""
    if data is None:
        data, src = read_toml(path)
    else:
        src = Source(str(path), text)
    file = str(path)
    check_keys(src, data, TOP_KEYS, "", required=("class", "layout", "lawsets", "parameters", "laws", "records",
                                                    "components"))
    cl = data["class"]
    check_keys(src, cl, {"name", "title", "doc"}, "class", required=("name",))
    name = check_ident(src, cl["name"], "class.name", "model")
    why = records_mod.title_problem(name)
    if why:
        raise src.error("class.name", why)
    params = data["parameters"]
    if not isinstance(params, dict):
        raise src.error("parameters", "expected a table")
    laws = data["laws"]
    if not isinstance(laws, dict):
        raise src.error("laws", "expected a table of named law instances")
    counts, w, pattern = _class_layout(src, data, laws)
    lawsets = _class_lawsets(src, data, laws)
    dists = _class_distributions(src, data, params)
    corr = _class_correlations(src, data, dists)
    records = _class_records(src, data["records"], file)
    measures, primary, damping = _class_intensity(src, data)
    states = _class_states(src, data)
    comps = _class_components(src, data, states, lawsets)
    an = data.get("analysis", {})
    check_keys(src, an, {"count", "quick", "seed", "chunk"}, "analysis")
    integ, stats = _class_integrator(src, data), _class_statistics(src, data)
    fc = FragilityClass(name=name, file=file, data=data, span_counts=counts, span_weights=w, lawsets=lawsets,
                        pattern=pattern, dists=dists, corr=corr, records=records, measures=measures, primary=primary,
                        damping=damping, components=comps, states=states,
                        count=_int(src, "analysis.count", an.get("count", 1000), 2, MAX_ANALYSES),
                        quick_count=_int(src, "analysis.quick", an.get("quick", 100), 2, MAX_ANALYSES),
                        seed=_int(src, "analysis.seed", an.get("seed", 1), 0),
                        chunk=_int(src, "analysis.chunk", an.get("chunk", 25), 1, MAX_CHUNK), integrator=integ,
                        stats=stats,
                        text=src.text, sha256=hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest())
    for n, ls_ in fc.layouts():     # every layout must build: a bad template is one line here, not in a worker
        layout_network(fc, n, ls_)
    return fc


def _class_layout(src, data: dict, laws: dict) -> tuple[list, list, str]:
    """[layout]: (span counts, their weights, bearing pattern)."""
    lay = data["layout"]
    check_keys(src, lay, {"spans", "span_weights", "bearing_pattern", "abutment", "pier", "span", "deck_joint",
                          "abutment_joint", "doc"}, "layout", required=("spans", "abutment", "pier", "span"))
    sp_ = lay["spans"]
    if not (isinstance(sp_, list) and len(sp_) == 2 and all(isinstance(x, int) and not isinstance(x, bool)
                                                             for x in sp_)) or not 2 <= sp_[0] <= sp_[1] <= 30:
        raise src.error("layout.spans", f"expected [min, max] span counts, 2 <= min <= max <= 30, got {sp_!r}")
    counts = list(range(sp_[0], sp_[1] + 1))
    w = lay.get("span_weights", [1.0] * len(counts))
    if not (isinstance(w, list) and len(w) == len(counts)):
        raise src.error("layout.span_weights", f"expected {len(counts)} weights, one per span count {counts}")
    w = [_num(src, "layout.span_weights", x, "nonneg") for x in w]
    if sum(w) <= 0:
        raise src.error("layout.span_weights", "weights must not all be zero")
    pattern = lay.get("bearing_pattern", "fixed-movable")
    if pattern not in ("fixed-movable", "movable-fixed", "fixed-fixed"):
        raise src.error("layout.bearing_pattern", f"'{pattern}' is not fixed-movable, movable-fixed or fixed-fixed")
    for k, allowed, req in (("abutment", {"mass", "backfill", "foundation"}, ("mass", "backfill")),
                            ("pier", {"cap_mass", "pier", "height", "footing"}, ("cap_mass", "pier", "height")),
                            ("span", {"mass", "length", "seat"}, ("mass",)),
                            ("deck_joint", {"gap", "law"}, ("law",)),
                            ("abutment_joint", {"gap", "law"}, ("law",))):
        if k in lay:
            check_keys(src, lay[k], allowed, f"layout.{k}", required=req)
            for kk in ("backfill", "foundation", "pier", "law"):
                if kk in lay[k] and lay[k][kk] not in laws:
                    raise src.error(f"layout.{k}.{kk}", f"unknown law instance '{lay[k][kk]}'")
    return counts, w, pattern


def _class_lawsets(src, data: dict, laws: dict) -> dict:
    """[lawsets.<name>]: the fixed and movable bearing laws of each group and its weight."""
    ls = data["lawsets"]
    if not isinstance(ls, dict) or not ls:
        raise src.error("lawsets", "expected at least one law set, e.g. [lawsets.steel] fixed = ..., movable = ...")
    lawsets = {}
    for lname, spec in ls.items():
        key = f"lawsets.{lname}"
        check_ident(src, lname, key)
        check_keys(src, spec, {"fixed", "movable", "weight", "doc"}, key, required=("fixed", "movable"))
        for end in ("fixed", "movable"):
            if spec[end] not in laws:
                raise src.error(f"{key}.{end}", f"unknown law instance '{spec[end]}'")
        lawsets[lname] = {"fixed": spec["fixed"], "movable": spec["movable"],
                          "weight": _num(src, f"{key}.weight", spec.get("weight", 1.0), "pos")}
    return lawsets


def _class_distributions(src, data: dict, params: dict) -> list:
    """[distributions.<param>]: the sampled parameters."""
    dists = []
    for pname, d in (data.get("distributions") or {}).items():
        key = f"distributions.{pname}"
        if pname not in params:
            raise src.error(key, f"distribution of '{pname}', which [parameters] does not define")
        t = d.get("type") if isinstance(d, dict) else None
        if t not in DIST_TYPES:
            raise src.error(f"{key}.type", f"unknown distribution type {t!r}; use uniform, normal or lognormal")
        a_k, b_k = DIST_TYPES[t]
        check_keys(src, d, {"type", a_k, b_k, "truncate", "source"}, key, required=(a_k, b_k))
        a = _num(src, f"{key}.{a_k}", d[a_k], "pos" if t == "lognormal" else "any")
        b = _num(src, f"{key}.{b_k}", d[b_k], "nonneg")
        if t == "uniform" and b < a:
            raise src.error(f"{key}.high", f"high {b} is below low {a}")
        if t != "uniform" and b == 0:
            raise src.error(f"{key}.{b_k}", "must be positive (use a fixed parameter value for no scatter)")
        tr = d.get("truncate")
        if tr is not None:
            if not (isinstance(tr, list) and len(tr) == 2):
                raise src.error(f"{key}.truncate", "expected [low, high]")
            tr = (_num(src, f"{key}.truncate", tr[0]), _num(src, f"{key}.truncate", tr[1]))
            if not tr[0] < tr[1]:
                raise src.error(f"{key}.truncate", f"low {tr[0]} must be below high {tr[1]}")
            if t == "lognormal" and tr[0] < 0:
                raise src.error(f"{key}.truncate", "a lognormal variable cannot be truncated below 0")
        src_txt = _str(src, f"{key}.source", d.get("source", ""))
        dist = Dist(pname, t, a, b, tr, src_txt)
        if tr and not (dist._cdf(tr[1]) - dist._cdf(tr[0]) > 1e-9):
            raise src.error(f"{key}.truncate", "the truncation interval holds no probability")
        dists.append(dist)
    return dists


def _class_correlations(src, data: dict, dists: list):
    """[correlations]: the correlation matrix of the sampled parameters (None: independent)."""
    corr = None
    if "correlations" in data:
        c = data["correlations"]
        check_keys(src, c, {"names", "matrix", "source"}, "correlations", required=("names", "matrix"))
        names = c["names"]
        dn = [d.name for d in dists]
        if not isinstance(names, list) or len(set(names)) != len(names):
            raise src.error("correlations.names", "expected a list of distinct parameter names")
        for n in names:
            if n not in dn:
                raise src.error("correlations.names", f"'{n}' has no [distributions] entry")
        M = c["matrix"]
        if not (isinstance(M, list) and len(M) == len(names) and all(isinstance(r, list) and len(r) == len(names) for r in M)):
            raise src.error("correlations.matrix", f"expected a {len(names)} x {len(names)} matrix")
        R = np.array([[_num(src, "correlations.matrix", x) for x in r] for r in M])
        if not np.allclose(R, R.T) or not np.allclose(np.diag(R), 1) or np.any(np.abs(R) > 1):
            raise src.error("correlations.matrix", "must be symmetric, with a unit diagonal and entries in [-1, 1]")
        if np.min(np.linalg.eigvalsh(R)) <= 1e-10:
            raise src.error("correlations.matrix", "is not positive definite")
        corr = np.eye(len(dists))
        for i, a in enumerate(names):
            for j, b in enumerate(names):
                corr[dn.index(a), dn.index(b)] = R[i, j]
    return corr


def _class_records(src, rec, file: str) -> dict:
    """[records]: SIMQKE records (a recipe) or a folder of record files, every one read now."""
    srcname = rec.get("source") if isinstance(rec, dict) else None
    if srcname == "simqke":
        return _class_records_simqke(src, rec)
    if srcname == "files":
        return _class_records_files(src, rec, file)
    raise src.error("records.source", f"unknown record source {srcname!r}; use 'simqke' or 'files'")


def _class_records_simqke(src, rec: dict) -> dict:
    check_keys(src, rec, {"source", "spectrum", "soil", "levels", "count", "seed", "duration", "dt", "damping",
                          "doc"}, "records", required=("levels",))
    why = simqke.target_problem(rec.get("spectrum", "moct2005"), rec.get("soil", "I"))
    if why:
        raise src.error("records", why)
    lv = rec["levels"]
    if not (isinstance(lv, list) and lv) or len(lv) > 100:
        raise src.error("records.levels", "expected a list of 1 to 100 PGA levels (g)")
    if any(isinstance(x, (int, float)) and not isinstance(x, bool) and x > MAX_PGA for x in lv):
        raise src.error("records.levels", f"a PGA level above {MAX_PGA:g} g is not an earthquake")
    if len({x for x in lv if isinstance(x, (int, float))}) < len(lv) and all(isinstance(x, (int, float)) for x in lv):
        # as a study refuses it (red team): the suite of that level would be drawn twice
        raise src.error("records.levels", "a level is listed twice")
    records = {"source": "simqke", "spectrum": rec.get("spectrum", "moct2005"), "soil": _str(src, "records.soil", rec.get("soil", "I")),
               "levels": [_num(src, "records.levels", x, "pos") for x in lv],
               "count": _int(src, "records.count", rec.get("count", 5), 1, MAX_RECORDS),
               "seed": _int(src, "records.seed", rec.get("seed", 1), 0),
               "duration": _num(src, "records.duration", rec.get("duration", 20.0), "pos"),
               "dt": _num(src, "records.dt", rec.get("dt", 0.01), "pos"),
               "damping": _num(src, "records.damping", rec.get("damping", 0.05), "prob")}
    why = simqke.check_options(records["duration"], records["dt"])
    if why:
        raise src.error("records.dt" if why.startswith("dt ") else "records.duration", why)
    why = engine.seed_overlap(records["count"], len(records["levels"]))
    if why:
        raise src.error("records.count", why)
    return records


def _class_records_files(src, rec: dict, file: str) -> dict:
    check_keys(src, rec, {"source", "path", "pattern", "factors", "doc", "allow_implausible"}, "records",
               required=("path",))
    allow = rec.get("allow_implausible", False)
    if not isinstance(allow, bool):
        raise src.error("records.allow_implausible", "expected true or false (read records whose peak or "
                                                     "interval looks like a unit mistake)")
    folder = (Path(file).parent / _str(src, "records.path", rec["path"])).resolve()
    if not folder.is_dir():
        raise src.error("records.path", f"folder '{folder}' does not exist")
    pat = _str(src, "records.pattern", rec.get("pattern", "*"))
    if "/" in pat or ".." in pat:
        raise src.error("records.pattern", "a file pattern inside records.path (no '/' or '..')")
    files = [str(p) for p in sorted(folder.glob(pat))]
    if "pattern" not in rec:        # without a pattern: record files only (not checksums, READMEs)
        files = [f for f in files if Path(f).suffix.lower() in study.RECORD_SUFFIXES]
    for f in files:                 # a link to a file is followed; a FIFO or device is refused, never skipped
        why = study.record_entry_problem(Path(f))
        if why:
            raise src.error("records.path", f"{f}: {why}")
    if not files:
        raise src.error("records.pattern", f"no record file matches '{pat}' in '{folder}'")
    fac = rec.get("factors", [1.0])
    if not isinstance(fac, list) or not fac:
        raise src.error("records.factors", "expected a list of scale factors")
    factors = [_num(src, "records.factors", x, "pos") for x in fac]
    for f in files:                 # every record read before any analysis: a bad one exits 2 naming it
        r_ = records_mod.read_record(f, allow_implausible=allow)
        if r_.acc.ndim != 1:
            raise src.error("records.path", f"{f}: a multi-support record (several acceleration columns); "
                            "a class study applies one motion to every support")
        # issue 21: factors = [100, 1e6] ran every analysis into a misleading "cm/s^2 read as m/s^2"
        # failure; a scaled record above MAX_PGA is no earthquake (allow_implausible: the override)
        pga = float(np.max(np.abs(r_.acc))) / G if r_.acc.size else 0.0
        if not allow and factors and max(factors) * pga > MAX_PGA:
            raise src.error("records.factors", f"factor {max(factors):g} scales {f} (PGA {pga:.3g} g) to "
                            f"{max(factors) * pga:.3g} g, above the {MAX_PGA:g} g of any earthquake")
    for m in sorted({Path(f).parent / "metadata.csv" for f in files}):    # read at report time: check it now
        if m.exists():
            try:
                selection.read_metadata(m)
            except RecordError as exc:
                raise src.error("records.path", str(exc)) from None
    records = {"source": "files", "files": files, "factors": factors}
    if allow:
        records["allow_implausible"] = True
    return records


def _class_intensity(src, data: dict) -> tuple[list, str, float]:
    """[intensity]: (measures, the primary one, the damping of spectral measures)."""
    im = data.get("intensity", {})
    check_keys(src, im, {"measures", "primary", "damping"}, "intensity")
    ms = im.get("measures", ["PGA", "PGV", "Sa(T1)", "Sa(1.0)"])
    if not isinstance(ms, list) or not ms:
        raise src.error("intensity.measures", "expected a list of intensity measures")
    measures = [parse_measure(src, "intensity.measures", m) for m in ms]
    primary = im.get("primary", measures[0][0])
    if primary not in [m[0] for m in measures]:
        raise src.error("intensity.primary", f"'{primary}' is not one of the measures {[m[0] for m in measures]}")
    damping = _num(src, "intensity.damping", im.get("damping", 0.05), "prob")
    return measures, primary, damping


def _class_states(src, data: dict) -> list[str]:
    """[damage_states]: the names, lightest first."""
    states = data.get("damage_states", {}).get("names", DEFAULT_STATES) if isinstance(data.get("damage_states", {}), dict) else None
    if "damage_states" in data:
        check_keys(src, data["damage_states"], {"names", "source"}, "damage_states", required=("names",))
    if not (isinstance(states, list) and states and all(isinstance(s, str) for s in states)):
        raise src.error("damage_states.names", "expected a list of damage-state names")
    for s in states:
        check_ident(src, s, "damage_states.names")
    dup = sorted({s for s in states if states.count(s) > 1})
    if dup:     # issue 21: a repeated name was blamed on components.<c>.<state> ("unknown key")
        raise src.error("damage_states.names", f"damage state '{dup[0]}' is named twice; each state once, "
                        "lightest first")
    return states


def _class_components(src, data: dict, states: list, lawsets: dict) -> list:
    """[components.<name>]: demand and capacities (per law set), each with its provenance."""
    comps = []
    craw = data["components"]
    if not isinstance(craw, dict) or not craw:
        raise src.error("components", "expected at least one component table")
    for cname, c in craw.items():
        key = f"components.{cname}"
        check_ident(src, cname, key)
        check_keys(src, c, {"demand", "doc", "lawsets", *PROV_KEYS, *states}, key, required=("demand",))
        if c["demand"] not in DEMANDS:
            raise src.error(f"{key}.demand", f"unknown demand '{c['demand']}'; use one of {', '.join(DEMANDS)}")

        def caps_of(tbl, k):
            caps = {}
            for s in states:
                if s in tbl:
                    v = tbl[s]
                    check_keys(src, v, {"median", "beta", *PROV_KEYS}, f"{k}.{s}", required=("median", "beta"))
                    caps[s] = (_num(src, f"{k}.{s}.median", v["median"], "pos"),
                               _num(src, f"{k}.{s}.beta", v["beta"], "nonneg"))
                    top = CAPACITY_MAX.get(c["demand"], math.inf)    # a demand without a bound: none
                    if caps[s][0] > top:     # red team: bearing capacities of 6/20/40/255 (mm in a file in m) ran
                        unit = DEMANDS[c["demand"]][1]
                        raise src.error(f"{k}.{s}.median", f"capacity {caps[s][0]:g} {unit} is beyond any "
                                        f"{DEMANDS[c['demand']][0]} of a bridge (at most {top:g} {unit}): "
                                        + ("a deformation in mm? (the file's lengths are m)" if unit == "m" else
                                           "a percentage? (give the ratio)"))
            # a heavier damage state needs a larger demand (issue 21: slight 0.454 g above moderate
            # 0.227 g was written as it came): the medians rise strictly in damage_states.names order
            given = [s for s in states if s in caps]
            for lo_s, hi_s in zip(given, given[1:]):
                if not caps[hi_s][0] > caps[lo_s][0]:
                    raise src.error(f"{k}.{hi_s}.median",
                                    f"capacity {caps[hi_s][0]:g} is not above the {lo_s} median {caps[lo_s][0]:g}: "
                                    f"the medians must increase with the damage state ({' < '.join(given)})")
            return caps

        caps = {"*": caps_of(c, key)}
        sources = {"*": _str(src, f"{key}.source", c.get("source", ""))}
        per = c.get("lawsets", {})
        if not isinstance(per, dict):
            raise src.error(f"{key}.lawsets", "expected tables of capacities per law set")
        for ln, tbl in per.items():
            k2 = f"{key}.lawsets.{ln}"
            if ln not in lawsets:
                raise src.error(k2, f"unknown law set '{ln}'; defined: {', '.join(lawsets)}")
            check_keys(src, tbl, {*PROV_KEYS, *states}, k2)
            caps[ln] = caps_of(tbl, k2)
            sources[ln] = _str(src, f"{k2}.source", tbl.get("source", ""))   # issue 27: its own, not inherited
        for ln in lawsets:
            if not caps.get(ln, caps["*"]):
                raise src.error(key, f"no capacity for any damage state ({', '.join(states)}) for law set '{ln}'")
        prov = _component_provenance(src, key, c, per, caps, sources)   # issue 27
        comps.append(Component(cname, c["demand"], caps, sources, DEMANDS[c["demand"]][1], prov))
    return comps


def _class_integrator(src, data: dict) -> dict:
    """[integrator]: method and tolerances (the study's defaults where not given)."""
    it = data.get("integrator", {})
    check_keys(src, it, {"method", "rtol", "atol", "dt"}, "integrator")
    if it.get("method", "dopri5") not in ("dopri5", "rk4"):
        raise src.error("integrator.method", f"unknown method {it.get('method')!r}; dopri5 or rk4")
    for k in ("rtol", "atol", "dt"):
        if k in it:
            _num(src, f"integrator.{k}", it[k], "pos")
    if "rtol" in it and not it["rtol"] < 1:
        raise src.error("integrator.rtol", f"a relative tolerance must be below 1, got {it['rtol']!r}")
    integ = {k: v for k, v in integrator_settings(it).items() if k != "hmax"}
    return integ


def _class_statistics(src, data: dict) -> dict:
    """[statistics]: bootstrap and Monte Carlo sizes, confidence, the IM range of the curves."""
    st = data.get("statistics", {})
    check_keys(src, st, {"bootstrap", "mc", "confidence", "im_range", "seed"}, "statistics")
    stats = {"bootstrap": _int(src, "statistics.bootstrap", st.get("bootstrap", 200), 0, MAX_BOOTSTRAP),
             "mc": _int(src, "statistics.mc", st.get("mc", 20000), 100, MAX_MC),
             "confidence": _num(src, "statistics.confidence", st.get("confidence", 0.9), "prob"),
             "seed": _int(src, "statistics.seed", st.get("seed", 7), 0)}
    rng_ = st.get("im_range", [0.01, 3.0])
    if not (isinstance(rng_, list) and len(rng_) == 2):
        raise src.error("statistics.im_range", "expected [low, high] of the primary IM")
    lo, hi = (_num(src, "statistics.im_range", x, "pos") for x in rng_)
    if not lo < hi:
        raise src.error("statistics.im_range", "low must be below high")
    stats["im_range"] = [lo, hi]
    return stats


# ---------------------------------------------------------------------------------------
# layouts
# ---------------------------------------------------------------------------------------

def layout_dict(fc: FragilityClass, n_spans: int, lawset: str) -> dict:
    """The bridge-level description (a dict for :func:`generator.describe.topology.load_dict`) of the
    class's layout with ``n_spans`` spans and the bearing laws of ``lawset``: units A1, P1 ..
    P(n-1), A2; span Si on the units either side, its bearings by the pattern (fixed-movable:
    fixed at the left end); joints at the abutments and between spans."""
    d = fc.data
    lay = d["layout"]
    L = fc.lawsets[lawset]
    end = {"fixed": L["fixed"], "movable": L["movable"]}
    pat = fc.pattern.split("-")
    units = [{"name": "A1", "type": "abutment", "side": "left", **lay["abutment"]}]
    for i in range(1, n_spans):
        units.append({"name": f"P{i}", "type": "pier", "footing": "fixed", **lay["pier"]})
    units.append({"name": "A2", "type": "abutment", "side": "right", **lay["abutment"]})
    names = [u["name"] for u in units]
    spans = []
    for i in range(n_spans):
        s = {"name": f"S{i + 1}", "left": names[i], "right": names[i + 1], "mass": lay["span"]["mass"],
             "bearings": [end[pat[0]], end[pat[1]]]}
        for k in ("length", "seat"):
            if k in lay["span"]:
                s[k] = lay["span"][k]
        spans.append(s)
    joints = []
    for a, b, kind in ([("A1", "S1", "abutment_joint")] + [(f"S{i}", f"S{i + 1}", "deck_joint") for i in range(1, n_spans)]
                       + [(f"S{n_spans}", "A2", "abutment_joint")]):
        if kind in lay:
            joints.append({"between": [a, b], **lay[kind]})
    return {"model": {"name": f"{fc.name}_{n_spans}s_{lawset}", "level": "bridge", "excitation": "uniform",
                      "title": f"{fc.name}: {n_spans} spans, {lawset} bearings"},
            "parameters": d["parameters"], "laws": d["laws"], "units": units, "spans": spans, "joints": joints}


def layout_network(fc: FragilityClass, n_spans: int, lawset: str):
    try:
        return topology.load_dict(layout_dict(fc, n_spans, lawset), fc.file, text=fc.text)
    except TopologyError as exc:
        key = exc.key or ""
        if re.match(r"(units|spans|joints)\[", key):     # generated keys: name the template instead
            part = {"u": "layout.pier / layout.abutment", "s": "layout.span / lawsets", "j": "layout.*_joint"}[key[0]]
            raise TopologyError(f"{exc.problem} (generated {n_spans}-span '{lawset}' layout, {key})", fc.file,
                                part) from None
        raise


# ---------------------------------------------------------------------------------------
# sampling
# ---------------------------------------------------------------------------------------

def lhs_uniform(n: int, k: int, rng) -> np.ndarray:
    """n x k Latin-hypercube sample of U(0, 1): one point in each of n equal strata per column."""
    u = (np.argsort(rng.random((n, k)), axis=0) + rng.random((n, k))) / n
    return u


def van_der_waerden(n: int) -> np.ndarray:
    return np.array([_ND.inv_cdf((i + 1) / (n + 1)) for i in range(n)])


def iman_conover(x: np.ndarray, target: np.ndarray, rng) -> np.ndarray:
    """Rearrange each column of ``x`` (n x k) so that its rank correlation approaches ``target``
    (Iman & Conover 1982); the values of each column (the marginals) are kept exactly."""
    n, k = x.shape
    if k < 2 or np.allclose(target, np.eye(k)):
        return x
    sub = [j for j in range(k) if np.any(np.abs(np.delete(target[j], j)) > 0)]
    if len(sub) < k:        # only the correlated columns are rearranged (the others stay independent)
        out = x.copy()
        out[:, sub] = iman_conover(x[:, sub], target[np.ix_(sub, sub)], rng)
        return out
    if n <= k + 1:
        raise StudyError(f"{n} samples are too few to impose a {k} x {k} rank correlation (need more than {k + 1})")
    s = van_der_waerden(n)
    S = np.column_stack([rng.permutation(s) for _ in range(k)])
    E = np.corrcoef(S, rowvar=False)
    P = np.linalg.cholesky(target)
    Q = np.linalg.cholesky(E)
    T = S @ np.linalg.inv(Q).T @ P.T
    out = np.empty_like(x)
    for j in range(k):
        ranks = np.argsort(np.argsort(T[:, j]))
        out[:, j] = np.sort(x[:, j])[ranks]
    return out


def rank_corr(x: np.ndarray) -> np.ndarray:
    """Spearman rank-correlation matrix of the columns of x."""
    r = np.argsort(np.argsort(x, axis=0), axis=0).astype(float)
    return np.corrcoef(r, rowvar=False)


def _categorical(u: np.ndarray, weights) -> np.ndarray:
    c = np.cumsum(weights) / np.sum(weights)
    return np.minimum(np.searchsorted(c, u, side="right"), len(weights) - 1)


def sample_class(fc: FragilityClass, n: int, seed: int | None = None) -> dict:
    """The n samples of the class: 'params' (n x k, columns ``names``), 'spans', 'lawset'
    (indices) and 'record' (index into the record list, a Latin permutation)."""
    rng = np.random.default_rng(fc.seed if seed is None else seed)
    k = len(fc.dists)
    U = lhs_uniform(n, k + 3, rng)
    X = np.column_stack([d.ppf(U[:, j]) for j, d in enumerate(fc.dists)]) if k else np.zeros((n, 0))
    if fc.corr is not None and k > 1:
        X = iman_conover(X, fc.corr, rng)
    spans = np.array(fc.span_counts)[_categorical(U[:, k], fc.span_weights)]
    names = list(fc.lawsets)
    lawset = _categorical(U[:, k + 1], [fc.lawsets[x]["weight"] for x in names])
    return {"names": [d.name for d in fc.dists], "params": X, "spans": spans, "lawset": lawset,
            "lawset_names": names, "u_record": U[:, k + 2]}


def pair_records(u: np.ndarray, n_rec: int) -> np.ndarray:
    """Latin pairing: sample i gets record floor(u_i n_rec), u a Latin-hypercube column, so that
    every record is used n / n_rec times (+-1) and the pairing is random."""
    return np.minimum((np.asarray(u) * n_rec).astype(int), n_rec - 1)


# ---------------------------------------------------------------------------------------
# records and intensity measures
# ---------------------------------------------------------------------------------------

def record_list(fc: FragilityClass, out: Path, workers: int = 1, quiet: bool = True, ex=None) -> list[dict]:
    """The class's records: [{'file', 'factor', 'level', 'sha256'}]; SIMQKE suites are generated
    (once: a record whose checksum file matches is kept) into OUT/records/ with the study's
    recipe (:func:`.engine.simqke_recipe`), on ``ex`` (else a pool of ``workers``), and written
    here."""
    r = fc.records
    if r["source"] == "files":
        out_l = []
        for f in r["files"]:
            h = sha(Path(f).read_bytes())
            for fac in r["factors"]:
                out_l.append({"file": f, "factor": fac, "level": None, "sha256": h,
                              **({"allow_implausible": True} if r.get("allow_implausible") else {})})
        return out_l
    jobs, out_l = [], []
    for li, lev in enumerate(r["levels"]):
        for i in range(r["count"]):
            recipe = engine.simqke_recipe(r, r["levels"], li, i)
            p = engine.recipe_path(out, recipe, li, i)
            if not engine.record_ok(p):
                jobs.append((recipe, str(p)))
            out_l.append({"file": str(p), "factor": 1.0, "level": lev})
    (out / "records").mkdir(parents=True, exist_ok=True)
    (out / "store").mkdir(parents=True, exist_ok=True)
    if jobs and ex is not None:
        engine.generate_records(ex, jobs, fc.name, quiet)
    elif jobs:
        with parallel.open_executor(workers) as own:
            engine.generate_records(own, jobs, fc.name, quiet)
    for x in out_l:
        x["sha256"] = sha(Path(x["file"]).read_bytes())
    return out_l


def record_measures(acc: np.ndarray, dt: float, measures, damping: float) -> dict:
    """Record-only intensity measures by :mod:`..motions.intensity`: PGA (g), PGV (m/s,
    trapezoidal velocity), Sa(T) (g), CAV and Arias (m/s)."""
    out = {}
    for name, kind, T in measures:
        if kind == "sa":
            out[name] = intensity.sa(acc, dt, T, damping)
        elif kind in ("pga", "pgv", "cav", "arias"):
            out[name] = getattr(intensity, kind)(acc, dt)
    return out


# ---------------------------------------------------------------------------------------
# the worker side
# ---------------------------------------------------------------------------------------

_MODELS: dict = {}
_RECORDS: dict = {}


def _load_model(m: dict, bundle: dict | None = None):
    """A layout's compiled model: from the bundle the client sent (a Dask worker: installed
    into its own cache), else from the library the runner built."""
    if bundle is not None:
        return engine.model_from_bundle(bundle)
    key = m["lib"]
    if key not in _MODELS:
        _MODELS[key] = build_model.load_prebuilt(m["lib"], m["metadata"])
    return _MODELS[key]


def _first_column(r, factor: float):
    acc = r.acc if r.acc.ndim == 1 else r.acc[:, 0]
    return np.ascontiguousarray(acc * factor), r.dt, r.t0


def _load_record(f: str, factor: float, allow_implausible: bool = False, rec=None):
    """(acc (m/s^2, scaled by ``factor``), dt, t0) of a record file, or of the Record ``rec``
    the client sent (a remote worker reads no client path)."""
    if rec is not None:
        return _first_column(rec, factor)
    key = (f, factor, allow_implausible)
    if key not in _RECORDS:
        _RECORDS[key] = _first_column(records_mod.read_record(f, allow_implausible=allow_implausible), factor)
        if len(_RECORDS) > 400:
            _RECORDS.pop(next(iter(_RECORDS)))
    return _RECORDS[key]


def demand_values(peaks: dict, demands: list, params: dict) -> dict:
    """Component demands of one analysis from the output peaks ({output: (max, min)}, m)."""
    out = {}
    for d in demands:
        kind, vals = d["kind"], []
        for o in d["outputs"]:
            mx, mn = peaks[o["output"]]
            if kind in ("pier_ductility", "pier_drift"):
                v = max(abs(mx), abs(mn)) / (params[o["fy"]] / params[o["k"]] if kind == "pier_ductility" else params[o["h"]])
            elif kind in ("bearing_fixed", "bearing_movable"):
                v = max(abs(mx), abs(mn))
            elif kind in ("abutment_passive", "joint_closing"):
                v = max(mx, 0.0)
            else:                        # abutment_active, joint_opening
                v = max(-mn, 0.0)
            vals.append(v)
        out[d["name"]] = max(vals) if vals else 0.0
    return out


def _one(chunk: dict, a: dict, shipped: dict | None) -> dict:
    """One analysis of a chunk: its demands and intensity measures."""
    it = chunk["integrator"]
    m = chunk["models"][a["layout"]]
    cm = _load_model(m, shipped["models"][a["layout"]]) if shipped else _load_model(m)
    acc, dt, t0r = _load_record(a["record_file"], a["factor"], a.get("allow_implausible", False),
                                shipped["records"][a["record_file"]] if shipped else None)
    if a.get("record_samples_sha256") and engine.samples_sha(acc) != a["record_samples_sha256"]:
        raise RecordError(f"{a['record_file']}: the record changed after the analyses were planned (its "
                          "samples differ from those the plan measured): run the class again")
    opts = runtime.Options(method=it["method"], rtol=it["rtol"], atol=it["atol"], dt=it["dt"],
                           hmax=it.get("hmax", 0.0), handle_sigint=False)
    r = cm.simulate(acc, dt, opts, params=a["overrides"], t0=t0r,
                    allow_implausible=bool(a.get("allow_implausible", False)))
    peaks = {}
    for d in m["demands"]:
        for o in d["outputs"]:
            p = r.peak(o["output"])
            peaks[o["output"]] = (p["max"], p["min"])
    ims = dict(a["record_ims"])
    if a.get("T1"):
        ims["Sa(T1)"] = intensity.sa(acc, dt, a["T1"], chunk["damping"])
    return {"demands": demand_values(peaks, m["demands"], a["values"]), "ims": ims, "steps": r.stats.get("steps", 0)}


def run_chunk(chunk: dict, shipped: dict | None = None) -> dict:
    """Run the analyses of one chunk (safe in a worker; ``shipped``: the model bundles and
    Records a Dask worker gets from the client); returns the chunk result."""
    check_parent()
    t0 = time.perf_counter()
    res = []
    for a in chunk["analyses"]:
        head = {"i": a["i"], "fingerprint": a["fingerprint"]}
        try:
            res.append({**head, **_one(chunk, a, shipped)})
        except (Interrupted, KeyboardInterrupt):
            raise
        except Exception as exc:    # noqa: BLE001 - a failed analysis is reported, the others go on
            res.append({**head, "error": f"{type(exc).__name__}: {exc}"})
    return {"fingerprint": chunk["fingerprint"], "results": res, "wall_s": time.perf_counter() - t0,
            "pid": os.getpid()}


# ---------------------------------------------------------------------------------------
# the runner
# ---------------------------------------------------------------------------------------

def _demand_plan(fc: FragilityClass, cm, n_spans: int, lawset: str) -> list:
    """Which outputs each component demand reads in this layout."""
    names = set(cm.output_names)
    pat = fc.pattern.split("-")
    plan = []
    for c in fc.components:
        outs = []
        if c.demand.startswith("pier"):
            lay = fc.data["layout"]["pier"]
            law = fc.data["laws"][lay["pier"]]
            for i in range(1, n_spans):
                o = {"output": f"pier.P{i}.deformation"}
                if c.demand == "pier_ductility":
                    k, fy = law.get("k"), law.get("Fy")
                    if not (isinstance(k, str) and isinstance(fy, str) and k in fc.data["parameters"]
                            and fy in fc.data["parameters"]):
                        raise TopologyError("pier_ductility needs the pier law's k and Fy to be parameter names",
                                            fc.file, f"components.{c.name}.demand")
                    o.update(k=k, fy=fy)
                else:
                    h = lay["height"]
                    if not (isinstance(h, str) and h in fc.data["parameters"]):
                        raise TopologyError("pier_drift needs layout.pier.height to be a parameter name", fc.file,
                                            f"components.{c.name}.demand")
                    o["h"] = h
                outs.append(o)
        elif c.demand.startswith("bearing"):
            want = c.demand.split("_")[1]
            units = ["A1"] + [f"P{i}" for i in range(1, n_spans)] + ["A2"]
            for i in range(n_spans):
                for j, un in enumerate((units[i], units[i + 1])):
                    if pat[j] == want:
                        outs.append({"output": f"bearing.S{i + 1}.{un}.deformation"})
        elif c.demand.startswith("abutment"):
            outs = [{"output": f"backfill.{a}.deformation"} for a in ("A1", "A2")]
        else:
            outs = [{"output": n} for n in sorted(names) if n.startswith("joint.") and n.count(".") == 1]
        for o in outs:
            if o["output"] not in names:
                raise TopologyError(f"the {n_spans}-span '{lawset}' layout has no output '{o['output']}'",
                                    fc.file, f"components.{c.name}.demand")
        plan.append({"name": c.name, "kind": c.demand, "outputs": outs})
    return plan


_BUILT: dict = {}

DOMAIN_TAIL = 1e-6
"""The tail probability at each end of a sampled parameter's distribution that must lie inside
the domains of the laws it feeds (:func:`check_distribution_domains`)."""


def check_distribution_domains(fc: FragilityClass, models: dict, base: dict) -> None:
    """Each sampled parameter's DOMAIN_TAIL and 1 - DOMAIN_TAIL quantiles, the others at their
    class values, through the load-time checks of every layout that reads it: a distribution
    whose samples leave a law's domain is refused naming ``distributions.<name>`` (red team: an
    untruncated normal(0.045, 0.05) damping ratio, 18 % of it negative, ran; the analyses of
    those samples failed at run time and the curves were fitted on the others, exit 0)."""
    for d in fc.dists:
        ends = [float(x) for x in d.ppf([DOMAIN_TAIL, 1.0 - DOMAIN_TAIL])]
        for m in models.values():
            cm = m["_cm"]
            if d.name not in cm.param_names:
                continue
            p = dict(m["defaults"])
            p.update({k: float(v) for k, v in base.items() if k in p})
            for x in ends:
                try:
                    cm.check_params([x if n == d.name else p[n] for n in cm.param_names], key=f"distributions.{d.name}")
                except TopologyError as e:
                    raise TopologyError(f"its {d.type} distribution reaches {x:.6g} (the {DOMAIN_TAIL:g} or "
                                        f"{1 - DOMAIN_TAIL:g} quantile) outside a law's domain: {e.problem}; truncate "
                                        "it to the domain (truncate = [low, high])", fc.file,
                                        f"distributions.{d.name}") from None


def build_layouts(fc: FragilityClass, needed, store: Path) -> dict:
    """Compile each needed layout once (build cache); returns layout key -> model info."""
    models = {}
    for n, ls in needed:
        key = f"{n}:{ls}"
        net = layout_network(fc, n, ls)
        cm = build_model.compile_network(net, energy=False)
        md = cm.ir.metadata()
        models[key] = {"lib": str(cm.path), "metadata": md, "model_hash": cm.ir.model_hash(),
                       "demands": _demand_plan(fc, cm, n, ls), "param_names": cm.param_names,
                       "defaults": cm.defaults(), "_cm": cm}
        _BUILT[key] = cm
    return models


def plan(fc: FragilityClass, n: int, out: Path, workers: int = 1, quiet: bool = True, ex=None) -> dict:
    """Samples, layouts (compiled), records, intensity measures and the chunks to run
    (records generated on ``ex``, else on a pool of ``workers``)."""
    S = sample_class(fc, n)
    needed = sorted({(int(S["spans"][i]), S["lawset_names"][S["lawset"][i]]) for i in range(n)})
    t0 = time.perf_counter()
    models = build_layouts(fc, needed, out / "store")
    t_build = time.perf_counter() - t0
    base = {k: float(v["value"]) if isinstance(v, dict) else float(v) for k, v in fc.data["parameters"].items()}
    check_distribution_domains(fc, models, base)       # before any record is written
    recs = record_list(fc, out, workers, quiet, ex)
    rec_idx = pair_records(S["u_record"], len(recs))
    rims, rsha = [], []
    for r in recs:
        acc, dt, _ = _load_record(r["file"], r["factor"], r.get("allow_implausible", False))
        rims.append(record_measures(acc, dt, fc.measures, fc.damping))
        rsha.append(engine.samples_sha(acc))
    want_t1 = any(k == "sa_t1" for _, k, _ in fc.measures)
    analyses = []
    for i in range(n):
        lk = f"{int(S['spans'][i])}:{S['lawset_names'][S['lawset'][i]]}"
        m = models[lk]
        vals = dict(base)
        vals.update({nm: float(S["params"][i, j]) for j, nm in enumerate(S["names"])})
        over = {k: vals[k] for k in S["names"] if k in m["param_names"]}
        T1 = 0.0
        if want_t1:
            T1 = float(m["_cm"].symbolic.modal(over)[0][0])
        r = recs[rec_idx[i]]
        fp = fingerprint({"numbers": NUMBERS_VERSION, "model": m["model_hash"], "params": over,
                          "record": r["sha256"], "factor": r["factor"], "integrator": fingerprinted_settings(fc.integrator),
                          "demands": m["demands"], "vals": {k: vals[k] for k in sorted(vals)},
                          "measures": fc.measures, "damping": fc.damping})
        analyses.append({"i": i, "layout": lk, "overrides": over, "values": vals, "record": int(rec_idx[i]),
                         "record_file": r["file"], "factor": r["factor"], "record_ims": rims[rec_idx[i]],
                         "record_samples_sha256": rsha[rec_idx[i]],
                         "T1": T1, "fingerprint": fp, "spans": int(S["spans"][i]),
                         "lawset": S["lawset_names"][S["lawset"][i]],
                         **({"allow_implausible": True} if r.get("allow_implausible") else {})})
    chunks = []
    for c0 in range(0, n, fc.chunk):
        part = analyses[c0:c0 + fc.chunk]
        fp = fingerprint([a["fingerprint"] for a in part])
        used = {a["layout"] for a in part}
        chunks.append({"fingerprint": fp, "analyses": part, "integrator": fc.integrator, "damping": fc.damping,
                       "models": {k: {kk: vv for kk, vv in models[k].items() if kk != "_cm"} for k in used}})
    return {"samples": S, "records": recs, "analyses": analyses, "chunks": chunks, "models": models,
            "build_s": t_build, "n_builds": len(needed)}


_checked = with_checksum


def _chunk_args(ex):
    """The argument sets of the chunks: (chunk,) locally; on Dask also the model bundles and
    the Records of the chunk, each scattered once (models and records travel as content)."""
    if not ex.remote:
        return lambda c: (c,)
    bundles: dict = {}
    recs: dict = {}

    def args(c):
        for k, m in c["models"].items():
            if k not in bundles:
                b = engine.model_bundle(m["lib"], json.dumps(m["metadata"]))
                bundles[k] = ex.share(("model", *engine.bundle_key(b)), b)
        for a in c["analyses"]:
            f = a["record_file"]
            if f not in recs:
                recs[f] = ex.share(("record", f), records_mod.read_record(
                    f, allow_implausible=a.get("allow_implausible", False)))
        files = {a["record_file"] for a in c["analyses"]}
        return c, {"models": {k: bundles[k] for k in c["models"]}, "records": {f: recs[f] for f in files}}
    return args


def _run_chunks(ex, todo: list, cdir: Path, store: Path, quiet: bool) -> float:
    """Run the chunks on ``ex``; the client stores each as it comes back; returns the workers'
    busy time (s)."""
    prog = engine.progress(ex, sum(len(c["analyses"]) for c in todo), "analyses", quiet)
    busy = [0.0]

    def done(res):
        busy[0] += res["wall_s"]
        write_atomic(cdir / f"{res['fingerprint']}.json", json.dumps(_checked(res)) + "\n", durable=False)
        log(store, f"{res['fingerprint']} {len(res['results'])} {res['pid']}")
        prog.step(len(res["results"]))
    args = _chunk_args(ex)
    ex.map(run_chunk, (args(c) for c in todo), done, window=2 * ex.threads())
    fsync_dir(cdir)
    return busy[0]


def _kept_chunks(P: dict, cdir: Path) -> tuple[list, int]:
    todo, kept = [], 0
    for c in P["chunks"]:
        d, _why = read_checked(cdir / f"{c['fingerprint']}.json", c["fingerprint"])
        if d is None:
            todo.append(c)
        else:
            kept += 1
    return todo, kept


def run_class(fc: FragilityClass, out: str | Path, n: int | None = None, workers: int | None = None,
              dask: str | None = None, resume: bool = False, quiet: bool = False, max_chunks: int | None = None,
              statistics: bool = True) -> dict:
    """Run (or resume) the class's analyses into ``out`` and, with ``statistics``, analyse and
    report them; returns the summary. ``max_chunks`` stops after that many new chunks (tests)."""
    out = Path(out)
    n = n or fc.count
    if statistics:              # before the folder: a refused plan leaves nothing behind
        check_group_counts(fc, n, "the analysis count")
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StudyError(f"{out}: cannot create the output folder ({exc.strerror})") from None
    try:
        return _run_class(fc, out, n, workers, dask, resume, quiet, max_chunks, statistics)
    except TopologyError:
        # a class refused when its layouts are built (check_distribution_domains): the folder this run
        # made holds no file yet (the records come after that check): nothing is left behind
        if created and not any(f.is_file() and f.name != LOCK_NAME for f in out.rglob("*")):
            shutil.rmtree(out, ignore_errors=True)
        raise


def _run_class(fc: FragilityClass, out: Path, n: int, workers, dask, resume: bool, quiet: bool, max_chunks,
               statistics: bool) -> dict:
    workers = workers if workers is not None else (os.cpu_count() or 1)
    with FolderLock(out):
        store = out / "store"
        man_p = store / "fragility.json"
        if man_p.exists() and not resume:
            raise StudyError(f"{out} already holds a fragility store; use --resume to continue it or another folder")
        for d in (store, out / "tables", out / "figures", out / "records"):   # a killed run's temporaries
            clean_temp(d)
        clean_temp(out, recursive=False)
        cdir = store / "chunks"
        with parallel.open_executor(workers, dask) as ex:
            kind, n_workers = ex.kind, ex.n_workers()
            try:
                t0 = time.perf_counter()
                P = plan(fc, n, out, workers, quiet, ex)
                t_plan = time.perf_counter() - t0
                write_atomic(man_p, json.dumps(_checked({"class": fc.name, "class_sha256": fc.sha256, "analyses": n,
                                                         "chunks": sorted({c["fingerprint"] for c in P["chunks"]}),
                                                         "numbers": NUMBERS_VERSION}), indent=1))
                cdir.mkdir(parents=True, exist_ok=True)
                todo, kept = _kept_chunks(P, cdir)
                todo = todo[:max_chunks] if max_chunks is not None else todo
                n_todo = sum(len(c["analyses"]) for c in todo)
                if not quiet and kept:
                    sys.stderr.write(f"resume: {kept} chunks kept, {len(todo)} to run\n")
                t0 = time.perf_counter()
                busy = _run_chunks(ex, todo, cdir, store, quiet)
                t_run = time.perf_counter() - t0
            except KeyboardInterrupt:
                raise Interrupted(f"interrupted: the finished chunks are in the store {out}; --resume "
                                  "continues") from None
        results = load_results(out, P)
        summary = {"class": fc.name, "analyses": n, "stored": len(results), "new_analyses": n_todo,
                   "chunks_kept": kept, "n_builds": P["n_builds"], "build_s": P["build_s"], "plan_s": t_plan,
                   "run_s": t_run, "per_analysis_ms": 1000 * busy / n_todo if n_todo else None,
                   "analyses_per_s": n_todo / t_run if n_todo and t_run > 0 else None,
                   "workers": n_workers if kind == "pool" else (1 if kind == "serial" else "dask"),
                   "failed": sum(1 for r in results if "error" in r)}
        if statistics and len(results) == n:
            As = [analyse(fc, results, g) for g in groups_of(fc)]
            summary.update(report(fc, As, out, summary))
        write_atomic(out / "summary.json", json_text(summary, indent=1, default=float))
        return summary


def load_results(out: Path, P: dict) -> list[dict]:
    """The stored results of the planned analyses, in sample order (a chunk not stored: absent)."""
    res = []
    for c in P["chunks"]:
        d, _ = read_checked(Path(out) / "store" / "chunks" / f"{c['fingerprint']}.json", c["fingerprint"])
        if d is None:
            continue
        byi = {r["i"]: r for r in d["results"]}
        for a in c["analyses"]:
            r = byi.get(a["i"])
            if r is not None:
                res.append({**r, "spans": a["spans"], "lawset": a["lawset"], "T1": a["T1"],
                            "record_file": a["record_file"]})
    return res


# ---------------------------------------------------------------------------------------
# statistics
# ---------------------------------------------------------------------------------------

def ncdf(x):
    x = np.asarray(x, dtype=float)
    return 0.5 * np.vectorize(math.erfc)(-x / math.sqrt(2))


@dataclass
class PSDM:
    """ln D = a + b ln IM + beta eps (least squares); D in the demand's unit, IM in its own."""
    a: float
    b: float
    beta: float
    n: int
    xbar: float
    sxx: float
    se_a: float
    se_b: float

    def median(self, im):
        return np.exp(self.a + self.b * np.log(im))

    def band(self, im, conf: float = 0.9):
        """Confidence band (lower, upper) of the median demand line at ``im`` (normal quantile)."""
        z = _ND.inv_cdf(0.5 + conf / 2)
        x = np.log(im)
        s = self.beta * np.sqrt(1 / self.n + (x - self.xbar) ** 2 / self.sxx)
        m = self.a + self.b * x
        return np.exp(m - z * s), np.exp(m + z * s)


def fit_psdm(im, d) -> PSDM:
    """Least-squares fit of ln d on ln im; dispersion sqrt(SSE / (n - 2))."""
    x, y = np.log(np.asarray(im, float)), np.log(np.maximum(np.asarray(d, float), DEMAND_FLOOR))
    n = len(x)
    xbar = float(np.mean(x))
    sxx = float(np.sum((x - xbar) ** 2))
    if n < 3 or sxx <= 0:
        raise StudyError(f"PSDM fit needs at least 3 analyses with different IMs (got {n})")
    b = float(np.sum((x - xbar) * (y - np.mean(y))) / sxx)
    a = float(np.mean(y) - b * xbar)
    r = y - a - b * x
    s = math.sqrt(float(np.sum(r * r)) / (n - 2))
    return PSDM(a, b, s, n, xbar, sxx, s * math.sqrt(1 / n + xbar**2 / sxx), s / math.sqrt(sxx))


def component_fragility(p: PSDM, cap_median: float, cap_beta: float) -> tuple[float, float]:
    """(median IM, lognormal dispersion) of P(D > C | IM) with lognormal D|IM and C."""
    if p.b <= 0:
        return math.inf, math.inf
    return math.exp((math.log(cap_median) - p.a) / p.b), math.sqrt(p.beta**2 + cap_beta**2) / p.b


def system_curve(psdms: list, caps: list, corr: np.ndarray, ims: np.ndarray, n_mc: int, rng) -> np.ndarray:
    """P(any component's demand exceeds its capacity | IM) at each ``ims`` by Monte Carlo:
    joint lognormal demands with the residual correlation ``corr``, independent lognormal
    capacities ``caps`` [(median, beta)]; common random numbers across the IM grid. One damage
    state of :func:`system_curves`."""
    return system_curves(psdms, [{"s": c} for c in caps], ["s"], corr, ims, n_mc, rng)["s"]


def fit_lognormal_curve(ims, P) -> tuple[float, float]:
    """(median, beta) of the fragility curve given at the points (ims, P): the median is the IM
    at which the curve itself crosses P = 0.5 (Phi^-1(P) linear in ln IM between the grid points
    around the crossing: exact for a lognormal curve), beta the slope of a regression of Phi^-1(P) on ln IM through that median, over the
    points with 0.005 < P < 0.995. A series system's curve is not lognormal, and the free probit
    regression used before weighted its tails like its middle: its "median" sat where the curve
    read 0.44-0.46 (red team P: steel moderate 0.180 g, the curve's 50 % at 0.195 g, outside the
    band 0.169-0.187). For a lognormal curve both are its own parameters. Where the curve does not
    reach 0.5 on the grid, the free regression's extrapolated median."""
    ims, P = np.asarray(ims, float), np.asarray(P, float)
    ok = (P > 0.005) & (P < 0.995)
    if ok.sum() < 2:
        return math.nan, math.nan
    y = np.array([_ND.inv_cdf(float(p)) for p in P[ok]])
    x = np.log(ims[ok])
    if np.ptp(x) <= 0:
        return math.nan, math.nan
    slope, icpt = (float(v) for v in np.polyfit(x, y, 1))
    if not slope > 0:           # a flat or falling curve has no lognormal fit (no divide warning)
        return math.nan, math.nan
    lx = np.log(ims)
    up = np.flatnonzero((P[:-1] < 0.5) & (P[1:] >= 0.5))
    if up.size == 0:
        return math.exp(-icpt / slope), 1.0 / slope
    i = int(up[0])
    if 0.0 < P[i] and P[i + 1] < 1.0:         # on the probit scale: exact for a lognormal curve
        z0, z1 = _ND.inv_cdf(float(P[i])), _ND.inv_cdf(float(P[i + 1]))
        xm = lx[i] - z0 * (lx[i + 1] - lx[i]) / (z1 - z0)
    else:
        xm = lx[i] + (0.5 - P[i]) * (lx[i + 1] - lx[i]) / (P[i + 1] - P[i])
    dx = x - xm
    sl = float(np.dot(dx, y) / np.dot(dx, dx))
    if not sl > 0:
        return math.exp(-icpt / slope), 1.0 / slope
    return math.exp(xm), 1.0 / sl


def _fit_all(fc, im, D):
    ps = [fit_psdm(im, D[:, j]) for j in range(D.shape[1])]
    R = np.column_stack([residuals(p, im, D[:, j]) for j, p in enumerate(ps)])
    return ps, residual_corr(R)


def residual_corr(R: np.ndarray) -> np.ndarray:
    """Correlation matrix of the residual columns of R. A column without spread (a bootstrap
    resample of one repeated analysis, a demand floored everywhere) has no correlation: it is
    taken as uncorrelated with the others (unit diagonal), computed explicitly (issue 21:
    np.corrcoef divided by its zero deviation and printed a RuntimeWarning on the terminal)."""
    m = R.shape[1]
    if m < 2:
        return np.ones((1, 1))
    Z = R - R.mean(axis=0)
    sd = np.sqrt(np.sum(Z * Z, axis=0))
    ok = sd > 1e-300
    Z[:, ok] = Z[:, ok] / sd[ok]
    Z[:, ~ok] = 0.0
    C = Z.T @ Z
    C = np.clip(C, -1.0, 1.0)
    np.fill_diagonal(C, 1.0)
    return C


def system_curves(psdms: list, caps: list, states: list, corr: np.ndarray, ims: np.ndarray, n_mc: int,
                  rng) -> dict:
    """P(system in damage state s or worse | IM) for every state s at once, by Monte Carlo:
    joint lognormal demands (residual correlation ``corr``) and one standard normal capacity
    quantile per component shared by its states (C_s = median_s exp(beta_s z_c)).

    Component j is in state s or worse when its demand exceeds the capacity of *some* state
    s' >= s it defines, i.e. the smallest of those capacities: a component with only a
    ``complete`` state (unseating) counts for every lighter state (states that no component
    defines are not reported), and a sample can never be in
    a heavier state without the lighter ones. The system is in state s or worse when any
    component is. With the same draws for every state the curves are nested at every IM
    (P_slight >= P_moderate >= ...), so the lognormal medians fitted to them increase with the
    state (each is its curve's own 50 % point, :func:`fit_lognormal_curve`); :func:`analyse`
    checks the fitted medians and says so when they do not.

    Before issue 21 each state was its own series system of the components defining it,
    drawn with its own random numbers, so nothing kept the states in order."""
    m = len(psdms)
    Lc = np.linalg.cholesky(corr + 1e-12 * np.eye(m))
    z = rng.standard_normal((n_mc, m)) @ Lc.T
    zc = rng.standard_normal((n_mc, m))
    a = np.array([p.a for p in psdms]); b = np.array([p.b for p in psdms]); bd = np.array([p.beta for p in psdms])
    lcs = {s: np.array([math.log(c[s][0]) if s in c else math.inf for c in caps])[None, :]
           + np.array([c[s][1] if s in c else 0.0 for c in caps])[None, :] * zc for s in states}
    out, eff = {}, np.full((n_mc, m), math.inf)
    lims = np.log(np.asarray(ims, float))
    for s in reversed(states):              # the smallest capacity of the states s' >= s, per sample
        eff = np.minimum(eff, lcs[s])
        use = np.isfinite(eff[0])           # components with some state >= s
        if not any(s in c for c in caps):   # a state no component defines is not reported
            continue
        if np.all(b[use] > 0):
            x_star = np.min((eff[:, use] - a[use] - bd[use] * z[:, use]) / b[use], axis=1)
            out[s] = np.searchsorted(np.sort(x_star), lims, side="left") / n_mc
        else:
            out[s] = np.array([float(np.mean(np.any((a + b * li + bd * z)[:, use] > eff[:, use], axis=1)))
                               for li in lims])
    return {s: out[s] for s in states if s in out}


def system_rng(fc) -> np.random.Generator:
    """The generator of the system curves' first draw: :func:`analyse` takes the reported system
    medians from it (its bootstrap continues it) and the tornado its base and trials, so the
    tornado's base is the system median of the same report, digit for digit."""
    return np.random.default_rng(fc.stats["seed"])


def _system_medians(fc, ps, C, grid, n_mc, rng, group) -> dict:
    caps = [c.capacities_for(group) for c in fc.components]
    curves = system_curves(ps, caps, fc.states, C, grid, n_mc, rng)
    return {s: (fit_lognormal_curve(grid, P), P) for s, P in curves.items()}


def order_problem(system: dict, states: list) -> str:
    """'' when the fitted system medians increase with the damage state, else a sentence."""
    meds = [(s, system[s][0]) for s in states if s in system and math.isfinite(system[s][0])]
    bad = [f"{s1} {m1:.3g} >= {s2} {m2:.3g}" for (s1, m1), (s2, m2) in zip(meds, meds[1:]) if not m2 > m1]
    if not bad:
        return ""
    return ("the fitted system medians do not increase with the damage state (" + "; ".join(bad) + "): the "
            "Monte Carlo curves are nested, so a lognormal fit far from its curve made the order; read the "
            "curves in the figure, not the medians")


def groups_of(fc: FragilityClass) -> list:
    """The sub-classes analysed: the whole class (None) when every component has one capacity
    table, else one group per law set (their capacities differ)."""
    if all(set(c.caps) == {"*"} for c in fc.components) or len(fc.lawsets) == 1:
        return [None] if len(fc.lawsets) > 1 else [next(iter(fc.lawsets))]
    return list(fc.lawsets)


def check_group_counts(fc: FragilityClass, n: int, option: str = "--analyses") -> None:
    """Refuse, before any analysis, a plan whose Latin sample gives some analysed group fewer
    than :data:`MIN_ANALYSES` analyses (issue 21: a law set of weight 0.25 got 3 of 12 analyses,
    and its PSDMs were fitted from n = 3 with tight bootstrap bands; weight 0.08 ran every
    analysis, then stopped naming no key). One TopologyError naming lawsets.<name>.weight."""
    if n < MIN_ANALYSES:
        msg = f"at least {MIN_ANALYSES} analyses are needed for the PSDM fits, got {n}"
        if option.startswith("analysis."):          # a class key: name the file and the key
            raise TopologyError(msg, fc.file, option)
        raise StudyError(f"{option}: {msg}")
    gs = groups_of(fc)
    if gs == [None] or len(gs) == 1:
        return
    S = sample_class(fc, n)
    names = S["lawset_names"]
    counts = np.bincount(S["lawset"], minlength=len(names))
    few = sorted((int(counts[i]), g) for i, g in enumerate(names) if g in gs and counts[i] < MIN_ANALYSES)
    if few:                     # the smallest group named first (its weight is the key to raise)
        k, g = few[0]
        more = "".join(f"; '{g2}' gets {k2}" for k2, g2 in few[1:])
        raise TopologyError(f"law set '{g}' gets {k} of the {n} analyses{more}, below the {MIN_ANALYSES} each law "
                            f"set's demand models need (its capacities differ, so it is fitted on its own): raise "
                            f"{option} or lawsets.{g}.weight", fc.file,
                            Source(fc.file, fc.text).error(f"lawsets.{g}.weight", "").key)


def analyse(fc: FragilityClass, results: list[dict], group: str | None = None, im_name: str | None = None) -> dict:
    """PSDMs, joint demand model, component and system fragilities with bootstrap bands and
    the convergence of the medians, over the analyses of law set ``group`` (None: all).
    IM in its own unit (PGA g)."""
    ok = [r for r in results if "error" not in r and (group is None or r["lawset"] == group)]
    im_name = im_name or fc.primary
    names = [c.name for c in fc.components]
    if len(ok) < 3:
        nf = sum(1 for r in results if "error" in r and (group is None or r["lawset"] == group))
        raise StudyError(f"only {len(ok)} successful analyses for {group or 'the class'} ({nf} failed; the first: "
                         + next((" ".join(r["error"].split())[:200] for r in results
                                 if "error" in r and (group is None or r["lawset"] == group)), "none")
                         + "): too few to fit demand models")
    D = np.array([[r["demands"][c] for c in names] for r in ok])
    IMS = {m[0]: np.array([r["ims"][m[0]] for r in ok]) for m in fc.measures}
    floored = {c: int(np.sum(D[:, j] < DEMAND_FLOOR)) for j, c in enumerate(names)}
    im = IMS[im_name]
    ps, C = _fit_all(fc, im, D)
    psdm_all = {m: {c: fit_psdm(IMS[m], D[:, j]) for j, c in enumerate(names)} for m in IMS}
    comp = {}
    for j, c in enumerate(fc.components):
        caps = c.capacities_for(group)
        comp[c.name] = {s: component_fragility(ps[j], *caps[s]) for s in fc.states if s in caps}
    st = fc.stats
    rng_im = st["im_range"] if not st.get("im_range_from_data") else (float(im.min()) / 3, float(im.max()) * 3)
    grid = np.geomspace(rng_im[0], rng_im[1], 60)
    rng = system_rng(fc)
    sysm = _system_medians(fc, ps, C, grid, st["mc"], rng, group)
    B, nb = st["bootstrap"], len(ok)
    boot = {s: [] for s in sysm}
    for _ in range(B):
        idx = rng.integers(0, nb, nb)
        try:
            pb, Cb = _fit_all(fc, im[idx], D[idx])
        except StudyError:
            continue
        for s, ((med, _b), _P) in _system_medians(fc, pb, Cb, grid, max(2000, st["mc"] // 10), rng, group).items():
            boot[s].append(med)
    lo_q, hi_q = 50 * (1 - st["confidence"]), 50 * (1 + st["confidence"])
    fin = {s: [x for x in v if math.isfinite(x)] for s, v in boot.items()}   # no All-NaN warning on the terminal
    bands = {s: ((float(np.percentile(v, lo_q)), float(np.percentile(v, hi_q))) if v else (math.nan, math.nan))
             for s, v in fin.items()}
    order = np.random.default_rng(st["seed"] + 1).permutation(nb)
    ns = sorted({int(x) for x in np.geomspace(min(20, nb), nb, 8)})
    conv = []
    for k in ns:
        sel = order[:k]
        try:
            pk, Ck = _fit_all(fc, im[sel], D[sel])
        except StudyError:
            continue
        sm = _system_medians(fc, pk, Ck, grid, max(2000, st["mc"] // 4), rng, group)
        conv.append({"n": k, **{s: sm[s][0][0] for s in sm}})
    return {"group": group, "im": im_name, "names": names, "D": D, "IMS": IMS, "psdm": ps, "psdm_all": psdm_all,
            "corr": C, "component": comp, "system": {s: sysm[s][0] for s in sysm},
            "system_curve": {s: sysm[s][1] for s in sysm}, "grid": grid, "bands": bands, "convergence": conv,
            "order": order_problem({s: sysm[s][0] for s in sysm}, fc.states),
            "n": nb, "failed": sum(1 for r in results if "error" in r and (group is None or r["lawset"] == group)),
            "record_files": [r.get("record_file") for r in ok],
            "too_few": nb < MIN_ANALYSES,
            "floored": floored, "layouts": sorted({(r["spans"], r["lawset"]) for r in ok})}


# ---------------------------------------------------------------------------------------
# reports
# ---------------------------------------------------------------------------------------

def _csv(rows: list[list]) -> str:
    def cell(v):
        if isinstance(v, float):
            return f"{v:.6g}"
        s = str(v)
        return '"' + s.replace('"', '""') + '"' if any(ch in s for ch in ',"\n') else s
    return "".join(",".join(cell(v) for v in r) + "\n" for r in rows)


def _md(rows: list[list]) -> str:
    def cell(v):
        return f"{v:.4g}" if isinstance(v, float) else md_cell(v)     # class-file citations: one line, no HTML
    head, body = rows[0], rows[1:]
    return ("| " + " | ".join(md_cell(h) for h in head) + " |\n|" + "---|" * len(head) + "\n"
            + "".join("| " + " | ".join(cell(v) for v in r) + " |\n" for r in body))


def im_unit(name: str) -> str:
    """The unit of an intensity measure of :func:`parse_measure`: PGV m/s, PGA and Sa g."""
    return "m/s" if name in ("PGV", "CAV", "Arias") else "g"


def _gname(A) -> str:
    return A["group"] or "class"


CHOI_2004_SLIGHT_PGA = (0.19, 0.24)     # g: Choi, DesRoches & Nielson (2004), abstract, slight, CSUS types


def _value_status(c, ls: str) -> str:
    """'cited', 'assumed' or 'mixed' over a capacity table's medians and dispersions."""
    kinds = {v[k][0] for v in (c.provenance or {}).get(ls, {}).values() for k in ("median", "beta")}
    return "cited" if kinds == {"source"} else ("assumed" if kinds == {"assumed"} else "mixed")


def caveats(fc: FragilityClass, As: list) -> list[str]:
    """The caveats of docs/fragility.md, with this run's numbers, for fragility.md (issue 21:
    the generated report carried none of them): how each capacity and dispersion is sourced
    and the share assumed (issue 27), the slight median against Choi et al. (2004) and HAZUS,
    the records, the model and the state order."""
    md = ["\n## Caveats: read before using these numbers\n\n"]
    rows = []
    for c in fc.components:
        for ls in c.caps:
            if not c.caps[ls]:
                continue
            pv = c.provenance[ls]
            med = "; ".join(sorted({f"{v['median'][0]}: {v['median'][1]}" for v in pv.values()}))
            bet = "; ".join(sorted({f"{v['beta'][0]}: {v['beta'][1]}" for v in pv.values()}))
            rows.append([c.name, "every law set" if ls == "*" else ls, _value_status(c, ls), med, bet])
    a, n = assumed_share(fc)
    md += [f"**Capacities.** {a} of the {n} capacity values (medians and dispersions) are assumed "
           f"({100 * a / n:.0f} %), {n - a} cited with a table or page. An assumed value is marked "
           f"`assumed = true` in the class file with its reason (values recalled from a paper not at hand, "
           f"estimates); check them before citing these curves.\n\n",
           _md([["component", "law set", "values", "medians", "dispersions"]] + rows), "\n"]
    if fc.primary == "PGA":
        lo, hi = CHOI_2004_SLIGHT_PGA
        for A in As:
            if "slight" in A["system"] and math.isfinite(A["system"]["slight"][0]):
                m = A["system"]["slight"][0]
                md.append(f"**Against the published class fragilities ({_gname(A)}).** The slight-damage system "
                          f"median is {m:.3g} g PGA, {m / hi:.2f}-{m / lo:.2f} x the {lo:g}-{hi:g} g PGA that Choi, "
                          f"DesRoches & Nielson (2004, abstract) give for the four CSUS bridge types"
                          + (" (lower: more fragile than published)" if m < lo else
                             (" (higher: less fragile than published)" if m > hi else " (within their range)"))
                          + ". HAZUS (HWB12) is not compared here: its medians (in Sa(1.0 s), not PGA) were not "
                          f"reachable when this report's comparison was written, and values from memory are not "
                          f"printed.\n\n")
    rs = fc.records
    what = (f"SIMQKE records fitted to the {rs['spectrum']} spectrum at chosen PGA levels" if rs["source"] == "simqke"
            else f"{len(rs['files'])} record files")
    md.append(f"**Records and model.** {what}; the published studies used other motions (Choi et al.: synthetic "
              f"Memphis-area records), whose spectral shape changes the demand per g. The model's stiffnesses and "
              f"strengths not cited in the class file are estimates (see docs/fragility.md). These curves show the "
              f"method on an illustrative class; they are not a re-derivation of published curves.\n")
    for A in As:
        if A.get("order"):
            md.append(f"\n**State order ({_gname(A)}).** {A['order']}.\n")
    return md


def report(fc: FragilityClass, As: list, out: Path, run: dict) -> dict:
    """Tables (CSV + Markdown: fragility, psdm, convergence, residual_correlation_<group>) and
    figures (PNG, when matplotlib is importable) into OUT; returns the summary part."""
    tdir = out / "tables"
    u = im_unit(fc.primary)
    conf = int(round(100 * fc.stats["confidence"]))
    frag = [["group", "component", "damage state", f"median {fc.primary} ({u})", "beta", f"{conf} % band low ({u})",
             f"{conf} % band high ({u})", "capacity median", "capacity beta", "capacity source", "capacity unit"]]
    psdm = [["group", "IM", "component", "demand", "a", "b", "beta_D|IM", "se(a)", "se(b)", "n"]]
    conv = [["group", "analyses"] + [f"{s} ({u})" for s in fc.states]]
    summ = {"im": fc.primary, "groups": {}}
    md = [f"# Fragility of the class {fc.name}\n\n",
          f"{sum(A['n'] for A in As)} analyses, {run.get('n_builds')} model builds (one per layout).\n"]
    figs = []
    for A in As:
        g = _gname(A)
        comp_rows = []
        for c in fc.components:
            caps = c.capacities_for(A["group"])
            for s, (med, beta) in A["component"][c.name].items():
                comp_rows.append([g, c.name, s, med, beta, "", "", caps[s][0], caps[s][1], c.source_for(A["group"]),
                                  c.unit])
        sys_rows = [[g, "system", s, A["system"][s][0], A["system"][s][1], A["bands"][s][0], A["bands"][s][1], "", "",
                     "series system, Monte Carlo over the joint demand model", ""] for s in A["system"]]
        frag += comp_rows + sys_rows
        for m, d in A["psdm_all"].items():
            for c in fc.components:
                p = d[c.name]
                psdm.append([g, m, c.name, f"{c.demand} ({c.unit})", p.a, p.b, p.beta, p.se_a, p.se_b, p.n])
        conv += [[g, c["n"]] + [c.get(s, "") for s in fc.states] for c in A["convergence"]]
        corr = [["component"] + A["names"]] + [[A["names"][i]] + [float(x) for x in A["corr"][i]]
                                               for i in range(len(A["names"]))]
        write_atomic(tdir / f"residual_correlation_{g}.csv", _csv(corr))
        write_atomic(tdir / f"residual_correlation_{g}.md", _md(corr))
        figs += figures(fc, A, out)
        summ["groups"][g] = {
            "analysed": A["n"], "failed": A["failed"], "layouts": [f"{n} spans {ls}" for n, ls in A["layouts"]],
            "system": {s: {"median": A["system"][s][0], "beta": A["system"][s][1], "band": list(A["bands"][s])}
                       for s in A["system"]},
            "component": {c: {s: {"median": v[0], "beta": v[1]} for s, v in d.items()} for c, d in A["component"].items()},
            "psdm": {c.name: {"a": A["psdm"][j].a, "b": A["psdm"][j].b, "beta": A["psdm"][j].beta}
                     for j, c in enumerate(fc.components)},
            "residual_correlation": [[float(x) for x in r] for r in A["corr"]],
            "convergence": A["convergence"], "floored_demands": A["floored"], "too_few": A["too_few"]}
        md += [f"\n## {g}: system fragility ({fc.primary}, {u}; {conf} % bootstrap band of the median)\n\n",
               f"{A['n']} analyses ({A['failed']} failed); layouts: "
               + ", ".join(summ['groups'][g]['layouts']) + "\n\n",
               (f"**Too few analyses: {A['n']} successful < {MIN_ANALYSES}.** The demand models of {g} are fitted "
                f"from {A['n']} analyses; their medians and bands are not reliable. Run more analyses.\n\n"
                if A["too_few"] else ""),
               _md([["damage state", f"median ({u})", f"band ({u})", "beta"]]
                   + [[s, A["system"][s][0], f"{A['bands'][s][0]:.3g}-{A['bands'][s][1]:.3g}", A["system"][s][1]]
                      for s in A["system"]]),
               f"\n### {g}: components\n\n",
               _md([["component", "damage state", f"median ({u})", "beta", "capacity median", "capacity unit",
                     "capacity beta"]]
                   + [[r[1], r[2], r[3], r[4], r[7], r[10] or "-", r[8]] for r in comp_rows]),
               f"\n### {g}: convergence of the system medians\n\n",
               _md([["analyses"] + [f"{s} ({u})" for s in A["system"]]] + [[c["n"]] + [c[s] for s in A["system"]]
                                                          for c in A["convergence"]])]
    if len(fc.measures) > 1:        # issue 27: the IMs ranked by efficiency, sufficiency where M, R are known
        for A in As:
            md += im_compare.report_lines(A, A["names"], im_compare.record_metadata(A["record_files"]), _md)
    if assumed_share(fc)[0]:        # issue 27: the system medians' sensitivity to each assumed capacity
        for A in As:
            def medians_of(caps, A=A):
                grid = A["grid"]
                cur = system_curves(A["psdm"], caps, fc.states, A["corr"], grid, fc.stats["mc"], system_rng(fc))
                return {s_: fit_lognormal_curve(grid, P)[0] for s_, P in cur.items()}
            base, rows = tornado.table(fc.components, A["group"], fc.states, medians_of)
            md += tornado.report_lines(base, rows, _gname(A), u, _md)
    md += caveats(fc, As)
    md += ["\n## PSDMs (ln D = a + b ln IM, dispersion beta_D|IM)\n\n", _md(psdm)]
    for nm, rows in (("fragility", frag), ("psdm", psdm), ("convergence", conv)):
        write_atomic(tdir / f"{nm}.csv", _csv(rows))
        write_atomic(tdir / f"{nm}.md", _md(rows))
    write_atomic(out / "fragility.md", "".join(md))
    summ["figures"] = figs
    return summ


def figures(fc: FragilityClass, A: dict, out: Path) -> list[str]:
    """fragility_<group>.png, psdm_<group>.png, convergence_<group>.png; [] without matplotlib."""
    try:
        matplotlib.use("Agg")
    except ImportError:
        return []
    fdir = out / "figures"
    fdir.mkdir(parents=True, exist_ok=True)
    made = []
    grid = A["grid"]
    gn = _gname(A)
    iu = im_unit(A["im"])      # every IM axis with its unit (issue 21: the PGA axes had none)

    def save(fig, name):
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        write_atomic(fdir / name, buf.getvalue())
        made.append(f"figures/{name}")

    states = list(A["system"])
    fig, axs = plt.subplots(1, len(states), figsize=(3.6 * len(states), 3.4), sharey=True, squeeze=False)
    for ax, s in zip(axs[0], states):
        for c in fc.components:
            if s in A["component"][c.name]:
                med, beta = A["component"][c.name][s]
                if math.isfinite(med) and beta > 0:
                    ax.plot(grid, ncdf(np.log(grid / med) / beta), lw=1, label=c.name)
        ax.plot(grid, A["system_curve"][s], "k", lw=2, label="system (MC)")
        ax.set_xscale("log"); ax.set_title(f"{gn}: {s}"); ax.set_xlabel(f"{A['im']} ({iu})"); ax.grid(alpha=.3)
    axs[0][0].set_ylabel("P(state reached or exceeded)")
    axs[0][0].legend(fontsize=6)
    fig.tight_layout()
    save(fig, f"fragility_{gn}.png")
    m = len(fc.components)
    cols = min(3, m)
    rows = -(-m // cols)
    fig, axs = plt.subplots(rows, cols, figsize=(3.8 * cols, 3.2 * rows), squeeze=False)
    im = A["IMS"][A["im"]]
    for j, c in enumerate(fc.components):
        ax = axs[j // cols][j % cols]
        ax.loglog(im, np.maximum(A["D"][:, j], DEMAND_FLOOR), ".", ms=2, alpha=.5)
        p = A["psdm"][j]
        x = np.geomspace(im.min(), im.max(), 50)
        lo, hi = p.band(x, fc.stats["confidence"])
        ax.plot(x, p.median(x), "r")
        ax.fill_between(x, lo, hi, color="r", alpha=.3)
        ax.set_title(f"{c.name}: b = {p.b:.2f}, beta = {p.beta:.2f}", fontsize=8)
        ax.set_xlabel(f"{A['im']} ({iu})"); ax.set_ylabel(f"{c.demand} ({c.unit})", fontsize=8)
    for j in range(m, rows * cols):
        axs[j // cols][j % cols].axis("off")
    fig.tight_layout()
    save(fig, f"psdm_{gn}.png")
    if A["convergence"]:
        fig, ax = plt.subplots(figsize=(5, 3.4))
        ns = [c["n"] for c in A["convergence"]]
        for s in states:
            ax.semilogx(ns, [c[s] for c in A["convergence"]], "o-", label=s)
        ax.set_xlabel("analyses"); ax.set_ylabel(f"system median {A['im']} ({iu})"); ax.set_title(gn)
        ax.legend(fontsize=7); ax.grid(alpha=.3)
        fig.tight_layout()
        save(fig, f"convergence_{gn}.png")
    return made


if __name__ == "__main__":      # python -m generator.ensemble.fragility: the command lives in fragility_cli
    sys.exit(importlib.import_module(".fragility_cli", __package__).main())
