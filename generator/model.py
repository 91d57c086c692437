"""The pipeline: topology -> derivation -> IR -> emitted code -> cached library -> model.

``load_model("bridge.toml", variant="N-L")`` returns a :class:`CompiledModel` whose
parameters can be changed at run time without regenerating or recompiling anything.
Each phase (derive, ir + CSE, render, compile) reports its time in ``model.timings``.
"""
from __future__ import annotations

import ctypes as C
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import build as _build
from . import emit_c, ir as _ir, mechanics, topology
from .errors import BuildError, TopologyError
from .expr import ExprError, evaluate, parse_float
from .network import Network
from .runtime import BGModel, Options, Result, bind_integrator, integrate

DP = C.POINTER(C.c_double)


def _dp(a):
    return a.ctypes.data_as(DP)


@dataclass
class CompiledModel:
    ir: _ir.ModelIR
    lib: C.CDLL
    path: Path
    backend: str
    build_hit: bool
    timings: dict = field(default_factory=dict)
    symbolic: mechanics.SymbolicModel | None = None

    def __post_init__(self):
        P = self.ir.prefix
        lib = self.lib
        getattr(lib, f"{P}_abi_version").restype = C.c_int
        getattr(lib, f"{P}_model_hash").restype = C.c_char_p
        abi = getattr(lib, f"{P}_abi_version")()
        if abi != _ir.ABI_VERSION:
            raise BuildError(f"{self.path}: ABI version {abi}, expected {_ir.ABI_VERSION}")
        h = getattr(lib, f"{P}_model_hash")().decode()
        if h != self.ir.model_hash():
            raise BuildError(f"{self.path}: model hash {h[:12]} does not match the IR ({self.ir.model_hash()[:12]})")
        sig5 = [C.c_double, DP, DP, DP, DP, DP]
        for fn in ("rhs", "guards", "outputs"):
            f = getattr(lib, f"{P}_{fn}")
            f.argtypes = sig5
            f.restype = C.c_int
        getattr(lib, f"{P}_jump").argtypes = [C.c_int, C.c_double, DP, DP, DP, DP]
        getattr(lib, f"{P}_init_modes").argtypes = [C.c_double, DP, DP, DP, DP]
        getattr(lib, f"{P}_derived_params").argtypes = [DP]
        getattr(lib, f"{P}_init_state").argtypes = [DP, DP]
        bgm = getattr(lib, f"{P}_bg_model")
        bgm.restype = C.POINTER(BGModel)
        self.model_ptr = bgm()
        self.model_struct = self.model_ptr.contents
        self.integrate_fn = bind_integrator(lib)
        self.event_names = self.ir.event_names()

    # --- tables --------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.ir.name

    @property
    def dims(self) -> dict:
        return self.ir.dims()

    @property
    def output_names(self) -> list[str]:
        return [e.name for e in self.ir.outputs]

    @property
    def state_names(self) -> list[str]:
        return [e.name for e in self.ir.states]

    @property
    def param_names(self) -> list[str]:
        return [e.name for e in self.ir.params[: self.ir.n_user_params]]

    def defaults(self) -> dict[str, float]:
        return {e.name: e.default for e in self.ir.params[: self.ir.n_user_params]}

    # --- parameters and direct calls ----------------------------------------------
    def params(self, overrides: dict[str, float] | None = None) -> np.ndarray:
        """Full parameter vector: defaults, ``overrides`` by name, derived constants filled in."""
        n = self.ir.n_user_params
        p = np.zeros(len(self.ir.params))
        names = self.param_names
        for i, e in enumerate(self.ir.params[:n]):
            p[i] = e.default
        for k, v in (overrides or {}).items():
            if k not in names:
                raise TopologyError(f"unknown parameter '{k}'; parameters: {', '.join(names)}", self.name, "--set")
            try:
                p[names.index(k)] = parse_float(v)
            except ExprError as exc:
                raise TopologyError(str(exc), self.name, f"--set {k}") from None
        if overrides:
            self.check_params(p[:n])
        getattr(self.lib, f"{self.ir.prefix}_derived_params")(_dp(p))
        bad = [i for i in range(n, len(p)) if not np.isfinite(p[i])]
        if bad:
            e = self.ir.params[bad[0]]
            raise TopologyError(f"derived constant '{e.name}' is {p[bad[0]]!r} with these parameters "
                                f"({e.doc})", self.name, "--set")
        return p

    def check_params(self, p_user) -> None:
        """Every law parameter and mass inside its declared domain for these user parameter
        values (the checks of the topology load, replayed on the run-time vector)."""
        from .elements import domain_problem
        vals = dict(zip(self.param_names, (float(v) for v in p_user)))
        for name, v in vals.items():
            if not np.isfinite(v):
                raise TopologyError(f"parameter '{name}' is {v!r}; it must be finite", self.name, f"--set {name}")
        for chk in self.ir.meta.get("param_checks", []):
            v = evaluate(chk["expr"], vals)
            why = domain_problem(v, chk["domain"])
            if why:
                names = [n for n in vals if re.search(rf"\b{re.escape(n)}\b", chk["expr"])]
                raise TopologyError(f"{chk['what']} = {chk['expr']} {why}", self.name,
                                    "--set " + ",".join(names) if names else "--set")

    def init_state(self, p: np.ndarray) -> np.ndarray:
        x = np.zeros(self.dims["nx"])
        getattr(self.lib, f"{self.ir.prefix}_init_state")(_dp(np.ascontiguousarray(p)), _dp(x))
        return x

    def _call(self, fn: str, n_out: int, t, x, d, p, u):
        out = np.zeros(max(n_out, 1))
        args = [np.ascontiguousarray(a, dtype=float) for a in (x, d if len(d) else np.zeros(1), p,
                                                              u if len(u) else np.zeros(1))]
        rc = getattr(self.lib, f"{self.ir.prefix}_{fn}")(float(t), *[_dp(a) for a in args], _dp(out))
        if rc < 0:
            raise RuntimeError(f"{fn} returned {rc}")
        return out[:n_out]

    def rhs(self, t, x, d, p, u):
        return self._call("rhs", self.dims["nx"], t, x, d, p, u)

    def guards(self, t, x, d, p, u):
        return self._call("guards", self.dims["ng"], t, x, d, p, u)

    def outputs(self, t, x, d, p, u):
        return self._call("outputs", self.dims["ny"], t, x, d, p, u)

    def jump(self, k, t, x, d, p, u):
        x = np.array(x, dtype=float)
        d = np.array(d if len(d) else np.zeros(1), dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        u = np.ascontiguousarray(u if len(u) else np.zeros(1), dtype=float)
        rc = getattr(self.lib, f"{self.ir.prefix}_jump")(int(k), float(t), _dp(x), _dp(d), _dp(p), _dp(u))
        return rc, x, d[: self.dims["nd"]]

    def init_modes(self, t, x, p, u):
        d = np.zeros(max(self.dims["nd"], 1))
        u = np.ascontiguousarray(u if len(u) else np.zeros(1), dtype=float)
        getattr(self.lib, f"{self.ir.prefix}_init_modes")(float(t), _dp(np.ascontiguousarray(x, dtype=float)), _dp(d),
                                                 _dp(np.ascontiguousarray(p, dtype=float)), _dp(u))
        return d[: self.dims["nd"]]

    # --- analyses ------------------------------------------------------------------
    def simulate(self, acc, dt_rec: float, options: Options | None = None, params: dict | None = None,
                 sample: list[str] | None = None, **kw) -> Result:
        """Integrate under a ground-motion record ``acc`` (m/s^2, sampled every ``dt_rec`` s)."""
        p = self.params(params)
        return integrate(self, np.asarray(acc, dtype=float), dt_rec, p, options or Options(), sample, **kw)


_MEMO: dict[tuple, CompiledModel] = {}


def compile_network(net: Network, backend: str = "c", energy: bool = True) -> CompiledModel:
    """Derive, emit, build (cached) and load a network."""
    timings = {}
    t0 = time.perf_counter()
    sm = mechanics.derive(net)
    timings["derive_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    model_ir = _ir.build(sm, energy=energy)
    timings["ir_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    if backend == "c":
        files = emit_c.render_files(model_ir)
        P = model_ir.prefix
        sources = [f"{P}.c", f"{P}_bind.c", "bg_integrator.c"]
    elif backend == "casadi":
        from . import emit_casadi
        files, sources = emit_casadi.render_files(model_ir)
    else:
        raise TopologyError(f"unknown backend '{backend}' (c or casadi)", net.name, "--backend")
    timings["render_s"] = time.perf_counter() - t0
    key = (backend, model_ir.prefix, _build.cache_key(files, sources, _build.find_compiler()))
    if key in _MEMO:
        return _MEMO[key]
    res = _build.build_library(model_ir.prefix + ("" if backend == "c" else "_casadi"), files, sources)
    timings["compile_s"] = res.seconds
    lib = _build.load_library(res.path)
    cm = CompiledModel(model_ir, lib, res.path, backend, res.hit, timings, sm)
    _MEMO[key] = cm
    return cm


def load_prebuilt(lib_path: str | Path, metadata: dict) -> CompiledModel:
    """A built library and its metadata JSON (no derivation): how study workers load models."""
    key = ("prebuilt", str(lib_path), metadata["model_hash"])
    if key not in _MEMO:
        lib = _build.load_library(Path(lib_path))
        _MEMO[key] = CompiledModel(_ir.MetaIR(metadata), lib, Path(lib_path), "c", True, {})
    return _MEMO[key]


def load_model(path: str | Path, variant: str | None = None, backend: str = "c", energy: bool = True) -> CompiledModel:
    t0 = time.perf_counter()
    net = topology.load(path, variant)
    t_load = time.perf_counter() - t0
    cm = compile_network(net, backend, energy)
    cm.timings.setdefault("load_s", t_load)
    return cm
