"""The pipeline's phases: load -> derive -> lower (IR) -> emit -> build, each timed.

The phases turn a topology file into files and a built library; they hold no open library.
:mod:`generator.build.model` opens what they build (:class:`~generator.build.model.CompiledModel`)
and is the door every caller uses: ``load_model``, ``compile_network``, ``load_prebuilt`` (the
CLI's ``simulate``, the Python API :func:`bridgegen.load`, the study runner, the benchmarks);
``generate`` and the exporters call the phases here directly.

Phases (each timed into ``CompiledModel.timings``, seconds):

* ``load``: TOML -> validated :class:`generator.describe.network.Network` (:mod:`generator.describe.topology`)
* ``derive``: Lagrange's equations (:func:`generator.derive.mechanics.derive`)
* ``ir``: the index tables and expression blocks (:func:`generator.derive.ir.build`)
* ``render``: the files of one backend (:func:`emit`, a backend of :mod:`generator.emit.backends`)
* ``compile``: the content-addressed build (:func:`build`, :mod:`generator.build.compile`), with
  the ABI layout unit ``bg_abi.c`` (:mod:`generator.runtime.abi`) compiled in
* ``open`` (in :mod:`generator.build.model`): ``dlopen`` after the library's manifest check, ABI,
  struct-layout and model-hash checks

**The input-keyed model cache.** A model is keyed (:func:`input_key`) by the sha256 of the
topology file's bytes, the variant asked for, the backend, the energy option and the generator's
own source (every ``.py``, template and runtime source of the package: a changed generator never
reuses an old model). An entry ``models/<key>.json`` in the build cache (:func:`read_entry`,
:func:`write_entry`) holds the model's metadata and its library's path, so that a hit opens the
library with :class:`generator.build.meta.MetaIR` alone: no sympy, no casadi, no derivation.
Entries are plain data; the library they name is verified before it is opened
(:func:`generator.build.compile.verify_library`), and a stale or unreadable entry is rebuilt.
"""
from __future__ import annotations

import hashlib
import json
import time
from functools import lru_cache
from pathlib import Path

from . import compile as _build
from ..common import resources
from ..common.errors import BuildError, TopologyError
from ..common.io import write_atomic
from ..common.lazy import lazy
from ..emit import backends
from ..runtime import abi

topology = lazy("..describe.topology", __package__)
mechanics = lazy("..derive.mechanics", __package__)
_ir = lazy("..derive.ir", __package__)

CACHE_ENTRY_VERSION = "1"
#: the models opened in this process, (kind, key) -> CompiledModel (kept by generator.build.model,
#: which opens them; here so that one dict serves every door and a test can empty it)
_MEMO: dict[tuple, object] = {}


@lru_cache(maxsize=1)
def source_version() -> str:
    """sha256 of the generator's own sources: every .py of the package (its stage packages
    included), the templates and the runtime C."""
    h = hashlib.sha256()
    roots = [(resources.PKG, ("**/*.py", "runtime/*.c", "runtime/*.h")), (resources.template_dir(), ("*.j2",))]
    for root, pats in roots:
        for pat in pats:
            for f in sorted(root.glob(pat)):
                h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def input_key(text: bytes, variant: str | None, backend: str, energy: bool) -> str:
    """The model-cache key of a topology file's bytes and the options that shape the model."""
    h = hashlib.sha256()
    for part in (CACHE_ENTRY_VERSION, source_version(), backend, "energy" if energy else "noenergy",
                 "variant:" + (variant if variant is not None else "\0default")):
        h.update(part.encode() + b"\0")
    h.update(text)
    return h.hexdigest()


# --- the phases ---------------------------------------------------------------------------
def load(path: str | Path, variant: str | None = None, data: bytes | None = None):
    """Phase 'load': a validated network (see :mod:`generator.describe.topology`); ``data``: the
    file's bytes when the caller has read them already."""
    return topology.load(path, variant, data)


def lower(net, energy: bool = True, timings: dict | None = None):
    """Phases 'derive' and 'ir': (symbolic model, IR)."""
    timings = {} if timings is None else timings
    t0 = time.perf_counter()
    sm = mechanics.derive(net)
    timings["derive_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    model_ir = _ir.build(sm, energy=energy)
    timings["ir_s"] = time.perf_counter() - t0
    return sm, model_ir


#: the last few renderings in this process, (id(IR), backend name, id(backend)) -> (IR, backend,
#: files, sources): the IR is frozen and rendering is deterministic, so the same IR object through
#: the same backend object gives the same files. ``compile_network`` renders to find its memo key,
#: and a fragility plan asks for each layout again (the memoised derivation returns the same IR
#: object): each of those re-rendered the C (1-3 s CPU a bridge). The entry keeps the IR and the
#: backend alive, so their ids cannot be reused while it exists.
_EMITTED: dict[tuple, tuple] = {}
EMITTED_KEEP = 8


def emit(model_ir, backend: str = "c", timings: dict | None = None) -> tuple[dict[str, str], list[str]]:
    """Phase 'render': ({relative path: text}, the sources to compile) of one backend
    (:data:`generator.emit.backends.BACKENDS`); the last few renderings are kept (``_EMITTED``),
    and each call returns its own copies."""
    timings = {} if timings is None else timings
    be = backends.get(backend)
    key = (id(model_ir), backend, id(be))
    hit = _EMITTED.get(key)
    if hit is not None and hit[0] is model_ir and hit[1] is be:
        timings["render_s"] = 0.0
        _EMITTED[key] = _EMITTED.pop(key)          # the most recent last
        return dict(hit[2]), list(hit[3])
    t0 = time.perf_counter()
    out = be.render(model_ir)
    timings["render_s"] = time.perf_counter() - t0
    _EMITTED[key] = (model_ir, be, dict(out.files), list(out.sources))
    while len(_EMITTED) > EMITTED_KEEP:
        _EMITTED.pop(next(iter(_EMITTED)))
    return out.files, out.sources


def build(model_ir, files: dict[str, str], sources: list[str], backend: str = "c",
          timings: dict | None = None) -> _build.BuildResult:
    """Phase 'compile': the backend's sources and the ABI layout unit (``bg_abi.c``, not one of
    the emitted files: the generated folder stays what the backend wrote) in the build cache."""
    timings = {} if timings is None else timings
    be = backends.get(backend)
    res = _build.build_library(model_ir.prefix + be.library_suffix, {**files, abi.ABI_SOURCE: abi.abi_c_source()},
                               [*sources, abi.ABI_SOURCE])
    timings["compile_s"] = res.seconds
    return res


#: the sources every C library links whatever the model (:func:`prebuild_runtime`)
RUNTIME_SOURCES = ("bg_integrator.c", abi.ABI_SOURCE)


def prebuild_runtime() -> bool:
    """Compile the objects that every C model links, the integrator and the ABI unit, into the
    build cache now (a model's build then compiles only its own sources). Returns False when
    that failed: the model's own build then compiles them and reports why."""
    rt = resources.runtime_dir()
    files = {"bg_integrator.h": (rt / "bg_integrator.h").read_text(encoding="utf-8"),
             "bg_integrator.c": (rt / "bg_integrator.c").read_text(encoding="utf-8"),
             abi.ABI_SOURCE: abi.abi_c_source()}
    try:
        _build.build_objects("bg_runtime", files, list(RUNTIME_SOURCES))
    except (BuildError, OSError):
        return False
    return True


def memo_key(model_ir, files: dict[str, str], sources: list[str], backend: str) -> tuple:
    """What identifies one built model in a process: its generated bytes, the compiler and the build
    cache it lives in (a model of another cache is not this cache's: after BRIDGEGEN_CACHE changed,
    a study refused every analysis of a memoised model whose library is in the old cache)."""
    return ("net", backend, model_ir.prefix, _build.cache_key(files, sources, _build.find_compiler()),
            str(_build.cache_root()))


# --- the input-keyed cache's entries ------------------------------------------------------
def check_request(path, variant, backend: str) -> None:
    """The options of a load, refused in one line when wrong."""
    if variant is not None and not isinstance(variant, str):
        raise TopologyError(f"variant must be a name (string) or None, got {variant!r}", str(path), "variant")
    backends.get(backend, str(path), "backend")


def entry_path(key: str) -> Path:
    d = _build.cache_root() / "models"
    d.mkdir(mode=0o700, exist_ok=True)      # two commands may start on a fresh cache at once
    return d / f"{key}.json"


def read_entry(key: str) -> dict | None:
    """The cache entry of ``key`` ({library, metadata, ...}), or None when there is none or it is
    unreadable or stale (then the model is rebuilt)."""
    entry = entry_path(key)
    if not entry.exists():
        return None
    try:
        rec = json.loads(entry.read_text(encoding="utf-8"))
        if rec.get("key") == key and isinstance(rec.get("library"), str) and isinstance(rec.get("metadata"), dict):
            return rec
    except (OSError, ValueError, TypeError, BuildError):
        pass
    return None


def write_entry(key: str, library: Path, backend: str, source: str, sha: str, metadata: dict) -> None:
    """Record a built model under its input key (atomically)."""
    write_atomic(entry_path(key), json.dumps({"key": key, "library": str(library), "backend": backend,
                                              "source": str(source), "source_sha256": sha,
                                              "metadata": metadata}) + "\n")
