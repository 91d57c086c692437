"""Probabilistic studies: many records x intensity levels x model variants.

Every (variant, level, record) analysis is one task, identified by a sha256 fingerprint of
everything its result depends on: the model (hash of its equations and the full parameter
vector), the record (sha256 of its samples, dt, t0, the scaling), the integrator options,
the requested outputs and :data:`NUMBERS_VERSION`. The store in the output folder is one
SQLite database, ``store/store.sqlite`` (:mod:`generator.ensemble.store`): each result a row
under its fingerprint holding its checksummed JSON and a seal checked on every read, written
by the parent as tasks finish, in batched transactions (``synchronous=FULL``: a batch costs
one fsync); a kill loses at most the tasks handed out and the uncommitted batch.
``--resume`` reuses exactly the results whose fingerprint still matches and says what it
recomputed and why ("10 kept, 2 recomputed (rtol changed)"); a store of a different study is
refused without ``--resume`` (``--force`` starts fresh). One run per folder (``fcntl.flock``
on ``.bridgegen-study.lock``, naming the PID). The plan (fingerprint -> task, in task order)
is a table of the database, written with the manifest in one transaction;
``store/manifest.json`` is the manifest's copy (what the study depends on, the plan's count
and sha256); ``bridgegen study --status DIR`` reads the database. Every computation is
appended to ``store/computed.log`` (one line per task run), which is how tests check that
nothing was computed twice. A task that fails is a row of the ``failed`` table with its
inputs and error, and the others go on. An old store (one JSON file per task under
``store/results/``) is read as it is and migrated into the database by the next writing run.

Store layout (OUT/): ``store/{store.sqlite, manifest.json, corrupt/, histories/,
models/<sha256 of metadata>.json, computed.log}``, ``records/L<i>_R<nn>_<recipe hash>.txt``
(+ ``.sha256``), ``tables/``, ``figures/``, ``summary.json`` (with provenance: software,
machine, wall time per phase, the fingerprints behind every table).

Records: every record of the plan is read and checked before any analysis runs (a folder
source before anything is written): a file that is not a record, whose columns do not fit a
variant's supports (multi-support records are matched to the model's supports by the names of
their ``# t A B`` header, :meth:`~generator.motions.records.Record.for_supports`, else by
position; a plan model with multi-support excitation, supports ``U.x``, ``U.y``: by name only,
docs/plan.md section 12) or, with ``scaling = "pga"``, that is all zero, is bad input (RecordError
naming the file, exit 2), not a failed analysis. ``scaling = "pga"`` scales a record by one
factor, its strongest component over every column (a pair's stronger component, a multi-support
record's largest of any support) to the level; ``records.incidence_deg`` then turns the pair, or
every support's pair by the same angle. A folder source without ``records.pattern`` takes the
``*.txt`` and ``*.AT2``/``*.at2`` files only. ``scaling = "none"`` runs the records as they are
and allows one level (a label, said so in the tables and summary.json).

Execution: serial, a local process pool (``--workers N``, default all cores) or a Dask
cluster (``--dask tcp://host:port`` or ``--dask local``). Models are built once per worker
process from the build cache, never per task.

Units: peaks in m (tables in cm), PGA in g.
"""
from __future__ import annotations

import contextlib
import copy
import csv
import errno
import io
import json
import math
import os
import platform
import re
import shutil
import stat
import sys
import time
import tomllib
import warnings
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..common import parallel
from ..common.constants import MAX_PGA
from ..common.defaults import fingerprinted_settings, integrator_settings
from ..common.errors import BridgegenError, IntegrationError, Interrupted, RecordError, StudyError, SupportDriftWarning
from ..common.io import clean_temp, json_text, write_atomic
from ..common.lazy import lazy
from ..common.parallel import check_parent
from ..common.version import __version__
from ..describe.source import check_keys, read_source_bytes, read_toml, sha256_hex
from ..motions import selection
from ..motions.cli import MAX_COUNT as MAX_RECORDS     # records per level: that of `motions --count`
from . import engine, store
from .engine import NUMBERS_VERSION, record_ok
from .stats import FITS, MIN_FIT_RECORDS, fractile_name, lognormal_fragility, summarize, too_few
from .store import LOCK_NAME, FolderLock, fingerprint  # noqa: F401 (LOCK_NAME: public)

build_model = lazy("..build.model", __package__)
build_compile = lazy("..build.compile", __package__)
records_mod = lazy("..motions.records", __package__)
simqke = lazy("..motions.simqke", __package__)
spectra = lazy("..motions.spectra", __package__)
topology = lazy("..describe.topology", __package__)
elements = lazy("..describe.elements", __package__)
runtime = lazy("..runtime", __package__)
report = lazy(".report", __package__)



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
    params: dict = field(default_factory=dict)      # run-time parameter overrides {name: value}, every variant
    models: dict = field(default_factory=dict)      # variant -> {"lib": path, "metadata": dict}, set by the runner
    file_sha256: str = ""       # of the study-file bytes this spec was parsed from (provenance)
    topology_data: tuple | None = field(default=None, repr=False)
    """(path, bytes) of the topology as read once (by :func:`load_study`, or on first use by
    :func:`topology_bytes`): the variants check, the models, the derived topologies and the
    provenance all use these bytes, so a FIFO or a file rewritten meanwhile cannot mix two."""

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d.pop("file_sha256", None)
        d.pop("topology_data", None)
        return d


STUDY_RTOL_MAX = 1e-2     # red team 5: rtol 0.9 ran (peaks 0.02 % off, but 176 events against 136)


def topology_bytes(spec: "StudySpec") -> bytes:
    """The bytes of ``spec.topology``, read once per path (a spec whose topology was replaced,
    e.g. by a derived copy, reads the new file once)."""
    td = spec.topology_data
    if td is None or td[0] != spec.topology:
        spec.topology_data = td = (spec.topology, read_source_bytes(spec.topology))
    return td[1]


def topology_toml(spec: "StudySpec") -> dict:
    """The parsed topology of ``spec`` (from :func:`topology_bytes`)."""
    return read_toml(spec.topology, topology_bytes(spec))[0]


def as_given(path: str | Path, base: str | Path | None = None) -> Path:
    """An absolute path of ``path`` (relative to ``base``): resolved when it names a regular file
    or folder, else kept as given (``/dev/stdin``, ``/dev/fd/3``, ``/proc/self/fd/0`` resolve to
    ``pipe:[...]``, a name that does not exist)."""
    q = Path(path)
    if base is not None and not q.is_absolute():
        q = Path(base) / q
    try:
        r = q.resolve()
        if r.is_file() or r.is_dir():
            return r
    except OSError:
        pass
    return Path(os.path.abspath(q))


MAX_LEVEL = MAX_PGA      # g: no study level above this is an earthquake (constants.MAX_PGA)
MIN_LEVEL = 1e-3         # g: a study level below this is no earthquake (a unit mistake: cm/s^2 or m/s^2 for g)


def _check_number(src, key: str, v, kind: str) -> None:
    """A study number: 'count' (integer >= 1), 'int', 'pos' (finite > 0), 'nonneg' (finite >= 0);
    None (absent: the default) passes."""
    if v is None:
        return
    if kind in ("count", "int"):
        if isinstance(v, bool) or not isinstance(v, int) or (kind == "count" and v < 1):
            raise src.error(key, f"expected {'a positive ' if kind == 'count' else 'an '}integer, got {v!r}")
        return
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or \
            (v <= 0 if kind == "pos" else v < 0):
        raise src.error(key, f"expected a finite {'positive' if kind == 'pos' else 'non-negative'} number, got {v!r}")


def check_simqke_records(src, rec: dict) -> None:
    """The rules of a ``source = "simqke"`` records table (keys, counts, seeds, durations, the
    spectrum, soil and envelope names): for study files and for a sensitivity's ``--vary
    records.KEY`` values alike (those went into the study unchecked)."""
    check_keys(src, rec, {"source", "spectrum", "soil", "count", "seed", "duration", "dt", "damping",
                          "envelope", "iterations", "components", "ratio_y", "incidence_deg"}, "records",
               required=("count",))
    nc = rec.get("components", 1)
    if isinstance(nc, bool) or not isinstance(nc, int) or nc not in (1, 2):      # 2.0 is not a count
        raise src.error("records.components", f"1 (one ground motion) or 2 (the pair x, y of a plan model), got "
                                              f"{rec.get('components')!r}")
    if rec.get("ratio_y") is not None:
        if rec.get("components", 1) != 2:
            raise src.error("records.ratio_y", "a ratio of the y component's intensity needs pairs (components = 2)")
        why = simqke.check_ratio(rec["ratio_y"])
        if why:
            raise src.error("records.ratio_y", why)
    for k, kind in (("count", "count"), ("seed", "int"), ("iterations", "count"), ("duration", "pos"),
                    ("dt", "pos"), ("damping", "pos")):
        _check_number(src, f"records.{k}", rec.get(k), kind)
    if rec.get("seed") is not None and rec["seed"] < 0:
        raise src.error("records.seed", f"a seed is a non-negative integer, got {rec['seed']}")
    if rec["count"] > MAX_RECORDS:
        raise src.error("records.count", f"at most {MAX_RECORDS} records per level, got {rec['count']}")
    if rec.get("damping") is not None and not rec["damping"] < 1:
        raise src.error("records.damping", f"a damping ratio is below 1, got {rec['damping']}")
    why = simqke.check_options(rec.get("duration", 20.0), rec.get("dt", 0.01))
    if why:
        raise src.error("records.dt" if why.startswith("dt ") else "records.duration", why)
    why = simqke.target_problem(rec.get("spectrum", "moct2005"), rec.get("soil", "I"), rec.get("envelope", "compound"))
    if why:          # else a worker raised it, with a traceback, after the plan was made
        raise src.error("records", why)
    check_incidence(src, rec)          # also a sensitivity's --vary records.incidence_deg


def check_incidence(src, rec: dict) -> None:
    """``records.incidence_deg``: a non-empty list of distinct finite angles (degrees) at which
    every record pair arrives (:func:`generator.motions.records.rotate_pair`)."""
    a = rec.get("incidence_deg")
    if a is None:
        return
    if not (isinstance(a, list) and a and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                              and math.isfinite(v) for v in a)):
        raise src.error("records.incidence_deg", f"expected a non-empty list of finite angles (degrees), got {a!r}")
    if len({float(v) for v in a}) != len(a):
        raise src.error("records.incidence_deg", "an angle is listed twice")
    rad = [v for v in a if v != int(v) and 0 < abs(v) <= 2 * math.pi + 0.005
           and min(abs(abs(v) - k * math.pi / 12) for k in range(1, 25)) < 0.005]
    if rad:     # 0.5236 and 1.5708 are 30 and 90 degrees in radians (red team M: a study ran them as degrees)
        raise src.error("records.incidence_deg", f"angle {rad[0]!r} is a multiple of 15 degrees in radians "
                        f"({math.degrees(rad[0]):.4g} deg): give the angles in degrees")
    big = [v for v in a if abs(v) > 360]
    if big:     # cos/sin of 1e300 degrees are round-off, not an angle (and a typo for 36 or 3.6 is likelier)
        raise src.error("records.incidence_deg", f"angle {big[0]!r} deg is beyond one turn: give angles in "
                        f"[-360, 360]")
    seen: dict = {}
    for v in a:
        for k in (round(float(v) % 360.0, 9), f"{float(v):g}"):    # the same turn; the same task id and column
            if k in seen:
                what = ("label" if not isinstance(k, float) else
                        "turn of the pair (360 deg apart)" if abs(float(v) - float(seen[k])) > 180 else
                        "direction to 1e-9 deg")       # review: 0 and 1e-12 were called 360 deg apart
                raise src.error("records.incidence_deg", f"angles {seen[k]!r} and {v!r} are the same {what} "
                                f"('{float(v):g}' in task ids and table columns): give distinct angles")
            seen[k] = v


MAX_LIMIT_LENGTH = 2.0     # m: a [[limits]] value of a displacement above this is no bridge's (cm or mm given?)


def limit_kind(output: str, unit: str | None = None) -> str:
    """What a [[limits]] output measures: 'length' (m; a rotation's rad), 'force' (kN, kN m),
    'energy' (kN m) or 'unknown'; by the model's unit when known, else by the output's name
    (``*.force``; ``energy.*``, ``*.dissipated``; ``unit.*``, ``joint.*``, ``seat.*``,
    ``corner.*``, ``*.deformation`` are displacements; any other, a coordinate or a named output,
    unknown until the model is built)."""
    if unit is not None:
        if unit in ("m", "rad"):
            return "length"
        return "energy" if "energy" in output or output.endswith(".dissipated") else "force" if unit else "unknown"
    if output.endswith(".force"):
        return "force"
    if output.startswith("energy.") or output.endswith(".dissipated"):
        return "energy"
    # by the name alone, only what bridgegen names as a displacement: a named output ([[outputs]]) may
    # be in any unit (a review: a 300 kN limit on a named force was refused as 300 m); the model's
    # units decide it once it is built (_build_models)
    if output.split(".")[0] in ("unit", "joint", "seat", "corner") or output.endswith(".deformation"):
        return "length"
    return "unknown"


def limit_value_problem(v, output: str, unit: str | None = None) -> str | None:
    """What is wrong with a [[limits]] value (None: nothing): a finite positive number in the
    output's own unit (m for a displacement, rad for a rotation, kN for a force), compared as
    ``absmax > value``; a displacement limit above :data:`MAX_LIMIT_LENGTH` is refused as a unit
    mistake (red team: "abc" crashed after every analysis had run, 51, meant in cm, was never
    exceeded, "nan" was written as NaN). ``unit``: the model's, once it is built (None: by name)."""
    u = unit if unit in ("m", "rad") else "m"
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        return (f"expected a finite positive number in the unit of '{output}' ({u} for a displacement, "
                f"compared as absmax > value), got {v!r}")
    if limit_kind(output, unit) == "length" and v > MAX_LIMIT_LENGTH:
        return (f"{v!r} {u} is beyond any displacement limit of a bridge (at most {MAX_LIMIT_LENGTH:g} {u}): the value "
                f"is in the output's unit, {u} (a limit in cm or mm?)")
    return None


def check_limit_value(src, key: str, v, output: str) -> None:
    """:func:`limit_value_problem` at load, as the study file's error (the key, its line)."""
    why = limit_value_problem(v, output)
    if why:
        raise src.error(key, why)


def load_study(path: str | Path, overrides: dict | None = None) -> StudySpec:
    p = Path(path)
    data, src = read_toml(p)
    check_keys(src, data, {"study", "records", "integrator", "statistics", "limits", "histories"}, "",
               required=("study", "records"))
    st = data["study"]
    check_keys(src, st, {"name", "topology", "variants", "levels", "scaling", "outputs", "doc"}, "study",
               required=("name", "topology", "levels", "outputs"))
    _check_name(src, "study.name", st["name"])
    why = records_mod.title_problem(f"study {st['name']}")
    if why:
        raise src.error("study.name", why)
    if not (isinstance(st["outputs"], list) and st["outputs"] and all(isinstance(o, str) for o in st["outputs"])):
        raise src.error("study.outputs", f"expected a non-empty list of output names, got {st['outputs']!r}")
    for o in st["outputs"]:
        _check_name(src, "study.outputs", o)
    dup = next((o for i, o in enumerate(st["outputs"]) if o in st["outputs"][:i]), None)
    if dup is not None:
        raise src.error("study.outputs", f"'{dup}' is listed twice (each output is one column of the tables)")
    for v in st.get("variants") or []:
        _check_name(src, "study.variants", v)
    dup = next((v for i, v in enumerate(st.get("variants") or []) if v in st["variants"][:i]), None)
    if dup is not None:
        raise src.error("study.variants", f"'{dup}' is listed twice (its analyses would count twice in every "
                                          f"statistic)")
    if not isinstance(st["topology"], str) or not st["topology"]:
        raise src.error("study.topology", f"expected the path of a topology file, got {st['topology']!r}")
    topo = as_given(st["topology"], p.parent)
    if not topo.exists():
        raise src.error("study.topology", f"topology file '{st['topology']}' not found")
    levels = st["levels"]
    if not (isinstance(levels, list) and levels and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                        and math.isfinite(v) and MIN_LEVEL <= v <= MAX_LEVEL
                                                        for v in levels)):
        raise src.error("study.levels", f"expected a non-empty list of PGA values (g) in [{MIN_LEVEL:g}, "
                                        f"{MAX_LEVEL:g}], got {levels!r}")
    if len(set(levels)) != len(levels):
        raise src.error("study.levels", "a level is listed twice")
    seen_label: dict = {}
    for v in levels:        # the label of task ids, table rows, figures (as check_incidence does for angles)
        lab = f"{float(v):g}"
        if lab in seen_label:
            raise src.error("study.levels", f"levels {seen_label[lab]!r} and {v!r} print as the same level "
                            f"'{lab} g' (task ids, table rows): give levels that differ in 6 significant digits")
        seen_label[lab] = v
    scaling = st.get("scaling", "pga")
    if scaling not in ("pga", "none"):
        raise src.error("study.scaling", f"'{scaling}' is not 'pga' or 'none'")
    if scaling == "none" and len(levels) > 1:
        raise src.error("study.scaling", f"'none' runs the records as they are, so the {len(levels)} study.levels "
                                         f"would all be the same analyses: give one level (a label) or scaling = "
                                         f"'pga'")
    rec = data["records"]
    source = rec.get("source")
    if source == "simqke":
        check_simqke_records(src, rec)
        why = engine.seed_overlap(rec["count"], len(levels))
        if why:
            raise src.error("records.count", why)
    elif source == "folder":
        check_keys(src, rec, {"source", "path", "pattern", "allow_implausible", "incidence_deg"}, "records",
                   required=("path",))
        check_incidence(src, rec)
        if not isinstance(rec.get("allow_implausible", False), bool):
            raise src.error("records.allow_implausible", "expected true or false (read records whose peak or "
                                                         "interval looks like a unit mistake)")
        for key in ("path", "pattern"):
            if key not in rec:          # path is required (above); pattern has a default
                continue
            v = rec[key]
            if not isinstance(v, str) or not v.strip() or any(c in v for c in "\n\r"):
                raise src.error(f"records.{key}", "expected a non-empty name on one line (text), got "
                                                  f"{v!r:.60}")
        pat = rec.get("pattern", "*.txt")
        if "\0" in pat or pat.startswith(("/", "\\")) or ".." in re.split(r"[/\\]", pat):
            raise src.error("records.pattern", f"pattern '{pat}' may not leave the record folder ('..' or an "
                                               f"absolute path)")
        if not (p.parent / rec["path"]).is_dir():
            raise src.error("records.path", f"record folder '{rec['path']}' not found")
    else:
        raise src.error("records.source", f"'{source}' is not 'simqke' or 'folder'")
    integ = data.get("integrator", {})
    check_keys(src, integ, {"method", "rtol", "atol", "dt", "hmax"}, "integrator")
    if integ.get("method", "dopri5") not in ("rk4", "dopri5"):
        raise src.error("integrator.method", f"'{integ.get('method')}' is not 'rk4' or 'dopri5'")
    for k in ("rtol", "atol", "dt"):
        _check_number(src, f"integrator.{k}", integ.get(k), "pos")
    if integ.get("rtol") is not None and not integ["rtol"] <= STUDY_RTOL_MAX:
        raise src.error("integrator.rtol", f"a study's relative tolerance must be at most {STUDY_RTOL_MAX:g} (above it "
                                           f"the events and peaks are the integrator's, not the bridge's), got "
                                           f"{integ['rtol']!r}")
    _check_number(src, "integrator.hmax", integ.get("hmax"), "nonneg")
    stt = data.get("statistics", {})
    check_keys(src, stt, {"fit", "probability"}, "statistics")
    _check_number(src, "statistics.probability", stt.get("probability"), "pos")
    if stt.get("probability") is not None and not stt["probability"] < 1:
        raise src.error("statistics.probability", f"a non-exceedance probability is below 1, got {stt['probability']}")
    if stt.get("fit", "moments") not in FITS:
        raise src.error("statistics.fit", f"'{stt.get('fit')}' is not one of {', '.join(FITS)}")
    limits = data.get("limits", [])
    for i, lim in enumerate(limits):
        check_keys(src, lim, {"name", "output", "value"}, f"limits[{i}]", required=("name", "output", "value"))
        if any(str(other.get("name")) == str(lim["name"]) for other in limits[:i]):
            raise src.error(f"limits[{i}].name", f"limit name '{lim['name']}' is given twice (summary.json and the "
                                                 "tables name a limit by it)")
        if lim["output"] not in st["outputs"]:
            raise src.error(f"limits[{i}].output", f"'{lim['output']}' is not one of the study's outputs "
                                                  f"({', '.join(map(str, st['outputs']))})")
        check_limit_value(src, f"limits[{i}].value", lim["value"], lim["output"])
    hist = data.get("histories", [])
    for i, h in enumerate(hist):
        check_keys(src, h, {"variant", "level", "record"}, f"histories[{i}]", required=("level", "record"))
        if h["level"] not in levels:
            raise src.error(f"histories[{i}].level", f"{h['level']!r} is not one of the study's levels {levels}")
        n_rec = rec.get("count") if source == "simqke" else None
        if not (isinstance(h["record"], int) and h["record"] >= 1 and (n_rec is None or h["record"] <= n_rec)):
            raise src.error(f"histories[{i}].record", f"{h['record']!r} is not a record number (1 to {n_rec})")
    topo_data = read_source_bytes(topo)       # once: the variants checked here and the models built are one file
    tdata, _ = topology.read_toml(topo, topo_data)
    known = topology.variants_of(tdata)
    variants = st.get("variants") or [None]
    for v in variants:
        if v is not None and v not in known:
            raise src.error("study.variants", f"variant '{v}' is not defined in {topo.name} ({', '.join(known)})")
    spec = StudySpec(name=str(st["name"]), topology=str(topo), variants=variants, levels=[float(v) for v in levels],
                     scaling=scaling, outputs=list(st["outputs"]), records=dict(rec), integrator=dict(integ),
                     fit=stt.get("fit", "moments"), probability=float(stt.get("probability", 0.9)), limits=limits,
                     histories=hist, file=str(as_given(p)), file_sha256=src.sha256,
                     topology_data=(str(topo), topo_data))
    if rec.get("source") == "folder":
        spec.records["path"] = str((p.parent / rec["path"]).resolve())
    for k, v in (overrides or {}).items():
        if k == "count":
            spec.records["count"] = v
        elif k in ("method", "rtol", "dt"):
            spec.integrator[k] = v
    return spec




# ---------------------------------------------------------------------------------------
# store and fingerprints (generator.ensemble.store)
# ---------------------------------------------------------------------------------------

STORE_FORMAT = 3                # 3: results, failures and the plan as rows of store/store.sqlite
WORKER_MARK = parallel.WORKER_MARK      # /proc/<pid>/comm of a study pool worker (Linux)
_sha, _canon, _with_checksum, _log, _failpoint = store.sha, store.canon, store.with_checksum, store.log, store.failpoint


_UNSAFE = re.compile(r"[\x00-\x1f\x7f/\\]")


def safe_component(name, what: str = "name") -> str:
    """A name used as (part of) a file name: refused (StudyError) if it could leave its folder
    or names nothing ('..', '/', a back slash, NUL or another control character, empty after
    sanitising); returns the sanitised form (characters ``[A-Za-z0-9._-]``)."""
    s = str(name)
    if _UNSAFE.search(s) or s.strip() in (".", "..") or s.startswith("~"):
        raise StudyError(f"{what} {s!r} cannot be used in a file name (no '/', '\\', '..', NUL or control "
                         f"characters)")
    clean = re.sub(r"[^A-Za-z0-9._-]+", "_", s).strip("._-")
    if not clean:
        raise StudyError(f"{what} {s!r} is empty once made a file name")
    return clean


def _check_name(src, key: str, name) -> None:
    try:
        safe_component(name, "name")
    except StudyError as exc:
        raise src.error(key, str(exc)) from None


def _write_json(path: Path, d: dict) -> None:
    write_atomic(path, json_text(d, indent=1))


def _put(path: Path, text: str) -> None:
    """A table or summary file of the aggregation phase, atomically."""
    _failpoint("aggregate")
    write_atomic(path, text)


# ---------------------------------------------------------------------------------------
# records
# ---------------------------------------------------------------------------------------

def record_recipe(spec: StudySpec, level_index: int, i: int) -> dict:
    """Everything a generated record depends on (:func:`.engine.simqke_recipe`; a pair: its
    ``components`` and ``ratio_y`` too)."""
    r = engine.simqke_recipe(spec.records, spec.levels, level_index, i)
    if spec.records.get("components", 1) == 2:
        r.update(components=2, ratio_y=float(spec.records.get("ratio_y", 1.0)))
    return r


def record_path(out: Path, spec: StudySpec, level_index: int, i: int) -> Path:
    """The file of a generated record: named by level, number and the hash of its recipe, so a
    changed recipe never reuses an old file."""
    return engine.recipe_path(out, record_recipe(spec, level_index, i), level_index, i)


def make_record(recipe: dict, path: str, title: str, run_id: str = "") -> str:
    """Generate one record into ``path`` here (atomic, durable, with a checksum file); returns
    the path. A study generates on its executor and writes in the client
    (:func:`.engine.generate_records`)."""
    return engine.store_record(*engine.generate_record(recipe, path, title), run_id=run_id)


# The files a folder-source study takes without a ``records.pattern``: one list with
# ``records select`` (:data:`..motions.selection.RECORD_SUFFIXES`).
RECORD_SUFFIXES = selection.RECORD_SUFFIXES


def folder_records(spec: StudySpec) -> list[str]:
    """The record files of a folder-source study, sorted: those matching ``records.pattern``,
    or without one every ``*.txt``, ``*.AT2`` / ``*.at2`` file (:data:`RECORD_SUFFIXES`).
    A symbolic link to a regular file is a record the user put there (followed, wherever it
    points); an entry that is no regular file (a FIFO, a device, a socket, a folder, a broken
    link) is refused naming it (:func:`record_entry_problem`), never skipped silently."""
    folder = Path(spec.records["path"]).resolve()
    pat = spec.records.get("pattern")
    files = []
    for p in sorted(folder.glob(pat or "*")):
        if pat is None and p.suffix.lower() not in RECORD_SUFFIXES:
            continue
        why = record_entry_problem(p)
        if why:
            raise RecordError(f"{p}: {why}")
        files.append(str(p))
    return files


def record_entry_problem(p: Path) -> str | None:
    """Why the folder entry ``p`` cannot be a record file (read once, as a regular file), or
    None: a link is followed to what it names."""
    try:
        mode = os.stat(p).st_mode
    except FileNotFoundError:
        return f"a broken symbolic link (to '{os.readlink(p)}')" if p.is_symlink() else "file not found"
    except OSError as exc:
        return f"cannot read: {exc.strerror or exc}"
    if stat.S_ISREG(mode):
        return None
    kind = ("a folder" if stat.S_ISDIR(mode) else "a FIFO (named pipe)" if stat.S_ISFIFO(mode)
            else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "a socket" if stat.S_ISSOCK(mode)
            else "not a regular file")
    return (f"{kind}, not a record file: a folder source reads regular files only (remove it or narrow "
            f"records.pattern)")


def check_records(spec: StudySpec, files, models: dict) -> dict:
    """Read and validate every record file of the plan before any analysis runs: the file is a
    record, it has one acceleration column per support of every variant's model (a header
    naming the supports must name the model's, :meth:`Record.for_supports`) and, with
    ``scaling = "pga"``, it can be scaled (not all zero). Raises RecordError naming the file;
    returns file -> the record's fingerprint part (sha256 of its samples (m/s^2), shape, dt and
    t0 (s))."""
    part: dict = {}
    for f in files:
        if f in part:
            continue
        r = records_mod.read_record(f, allow_implausible=spec.records.get("allow_implausible") is True)
        for m in models.values():
            sup = m.get("supports")
            if sup:
                r.for_model(True, sup)      # a plan model's U.x, U.y: every column named (Record._plan_columns)
            elif r.acc.ndim != 1:
                raise RecordError(f"{f}: the record has {r.acc.shape[1]} acceleration columns but the model "
                                  f"{m.get('name', '')} has one support (uniform excitation)")
        if spec.scaling == "pga" and not r.pga > 0:
            raise RecordError(f"{f}: every sample is zero: the record cannot be scaled to the study's PGA levels")
        part[f] = {"samples_sha256": engine.samples_sha(r.acc), "shape": list(np.shape(r.acc)), "dt": r.dt,
                   "t0": r.t0}
    # two files of one record (a copy, with or without another header) would count twice in every mean
    # and Gumbel fit (red team P: b.txt = c.txt, both used, no warning)
    seen: dict = {}
    for f, fp in part.items():
        key = (fp["samples_sha256"], tuple(fp["shape"]), fp["dt"], fp["t0"])
        if key in seen:
            raise RecordError(f"{f} and {seen[key]} hold the same record (the same samples, dt and start time): it "
                              "would count twice in every statistic; remove one")
        seen[key] = f
    return part


# ---------------------------------------------------------------------------------------
# tasks
# ---------------------------------------------------------------------------------------

_MODELS: dict = {}


def _model(minfo: dict, bundle: dict | None = None):
    """The compiled model of a task, once per process: from the bundle the client sent (a Dask
    worker, maybe on another machine: installed into its own build cache,
    :func:`.engine.model_from_bundle`), else from the library the runner built (no derivation
    in the worker) when it is reachable, else derived and built here."""
    if bundle is not None:
        return engine.model_from_bundle(bundle)
    key = (minfo["lib"], minfo["metadata_sha256"])
    if key not in _MODELS:
        mf = Path(minfo["metadata_file"])
        if Path(minfo["lib"]).exists() and mf.exists():
            _MODELS[key] = build_model.load_prebuilt(minfo["lib"], json.loads(mf.read_text()))
        else:           # the bytes must be those the runner built from (a FIFO or an edited file is not)
            data = read_source_bytes(minfo["topology"])
            if minfo.get("topology_sha256") and sha256_hex(data) != minfo["topology_sha256"]:
                raise StudyError(f"{minfo['topology']}: the topology changed since the study built its models "
                                 f"(or is a stream that cannot be read again): rerun the study")
            _MODELS[key] = build_model.load_model(minfo["topology"], minfo["variant"], data=data)
    return _MODELS[key]


def task_id(variant, level: float, rec: int, incidence: float | None = None) -> str:
    return f"{variant or 'default'}__{level:g}g__R{rec + 1:02d}" + ("" if incidence is None else f"__i{incidence:g}")


def wants_history(spec: StudySpec, variant, level: float, rec: int) -> bool:
    for h in spec.histories:
        if (h.get("variant", "*") in ("*", variant)) and abs(float(h["level"]) - level) < 1e-12 and int(h["record"]) == rec + 1:
            return True
    return False


def _task_record(t: dict, shipped: dict | None):
    """The task's record, scaled and matched to the model's supports: the Record the client sent
    (a remote worker) or the file of the plan; its samples must be the fingerprinted ones."""
    r = shipped.get("record") if shipped else None
    if r is None:
        r = records_mod.read_record(t["record_file"], allow_implausible=t.get("allow_implausible", False))
    want = t.get("record_samples_sha256")
    if want and engine.samples_sha(r.acc) != want:
        # the file was edited after the plan fingerprinted it: these are not the samples the
        # task's fingerprint (and the study's provenance) names, so no result is made of them
        raise RecordError(f"{t['record_file']}: the record changed after the study was planned (its samples "
                          "differ from the fingerprinted ones): run the study again to plan with the new file")
    if t["model"].get("supports"):
        r = r.for_model(True, t["model"]["supports"])     # columns by the header's support names
    if t["scaling"] == "pga":
        # one factor for every column: a pair's stronger component, a multi-support record's largest |a| of
        # any support's x or y column, to the level; before turning it (every angle has the same intensity)
        r = r.scaled_to_pga(t["level"])
    if t.get("incidence_deg") is not None:
        turn = records_mod.rotate_supports if records_mod.is_plan_multi(r.supports) else records_mod.rotate_pair
        r = turn(r, t["incidence_deg"])       # a multi-support record: every support's (x, y) by the same angle
    return r


def run_task(t: dict, run_id: str = "", shipped: dict | None = None) -> dict:
    """One analysis, described entirely by ``t`` (see :func:`plan`; ``shipped``: the model
    bundle and the Record on a Dask worker); returns the result dict, which the client
    stores (a history as ``_history_npz`` bytes). Peaks in m; safe to run in a worker."""
    check_parent()
    tid = t["task"]
    head = {"task": tid, "fingerprint": t["fingerprint"], "variant": t["variant"], "level": t["level"],
            "record": t["rec"] + 1, "record_file": t["record_file"]}
    if t.get("incidence_deg") is not None:
        head["incidence_deg"] = t["incidence_deg"]
    t0 = time.perf_counter()
    try:
        r = _task_record(t, shipped)
        cm = _model(t["model"], shipped["model"]) if shipped else _model(t["model"])
        it = t["integrator"]
        opts = runtime.Options(method=it["method"], rtol=it["rtol"], atol=it["atol"], dt=it["dt"], hmax=it["hmax"])
        hist = t["history"]
        if hist:
            opts.out_dt = r.dt
        # only the study's outputs are tracked and no energy states (issue 15: pay for what is asked;
        # the energy balance is a check mode of simulate --energy)
        with warnings.catch_warnings():
            # a drift between supports is warned by simulate and the API, not per task of a study (one
            # line per level and variant would flood it; SIMQKE records end at v = u = 0 anyway)
            warnings.simplefilter("ignore", SupportDriftWarning)
            # a multi-support plan model takes its columns by name only: the Record, not its array
            named = records_mod.is_plan_multi(t["model"].get("supports") or [])
            res = cm.simulate(r if named else r.acc, None if named else r.dt, opts, params=t["model"]["params"],
                              sample=t["outputs"] if hist else None, t0=r.t0, outputs=list(t["outputs"]), energy=False,
                              allow_implausible=bool(t.get("allow_implausible", False)))
        peaks = {o: res.peak(o) for o in t["outputs"]}
        out_d = {**head, "peaks": peaks, "events": res.events, "energy": res.energy(), "stats": res.stats,
                 "wall_s": time.perf_counter() - t0}
        if hist:
            buf = io.BytesIO()
            np.savez(buf, t=res.t, y=res.y, names=np.array(res.sampled))
            out_d["history"] = f"store/histories/{t['fingerprint']}.npz"
            out_d["_history_npz"] = buf.getvalue()
    except (Interrupted, KeyboardInterrupt):
        raise
    except Exception as exc:  # noqa: BLE001 - a failed task is reported, the study goes on
        return {**head, "error": f"{type(exc).__name__}: {exc}"}
    return out_d


Progress = engine.Progress


def _software() -> dict:
    v = {"python": platform.python_version(), "bridgegen": __version__, "numbers_version": NUMBERS_VERSION}
    for m in ("numpy", "sympy", "casadi"):
        try:
            v[m] = metadata.version(m)
        except metadata.PackageNotFoundError:
            v[m] = None
    return v


def _machine() -> dict:
    return {"platform": platform.platform(), "machine": platform.machine(), "cpu_count": os.cpu_count()}


def _file_sha(path) -> str | None:
    """sha256 of a regular file's bytes; None for a stream (``/dev/stdin``: reading it would
    consume or wait for someone else's input) or a file that cannot be read."""
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return None
        return _sha(Path(path).read_bytes())
    except OSError:
        return None


def _regular(path) -> bool:
    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except OSError:
        return True          # missing: reported as changed


def _models_topology_sha(models: dict, spec: StudySpec) -> str | None:
    """The sha256 of the topology bytes the study's models were built from (read once, in
    :func:`_build_models`), not of the file as it is now: provenance names what was run."""
    for m in models.values():
        if m.get("topology_sha256"):
            return m["topology_sha256"]
    return _sha(topology_bytes(spec))



def _integrator(spec: StudySpec) -> dict:
    return integrator_settings(spec.integrator)


_BUILT: dict = {}


def _build_models(spec: StudySpec, store: Path, ex: parallel.Executor | None = None, rk4_check: bool = True) -> dict:
    """Build every variant once (at once on ``ex``'s pool workers when the cache lacks them,
    :func:`.build_model.build_models`; the analyses' workers load the libraries without
    deriving); returns variant -> model info with the model hash and the full parameter vector."""
    models = {}
    topo_bytes = topology_bytes(spec)     # read once (load_study): the check, the models, the provenance share them
    topo_sha = sha256_hex(topo_bytes)
    build_model.build_models([(spec.topology, v, topo_bytes) for v in spec.variants], ex)
    known: set = set()
    for v in spec.variants:
        # a topology is one file: same bytes, same model (once per process), in the cache now in force
        # (a library of another BRIDGEGEN_CACHE is refused by the workers' load)
        key = (topo_sha, str(v), str(build_compile.cache_root()))
        cm = _BUILT.get(key)
        if cm is None or not Path(cm.path).exists():
            cm = _BUILT[key] = build_model.load_model(spec.topology, v, data=topo_bytes)
        md_text = json.dumps(cm.ir.metadata()) + "\n"
        md_sha = _sha(md_text)
        mf = store / "models" / f"{md_sha}.json"      # by content hash, never by a sanitised name
        over = {k: float(x) for k, x in (spec.params or {}).items() if k in cm.param_names}
        p = cm.params(over)       # checks the overrides against the declared domains
        models[str(v)] = {"lib": str(cm.path), "metadata_file": str(mf), "metadata_sha256": md_sha, "_text": md_text,
                          "model_hash": cm.ir.model_hash(), "params": {**cm.defaults(), **over},
                          "param_vector": [float(x) for x in p], "topology": spec.topology, "variant": v,
                          "topology_sha256": topo_sha,
                          "name": cm.name, "supports": list(cm.ir.supports) if cm.ir.multi else None}
        known |= set(cm.param_names)
        _check_pairs(spec, cm)
        if rk4_check:
            _check_rk4(spec, cm, p)
        missing = [o for o in spec.outputs if o not in cm.output_names]
        if missing:          # before any analysis runs (they would all fail)
            raise StudyError(f"{spec.file}: study.outputs: '{missing[0]}' is not an output of {cm.name}; outputs: "
                             f"{', '.join(n for n, e in zip(cm.output_names, cm.ir.outputs) if e.kind == 'named')}, "
                             "the coordinates and <element>.deformation/.force")
        unit_of = {n: e.unit for n, e in zip(cm.output_names, cm.ir.outputs)}
        for i, lim in enumerate(spec.limits):      # again with the model's units (a named output in m, say)
            why = limit_value_problem(lim["value"], lim["output"], unit_of.get(lim["output"]))
            if why:
                raise StudyError(f"{spec.file}: limits[{i}].value: {why}")
    unknown = sorted(set(spec.params or {}) - known)
    if unknown:
        raise StudyError(f"{spec.topology}: no parameter named {', '.join(map(repr, unknown))} in any variant "
                         f"(parameters: {', '.join(sorted(known))})")
    return models


def _check_rk4(spec: StudySpec, cm, p) -> None:
    """An RK4 study's step against the model's stable step at rest and a SIMQKE suite's sampling
    interval, once per model before any analysis (red team P: dt = 0.01 s ran all 35 analyses
    of two_span, each failing with the same 'larger than the stable step 0.00829 s', a folder of
    n/a tables and exit 1): refused as bad input naming integrator.dt."""
    it = _integrator(spec)
    if it["method"] != "rk4":
        return
    opts = runtime.Options(method="rk4", dt=it["dt"], hmax=it["hmax"])
    # a SIMQKE suite's interval as its records are drawn (the recipe's default, not a second copy of it)
    dt_rec = engine.simqke_recipe(spec.records, spec.levels, 0, 0)["dt"] if spec.records.get("source") == "simqke" \
        else math.inf
    try:
        runtime._check_rk4_step(cm, p, opts, 0.0, cm.init_state(p), None, dt_rec)
    except IntegrationError as exc:
        raise StudyError(f"{spec.file or 'study'}: integrator.dt: {exc}") from None


def _check_pairs(spec: StudySpec, cm) -> None:
    """Record pairs (``records.components = 2``) and incidence angles are a plan model's
    (supports ``x``, ``y``); SIMQKE's one ground motion is a model with one support's."""
    plan = cm.ir.multi and list(cm.ir.supports) == records_mod.PLAN_COMPONENTS
    multi_plan = records_mod.is_plan_multi(cm.ir.supports)     # U.x, U.y per unit (docs/plan.md section 12)
    rec = spec.records
    if multi_plan and rec.get("source") == "simqke":
        raise StudyError(f"{spec.file}: records: {cm.name} has multi-support excitation in plan (supports "
                         f"{', '.join(cm.ir.supports)}): SIMQKE generates one ground motion (or pair) per record; "
                         f"use a folder of records whose header names every support's columns "
                         f"('# t {' '.join(cm.ir.supports)}', e.g. written by motions --wave-speed)")
    if multi_plan:
        return          # a folder of named records; incidence_deg turns every support's pair
    if rec.get("components", 1) == 2 and not plan:
        raise StudyError(f"{spec.file}: records.components: 2 components are the pair (x, y) of a plan model; "
                         f"{cm.name} is not one ([model] plane = \"plan\"): give components = 1")
    if rec.get("incidence_deg") is not None and not plan:
        raise StudyError(f"{spec.file}: records.incidence_deg: an angle of incidence turns a record pair (x, y) of a "
                         f"plan model; {cm.name} is not one ([model] plane = \"plan\")")
    if rec.get("source") == "simqke" and rec.get("components", 1) == 1 and cm.ir.multi and len(cm.ir.supports) > 1:
        hint = ("records.components = 2 (the pair x, y)" if plan else "a folder of records with one column per "
                f"support (header '# t {' '.join(cm.ir.supports)}')")
        raise StudyError(f"{spec.file}: records.source: SIMQKE generates one ground acceleration per record but "
                         f"{cm.name} has {len(cm.ir.supports)} supports ({', '.join(cm.ir.supports)}): use {hint}")


def _components(spec: StudySpec, models: dict) -> dict:
    """What the study's results depend on, by heading, for naming what changed."""
    recs = {k: v for k, v in spec.records.items()}
    return {"numbers version": NUMBERS_VERSION, "variants": [str(v) for v in spec.variants], "levels": spec.levels,
            "scaling": spec.scaling, "outputs": spec.outputs, "histories": spec.histories,
            "integrator": fingerprinted_settings(_integrator(spec)), "records": recs,
            "models": {v: {"equations": m["model_hash"], "parameters": _sha(_canon(m["param_vector"]))}
                       for v, m in models.items()}}


def _what_changed(old: dict | None, new: dict) -> list[str]:
    if not old:
        return ["no manifest of the old store"]
    why = []
    for k in new:
        a, b = old.get(k), new[k]
        if a == b:
            continue
        if k in ("integrator", "records") and isinstance(a, dict):
            for kk in sorted(set(a) | set(b)):
                if a.get(kk) != b.get(kk):
                    why.append(f"{kk} changed" if k == "integrator" else f"records.{kk} changed")
        elif k == "models" and isinstance(a, dict):
            for v in b:
                if v in a:
                    for part in ("equations", "parameters"):
                        if a[v].get(part) != b[v].get(part):
                            why.append(f"model {'(default variant)' if v == 'None' else v} {part} changed")
        else:
            why.append(f"{k} changed")
    return why


def plan(spec: StudySpec, models: dict, rec_files: dict, n_rec: int,
         rec_part: dict | None = None) -> list[dict]:
    """Every analysis of the study, each with its fingerprint: the model (hash of the
    equations and the full parameter vector), the record (sha256 of its samples, dt, t0, the
    scaling), the integrator options, the outputs, the numbers version."""
    integ = _integrator(spec)
    if rec_part is None or not set(rec_files.values()) <= set(rec_part):
        rec_part = check_records(spec, rec_files.values(), models)     # a bad record stops the study here
    tasks = []
    for v in spec.variants:
        m = models[str(v)]
        for li, lev in enumerate(spec.levels):
            for i in range(n_rec):
                f = rec_files[(li, i)]
                hist = wants_history(spec, v, lev, i)
                for a in incidences(spec):
                    parts = {"numbers": NUMBERS_VERSION, "task": {"variant": v, "level": lev, "record": i + 1},
                             "model": {"hash": m["model_hash"], "params": m["param_vector"]},
                             "record": rec_part[f], "scaling": {"mode": spec.scaling, "pga": lev if spec.scaling == "pga" else None},
                             "integrator": fingerprinted_settings(integ), "outputs": list(spec.outputs), "history": hist}
                    if a is not None:       # absent without angles: the fingerprints of every other study stay
                        parts["task"]["incidence_deg"] = a
                    tasks.append({"task": task_id(v, lev, i, a), "fingerprint": fingerprint(parts), "variant": v,
                                  "level": lev, "li": li, "rec": i, "record_file": f, "scaling": spec.scaling,
                                  "record_samples_sha256": rec_part[f]["samples_sha256"], "incidence_deg": a,
                                  "allow_implausible": spec.records.get("allow_implausible") is True,
                                  "integrator": integ, "outputs": list(spec.outputs), "history": hist,
                                  "model": {k: m[k] for k in ("lib", "metadata_file", "metadata_sha256", "params",
                                                              "topology", "variant", "supports")}})
    return tasks


def incidences(spec: StudySpec) -> list:
    """The incidence angles (degrees) of a study's record pairs, ``[None]`` without
    ``records.incidence_deg`` (each record as it is)."""
    a = spec.records.get("incidence_deg")
    return [None] if a is None else [float(x) for x in a]


_store_dirs, _load_manifest = store.study_dirs, store.load_manifest


def _has_store(out: Path) -> bool:
    return store.exists(out)


#: what a study writes in OUT and --force clears: its folders, then its files
STUDY_FOLDERS = ("store", "records", "tables", "figures")
STUDY_FILES = ("summary.json", "comparison.csv", "comparison.md")


def _fresh_targets(out: Path) -> tuple[list[Path], list[Path]]:
    """What --force removes in OUT: the folders (store, generated records, tables, figures; a
    symbolic link to a folder is left alone) and the files (summary, comparison; a link is
    removed, not what it names)."""
    dirs = [out / d for d in STUDY_FOLDERS if (out / d).is_dir() and not (out / d).is_symlink()]
    files = [out / f for f in STUDY_FILES if (out / f).is_file()]
    return dirs, files


def _cleared(f: str, out: Path) -> Path | None:
    """The folder or file of OUT that --force removes, or that the study writes into (a store,
    records, tables or figures folder that is a symbolic link: --force leaves it, the study
    writes there), holding the record file f, a link on its way to the file, or the file itself;
    None when there is none."""
    dirs = [out / d for d in STUDY_FOLDERS if (out / d).is_dir()]
    where = [d.resolve() for d in dirs]
    names = [x.absolute() for x in _fresh_targets(out)[1]]
    hops, q = [], Path(f).absolute()
    for _ in range(40):                     # every link on the way (a chain through OUT/store ...)
        hops.append(q)
        if not q.is_symlink():
            break
        q = (q.parent / os.readlink(q)).absolute()
    hops.append(Path(f).resolve())
    for q in dict.fromkeys(hops):
        qr = q.parent.resolve() / q.name
        for d, dr in zip(dirs, where):
            if dr == qr or dr in qr.parents:
                return d
        if q in names or qr in names:
            return q
    return None


def _fresh(out: Path) -> None:
    """--force: remove what a study wrote in OUT (store, generated records, tables, figures,
    summary, comparison); nothing else in the folder is touched."""
    dirs, files = _fresh_targets(out)
    for d in dirs:
        shutil.rmtree(d)
    for f in files:
        f.unlink()


def _enospc(exc: OSError) -> bool:
    return exc.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC))


# ---------------------------------------------------------------------------------------
# the runner
# ---------------------------------------------------------------------------------------

def run_study(spec: StudySpec, out: str | Path, workers: int | None = None, dask: str | None = None,
              resume: bool = False, quiet: bool = False, max_tasks: int | None = None,
              force: bool = False, executor: parallel.Executor | None = None, keep_mark: bool = False,
              rk4_check: bool = True) -> dict:
    """Run (or resume) a study and write its store, statistics and reports.

    Every analysis is stored under its fingerprint as soon as it finishes (a row of the open batch);
    ``resume`` (or the same study again) reuses exactly the stored results whose fingerprint
    matches and recomputes the rest; a store of a different study is refused unless
    ``resume`` or ``force`` (start fresh). One run at a time per folder (file lock).
    ``executor``: an open :class:`generator.common.parallel.Executor` to run on (sensitivity
    and calibrate run many studies on one), else one is opened for ``workers`` / ``dask``.
    ``keep_mark``: leave the mark of the writing phase (``store/writing_tables``) for the caller,
    which writes more (the CLI's figures, a reproduction's comparison) and then calls
    :func:`done_writing`. ``rk4_check``: refuse an RK4 step above a model's stable step before any
    analysis (a study); False for a setting of sensitivity or a point of calibrate, whose failed
    analyses are reported with the setting and the run goes on (review R: the refusal ended the
    whole run at its first such setting)."""
    out = Path(out)
    with _study_lock(out), _disk_full(out):
        return _run_locked(spec, out, workers, dask, resume, quiet, max_tasks, force, executor, keep_mark, rk4_check)


def done_writing(out: str | Path) -> None:
    """The end of a study folder's writing phase: its mark removed (see :func:`run_study`)."""
    with contextlib.suppress(FileNotFoundError):
        _store_dirs(Path(out))["writing"].unlink()


@contextlib.contextmanager
def _study_lock(out: Path):
    """The study folder's lock for a block. Refused before anything was written (a --dask value
    that cannot be reached, a bad study): a folder this block created holds only its lock, which
    goes with it, so nothing half-written is left."""
    fresh = not os.path.lexists(out)
    lock = FolderLock(out).acquire()
    try:
        yield lock
    except BaseException:
        lock.release()
        if fresh and out.is_dir() and [q.name for q in out.iterdir()] == [lock.path.name]:
            lock.path.unlink(missing_ok=True)
            out.rmdir()
        raise
    finally:
        lock.release()                         # once only: release() is a no-op when not held


def _run_locked(spec, out, workers, dask, resume, quiet, max_tasks, force, executor=None, keep_mark=False,
                rk4_check=True) -> dict:
    t_all = time.perf_counter()
    workers = workers or os.cpu_count() or 1
    run_id = f"{os.getpid()}-{time.time_ns()}"
    store.batch_policy()                  # a malformed BRIDGEGEN_STORE_BATCH is refused before anything is written
    # first: a --dask address that cannot be reached is refused before anything is built or written
    ex = executor if executor is not None else parallel.open_executor(workers, dask)
    kind, n_workers = ex.kind, (ex.n_workers() if ex.kind != "serial" else 1)
    ctx: dict = {"tasks": []}
    try:
        ctx.update(_prepare(spec, out, resume, force, ex, rk4_check))
        rec_files, n_rec = _records_phase(spec, out, ex, ctx, run_id, quiet)
        todo = _plan_phase(spec, out, ctx, rec_files, n_rec, quiet)
        _analyses_phase(out, ex, ctx, todo[:max_tasks] if max_tasks is not None else todo, run_id, quiet)
    except (KeyboardInterrupt, Interrupted):
        if executor is None:
            ex.kill()
        _close_store(ctx, quiet=True)          # the last batch, then count what is stored
        raise Interrupted(f"interrupted: {_count_done(out, ctx['tasks'])} finished analyses are in the store {out}; "
                          f"--resume continues") from None
    except BaseException:
        if executor is None:
            ex.kill()
        _close_store(ctx, quiet=True)
        raise
    _close_store(ctx)
    if executor is None:
        ex.close()
    return _finish(spec, out, ctx, kind, n_workers, t_all, keep_mark)


def _close_store(ctx: dict, quiet: bool = False) -> None:
    """Commit the store's last batch and close it (``quiet``: on the way out of an error)."""
    if ctx.get("store") is not None:
        ctx.pop("store").close(quiet)


def _prepare(spec: StudySpec, out: Path, resume: bool, force: bool, ex=None, rk4_check: bool = True) -> dict:
    """Before any executor: clean a killed run's temporaries, build the models, check a folder
    source's records, compare with the store already in OUT; returns the run's context."""
    S = _store_dirs(out)
    files = []
    if spec.records["source"] == "folder":
        # the folder's files first: an empty or missing folder is bad input, refused before any
        # model is built or an old store is cleared (--force)
        files = folder_records(spec)
        if not files:
            path = spec.records["path"]
            what = "no such folder" if not Path(path).is_dir() else (
                f"no record files (pattern '{spec.records.get('pattern', '*.txt, *.AT2, *.at2')}')")
            raise StudyError(f"{spec.file or 'study'}: records.path = '{path}': {what}")
        # --force clears OUT's store, records, tables and figures: never the study's own records,
        # whether records.path or the pattern reaches there, or a record is a link to a file there
        for f in files if force else ():
            hit = _cleared(f, out)
            if hit is not None:
                pat = spec.records.get("pattern")
                raise StudyError(f"{spec.file or 'study'}: records.path = '{spec.records['path']}'"
                                 f"{f', pattern = {pat!r}' if pat else ''}: the record {f} is "
                                 f"{'inside ' if hit.is_dir() else ''}{hit}, "
                                 f"which --force clears or the study writes into: copy the records elsewhere or "
                                 f"choose another -o")
    if force:
        _fresh(out)
    cleaned = sum(len(clean_temp(out / d)) for d in STUDY_FOLDERS) + \
        len(clean_temp(out, recursive=False))
    timings = {}
    t0 = time.perf_counter()
    models = _build_models(spec, S["store"], ex, rk4_check)
    spec.models = {v: {"lib": m["lib"], "metadata_file": m["metadata_file"]} for v, m in models.items()}
    timings["models_s"] = time.perf_counter() - t0
    rec_part = None
    if spec.records["source"] == "folder":
        # every record is read and checked before anything is written or run: a file that is not a
        # record (or does not fit a variant's supports) is bad input, not a failed analysis
        t0 = time.perf_counter()
        rec_part = check_records(spec, files, models)
        timings["check_records_s"] = time.perf_counter() - t0
    comps = _components(spec, models)
    old = _load_manifest(out)
    existed = _has_store(out)
    if existed and old and old.get("study") not in (None, spec.name):
        raise StudyError(f"{out}: holds the store of study '{old.get('study')}', not '{spec.name}': --resume "
                         "never mixes two studies; use --force to start fresh, or another -o")
    if existed and not resume:
        changed = _what_changed(old["components"] if old else None, comps)
        if changed:
            raise StudyError(f"{out}: holds the store of a different study ({', '.join(changed)}); use --resume to "
                             f"keep the results that still match, --force to start fresh, or another -o")
    for d in (S["store"], out / "records"):
        d.mkdir(parents=True, exist_ok=True)
    for m in models.values():
        mf = Path(m["metadata_file"])
        if _file_sha(mf) != m["metadata_sha256"]:
            write_atomic(mf, m["_text"])
        del m["_text"]
    return {"S": S, "models": models, "rec_part": rec_part, "comps": comps, "old": old, "existed": existed,
            "timings": timings, "store_info": {"cleaned_temp_files": cleaned}}


def _records_phase(spec: StudySpec, out: Path, ex, ctx: dict, run_id: str, quiet: bool) -> tuple[dict, int]:
    """The record file of every (level, record): a folder's files, or SIMQKE records generated
    on the executor (those whose checksum file matches are kept) and written here."""
    t0 = time.perf_counter()
    rec_files: dict[tuple[int, int], str] = {}
    if spec.records["source"] == "simqke":
        n_rec = int(spec.records.get("count", 10))
        jobs = []
        for li in range(len(spec.levels)):
            for i in range(n_rec):
                p = record_path(out, spec, li, i)
                rec_files[(li, i)] = str(p)
                if not record_ok(p):
                    jobs.append((record_recipe(spec, li, i), str(p)))
        ctx["store_info"]["records_generated"] = engine.generate_records(
            ex, jobs, f"study {spec.name}", quiet, run_id, on_each=lambda: _failpoint("records"))
    else:
        files = list(ctx["rec_part"])
        n_rec = len(files)
        for li in range(len(spec.levels)):
            for i, f in enumerate(files):
                rec_files[(li, i)] = f
    ctx["timings"]["records_s"] = time.perf_counter() - t0
    return rec_files, n_rec


def _plan_phase(spec: StudySpec, out: Path, ctx: dict, rec_files: dict, n_rec: int, quiet: bool) -> list:
    """Plan, write the manifest, decide what is kept; returns the tasks to run."""
    t0 = time.perf_counter()
    S, models, old, existed = ctx["S"], ctx["models"], ctx["old"], ctx["existed"]
    tasks = ctx["tasks"] = plan(spec, models, rec_files, n_rec, ctx["rec_part"])
    old_plan = set(store.plan_of(out))
    kept, todo, corrupt = [], [], []
    reasons: dict[str, int] = {}
    db = ctx["store"] = store.Store(out)        # closed by _run_locked
    if db.moved_aside:
        corrupt.append(f"store/{store.DB_NAME}: {db.moved_aside[1]} (moved to {db.moved_aside[0]})")
    fps = [t["fingerprint"] for t in tasks]
    old_corrupt, ctx["store_info"]["migrated"] = db.migrate(set(fps))     # an old store's files become rows
    state = store.scan(out, fps)
    done = set(state["done"])
    for t in tasks:
        fp = t["fingerprint"]
        if fp in done:
            kept.append(t)
            continue
        if fp in state["corrupt"] or fp in old_corrupt:
            if fp in old_corrupt:
                corrupt.append(": ".join(old_corrupt[fp]))
            else:
                corrupt.append(f"{state['where'][fp]}: {state['corrupt'][fp]}")
                db.set_corrupt(fp, state["corrupt"][fp])
            reasons["corrupt"] = reasons.get("corrupt", 0) + 1
        elif fp in state["failed"]:
            reasons["failed before"] = reasons.get("failed before", 0) + 1
        elif fp in old_plan:
            reasons["not finished"] = reasons.get("not finished", 0) + 1
        else:
            reasons["new"] = reasons.get("new", 0) + 1
        todo.append(t)
    changed = _what_changed(old["components"] if old else None, ctx["comps"]) if old else []
    why = [f"{n} {k}" for k, n in reasons.items() if k != "new"]
    if reasons.get("new"):
        why.insert(0, ", ".join(changed) if changed and existed else f"{reasons['new']} new")
    msg = f"{len(kept)} kept, {len(todo)} recomputed" + (f" ({'; '.join(why)})" if why else "")
    ctx["store_info"].update(kept=len(kept), recomputed=len(todo), reasons=reasons, changed=changed,
                             corrupt=corrupt, message=msg)
    manifest = {"format": STORE_FORMAT, "study": spec.name, "study_file": spec.file,
                "study_file_sha256": (spec.file_sha256 or _file_sha(spec.file)) if spec.file else None,
                "topology": spec.topology, "topology_sha256": _models_topology_sha(models, spec),
                "spec": {k: v for k, v in spec.to_dict().items() if k != "models"}, "components": ctx["comps"],
                "software": _software(), "written": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    if spec.records.get("source") == "folder":
        manifest["records_sha256"] = _folder_digest(spec.records)
    # the plan goes into the database with the manifest (one transaction); manifest.json is its copy
    manifest = db.set_plan(manifest, [(t["fingerprint"], t["task"]) for t in tasks])
    _write_json(S["manifest"], manifest)
    _write_json(S["store"] / "study.json", manifest["spec"])
    if not quiet and (existed or corrupt):
        for c in corrupt:
            sys.stderr.write(f"corrupt result {c}: recomputed\n")
        sys.stderr.write(f"store {out}: {msg}\n")
    ctx["timings"]["plan_s"] = time.perf_counter() - t0
    return todo


def _shipping(ex, models: dict, todo: list):
    """The argument sets of the analyses: (task, run_id) locally; on Dask also the model bundle
    and the Record, scattered once each (models and records travel as content)."""
    if not ex.remote:
        return lambda t, run_id: (t, run_id)
    bundles = {v: engine.model_bundle(m["lib"], Path(m["metadata_file"]).read_text()) for v, m in models.items()}

    recs: dict = {}

    def args(t, run_id):
        b, f = bundles[str(t["variant"])], t["record_file"]
        if f not in recs:
            recs[f] = ex.share(("record", f), records_mod.read_record(
                f, allow_implausible=t.get("allow_implausible", False)))
        return t, run_id, {"model": ex.share(("model", b["lib_sha256"], b["metadata_sha256"]), b), "record": recs[f]}
    return args


def _analyses_phase(out: Path, ex, ctx: dict, todo: list, run_id: str, quiet: bool) -> None:
    """Run ``todo`` on the executor; the client stores each result as it comes back."""
    t0 = time.perf_counter()
    S, db = ctx["S"], ctx["store"]
    pr = engine.progress(ex, len(todo), "analyses", quiet)

    def done(res):
        fp = res["fingerprint"]
        if "error" not in res:          # one line per analysis computed (received: maybe not stored)
            _log(S["store"], f"{fp} {res['task']} {run_id}")
        _failpoint("analyses")
        if "error" in res:
            d = _with_checksum(res)
            db.put_failed(fp, d, json_text(d, indent=1))
            if not quiet:
                sys.stderr.write(f"\ntask {res['task']} failed: {res['error']} (record {res['record_file']})\n")
        else:
            npz = res.pop("_history_npz", None)
            if npz is not None:
                write_atomic(out / res["history"], npz)
            d = _with_checksum(res)
            db.put_result(fp, d, json_text(d, indent=1))       # a row of the open batch (and its failure goes)
        pr.step()
    args = _shipping(ex, ctx["models"], todo)
    # pool: one task per worker in flight (a kill loses at most those); Dask: batches of analyses
    ex.map(run_task, (args(t, run_id) for t in todo), done, batch=engine.DASK_BATCH)
    ctx["timings"]["analyses_s"] = time.perf_counter() - t0


def _finish(spec: StudySpec, out: Path, ctx: dict, kind: str, n_workers: int, t_all: float,
            keep_mark: bool = False) -> dict:
    """Statistics, tables, summary.json with provenance."""
    t0 = time.perf_counter()
    timings, models = ctx["timings"], ctx["models"]
    # a mark while tables/, figures/ and summary.json are rewritten, removed after summary.json: a run
    # killed in between leaves files of two runs side by side, which --status then reports (red team:
    # it said "done" over units.md of the new study beside joints.md and summary.json of the old).
    # Set before the statistics: a run that stops in aggregate wrote no table either (red team: a
    # [[limits]] value "abc" crashed there, and --status said "done")
    writing = _store_dirs(out)["writing"]
    write_atomic(writing, f"tables, figures and summary.json being written since {time.time():.0f} (PID {os.getpid()})\n")
    summary = aggregate(spec, out, ctx["tasks"])
    write_tables(spec, summary, out)
    timings["aggregate_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - t_all
    summary["timings"] = timings
    summary["workers"] = n_workers
    summary["executor"] = kind
    summary["store"] = ctx["store_info"]
    fps = summary.pop("_fingerprints")
    tables = {"statistics": fps, "tables/statistics.csv": fps, "limits": fps}
    for tname in ("units", "joints"):
        if (out / "tables" / f"{tname}.csv").exists():
            tables[f"tables/{tname}.csv"] = tables[f"tables/{tname}.md"] = fps
    summary["provenance"] = {"software": _software(), "machine": _machine(), "timings": timings,
                             "study_file_sha256": (spec.file_sha256 or _file_sha(spec.file)) if spec.file else None,
                             "topology_sha256": _models_topology_sha(models, spec), "tables": tables,
                             "models": {v: {"model_hash": m["model_hash"], "name": m["name"],
                                            "metadata_sha256": m["metadata_sha256"]} for v, m in models.items()}}
    _put(out / "summary.json", json_text(summary, indent=1))
    if not keep_mark:
        done_writing(out)
    return summary


def _count_done(out: Path, tasks: list) -> int:
    return store.count_done(out, [t["fingerprint"] for t in tasks])


_plan_of, load_results = store.plan_of, store.load_results


UNSCALED_NOTE = ("scaling 'none': the records are run as they are, each at its own PGA; the level is a label, "
                 "not a PGA the records were scaled to")


def aggregate(spec: StudySpec, out: Path, tasks: list | None = None) -> dict:
    """Statistics per (variant, level, output) over the records; limits and fragility.
    Only the results of the current plan are used (peaks in m)."""
    out = Path(out)
    groups: dict = {}         # (variant, level) -> [{output: peak |value| (m)}]: streamed, only the peaks kept
    fps = []
    for r in store.iter_results(out, tasks):
        fps.append(r["fingerprint"])
        groups.setdefault((r["variant"], r["level"], r.get("incidence_deg")), []).append(
            {o: p["absmax"] for o, p in r["peaks"].items()})
    failed = list(store.iter_failed(out, tasks))
    table = []
    planned = _planned_counts(spec, tasks)
    units = _output_units(spec)
    fractile = fractile_name(spec.probability)      # 'gumbel90' at p = 0.9, else 'gumbel50', 'gumbel95', ...
    for (v, lev, a), rs in sorted(groups.items(), key=lambda k: (str(k[0][0]), k[0][1], k[0][2] or 0.0)):
        for o in spec.outputs:
            x = [r[o] for r in rs]
            s = summarize(x, spec.probability)
            s.update(variant=v, level=lev, output=o, fit=spec.fit, **{fractile: s[f"gumbel_{spec.fit}"]},
                     planned=planned.get((v, lev, a), len(rs)), unit=units.get(o, ""))
            if a is not None:
                s["incidence_deg"] = a
            table.append(s)
    limits = []
    for lim in spec.limits:
        for v, a in ((v, a) for v in spec.variants for a in incidences(spec)):
            lv, k, n = [], [], []
            for lev in spec.levels:
                rs = groups.get((v, lev, a), [])
                if not rs:
                    continue
                lv.append(lev)
                n.append(len(rs))
                k.append(sum(1 for r in rs if r[lim["output"]] > float(lim["value"])))   # absmax > value
            if lv:
                limits.append({"limit": lim["name"], "output": lim["output"], "value": lim["value"], "variant": v,
                               **({} if a is None else {"incidence_deg": a}), "levels": lv, "exceedances": k, "totals": n,
                               "probability": [a / b for a, b in zip(k, n)],
                               "fragility_lognormal": lognormal_fragility(lv, k, n)})
    return {"study": spec.name, "n_results": len(fps), "n_failed": len(failed),
            "failed": [{"task": f["task"], "record_file": f["record_file"], "error": f["error"]} for f in failed],
            "fit": spec.fit, "probability": spec.probability, "scaling": spec.scaling,
            **({"level_note": UNSCALED_NOTE} if spec.scaling == "none" else {}),
            **_excitation_info(spec),
            "fit_note": _fit_note(table),
            "statistics": table, "limits": limits, "_fingerprints": fps}


def _excitation_info(spec: StudySpec) -> dict:
    """For a plan model with multi-support excitation (docs/plan.md section 12): the supports and
    a note of how its records were scaled and turned (``excitation`` and ``excitation_note`` of
    summary.json, said in the paper-layout tables too); {} for every other model."""
    sup = _metadata_of(spec).get("supports") or []
    if not records_mod.is_plan_multi(sup):
        return {}
    units = list(dict.fromkeys(str(n).rsplit(".", 1)[0] for n in sup))
    how = ("scaled by one factor per record (every column alike) so that its largest |acceleration| over the "
           "x and y columns of every support is the level" if spec.scaling == "pga" else
           "run as they are (scaling 'none')")
    turn = (f"; at each angle of incidence every support's pair (x, y) is turned by that angle "
            f"(x' = x cos a - y sin a, y' = x sin a + y cos a), after the scaling"
            if spec.records.get("incidence_deg") is not None else "")
    return {"excitation": {"kind": "multi-support in plan", "supports": list(sup)},
            "excitation_note": f"multi-support records in plan ({len(units)} supports {', '.join(units)}, each "
                               f"with its x and y columns, matched by the header's names): {how}{turn}"}


def _metadata_of(spec: StudySpec) -> dict:
    """The stored metadata of the study's first model ({} unknown)."""
    for m in (spec.models or {}).values():
        try:
            md = json.loads(Path(m["metadata_file"]).read_text())
        except (OSError, KeyError, ValueError, TypeError):
            return {}
        return md if isinstance(md, dict) else {}
    return {}


def _planned_counts(spec: StudySpec, tasks: list | None) -> dict:
    """(variant, level, incidence angle or None) -> the number of records planned for the cell."""
    out: dict = {}
    if tasks is not None:
        for t in tasks:
            key = (t["variant"], t["level"], t.get("incidence_deg"))
            out[key] = out.get(key, 0) + 1
    return out


def _output_units(spec: StudySpec) -> dict:
    """output name -> unit, from the stored metadata of the study's first model ({} unknown)."""
    try:
        return {e["name"]: e.get("unit", "") for e in _metadata_of(spec).get("outputs", [])}
    except (KeyError, TypeError, AttributeError):
        return {}


def _fit_note(table: list) -> str:
    """The note on the Gumbel fits, with the real record counts (issue 21: 'With 10 records'
    was printed for a study of 2)."""
    ns = sorted({s["n"] for s in table})
    if not ns:
        return "no results"
    count = f"{ns[0]}" if len(ns) == 1 else f"{ns[0]}-{ns[-1]}"
    few = sum(1 for s in table if s["n"] < MIN_FIT_RECORDS)
    return (f"the {table[0]['p'] * 100:g} % value of each cell ('{fractile_name(table[0]['p'])}') is the Gumbel "
            f"type-I fit named in 'fit'; all three "
            f"fits (moments, gumbel1958, mle) are listed per cell. With {count} records per cell the fits differ by "
            f"more than many model differences."
            + (f" A Gumbel fit needs at least {MIN_FIT_RECORDS} records: {few} of {len(table)} cells have fewer and no "
               f"fit (null)." if few else ""))


def _cell_text(s: dict | None, stat: str, scale: float, digits: int) -> str:
    """A paper-layout table cell: the value, 'n/a (n=2 < 5)' for a fit of too few records,
    'n/a (n=0)' for a cell without results, and '(n=8)' after a value from fewer records
    than planned (failed analyses)."""
    if not s or not s.get("n"):
        return "n/a (n=0)"
    if stat != "mean" and too_few(s["n"]):
        return too_few(s["n"])
    v = s.get(stat)
    if v is None or not math.isfinite(v):
        return f"n/a (n={s['n']})"
    txt = f"{v * scale:.{digits}f}"
    return txt + (f" (n={s['n']})" if s["n"] < s.get("planned", s["n"]) else "")


def _folder_digest(records: dict) -> dict:
    """{file: sha256} of a folder-source study's record files (the manifest's records_sha256):
    status compares it with the folder as it is now."""
    return {f: _file_sha(f) for f in folder_records(SimpleNamespace(records=records))}


def _folder_changes(m: dict) -> str:
    """'' when the record folder of a folder-source study holds the files it held at the last run
    (manifest records_sha256; a store without it: not checked), else what changed."""
    old = m.get("records_sha256")
    if not isinstance(old, dict):
        return ""
    try:
        now = _folder_digest(m["spec"]["records"])
    except (BridgegenError, OSError, KeyError, TypeError) as exc:
        return f"the record folder cannot be read ({exc})"
    if now == old:
        return ""
    changed = sum(1 for f in now if f in old and now[f] != old[f])
    added, removed = len(set(now) - set(old)), len(set(old) - set(now))
    parts = [f"{n} {w}" for n, w in ((changed, "changed"), (added, "added"), (removed, "removed")) if n]
    return f"the record folder changed since the last run ({', '.join(parts)})"


def status(out: str | Path) -> tuple[str, bool]:
    """(report, complete) of the store in OUT: done, missing, failed, corrupt and stale results
    against the plan in its manifest, whether a run holds the folder, whether the study or
    topology file changed since."""
    out = Path(out)
    S = _store_dirs(out)
    m, why = store.read_manifest(out)
    if m is None:
        if not S["manifest"].exists() and not S["db"].exists():
            raise StudyError(f"{out}: no study store here (no store/manifest.json)")
        raise StudyError(f"{S['manifest']}: the manifest is corrupt ({why})")
    state = store.scan(out)        # one query of the database in plan order (an old store: its files)
    tid = state["tasks"]
    done = state["done"]
    failed = [(tid[fp], err if err is not None else "?") for fp, err in state["failed"].items()]
    missing = [(tid[fp], "") for fp in state["missing"]]
    corrupt = [(tid[fp], why) for fp, why in state["corrupt"].items()]
    lines = [f"study {m['study']} in {out}: {state['planned']} analyses planned (manifest written "
             f"{m.get('written', '?')})",
             f"  done {len(done)}, missing {len(missing)}, failed {len(failed)}, corrupt {len(corrupt)}, "
             f"stale {state['stale']} (stored results of an earlier version of the study, not used)"]
    pid = FolderLock(out).holder()
    lines.append(f"  running now: PID {pid}" if pid else "  no run in progress")
    changed = False
    if S["writing"].exists() and not pid:
        lines.append("  the tables: a run stopped while writing tables/, figures/, summary.json (and a reproduction's "
                     "comparison; they may mix two runs): the same command with --resume writes them again (not complete)")
        changed = True
    for key, what in (("study_file", "study file"), ("topology", "topology file")):
        f = m.get(key)
        if not f:
            continue
        if not _regular(f):
            lines.append(f"  the {what} {f} is not a regular file (a pipe or device): not checked for changes")
        elif _file_sha(f) != m.get(f"{key}_sha256"):
            lines.append(f"  the {what} {f} changed since the last run: --resume recomputes what it changes "
                         "(the results above are of the old inputs: not complete)")
            changed = True
    moved = _folder_changes(m)
    if moved:
        lines.append(f"  {moved}: --resume reads them again and recomputes the analyses of the records whose "
                     "samples changed (not complete until it has)")
        changed = True
    if not pid and not S["writing"].exists() and not (missing or failed or corrupt) and \
            not ((out / "summary.json").is_file() and (out / "tables").is_dir()):
        # every analysis stored but no tables (a disk filled while writing them, or removed by hand):
        # red team P read "complete", exit 0
        lines.append("  the tables: summary.json or tables/ is missing: the same command with --resume writes them "
                     "(not complete)")
        changed = True
    for label, items in (("missing", missing), ("failed", failed), ("corrupt", corrupt)):
        for tid, why in items[:20]:
            lines.append(f"  {label}: {tid}" + (f": {why}" if why else ""))
        if len(items) > 20:
            lines.append(f"  ... and {len(items) - 20} more {label}")
    return "\n".join(lines), not (missing or failed or corrupt or changed)


def write_tables(spec: StudySpec, summary: dict, out: Path) -> None:
    """Generic CSV of every statistic, plus paper-layout tables (cm) of unit and joint peaks."""
    tdir = out / "tables"
    tdir.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    # every column names its unit (issue 21: units.csv was in cm, statistics.csv in m, neither said so):
    # the peaks in the output's own unit (the 'unit' column; in the headers when every output has the same)
    vals = ["mean", "std", "min", "max"]
    fractile = fractile_name(spec.probability)       # 'gumbel90' at p = 0.9: the p-fractile's name, everywhere
    fits = [fractile, "gumbel_moments", "gumbel_gumbel1958", "gumbel_mle"]
    us = {s.get("unit", "") for s in summary["statistics"]}
    suffix = f"_{next(iter(us)).replace(' ', '')}" if len(us) == 1 and "" not in us else "_in_unit"
    lev_col = "level_g" if spec.scaling == "pga" else "level_label"
    angles = spec.records.get("incidence_deg") is not None       # a column of its own, after the level
    cols = ["variant", lev_col] + (["incidence_deg"] if angles else []) + ["output", "unit", "n", "planned"] + \
        [c + suffix for c in vals] + ["fit"] + [c + suffix for c in fits]
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for s in summary["statistics"]:
        row = [s["variant"], s["level"]] + ([s.get("incidence_deg")] if angles else []) + \
            [s["output"], s.get("unit", ""), s["n"], s.get("planned", s["n"])]
        row += [f"{s[c]:.6g}" for c in vals] + [s["fit"]]
        row += [too_few(s["n"]) or f"{s[c]:.6g}" for c in fits]
        w.writerow(row)
    _put(tdir / "statistics.csv", buf.getvalue())
    cell = {(s["variant"], s["level"], s["output"], s.get("incidence_deg")): s for s in summary["statistics"]}
    columns = [(v, a) for v in spec.variants for a in incidences(spec)]
    for tname, outs in (("units", _in_metres(spec, summary, "unit.")), ("joints", _in_metres(spec, summary, "joint."))):
        if not outs:
            for ext in ("csv", "md"):       # a table of an earlier version of the study must not stay
                if (tdir / f"{tname}.{ext}").is_file():
                    (tdir / f"{tname}.{ext}").unlink()
            continue

        def head(o, v, a):
            return (o if v is None else f"{o} {v}") + ("" if a is None else f" at {a:g} deg")
        # the record count last: the columns that other checks read keep their places
        md = ["| PGA | statistic | " + " | ".join(head(o, v, a) for o in outs for v, a in columns) + " | n |",
              "|---|---|" + "---|" * (len(outs) * len(columns) + 1)]
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["pga_g", "statistic"] + [f"{head(o, v, a)} (cm)" for o in outs for v, a in columns] + ["n"])
        for lev in spec.levels:
            cs = [cell.get((v, lev, o, a)) for o in outs for v, a in columns]
            ns = sorted({c["n"] for c in cs if c} or {0})
            n_s = f"{ns[0]}" if len(ns) == 1 else f"{ns[0]}-{ns[-1]}"
            for st in ("mean", fractile):
                label = st if st == "mean" else f"{fractile} ({spec.fit})"
                lev_s = f"{lev:g} g" if spec.scaling == "pga" else f"{lev:g} (unscaled)"
                md.append(f"| {lev_s} | {label} | " + " | ".join(_cell_text(c, st, 100, 2) for c in cs) + f" | {n_s} |")
                w.writerow([lev, st] + [_cell_text(c, st, 100, 4) for c in cs] + [n_s])
        _put(tdir / f"{tname}.csv", buf.getvalue())
        note = f"\n\n{UNSCALED_NOTE}." if spec.scaling == "none" else ""
        if summary.get("excitation_note"):
            note += f"\n\nRecords: {summary['excitation_note']}."
        if spec.scaling == "pga" and incidences(spec) != [None]:
            # a red team could not reproduce a cell with simulate --pga on the turned pair: the level
            # is the pair's before it is turned (docs/plan.md section 10)
            note += ("\n\nAngles of incidence: each pair is scaled to the level (its stronger component) and then "
                     "turned, so every angle has the same motion; a component of a turned pair may exceed the level "
                     "(scaling the turned pair again, as simulate --pga would, gives other numbers).")
        counts = (f"\n\nn: records per cell. A cell from fewer records than planned (failed analyses) shows its "
                  f"count, (n=8); a Gumbel fractile needs at least {MIN_FIT_RECORDS} records (n/a below).")
        _put(tdir / f"{tname}.md", f"Peak {tname} (cm){note}{counts}\n\n" + "\n".join(md) + "\n")


def _in_metres(spec: StudySpec, summary: dict, prefix: str) -> list[str]:
    """The study's outputs named ``prefix...`` that are lengths (m; tables and figures in cm): a
    plan model's contact forces ``joint.A1-P1.N.force`` (kN) are no joint distance."""
    unit = {s["output"]: s.get("unit", "") for s in summary["statistics"]}
    return [o for o in spec.outputs if o.startswith(prefix) and unit.get(o, "") in ("m", "")]


def _column_label(variant, incidence):
    """A variant's label in the figures: the variant (None: the base model), with its angle of
    incidence when the study has angles."""
    return variant if incidence is None else f"{variant or 'base'} at {incidence:g} deg"


def figures(spec: StudySpec, summary: dict, out: Path) -> list[str]:
    """Figures of a study (matplotlib): peaks against PGA, chosen time histories."""
    fdir = out / "figures"
    made = []
    cell = {(_column_label(s["variant"], s.get("incidence_deg")), s["level"], s["output"]): s
            for s in summary["statistics"]}
    units, joints = _in_metres(spec, summary, "unit."), _in_metres(spec, summary, "joint.")
    stat = fractile_name(spec.probability)       # the p-fractile the tables print ('gumbel90' at p = 0.9)
    if units:
        report.plot_peaks_vs_pga(cell, units, fdir / "peaks_units.png", stat=stat)
        made.append("peaks_units.png")
    if joints:
        report.plot_peaks_vs_pga(cell, joints, fdir / "peaks_joints.png", stat=stat)
        made.append("peaks_joints.png")
    by_task = {tid: fp for fp, tid in _plan_of(out).items()}
    for h in spec.histories:
        lev, rec = float(h["level"]), int(h["record"]) - 1
        for o in spec.outputs:
            series = {}
            for v, a in ((v, a) for v in spec.variants for a in incidences(spec)):
                if h.get("variant", "*") not in ("*", v):
                    continue
                fp = by_task.get(task_id(v, lev, rec, a))
                p = out / "store" / "histories" / f"{fp}.npz"
                if fp and p.exists():
                    d = np.load(p)
                    names = list(d["names"])
                    series[str(_column_label(v, a))] = (d["t"], d["y"][:, names.index(o)])
            if series:
                fn = f"history_{safe_component(o, 'output').replace('.', '_')}_{lev:g}g_R{rec + 1:02d}.png"
                report.plot_histories(series, fdir / fn, f"{o}, PGA {lev:g} g, record {rec + 1}",
                                      "relative distance (cm)" if o.startswith("joint") else "displacement (cm)")
                made.append(fn)
    for p in fdir.glob("history_*.png"):      # histories of an earlier version of the study
        if p.name not in made:
            p.unlink()
    if not joints and (fdir / "peaks_joints.png").is_file():
        (fdir / "peaks_joints.png").unlink()
    if not units and (fdir / "peaks_units.png").is_file():
        (fdir / "peaks_units.png").unlink()
    return made


@contextlib.contextmanager
def _disk_full(out: Path):
    """A full disk (or quota) while writing: one line (StudyError), the store stays consistent."""
    try:
        yield
    except OSError as exc:
        if _enospc(exc):
            raise StudyError(f"{exc.filename or out}: no space left on device; every task stored so far is "
                             f"complete, free some space and run again with --resume") from None
        raise


def _print_summary(summary: dict, out: Path) -> None:
    t = summary.get("timings", {})
    print(f"{summary['study']}: {summary['n_results']} analyses, {summary['n_failed']} failed, "
          f"executor {summary.get('executor')} ({summary.get('workers')} workers); "
          + ", ".join(f"{k} {v:.1f} s" for k, v in t.items()))
    st = summary.get("store", {})
    if st.get("message"):
        print(f"store: {st['message']}")
    for f in summary.get("failed", []):
        print(f"  failed: {f['task']}: {f['error']}")
    if summary.get("level_note"):
        print(f"note: {summary['level_note']}")
    if summary.get("excitation_note"):
        print(f"records: {summary['excitation_note']}")
    print(f"results in {out}/ (summary.json, tables/, figures/)")


def run_study_cli(a) -> int:
    if getattr(a, "status", None):
        extra = [name for name, given in (("STUDY", getattr(a, "study", None)), ("-o", getattr(a, "output", None)),
                                          ("--resume", getattr(a, "resume", False)),
                                          ("--force", getattr(a, "force", False)), ("--dask", getattr(a, "dask", None)),
                                          ("--workers", getattr(a, "workers", None))) if given]
        if extra:        # were ignored: the report was of DIR whatever the study file or -o said
            raise StudyError(f"--status {a.status}: reports on its folder alone; not with {', '.join(extra)}")
        text, complete = status(a.status)
        print(text)
        return 0 if complete else 1
    if not a.study:
        raise StudyError("missing STUDY (the study TOML file), or --status DIR")
    spec = load_study(a.study)
    out = Path(a.output or f"out_{safe_component(spec.name, 'study name')}")
    with _study_lock(out), _disk_full(out):
        summary = run_study(spec, out, a.workers, a.dask, a.resume, force=getattr(a, "force", False),
                            quiet=getattr(a, "quiet", False), keep_mark=True)
        clean_temp(out / "figures")
        try:
            summary["figures"] = figures(spec, summary, out)
        except ImportError:
            pass
        done_writing(out)          # the figures written too (review: the mark went before them)
    _print_summary(summary, out)
    return 0 if summary["n_failed"] == 0 else 1


# ---------------------------------------------------------------------------------------
# derived topologies: a study's model with edited law options, law types or new laws
# ---------------------------------------------------------------------------------------

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _tkey(k) -> str:
    return k if _BARE.match(str(k)) else json.dumps(str(k))


def _tval(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise StudyError(f"value {v!r} cannot be written to a topology")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)        # a TOML basic string (JSON escapes are TOML escapes)
    if isinstance(v, list):
        return "[" + ", ".join(_tval(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_tkey(k)} = {_tval(x)}" for k, x in v.items()) + " }"
    raise StudyError(f"value {v!r} cannot be written to a topology")


def toml_dumps(data: dict) -> str:
    """TOML text of a topology's data (tables one level deep, arrays of tables, inline tables
    below): what tomllib reads back is ``data`` exactly."""
    lines = []
    for k, v in data.items():
        if not isinstance(v, (dict, list)) or (isinstance(v, list) and not all(isinstance(x, dict) for x in v)) \
                or (isinstance(v, list) and not v):
            lines.append(f"{_tkey(k)} = {_tval(v)}")
    for k, v in data.items():
        if isinstance(v, dict):
            subs = {kk: vv for kk, vv in v.items()}
            lines.append(f"\n[{_tkey(k)}]")
            for kk, vv in subs.items():
                lines.append(f"{_tkey(kk)} = {_tval(vv)}")
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                lines.append(f"\n[[{_tkey(k)}]]")
                for kk, vv in x.items():
                    lines.append(f"{_tkey(kk)} = {_tval(vv)}")
    return "\n".join(lines).lstrip("\n") + "\n"


def _law_has(ltype: str, key: str, value=None) -> bool:
    """The law type has a parameter ``key``, or an option ``key`` that allows ``value``."""
    law = elements.LAWS.get(ltype)
    if law is None:
        return False
    if key in {p.name for p in law.params}:
        return True
    opts = dict(law.options)
    return key in opts and (value is None or value in opts[key])


def edit_topology_data(data: dict, edits: dict) -> dict:
    """A copy of a topology's data with ``edits`` applied: ``{"laws.NAME.KEY": value}`` sets a
    law option or parameter binding of law instance NAME, in [laws] and in every variant that
    replaces NAME with a law that has KEY (a variant's law without KEY keeps its own reading);
    ``{"laws.NAME": {table}}`` defines or replaces a whole law instance (not in variants that
    replace it); ``{"units.UNIT.KEY": value}`` sets a key of the unit named UNIT (e.g. an
    abutment's ``foundation``). Raises StudyError naming the edit that does not apply."""
    d = copy.deepcopy(data)
    for path, value in edits.items():
        parts = str(path).split(".")
        if parts[0] == "laws" and len(parts) == 2:
            d.setdefault("laws", {})[parts[1]] = copy.deepcopy(value)
        elif parts[0] == "laws" and len(parts) == 3:
            name, key = parts[1], parts[2]
            law = d.get("laws", {}).get(name)
            if not isinstance(law, dict):
                raise StudyError(f"edit {path}: the topology defines no law '{name}' "
                                 f"({', '.join(d.get('laws', {}))})")
            hit = 0
            if _law_has(law.get("type", ""), key, value):
                law[key] = value
                hit += 1
            for vd in (d.get("variants") or {}).values():
                vl = (vd.get("laws") or {}).get(name) if isinstance(vd, dict) else None
                if isinstance(vl, dict) and _law_has(vl.get("type", ""), key, value):
                    vl[key] = value
                    hit += 1
            if not hit:
                raise StudyError(f"edit {path}: no law '{name}' (in [laws] or a variant) has a key '{key}' "
                                 f"accepting {value!r}")
        elif parts[0] == "units" and len(parts) == 3:
            u = next((u for u in d.get("units", []) if isinstance(u, dict) and u.get("name") == parts[1]), None)
            if u is None:
                raise StudyError(f"edit {path}: the topology has no unit '{parts[1]}'")
            u[parts[2]] = value
        elif parts[0] == "parameters" and len(parts) == 2:
            d.setdefault("parameters", {})[parts[1]] = copy.deepcopy(value)
        else:
            raise StudyError(f"edit {path}: expected laws.NAME, laws.NAME.KEY, units.UNIT.KEY or parameters.NAME")
    return d


def derived_topology(base: str | Path, edits: dict, folder: str | Path, base_bytes: bytes | None = None) -> str:
    """Write the topology ``base`` with ``edits`` (see :func:`edit_topology_data`) to
    ``folder/<name>_<hash>.toml`` (atomic; named by its content, so the same edits reuse the
    same file and the same compiled model); returns its path. No edits: ``base`` itself.
    ``base_bytes``: the bytes of ``base`` as the study read them (:func:`topology_bytes`), so
    the copy is edited from what the study checked, not from a second read of the file."""
    if not edits:
        return str(base)
    data, _ = topology.read_toml(base, base_bytes)
    text = f"# {Path(base).name} with {json.dumps(edits, sort_keys=True)}\n" + toml_dumps(edit_topology_data(data, edits))
    if tomllib.loads(text) != edit_topology_data(data, edits):
        raise StudyError(f"edits {edits} of {base} do not round-trip through TOML")
    p = Path(folder) / f"{Path(base).stem}_{_sha(text)[:12]}.toml"
    if not p.exists() or p.read_text() != text:
        write_atomic(p, text)
    return str(p)
