"""Python binding of the shared C event integrator (ctypes, preallocated NumPy buffers).

A step never crosses into Python: :func:`integrate` hands the model's function table, the
options, the record and the buffers to ``bg_integrate`` and reads the results back.
"""
from __future__ import annotations

import ctypes as C
import csv
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import IntegrationError

DP = C.POINTER(C.c_double)
IP = C.POINTER(C.c_int)
LP = C.POINTER(C.c_long)
MAX_MODES = 8
METHODS = {"rk4": 0, "dopri5": 1}
STATUS = {0: "ok", -1: "model function failed", -2: "non-finite state", -3: "step size collapsed",
          -4: "event cascade", -5: "maximum number of steps", -6: "jump failed", -7: "out of memory",
          -8: "bad arguments"}


class BGModel(C.Structure):
    _fields_ = [("nx", C.c_int), ("nd", C.c_int), ("np", C.c_int), ("nu", C.c_int), ("ng", C.c_int),
                ("ny", C.c_int), ("nsup", C.c_int), ("multi", C.c_int), ("guard_mode", IP),
                ("rhs", C.c_void_p), ("guards", C.c_void_p), ("jump", C.c_void_p),
                ("init_modes", C.c_void_p), ("outputs", C.c_void_p)]


class BGOptions(C.Structure):
    _fields_ = [("method", C.c_int), ("t0", C.c_double), ("t1", C.c_double), ("h", C.c_double),
                ("rtol", C.c_double), ("atol", C.c_double), ("hmax", C.c_double), ("hmin", C.c_double),
                ("n_scan", C.c_int), ("max_cascade", C.c_int), ("max_steps", C.c_long),
                ("out_dt", C.c_double), ("event_tol", C.c_double)]


class BGInput(C.Structure):
    _fields_ = [("nsamp", C.c_long), ("dt", C.c_double), ("t0", C.c_double), ("acc", DP)]


class BGResult(C.Structure):
    _fields_ = [("nsel", C.c_int), ("sel", IP), ("out_cap", C.c_long), ("out_t", DP), ("out_y", DP),
                ("peak_max", DP), ("peak_min", DP), ("t_max", DP), ("t_min", DP),
                ("ev_cap", C.c_long), ("ev_t", DP), ("ev_guard", IP), ("ev_mode_before", IP),
                ("ev_mode_after", IP), ("ev_count", LP), ("x_final", DP), ("d_final", DP), ("fail_x", DP),
                ("n_out", C.c_long), ("n_events", C.c_long), ("steps", C.c_long), ("rejected", C.c_long),
                ("rhs_calls", C.c_long), ("status", C.c_int), ("t_final", C.c_double), ("fail_t", C.c_double),
                ("fail_fn", C.c_char * 32), ("message", C.c_char * 256)]


def _dp(a: np.ndarray):
    return a.ctypes.data_as(DP)


def bind_integrator(lib: C.CDLL):
    f = lib.bg_integrate
    f.argtypes = [C.POINTER(BGModel), C.POINTER(BGOptions), C.POINTER(BGInput), DP, DP, DP, C.POINTER(BGResult)]
    f.restype = C.c_int
    lib.bg_default_options.argtypes = [C.POINTER(BGOptions)]
    lib.bg_default_options.restype = None
    return f


@dataclass
class Options:
    """Integrator settings. ``method``: rk4 (fixed step ``dt``, s) or dopri5 (``rtol``,
    ``atol``, ``hmax`` s); ``out_dt``: sampling interval of the recorded outputs (s)."""

    method: str = "dopri5"
    dt: float = 2e-5
    rtol: float = 1e-6
    atol: float = 1e-8
    hmax: float = 0.0
    hmin: float = 1e-12
    n_scan: int | None = None
    max_cascade: int = 64
    max_steps: int = 0
    out_dt: float = 0.0
    event_tol: float = 1e-13
    duration: float | None = None
    event_cap: int = 100000


@dataclass
class Result:
    """What one analysis returns. Units: outputs in their own units (m, kN, kN m), times s."""

    model: str
    method: str
    output_names: list[str]
    peak_max: np.ndarray
    peak_min: np.ndarray
    t_max: np.ndarray
    t_min: np.ndarray
    events: dict[str, int]
    event_log: list[tuple[float, int, str, int, int]]
    stats: dict
    t: np.ndarray
    y: np.ndarray
    sampled: list[str]
    final_outputs: np.ndarray
    x_final: np.ndarray
    d_final: np.ndarray
    meta: dict = field(default_factory=dict)

    def index(self, name: str) -> int:
        return self.output_names.index(name)

    def peak(self, name: str) -> dict:
        i = self.index(name)
        mx, mn = float(self.peak_max[i]), float(self.peak_min[i])
        if abs(mx) >= abs(mn):
            am, ta = abs(mx), float(self.t_max[i])
        else:
            am, ta = abs(mn), float(self.t_min[i])
        return {"max": mx, "min": mn, "absmax": am, "t_absmax": ta, "t_max": float(self.t_max[i]),
                "t_min": float(self.t_min[i])}

    @property
    def peaks(self) -> dict[str, dict]:
        return {n: self.peak(n) for n in self.output_names}

    def final(self, name: str) -> float:
        return float(self.final_outputs[self.index(name)])

    def energy(self) -> dict:
        if "energy.input" not in self.output_names:
            return {}
        e = {k: self.final(f"energy.{k}") for k in ("input", "kinetic", "strain", "dissipated")}
        inp = e["input"]
        e["balance_error"] = abs(inp - e["kinetic"] - e["strain"] - e["dissipated"]) / abs(inp) if inp else 0.0
        return e

    def series(self, name: str) -> np.ndarray:
        return self.y[:, self.sampled.index(name)]

    def unseating(self) -> dict:
        """Peak slip of every movable bearing against its seat (when given) and the AASHTO LRFD
        minimum seat N (150 % of N in seismic zones 2-4): a flag, not a collapse model."""
        import json as _json
        out = {}
        for c in _json.loads(self.meta.get("seat_checks", "[]")):
            if c["output"] not in self.output_names:
                continue
            slip = self.peak(c["output"])["absmax"]
            e = {"peak_slip": slip}
            if "seat" in c:
                e.update(seat=c["seat"], ratio=slip / c["seat"], unseated=bool(slip >= c["seat"]))
            if "aashto_N" in c:
                e.update(aashto_N=c["aashto_N"], aashto_required=c["aashto_required"],
                         exceeds_aashto_required=bool(slip >= c["aashto_required"]))
            out[c["bearing"]] = e
        return out

    def summary(self, names: list[str] | None = None) -> dict:
        names = names or self.output_names
        out = {"peaks": {n: self.peak(n) for n in names}, "events": dict(sorted(self.events.items())),
               "energy": self.energy(), "stats": self.stats}
        u = self.unseating()
        if u:
            out["unseating"] = u
        return out

    def to_json(self, names: list[str] | None = None) -> str:
        return json.dumps(self.summary(names), indent=2)

    def to_csv(self, path: str | Path) -> None:
        from ..emit_c import write_atomic
        import io
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["t"] + self.sampled)
        for i in range(len(self.t)):
            w.writerow([repr(float(self.t[i]))] + [repr(float(v)) for v in self.y[i]])
        write_atomic(Path(path), buf.getvalue())

    def to_npz(self, path: str | Path) -> None:
        import os
        import tempfile
        path = Path(path)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz")
        os.close(fd)
        np.savez(tmp, t=self.t, y=self.y, sampled=np.array(self.sampled), outputs=np.array(self.output_names),
                 peak_max=self.peak_max, peak_min=self.peak_min, t_max=self.t_max, t_min=self.t_min)
        os.replace(tmp, path)


def integrate(cm, acc: np.ndarray, dt_rec: float, p: np.ndarray, opts: Options, sample: list[str] | None = None,
              x0: np.ndarray | None = None, d0: np.ndarray | None = None, t0: float = 0.0) -> Result:
    """Run one analysis of a compiled model ``cm`` (see :class:`generator.model.CompiledModel`).

    ``acc``: ground acceleration samples (m/s^2), shape (n,) or (n, n_supports); ``p``: full
    parameter vector (derived constants filled in).
    """
    d = cm.dims
    acc = np.ascontiguousarray(acc, dtype=float)
    if acc.ndim == 1:
        acc = acc[:, None]
    nsup = cm.model_struct.nsup
    if acc.shape[1] == 1 and nsup > 1:
        acc = np.ascontiguousarray(np.repeat(acc, nsup, axis=1))
    if acc.shape[1] != nsup:
        raise IntegrationError(f"the record has {acc.shape[1]} columns but the model has {nsup} supports")
    n = acc.shape[0]
    duration = opts.duration if opts.duration is not None else (n - 1) * dt_rec
    o = BGOptions()
    cm.lib.bg_default_options(C.byref(o))
    if opts.method not in METHODS:
        raise IntegrationError(f"unknown method '{opts.method}' (rk4 or dopri5)")
    o.method = METHODS[opts.method]
    o.t0 = t0
    o.t1 = t0 + duration
    o.h = opts.dt if opts.method == "rk4" else 0.0
    o.rtol, o.atol, o.hmax, o.hmin = opts.rtol, opts.atol, opts.hmax, opts.hmin
    o.n_scan = opts.n_scan if opts.n_scan is not None else (0 if opts.method == "rk4" else 2)
    o.max_cascade, o.max_steps = opts.max_cascade, opts.max_steps
    o.out_dt, o.event_tol = opts.out_dt, opts.event_tol
    inp = BGInput(n, dt_rec, t0, _dp(acc))
    names = cm.output_names
    sample = list(sample or [])
    sel = np.array([names.index(s) for s in sample] or [0], dtype=np.intc)
    cap = int(duration / opts.out_dt) + 2 if opts.out_dt > 0 and sample else 0
    out_t = np.zeros(max(cap, 1))
    out_y = np.zeros((max(cap, 1), max(len(sample), 1)))
    ny, nx, nd, ng = d["ny"], d["nx"], d["nd"], d["ng"]
    pmax, pmin, tmax, tmin = (np.zeros(ny) for _ in range(4))
    ecap = opts.event_cap
    ev_t = np.zeros(ecap)
    ev_g, ev_mb, ev_ma = (np.zeros(ecap, dtype=np.intc) for _ in range(3))
    ev_count = np.zeros(max(ng, 1) * MAX_MODES, dtype=np.int_)
    xf, df, fx = np.zeros(nx), np.zeros(max(nd, 1)), np.zeros(nx)
    r = BGResult()
    r.nsel = len(sample)
    r.sel = sel.ctypes.data_as(IP)
    r.out_cap = cap
    r.out_t, r.out_y = _dp(out_t), _dp(out_y)
    r.peak_max, r.peak_min, r.t_max, r.t_min = _dp(pmax), _dp(pmin), _dp(tmax), _dp(tmin)
    r.ev_cap = ecap
    r.ev_t = _dp(ev_t)
    r.ev_guard, r.ev_mode_before, r.ev_mode_after = (a.ctypes.data_as(IP) for a in (ev_g, ev_mb, ev_ma))
    r.ev_count = ev_count.ctypes.data_as(LP)
    r.x_final, r.d_final, r.fail_x = _dp(xf), _dp(df), _dp(fx)
    x0 = cm.init_state(p) if x0 is None else np.ascontiguousarray(x0, dtype=float)
    p = np.ascontiguousarray(p, dtype=float)
    d0p = _dp(np.ascontiguousarray(d0, dtype=float)) if d0 is not None else None
    t_start = time.perf_counter()
    rc = cm.integrate_fn(cm.model_ptr, C.byref(o), C.byref(inp), _dp(p), _dp(x0), d0p, C.byref(r))
    wall = time.perf_counter() - t_start
    if rc != 0:
        msg = r.message.decode(errors="replace")
        state = {cm.state_names[i]: float(fx[i]) for i in range(nx)}
        worst = ", ".join(f"{k}={v:.6g}" for k, v in list(state.items())[: min(nx, 12)])
        raise IntegrationError(f"{cm.name}: integration stopped at t = {r.fail_t:.9g} s in "
                               f"{r.fail_fn.decode()}: {msg} [{STATUS.get(rc, rc)}]; state: {worst}"
                               + (" ..." if nx > 12 else ""), t=r.fail_t, state=state,
                               function=r.fail_fn.decode())
    evnames = cm.event_names
    events: dict[str, int] = {}
    for k in range(ng):
        for mb in range(MAX_MODES):
            cnt = int(ev_count[k * MAX_MODES + mb])
            if cnt:
                nm = evnames.get((k, mb), f"guard{k}.mode{mb}")
                events[nm] = events.get(nm, 0) + cnt
    nlog = min(int(r.n_events), ecap)
    log = [(float(ev_t[i]), int(ev_g[i]), evnames.get((int(ev_g[i]), int(ev_mb[i])), "?"), int(ev_mb[i]),
            int(ev_ma[i])) for i in range(nlog)]
    u_end = np.zeros(d["nu"])
    yf = cm.outputs(float(r.t_final), xf, df[:nd], p, u_end)
    nout = int(r.n_out)
    stats = {"steps": int(r.steps), "rejected": int(r.rejected), "rhs_calls": int(r.rhs_calls),
             "events": int(r.n_events), "wall_s": wall}
    return Result(cm.name, opts.method, names, pmax, pmin, tmax, tmin, events, log, stats, out_t[:nout].copy(),
                  out_y[:nout, : len(sample)].copy(), sample, yf, xf, df[:nd].copy(), dict(cm.ir.meta))
