"""Python binding of the shared C event integrator (ctypes, preallocated NumPy buffers).

A step never crosses into Python: :func:`integrate` hands the model's function table, the
options, the record and the buffers to ``bg_integrate`` and reads the results back.

Bounded runs. Every run has a step budget, a minimum step and optionally a wall-clock limit
(see :class:`Options` and bg_integrator.h); hitting one raises
:class:`~generator.common.errors.IntegrationError` with the time, the state, the stiffest state and
a hint (:func:`diagnose`). Ctrl-C during a run (main thread) stops the C loop within one step
and raises :class:`~generator.common.errors.Interrupted` carrying the time reached: ctypes releases
the GIL, so a Python signal handler cannot run during the call; instead Python's C-level
SIGINT handler writes to a wakeup socket (``signal.set_wakeup_fd``), and a watcher thread
blocked on it calls ``bg_request_stop()``.
"""
from __future__ import annotations

import ctypes as C
import csv
import io
import json
import math
import os
import re
import signal
import socket
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import warnings

import numpy as np

try:        # the C module that the signal module wraps (see _SigintWatch.__enter__)
    import _signal as _sig
except ImportError:           # not CPython: the wrappers
    _sig = signal

from ..common import defaults
from ..common.defaults import HEADER, atol_for
from ..common.errors import BuildError, IntegrationError, Interrupted, TopologyError
from ..common.io import write_atomic

from . import abi, frames
from .ground import GroundInput
from .abi import DP, IP, LP, MAX_MODES, BGInput, BGModel, BGOptions, BGResult, INTEGRATOR_VERSION  # noqa: F401

METHODS = {"rk4": 0, "dopri5": 1}
STATUS = {0: "ok", -1: "model function failed", -2: "non-finite state", -3: "step size collapsed",
          -4: "event cascade", -5: "step budget exhausted", -6: "jump failed", -7: "out of memory",
          -8: "bad arguments", -9: "interrupted", -10: "wall-clock limit"}
BG_ERR_NONFINITE, BG_ERR_STEPSIZE, BG_ERR_CASCADE, BG_ERR_MAXSTEPS = -2, -3, -4, -5
BG_ERR_INTERRUPTED, BG_ERR_WALLTIME = -9, -10

# Diagnosis of a stopped run (see diagnose()).
FD_REL_STEP = 1e-6            # central-difference step of the Jacobian, relative to max(|x_j|, state scale)
FD_MIN_STEP = 1e-9            # and never below this (state units)
RK4_STABLE = 2.8              # |lambda| h of RK4's stability boundary (2.785 real axis, 2.828 imaginary)
DOPRI5_STABLE = 3.3           # |lambda| h of DOPRI5's stability boundary (about 3.3 on both axes)
BALANCE_WARN = 1e-3           # a run whose energy balance closes worse than this (of its largest term) is said
                              # to be inaccurate (a warning): the examples' correct runs close to 1.2e-5 or better
                              # (docs/api.md; one-sided: a run below it need not be accurate)
GROWTH_REL = 1e-3             # a growing mode: Re(lambda) > GROWTH_REL * |lambda|max (hysteretic and
GROWTH_EFOLDS = 1.0           # friction states linearise to slightly positive roots) and it grows by more
                              # than GROWTH_EFOLDS e-folds over the run (Re(lambda) * duration)
GIB = 1024 ** 3
H_FLOOR = HEADER["BG_H_FLOOR"]                  # s: the default floor behind the step budget
MAX_STEPS_CAP = int(HEADER["BG_MAX_STEPS_CAP"])  # the largest default budget (steps)
EVENT_BYTES = 8 + 3 * 4       # one event-log entry: time, guard, modes before and after
EVENT_CAP_MAX = 10 ** 8       # entries (1.1 GiB); the counts by event are exact beyond the log


_dp, _ip = abi.double_ptr, abi.int_ptr


def all_finite(a: np.ndarray) -> bool:
    """Whether every value of the contiguous float array ``a`` is finite (np.isfinite(...).all():
    2.8 us on a call's short arrays; the sum of squares by np.dot saved 1.3 us but warned of an
    overflow for finite values above 1.3e154, an exception under -W error; review)."""
    return bool(np.isfinite(a.reshape(-1)).all())


def bind_integrator(lib: C.CDLL):
    """Bind the integrator's functions of ``lib`` (:data:`generator.runtime.abi.RUNTIME_FUNCTIONS`)
    after checking its version; returns ``bg_integrate``."""
    abi.bind_runtime(lib)
    if lib.bg_version() != INTEGRATOR_VERSION:
        raise BuildError(f"the library's integrator is version {lib.bg_version()}, the binding expects "
                         f"{INTEGRATOR_VERSION}: regenerate and rebuild the model")
    return lib.bg_integrate


def request_stop(lib: C.CDLL) -> None:
    """Make the integration running in ``lib`` (any thread) stop at its next step with
    :class:`~generator.common.errors.Interrupted`; the flag is cleared when the next run starts."""
    lib.bg_request_stop()




def resolved_atol(opts) -> float:
    """The absolute tolerance of a run: ``opts.atol`` when given, else ATOL_PER_RTOL * rtol, so
    that ``--rtol`` alone tightens both (the states that the error norm weighs -- displacements
    in m, rotations in rad, velocities, element states -- are all O(1e-2..1) in a bridge)."""
    return atol_for(opts.rtol, opts.atol)


@dataclass
class Options:
    """Integrator settings. ``method``: rk4 (fixed step ``dt``, s) or dopri5 (``rtol``,
    ``atol``, ``hmax`` s); ``out_dt``: sampling interval of the recorded outputs (s).

    Bounds: ``max_steps`` is the step budget (accepted + rejected steps; 0: the default,
    ceil(duration / h_floor) + 1e5 for dopri5 with ``h_floor`` 0 meaning 1e-6 s, and
    2 ceil(duration / dt) + 1e5 for rk4, capped at 1e9); ``hmin`` (s) the smallest step dopri5
    may retry; ``max_wall`` a wall-clock limit (s, 0: none, checked every 1024 model calls, inside a step too);
    ``max_output_bytes`` the largest buffer of sampled outputs (bytes, default 2 GiB);
    ``handle_sigint``: Ctrl-C stops the run with Interrupted (main thread only).
    """

    method: str = defaults.METHOD
    dt: float = defaults.RK4_DT
    rtol: float = defaults.RTOL
    atol: float | None = None      # None: ATOL_PER_RTOL * rtol (1e-8 at the default rtol 1e-6)
    hmax: float = 0.0
    hmin: float = defaults.HMIN
    n_scan: int | None = None      # None: BG_DEFAULT_N_SCAN for dopri5, 0 for rk4
    max_cascade: int = defaults.MAX_CASCADE
    max_steps: int = 0
    out_dt: float = 0.0
    event_tol: float = defaults.EVENT_TOL
    duration: float | None = None
    event_cap: int = 100000
    max_wall: float = 0.0
    h_floor: float = 0.0
    max_output_bytes: int = 2 * GIB
    handle_sigint: bool = True
    rk4_precheck: bool = True      # refuse an RK4 step above the record interval or the stable step at rest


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
    requested: list[str] | None = None     # the outputs whose peaks were tracked (None: every output)
    energy_tracked: bool = True            # the energy states steered the step (see integrate())
    units: dict = field(default_factory=dict)   # output name -> unit (m, kN, kN m ...)
    # the energy outputs at t0 (input, kinetic, strain, dissipated, kN m) from the initial state
    # and modes: a run from x0 starts with mechanical energy (None: not evaluated)
    energy_initial: dict | None = None

    def to_dataframe(self, what: str = "series"):
        """A pandas DataFrame: ``"series"`` the sampled histories indexed by ``t`` (s), ``"peaks"``
        one row per tracked output; units in ``.attrs["units"]`` (optional extra ``frames``)."""
        return frames.to_dataframe(self, what)

    def to_xarray(self):
        """An xarray Dataset with the histories over ``t`` and the peaks over ``output``, units as
        attributes (optional extra ``frames``; see :mod:`bridgegen.frames`)."""
        return frames.to_xarray(self)

    def index(self, name: str) -> int:
        """The position of output ``name``; an unknown name is refused listing the outputs."""
        try:
            return self.output_names.index(name)
        except ValueError:
            raise TopologyError(f"unknown output '{name}'; outputs: {', '.join(self.output_names)}", self.model,
                                "output") from None

    @property
    def peak_names(self) -> list[str]:
        """The outputs with peaks: the requested ones, else every output."""
        return list(self.requested) if self.requested is not None else list(self.output_names)

    def peak(self, name: str) -> dict:
        i = self.index(name)
        if self.requested is not None and name not in self.requested:
            raise IntegrationError(f"{self.model}: the peak of '{name}' was not tracked in this run (outputs "
                                   f"requested: {', '.join(self.requested)})")
        mx, mn = float(self.peak_max[i]), float(self.peak_min[i])
        if abs(mx) >= abs(mn):
            am, ta = abs(mx), float(self.t_max[i])
        else:
            am, ta = abs(mn), float(self.t_min[i])
        return {"max": mx, "min": mn, "absmax": am, "t_absmax": ta, "t_max": float(self.t_max[i]),
                "t_min": float(self.t_min[i])}

    @property
    def peaks(self) -> dict[str, dict]:
        return {n: self.peak(n) for n in self.peak_names}

    def final(self, name: str) -> float:
        return float(self.final_outputs[self.index(name)])

    def energy(self) -> dict:
        """The energy balance at the end of the run (kN m), {} when the model has no energy states
        or the run did not track them (outputs requested without energy.* and energy not asked)."""
        if "energy.input" not in self.output_names or not self.energy_tracked:
            return {}
        e = {k: self.final(f"energy.{k}") for k in ENERGY_TERMS}
        e0 = self.energy_initial or dict.fromkeys(ENERGY_TERMS, 0.0)
        # the balance over the run: input - kinetic - strain - dissipated changes by nothing from t0 on;
        # "initial" is the mechanical energy at t0 (kinetic + strain of x0; red team: a free vibration
        # from x0 read balance_error 0.197 with the initial energy left out, 3.2e12 under a 1e-12 record),
        # the scale the largest energy in the balance (not the input alone, ~0 in free vibration)
        e["initial"] = e0["kinetic"] + e0["strain"]
        resid = (e["input"] - e0["input"]) + e["initial"] - e["kinetic"] - e["strain"] - (e["dissipated"] - e0["dissipated"])
        scale = max(abs(e["input"] - e0["input"]), e["initial"], e["kinetic"] + e["strain"],
                    abs(e["dissipated"] - e0["dissipated"]))
        e["balance_error"] = abs(resid) / scale if scale > 0 else 0.0
        return e

    def series(self, name: str) -> np.ndarray:
        return self.y[:, self.sampled.index(name)]

    def unseating(self) -> dict:
        """Peak slip of every movable bearing against its seat (when given) and the AASHTO LRFD
        minimum seat N (150 % of N in seismic zones 2-4): a flag, not a collapse model."""
        out = {}
        checks = self.meta.get("seat_checks", [])
        if isinstance(checks, str):          # metadata written before the checks were structured
            checks = json.loads(checks)
        for c in checks:
            if c["output"] not in self.peak_names:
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
        names = names or self.peak_names
        out = {"peaks": {n: self.peak(n) for n in names}, "events": dict(sorted(self.events.items())),
               "energy": self.energy(), "stats": self.stats}
        u = self.unseating()
        if u:
            out["unseating"] = u
        return out

    def to_json(self, names: list[str] | None = None) -> str:
        return json.dumps(self.summary(names), indent=2)

    def to_csv(self, path: str | Path, units: dict[str, str] | None = None) -> None:
        """The sampled time histories, one column per output, written atomically; with ``units``
        (output name -> unit) the header carries them: ``t [s],unit.A1 [m],...``."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        if units is None:
            w.writerow(["t"] + self.sampled)
        else:
            w.writerow(["t [s]"] + [f"{n} [{units.get(n, '')}]" for n in self.sampled])
        for i in range(len(self.t)):
            w.writerow([repr(float(self.t[i]))] + [repr(float(v)) for v in self.y[i]])
        write_atomic(Path(path), buf.getvalue())

    def to_npz(self, path: str | Path) -> None:
        """The sampled series and the peaks as a NumPy .npz, written atomically (io.write_atomic)."""
        buf = io.BytesIO()
        np.savez(buf, t=self.t, y=self.y, sampled=np.array(self.sampled), outputs=np.array(self.output_names),
                 peak_max=self.peak_max, peak_min=self.peak_min, t_max=self.t_max, t_min=self.t_min)
        write_atomic(Path(path), buf.getvalue())


class _EventLog(Sequence):
    """The event log of a run, (time s, guard, event name, mode before, mode after) per event,
    kept as the C arrays and turned into tuples only when read (building the list of a few
    hundred tuples cost ~0.7 ms per run, more than a third of a short analysis)."""

    def __init__(self, t, g, mb, ma, names: dict):
        self._a = (t, g, mb, ma)
        self._names = names
        self._list = None

    def _build(self):
        if self._list is None:
            t, g, mb, ma = self._a
            nm = self._names
            self._list = [(float(a), int(b), nm.get((int(b), int(c)), "?"), int(c), int(d))
                          for a, b, c, d in zip(t.tolist(), g.tolist(), mb.tolist(), ma.tolist())]
        return self._list

    def __len__(self):
        return len(self._a[0])

    def __getitem__(self, i):
        return self._build()[i]

    def __iter__(self):
        return iter(self._build())

    def __eq__(self, other):
        return list(self) == list(other)

    def __repr__(self):
        return repr(self._build())


class _Watcher:
    """One daemon thread per process, blocked on the read end of a socket pair whose write end
    is Python's signal wakeup fd while a run is active; on a SIGINT byte it stops every active
    run. Created on first use, again after a fork (the thread does not survive it)."""

    def __init__(self):
        self.rs, self.ws = socket.socketpair()
        self.ws.setblocking(False)
        self.pid = os.getpid()
        self.active: list[_SigintWatch] = []
        self.lock = threading.Lock()
        threading.Thread(target=self._run, name="bridgegen-sigint", daemon=True).start()

    def _run(self):
        while True:
            try:
                data = self.rs.recv(64)
            except OSError:
                return
            if not data:
                return
            if signal.SIGINT in data:
                with self.lock:
                    for w in self.active:
                        w.hit = True
                        w.lib.bg_request_stop()


_WATCHER: _Watcher | None = None
_SIGINT = int(signal.SIGINT)


class _SigintWatch:
    """While active (main thread only), SIGINT calls ``bg_request_stop()`` of ``lib`` at once.

    Python's C-level handler writes the signal number to the wakeup socket as the signal
    arrives; the watcher thread blocked on the other end requests the stop (the main thread
    is inside the ctypes call, GIL released). The Python-level handler only records the signal
    (it runs when the call has returned, or at once when the signal comes before it). A
    previous handler set to SIG_IGN is honoured (no watch); a custom previous handler is
    called after the run when SIGINT came during it."""

    def __init__(self, lib, enabled: bool = True):
        self.lib = lib
        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.hit = False
        self._old = None

    def _handler(self, signum, frame):
        self.hit = True
        self.lib.bg_request_stop()

    def __enter__(self):
        global _WATCHER
        self.lib.bg_clear_stop()
        if not self.enabled:
            return self
        # the handlers through the C module's functions that the signal module wraps: the wrappers
        # convert both handlers to and from the Handlers enum by catching a TypeError and a
        # ValueError for every function handler, 25 us of the fixed cost of a call (issue 26)
        old = _sig.getsignal(_SIGINT)
        if old == signal.SIG_IGN or old is None:
            self.enabled = False
            return self
        if _WATCHER is None or _WATCHER.pid != os.getpid():
            _WATCHER = _Watcher()
        self._w = _WATCHER
        self._old = _sig.signal(_SIGINT, self._handler)
        try:
            self._old_fd = signal.set_wakeup_fd(self._w.ws.fileno(), warn_on_full_buffer=False)
        except (ValueError, OSError):
            self._old_fd = None
        with self._w.lock:
            self._w.active.append(self)
        return self

    def __exit__(self, *exc):
        if not self.enabled:
            return False
        with self._w.lock:
            self._w.active.remove(self)
        if self._old_fd is not None:
            signal.set_wakeup_fd(self._old_fd)
        _sig.signal(_SIGINT, self._old)
        if self.hit and callable(self._old) and self._old is not signal.default_int_handler:
            self._old(signal.SIGINT, None)      # chain a custom handler (e.g. a study runner's)
        return False


SCIPY_PREFIX = "scipy:"
SCIPY_SOLVERS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")   # the solve_ivp methods (scipy_driver)


def solver_name(method: str) -> str:
    """'scipy:LSODA' -> 'LSODA' (checked against the solve_ivp methods; see :mod:`generator.runtime.scipy_driver`)."""
    name = method[len(SCIPY_PREFIX):] if method.startswith(SCIPY_PREFIX) else method
    if name not in SCIPY_SOLVERS:
        raise IntegrationError(f"integrator option 'method' is '{method}' (rk4, dopri5 or scipy:<solver> with "
                               f"<solver> one of {', '.join(SCIPY_SOLVERS)})")
    return name


RTOL_MIN = 1e-13      # 450 units of rounding: a smaller DOPRI5 tolerance cannot be met (1e-300 collapsed the step)


#: the options that :func:`check_options` accepted, by their values and the values' types (a
#: call checks its options twice, in simulate and in integrate, and a study runs the same options
#: thousands of times); cleared when it holds OPTIONS_OK_MAX of them
_OPTIONS_OK: dict = {}
OPTIONS_OK_MAX = 256


def _number(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v)


def check_options(opts: "Options", duration: float | None = None) -> None:
    """Every integrator setting in its range, one line naming the field otherwise (the one rule
    the API and the CLI share). Integers are bounded by their C types, which would wrap a larger
    value silently (2^64 + 5 steps became a budget of 5); booleans are not numbers.

    Options whose values (with their types: 1, 1.0 and True are three keys) were accepted before
    are not checked again, only ``duration``: the checks read nothing else."""
    vals = getattr(opts, "__dict__", None)
    key = None if vals is None else (type(opts), tuple(vals.values()), tuple(map(type, vals.values())))
    try:
        known = key is not None and key in _OPTIONS_OK
    except TypeError:               # an unhashable value (a list for a number): checked, and refused
        key, known = None, False
    if not known:
        _check_option_values(opts, duration)
        if key is not None:
            if len(_OPTIONS_OK) >= OPTIONS_OK_MAX:
                _OPTIONS_OK.clear()
            _OPTIONS_OK[key] = True
    else:
        _check_duration(duration)


def _check_duration(duration) -> None:
    if duration is not None and not (_number(duration) and duration > 0):
        raise IntegrationError(f"integrator option 'duration' must be finite and > 0 s (None: the record's length), "
                               f"got {duration!r}")


def _check_option_values(opts: "Options", duration: float | None) -> None:
    """:func:`check_options`'s checks, in their order."""
    def bad(key, what):
        raise IntegrationError(f"integrator option '{key}' {what}")

    number = _number
    if not isinstance(opts.method, str) or (opts.method not in METHODS and not opts.method.startswith(SCIPY_PREFIX)):
        bad("method", f"is '{opts.method}' (rk4, dopri5 or scipy:<solve_ivp method>)")
    if opts.method.startswith(SCIPY_PREFIX):
        solver_name(opts.method)         # one of the solve_ivp methods, refused naming them otherwise
    _check_duration(duration)
    if not (number(opts.dt) and opts.dt > 0):
        bad("dt", f"must be finite and > 0 s, got {opts.dt!r}")
    for k in ("rtol", "atol"):
        v = getattr(opts, k)
        if k == "atol" and v is None:
            continue
        if not (number(v) and v > 0):
            bad(k, f"must be finite and > 0, got {v!r}")
    if not opts.rtol < 1:
        raise IntegrationError(f"rtol must be in (0, 1), got {opts.rtol!r}")
    if opts.rtol < RTOL_MIN:
        bad("rtol", f"must be at least {RTOL_MIN:g}, got {opts.rtol!r}: a relative error below that is rounding "
                    "(the step size would collapse)")
    for k in ("out_dt", "hmax", "hmin", "max_wall", "h_floor", "event_tol"):
        v = getattr(opts, k)
        if not (number(v) and v >= 0):
            bad(k, f"must be finite and >= 0 s, got {v!r}")
    for k, hi in (("max_steps", 2**63 - 1), ("event_cap", 2**63 - 1), ("max_cascade", 2**31 - 1),
                  ("n_scan", 2**31 - 1)):
        v = getattr(opts, k)
        if k == "n_scan" and v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= v <= hi:
            bad(k, f"must be an integer in [0, {hi}] (0: the default), got {v!r}")


def _jacobian(cm, t, x, d, p, nu, idx):
    """Central-difference Jacobian d(xdot_i)/dx_j, i and j in ``idx`` (1/s and the like), at
    (t, x) with the modes d frozen and the input set to zero (it enters additively)."""
    u = np.zeros(max(nu, 1))
    J = np.empty((len(idx), len(idx)))
    for c, j in enumerate(idx):
        h = max(FD_REL_STEP * abs(x[j]), FD_MIN_STEP)
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        J[:, c] = ((cm.rhs(t, xp, d, p, u) - cm.rhs(t, xm, d, p, u)) / (2 * h))[idx]
    return J


def diagnose(cm, p, opts: "Options", t: float, x, d, x0=None, d0=None, duration: float | None = None) -> dict:
    """Stiffness and growth of the linearised model where a run stopped.

    The eigenvalues lambda (1/s) of the finite-difference Jacobian of the right-hand side of
    the dynamic states (coordinates, velocities, internal variables; not the energy
    quadratures, which feed back into nothing), modes frozen, give ``omega_max`` = max
    |lambda| (rad/s) over the stopping and the initial state (a hysteretic element is
    stiffest at rest) and ``growth`` = max Re(lambda) (1/s) at the stopping state (at the
    initial one when the stopping state is not usable). The *stiffest state* is the state with the largest
    component of the eigenvector of the eigenvalue of largest modulus, velocity components
    divided by |lambda| so that a mode's displacement and velocity weigh alike (a velocity is
    reported as its coordinate); the *growing state* likewise for the eigenvalue of largest
    real part (growing: Re(lambda) > GROWTH_REL |lambda|max and, with ``duration`` (s),
    Re(lambda) duration > GROWTH_EFOLDS). The ``hint`` compares
    the step with the method's stable step (RK4: 2.8 / omega_max; DOPRI5: 3.3 / omega_max)
    and flags a growing mode as suspected negative damping or divergence.
    """
    kinds = [e.kind for e in cm.ir.states]
    idx = [i for i, k in enumerate(kinds) if k != "energy"]
    names = [cm.state_names[i] for i in idx]
    coord = {cm.state_names[i]: cm.state_names[i - kinds.count("q")] for i in idx if kinds[i] == "v"}
    nu = cm.dims["nu"]
    out = {"omega_max": None, "growth": None, "stiffest": None, "growing": None, "hint": "", "problem": False}
    eigs = []                       # (lambda, eigenvectors) at the stopping state, then the initial one
    for xs, ds in ((x, d), (x0, d0)):
        if xs is None or not np.all(np.isfinite(xs)):
            continue
        try:
            J = _jacobian(cm, t, np.asarray(xs, dtype=float), np.asarray(ds if ds is not None else [], dtype=float),
                          p, nu, idx)
        except (RuntimeError, FloatingPointError):
            continue
        if J.size and np.all(np.isfinite(J)):
            eigs.append(np.linalg.eig(J))
    if not eigs:
        out["hint"] = "the state diverged (no usable linearisation)"
        return out

    def state_of(lam, vec, k):
        v = np.abs(vec[:, k]).copy()
        mag = abs(lam[k])
        for i, n in enumerate(names):
            if n in coord and mag > 0:
                v[i] /= mag
        i = int(np.argmax(v))
        return coord.get(names[i], names[i])

    # growth where the run stopped (the first usable state); stiffness the largest of both states
    lam, vec = eigs[0]
    kgrow = int(np.argmax(lam.real))
    growth, growing = float(lam[kgrow].real), state_of(lam, vec, kgrow)
    lam, vec = max(eigs, key=lambda e: float(np.max(np.abs(e[0]))))
    kmax = int(np.argmax(np.abs(lam)))
    wmax = float(abs(lam[kmax]))
    out.update(omega_max=wmax, growth=growth, stiffest=state_of(lam, vec, kmax), growing=growing)
    hints = []
    if growth > GROWTH_REL * wmax and (duration is None or growth * duration > GROWTH_EFOLDS):
        hints.append(f"energy grows: suspected negative damping or divergence (a mode grows at "
                     f"Re(lambda) = {growth:.4g} 1/s, mostly in {out['growing']})")
    if wmax > 0:
        if opts.method == "rk4":
            hs = RK4_STABLE / wmax
            if opts.dt > hs:
                hints.insert(0, f"RK4 step {opts.dt:.3g} s larger than the stable step ~{RK4_STABLE}/omega_max = "
                                f"{hs:.3g} s (omega_max = {wmax:.4g} rad/s in {out['stiffest']}): use --dt below "
                                f"{hs / 2:.2g} s or dopri5")
        else:
            hs = DOPRI5_STABLE / wmax
            hf = opts.h_floor or H_FLOOR
            if hs < hf:
                hints.append(f"stiff model: dopri5's stable step ~{DOPRI5_STABLE}/omega_max = {hs:.3g} s "
                             f"(omega_max = {wmax:.4g} rad/s in {out['stiffest']}) is below the step floor "
                             f"{hf:.3g} s of the step budget")
            else:
                hints.append(f"fastest time scale 1/omega_max = {1 / wmax:.3g} s in {out['stiffest']} (dopri5's "
                             f"stable step ~{hs:.3g} s)")
    out["problem"] = any(not h.startswith("fastest") for h in hints)
    out["hint"] = "; ".join(hints) if hints else "no unstable or stiff mode found at the stopping state"
    return out


def _check_rk4_step(cm, p, opts, t0, x0, d0a, dt_rec) -> None:
    """Refuse an RK4 step that cannot give a meaningful answer before running: one longer than
    the record's sampling interval (the ground motion between samples would be skipped) or
    than the stable step RK4_STABLE / omega_max of the model at rest (the run would diverge or,
    worse, stay bounded and wrong: dt = 0.3 s on a 1 s oscillator gave 0.04 m for 0.09 m)."""
    if opts.dt > dt_rec * (1 + 1e-9):
        raise IntegrationError(f"{cm.name}: the RK4 step dt = {opts.dt:g} s is larger than the record's sampling "
                               f"interval {dt_rec:g} s: the ground motion between samples would be skipped; use "
                               f"dt <= {dt_rec:g} s (the paper: 2e-5 s) or dopri5")
    nu = max(cm.dims["nu"], 1)
    d_init = d0a if d0a is not None else cm.init_modes(t0, x0, p, np.zeros(nu))
    try:
        dg = diagnose(cm, p, opts, t0, x0, d_init)
    except Exception:       # noqa: BLE001 - a diagnosis that fails must not block a run
        return
    w = dg.get("omega_max")
    if w and opts.dt * w > RK4_STABLE:
        raise IntegrationError(f"{cm.name}: the RK4 step dt = {opts.dt:g} s is larger than the stable step "
                               f"~{RK4_STABLE}/omega_max = {RK4_STABLE / w:.3g} s of the model at rest (omega_max = "
                               f"{w:.4g} rad/s in {dg.get('stiffest')}): use dt below {RK4_STABLE / w / 2:.2g} s "
                               "or dopri5")


def _cascade_hint(cm, msg: str, t_fail: float, ev_t: np.ndarray, ev_g: np.ndarray, ev_mb: np.ndarray) -> str:
    """The element events behind an event cascade (more than max_cascade events at one instant
    ``t_fail``, s): the event it stopped before (from the C message's 'last guard K in mode M')
    and the events logged at that instant (``ev_t``, s; guards ``ev_g``, modes before ``ev_mb``),
    most frequent first. A cascade is a property of the
    model's switching logic at one state (modes that switch back and forth without time
    advancing), not of its stiffness: no linearisation is reported."""
    names = cm.event_names
    mt = re.search(r"last guard (\d+) in mode (-?\d+)", msg)
    parts = []
    if mt:
        k, mb = int(mt.group(1)), int(mt.group(2))
        parts.append(f"stopped before the event {names.get((k, mb), f'guard{k}.mode{mb}')}")
    at = np.nonzero(ev_t == t_fail)[0]
    if at.size:
        cnt: dict[str, int] = {}
        for i in at:
            k, mb = int(ev_g[i]), int(ev_mb[i])
            nm = names.get((k, mb), f"guard{k}.mode{mb}")
            cnt[nm] = cnt.get(nm, 0) + 1
        parts.append("events at this instant: " + ", ".join(f"{n} x{c}" for n, c in
                                                              sorted(cnt.items(), key=lambda kv: -kv[1])))
    parts.append("more events at one instant than max_cascade allows (e.g. an element's modes switching back "
                 "and forth without time advancing): the switching logic of these elements, not stiffness")
    return "; " + "; ".join(parts)


def _check_modes(cm, d0) -> np.ndarray:
    """``d0`` as the C integrator's mode vector, after checking it: one entry per mode variable
    of the model (the C code reads exactly that many: a shorter array would be read past its
    end), each a whole number naming one of that variable's modes (``cm.ir.modes[i].doc``)."""
    modes = list(cm.ir.modes)
    nd = len(modes)
    try:
        d0a = np.array(d0, dtype=float).reshape(-1) if np.ndim(d0) <= 1 else None
    except (TypeError, ValueError):
        d0a = None
    if d0a is None or np.ndim(d0) != 1 or d0a.shape != (nd,):
        raise IntegrationError(f"{cm.name}: d0 must be {nd} mode numbers, one per mode variable "
                               f"({', '.join(m.name for m in modes) or 'none'}), got "
                               f"{'shape ' + str(np.shape(d0)) if np.ndim(d0) else repr(d0)}")
    for i, (m, v) in enumerate(zip(modes, d0a)):
        names = [s for s in (m.doc or "").split(",") if s]
        if not (math.isfinite(v) and v == int(v) and 0 <= v < max(len(names), 1)):
            raise IntegrationError(f"{cm.name}: d0[{i}] ({m.name}) = {v!r} is not a mode number: 0 to "
                                   f"{max(len(names), 1) - 1} ({', '.join(names)})")
    return np.ascontiguousarray(d0a if nd else np.zeros(1))


ENERGY_TERMS = ("input", "kinetic", "strain", "dissipated")


def initial_energy(cm, t0: float, x, d, p, u) -> dict | None:
    """The energy outputs (kN m) at the start of a run: the model's outputs at (t0, x, d) with the
    inputs ``u`` (the kinetic and strain energy do not depend on the ground acceleration; the
    support motions start at rest); None for a model without energy outputs."""
    ix = _tables(cm).out_index
    if "energy.input" not in ix:
        return None
    y = cm.outputs(float(t0), x, d, p, u)
    return {k: float(y[ix[f"energy.{k}"]]) for k in ENERGY_TERMS}


T0_RESOLUTION = 1e-6     # of the record interval: the coarsest time resolution a run accepts at |t0| + duration


def _check_t0(cm, t0, dt_rec: float, duration: float) -> None:
    """``t0`` (s, the time of the record's first sample, where the run starts) is a finite number
    at which the run's times are resolved: the spacing of doubles at |t0| + duration is at most
    T0_RESOLUTION of the record interval (at t0 = 1e300, t0 + duration == t0 and the run was
    empty: all-zero peaks; measured on the sdof example, peaks move by 4e-11 at t0 = 1e7 s and
    6.5e-10 at 1e8 s, where the spacing is 1.5e-6 of a 0.01 s interval)."""
    if isinstance(t0, bool) or not isinstance(t0, (int, float, np.integer, np.floating)) or not math.isfinite(t0):
        raise IntegrationError(f"{cm.name}: t0 (the time of the record's first sample, s) must be a finite number, "
                               f"got {t0!r}")
    end = abs(float(t0)) + duration
    if math.ulp(end) > T0_RESOLUTION * dt_rec:
        bound = 2.0 ** (math.floor(math.log2(T0_RESOLUTION * dt_rec / math.ulp(1.0))) + 1)
        # name what makes the end large (red team: a duration of 1e9 s from t0 = 0 blamed "t0 = 0.0 s")
        what = (f"t0 = {t0!r} s is outside the times a run resolves" if abs(float(t0)) >= duration else
                f"the duration {duration:g} s (from t0 = {t0!r} s) is longer than a run resolves")
        raise IntegrationError(f"{cm.name}: {what}: the record's samples (every {dt_rec:g} s) would be placed at "
                               f"|t0| + duration = {end:g} s only to {math.ulp(end):.3g} s, more than "
                               f"{T0_RESOLUTION:g} of the interval; keep |t0| + duration below {bound:.4g} s")


def integrate(cm, acc: np.ndarray, dt_rec: float, p: np.ndarray, opts: Options, sample: list[str] | None = None,
              x0: np.ndarray | None = None, d0: np.ndarray | None = None, t0: float = 0.0,
              outputs: list[str] | None = None, energy: bool | None = None) -> Result:
    """Run one analysis of a compiled model ``cm`` (see :class:`generator.build.model.CompiledModel`).

    ``acc``: ground acceleration samples (m/s^2), shape (n,) or (n, n_supports); ``dt_rec``:
    their interval (s); ``p``: full parameter vector (derived constants filled in); ``t0``:
    time of the first sample (s).

    ``outputs``: the outputs whose peaks are tracked (None: every output, the default run);
    the run pays only for these (a linear output costs a few multiplications per step, a
    nonlinear one an evaluation of the outputs at every scan point). ``energy``: whether the
    energy states steer the DOPRI5 step and the energy balance is reported (None: when
    ``outputs`` is None or ``outputs`` or ``sample`` name an ``energy.*`` or ``*.dissipated``
    output). Without it the energy states are not controlled (those after the last other state
    not even integrated): ``Result.energy()`` is {} and their final values are NaN.

    Raises IntegrationError when the run stops early (step
    budget, step-size collapse, wall-clock limit, non-finite state: with time, state, the
    stiffest state and a hint) or when the sampled outputs would need more than
    ``opts.max_output_bytes``; Interrupted on Ctrl-C.
    """
    acc, dt_rec, duration = _check_record(cm, acc, dt_rec, opts)
    check_options(opts, duration)
    _check_t0(cm, t0, dt_rec, duration)
    if opts.method == "rk4" and opts.max_steps == 0 and duration / opts.dt > MAX_STEPS_CAP:
        raise IntegrationError(f"{cm.name}: rk4 at dt = {opts.dt:g} s needs {duration / opts.dt:.3g} steps for "
                               f"{duration:g} s, more than the largest default budget ({MAX_STEPS_CAP:.0e}): use a "
                               f"larger dt or dopri5, or set max_steps")
    sample, outputs, energy = check_outputs(cm, sample, outputs, energy)
    cap = int(duration / opts.out_dt) + 2 if opts.out_dt > 0 and sample else 0
    _check_buffers(cm, opts, cap, sample)
    p = _check_params(cm, p, acc, dt_rec, t0)
    o = _c_options(cm, opts, t0, duration, energy)
    inp = BGInput(acc.shape[0], dt_rec, t0, _dp(acc))
    buf = _buffers(cm, sample, outputs, cap, opts.event_cap)
    try:
        return _run(cm, acc, dt_rec, p, opts, sample, x0, d0, t0, outputs, energy, duration, o, inp, buf)
    finally:
        buf.busy = False


def _run(cm, acc, dt_rec, p, opts, sample, x0, d0, t0, outputs, energy, duration, o, inp, buf) -> Result:
    """The part of :func:`integrate` that holds the run's buffers ``buf``: the parameters are
    copied into ``buf.p`` and the initial state (``init_state`` of them, unless ``x0`` is given)
    into ``buf.x0``, whose pointers were made with the buffers."""
    tab = _tables(cm)
    nx = tab.nx
    buf.p[: len(p)] = p
    if x0 is None:
        x0 = buf.x0
        tab.init_state(buf.p_ptr, buf.x0_ptr)       # p is checked (finite, every parameter)
    else:
        x0 = np.ascontiguousarray(x0, dtype=float)
        if x0.shape == (nx,):
            buf.x0[:] = x0
    if x0.shape != (nx,) or not all_finite(x0):
        raise IntegrationError(f"{cm.name}: the initial state must be {nx} finite values")
    d0a = _check_modes(cm, d0) if d0 is not None else None
    if opts.method == "rk4" and opts.rk4_precheck:
        _check_rk4_step(cm, p, opts, t0, x0, d0a, dt_rec)
    t_start = time.perf_counter()
    with _SigintWatch(cm.lib, opts.handle_sigint) as watch:
        rc = cm.integrate_fn(cm.model_ptr, C.byref(o), C.byref(inp), buf.p_ptr, buf.x0_ptr,
                             _dp(d0a) if d0a is not None else None, buf.r_ref)
    wall = time.perf_counter() - t_start
    if rc == BG_ERR_INTERRUPTED or (watch.hit and rc == 0):
        t_int = buf.r.fail_t if rc != 0 else buf.r.t_final
        raise Interrupted(f"interrupted at t = {t_int:.6g} s of {o.t1:.6g} s ({cm.name})", t=t_int)
    if rc != 0:
        _raise_failure(cm, rc, buf, p, opts, t0, x0, d0a, duration)
    res = buf.result(cm, opts, sample, outputs, energy, wall)
    if energy:        # the inputs at t0 as the C run starts with them (its input_at(t0), as the SciPy driver)
        # input_at(t0) reads the first interval only (samples 0 and 1, integrals 0 there): the
        # record's first two samples give it operation for operation, without integrating the
        # whole record (O(n): 20-40 us of a short run's fixed cost on a 20 s record)
        u0 = np.asarray(GroundInput(acc[:2], dt_rec, t0, tab.multi, tab.nu)(t0), dtype=float)
        d_start = d0a if d0a is not None else cm.init_modes(t0, x0, p, u0)
        res.energy_initial = initial_energy(cm, t0, x0, d_start, p, u0)
        _warn_balance(cm, opts, res)
    return res


def _warn_balance(cm, opts: Options, res: Result) -> None:
    """A warning when the run's energy balance closes worse than BALANCE_WARN: the answer is
    not accurate, though nothing failed. Red team: RK4 at dt 0.01 s missed a stiff cable's yield
    inside a step (its guard negative and back between step ends) and reported 78117 kN for a
    yield force of 1500 (78309 on tests/test_rk4_wrong_answers.py's record), exit 0, with the
    balance closing to 0.19; the check of the RK4 step at
    rest did not see the cable, slack there."""
    e = res.energy()
    err = e.get("balance_error", 0.0) if e else 0.0
    if not err > BALANCE_WARN:
        return
    how = (f"rk4 at dt = {opts.dt:g} s: use a smaller dt (an element stiffer in a mode it enters during the run, "
           f"a taut cable or a closed contact, needs dt below about {RK4_STABLE}/omega of that mode, which the "
           f"check at rest cannot see) or dopri5" if opts.method == "rk4" else
           f"{opts.method} at rtol = {opts.rtol:g}, atol = {resolved_atol(opts):g}: use a tighter rtol, or an atol below "
           f"the smallest response that matters (a weak record's)")
    warnings.warn(f"{cm.name}: the energy balance closes only to {err:.2g} of its largest term (the examples' "
                  f"correct runs: 1e-5 or better): the answer is not accurate; {how}", stacklevel=_caller_level())


def _caller_level() -> int:
    """The stacklevel of warnings.warn that names the first frame outside this package (the
    user's call to simulate, wherever it came in)."""
    pkg = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    f, level = sys._getframe(1), 1
    while f is not None and os.path.abspath(f.f_code.co_filename).startswith(pkg + os.sep):
        f, level = f.f_back, level + 1
    return level


def _check_record(cm, acc, dt_rec, opts) -> tuple[np.ndarray, float, float]:
    """The record as a contiguous samples x supports array (one column repeated for every support
    of a multi-support model), its interval (s) and the run's duration (s), checked."""
    if np.iscomplexobj(acc) or (isinstance(acc, np.ndarray) and acc.dtype.kind not in "biuf"):
        raise IntegrationError(f"{cm.name}: the record must be real numbers (m/s^2), got an array of "
                               f"{np.asarray(acc).dtype}")      # complex: NumPy dropped the imaginary part
    acc = np.ascontiguousarray(acc, dtype=float)
    if acc.ndim == 1:
        acc = acc[:, None]
    if acc.ndim != 2 or acc.shape[0] < 1:
        raise IntegrationError(f"{cm.name}: the record must be samples x supports, got shape {acc.shape}")
    nsup = _tables(cm).nsup
    if acc.shape[1] == 1 and nsup > 1:
        if (getattr(cm.ir, "meta", None) or {}).get("plane") == "plan":
            # one component to a plan model (supports x, y of one motion): x only, and said so
            warnings.warn(f"{cm.name}: one ground-motion column to a plan model excites x only (give columns x, y)",
                          stacklevel=2)
            acc = np.ascontiguousarray(np.column_stack([acc[:, 0], np.zeros(acc.shape[0])]))
        else:
            acc = np.ascontiguousarray(np.repeat(acc, nsup, axis=1))
    if acc.shape[1] != nsup:
        raise IntegrationError(f"the record has {acc.shape[1]} columns but the model has {nsup} supports")
    n = acc.shape[0]
    if isinstance(dt_rec, bool) or not isinstance(dt_rec, (int, float, np.floating)) or not (
            math.isfinite(float(dt_rec)) and dt_rec > 0):
        raise IntegrationError(f"{cm.name}: the record's sampling interval must be a finite number > 0 s, "
                               f"got {dt_rec!r}")
    dt_rec = float(dt_rec)
    if n < 2 and opts.duration is None:
        raise IntegrationError(f"{cm.name}: a record needs at least 2 samples, got {n}")
    return acc, dt_rec, opts.duration if opts.duration is not None else (n - 1) * dt_rec


def check_outputs(cm, sample, outputs, energy) -> tuple[list[str], list[str] | None, bool]:
    """(sample, outputs, energy) of a run checked against the model's outputs: the sampled names,
    the tracked ones (None: all; deduplicated) and whether the energy states steer the step
    (None: when every output is tracked or an energy output is asked for)."""
    names = _tables(cm).out_index            # name -> index: a set lookup, not a scan of the list
    sample = list(sample or [])
    unknown = [s for s in sample if s not in names]
    if unknown:
        raise IntegrationError(f"{cm.name}: unknown output(s) to sample: {', '.join(unknown)}")
    if outputs is not None:
        if isinstance(outputs, str):
            outputs = [outputs]
        outputs = list(dict.fromkeys(outputs))
        unknown = [s for s in outputs if s not in names]
        if unknown:
            raise IntegrationError(f"{cm.name}: unknown output(s): {', '.join(unknown)}")
        if not outputs:
            raise IntegrationError(f"{cm.name}: outputs is empty (None tracks every output)")
    if energy is None:                       # (every name is the model's, checked above)
        en = _tables(cm).energy_names
        energy = outputs is None or not en.isdisjoint(outputs) or not en.isdisjoint(sample)
    return sample, outputs, bool(energy)


def _check_buffers(cm, opts, cap: int, sample: list[str]) -> None:
    """The sampled outputs and the event log within their memory limits."""
    need = cap * (len(sample) + 1) * 8
    if need > opts.max_output_bytes:
        raise IntegrationError(f"{cm.name}: the sampled outputs would need {need / GIB:.3g} GiB ({cap} samples x "
                               f"{len(sample)} outputs + time x 8 bytes) > the limit of "
                               f"{opts.max_output_bytes / GIB:.3g} GiB: raise out_dt ({opts.out_dt:g} s), sample "
                               f"fewer outputs, or raise max_output_bytes")
    if int(opts.event_cap) > EVENT_CAP_MAX:
        raise IntegrationError(f"{cm.name}: an event log of {opts.event_cap} entries would need "
                               f"{opts.event_cap * EVENT_BYTES / GIB:.3g} GiB: event_cap is at most {EVENT_CAP_MAX:.0e}")


def _check_params(cm, p, acc: np.ndarray, dt_rec: float, t0: float) -> np.ndarray:
    """The full parameter vector, finite and of the model's length; the record finite."""
    p = np.ascontiguousarray(p, dtype=float)
    if p.shape != (len(cm.ir.params),):
        raise IntegrationError(f"{cm.name}: the parameter vector must have {len(cm.ir.params)} entries, got "
                               f"shape {p.shape}")
    bad = [] if all_finite(p) else [cm.ir.params[i].name for i in np.flatnonzero(~np.isfinite(p))]
    if bad:
        raise IntegrationError(f"{cm.name}: non-finite parameter(s) (derived constants included): {', '.join(bad)}")
    if not all_finite(acc):
        i = int(np.flatnonzero(~np.all(np.isfinite(acc), axis=1))[0])
        raise IntegrationError(f"{cm.name}: non-finite ground acceleration in sample {i} (t = {t0 + i * dt_rec:.6g} s)")
    return p


def _c_options(cm, opts: Options, t0: float, duration: float, energy: bool) -> BGOptions:
    """The C options of a run: bg_default_options() (called once per model, :class:`_Tables`),
    then the run's settings."""
    o = BGOptions.from_buffer_copy(_tables(cm).default_options)
    o.method = METHODS[opts.method]
    o.t0 = t0
    o.t1 = t0 + duration
    o.h = opts.dt if opts.method == "rk4" else 0.0
    o.rtol, o.atol, o.hmax, o.hmin = opts.rtol, resolved_atol(opts), opts.hmax, opts.hmin
    o.n_scan = opts.n_scan if opts.n_scan is not None else (0 if opts.method == "rk4" else defaults.N_SCAN)
    o.max_cascade, o.max_steps = opts.max_cascade, int(opts.max_steps)
    o.out_dt, o.event_tol = opts.out_dt, opts.event_tol
    o.max_wall, o.h_floor = opts.max_wall, opts.h_floor
    # energy tracked: integrated, but out of the error norm (CVODES's default for quadratures), so
    # that asking for the energy never changes the response (red team: adding energy.input to a
    # study's outputs moved a pounding peak at 0.6 g by 11 %, a new step sequence through a chaotic
    # run); not tracked: not integrated either
    o.energy_err = 2 if energy else 0
    return o


#: buffers of at most this many sampled values (out_cap x outputs) are kept for the next run
POOL_MAX_SAMPLES = 1 << 16
#: the buffers of at most this many (outputs, sampling, event capacity) keys are kept per model
#: and thread, the least recently used dropped first (a study or a benchmark alternating the
#: requested outputs with the default run allocated new buffers at every call with one kept)
POOL_KEYS = 4


class _Tables:
    """What every run of a model reads of it, computed once per model (:func:`_tables`; issue 26:
    the dimensions, the output names and their index, the energy states and outputs, the units
    and the C default options were rebuilt from the IR at every call)."""

    def __init__(self, cm):
        ir = cm.ir
        d = self.dims = dict(cm.dims)
        self.nx, self.nd, self.ny, self.ng, self.nu = d["nx"], d["nd"], d["ny"], d["ng"], d["nu"]
        self.nsup = int(cm.model_struct.nsup)
        self.multi = bool(ir.multi)
        self.out_names = tuple(e.name for e in ir.outputs)
        self.out_index = {n: i for i, n in enumerate(self.out_names)}
        self.units = {e.name: e.unit for e in ir.outputs}
        # the outputs whose request makes a run track the energy (check_outputs)
        self.energy_names = frozenset(n for n in self.out_names if n.startswith("energy.") or n.endswith(".dissipated"))
        # the energy states and outputs: a slice when they are consecutive (they are last), else an index array
        self.x_energy = _index_or_slice([i for i, e in enumerate(ir.states) if e.kind == "energy"])
        self.y_energy = _index_or_slice([i for i, e in enumerate(ir.outputs) if e.kind == "energy"])
        o = BGOptions()
        cm.lib.bg_default_options(C.byref(o))
        self.default_options = bytes(o)
        self.init_state = getattr(cm.lib, f"{ir.prefix}_init_state")


def _index_or_slice(idx: list[int]):
    """``idx`` as a slice when its entries are consecutive (basic indexing: a third of the cost of
    an index array's assignment), else as an index array."""
    if idx and idx == list(range(idx[0], idx[-1] + 1)):
        return slice(idx[0], idx[-1] + 1)
    return np.array(idx, dtype=np.intp)


def _tables(cm) -> _Tables:
    """The :class:`_Tables` of ``cm``, made on its first run (kept in its ``__dict__``, as the
    buffer pool: a copy by ``with_source`` shares them, as it shares the library and the IR)."""
    t = cm.__dict__.get("_run_tables")
    if t is None:
        t = cm.__dict__.setdefault("_run_tables", _Tables(cm))
    return t


def _buffers(cm, sample: list[str], outputs: list[str] | None, cap: int, ecap: int) -> "_Buffers":
    """The buffers of a run of ``cm``: those of an earlier run of this model in this thread with the
    same sampled and tracked outputs, sampling capacity and event capacity when they are free (not
    held by a run in progress, e.g. one whose failure runs diagnose()), else new ones, kept for the
    next runs (the POOL_KEYS most recently used keys) unless their sampled part is large.
    Allocating the event log (2 MB at the default event_cap) and pointing ctypes at some 20 arrays
    was half the fixed cost of a call (issue 26); a Result holds copies, never these arrays."""
    pool = cm.__dict__.get("_buf_pool")
    if pool is None:
        pool = cm.__dict__.setdefault("_buf_pool", threading.local())
    bufs = getattr(pool, "bufs", None)
    if bufs is None:
        bufs = pool.bufs = {}                    # key -> _Buffers, the most recently used last
    key = (tuple(sample), None if outputs is None else tuple(outputs), cap, ecap)
    b = bufs.pop(key, None)
    if b is None or b.busy:
        if b is not None:
            bufs[key] = b                        # held by a run in progress: kept, a new one for this run
        b = _Buffers(cm, sample, outputs, cap, ecap)
        b.key = key
        if cap * max(len(sample), 1) > POOL_MAX_SAMPLES:
            b.busy = True
            return b
    bufs[key] = b
    while len(bufs) > POOL_KEYS:
        del bufs[next(iter(bufs))]
    b.busy = True
    return b


class _Buffers:
    """The caller's buffers of one bg_integrate call (NumPy arrays of the header's element types)
    and the bg_result pointing at them, with the pointers to the run's parameter vector ``p`` and
    initial state ``x0`` (copied in by :func:`_run`); :meth:`result` reads the run back (copies:
    the buffers serve the next run, :func:`_buffers`)."""

    key: tuple = ()
    busy: bool = False

    def __init__(self, cm, sample: list[str], outputs: list[str] | None, cap: int, ecap: int):
        tab = _tables(cm)
        names = tab.out_index
        ny, nx, nd, ng = tab.ny, tab.nx, tab.nd, tab.ng
        self.ecap = ecap
        self.sel = np.array([names[s] for s in sample] or [0], dtype=np.intc)
        self.out_t = np.zeros(max(cap, 1))
        self.out_y = np.zeros((max(cap, 1), max(len(sample), 1)))
        self.pmax, self.pmin, self.tmax, self.tmin = (np.zeros(ny) for _ in range(4))
        # the event log: uninitialised (bg_integrate writes every entry it counts in n_events up to
        # ev_cap, and only those are read): zeroing the 2 MB of the default event_cap was a third
        # of the fixed cost of a call (issue 26: 0.4 of 1.0 ms)
        self.ev_t = np.empty(max(ecap, 1))
        self.ev_g, self.ev_mb, self.ev_ma = (np.empty(max(ecap, 1), dtype=np.intc) for _ in range(3))
        self.ev_count = np.zeros(max(ng, 1) * MAX_MODES, dtype=abi.EV_COUNT_CTYPE)   # the header's long
        self.xf, self.df, self.fx, self.yf = np.zeros(nx), np.zeros(max(nd, 1)), np.zeros(nx), np.zeros(max(ny, 1))
        self.p, self.x0 = np.zeros(max(tab.dims["np"], 1)), np.zeros(max(nx, 1))
        self.p_ptr, self.x0_ptr = _dp(self.p), _dp(self.x0)
        r = self.r = BGResult()
        self.r_ref = C.byref(r)
        r.nsel = len(sample)
        r.sel = _ip(self.sel)
        r.out_cap = cap
        r.out_t, r.out_y = _dp(self.out_t), _dp(self.out_y)
        r.peak_max, r.peak_min, r.t_max, r.t_min = _dp(self.pmax), _dp(self.pmin), _dp(self.tmax), _dp(self.tmin)
        r.ev_cap = ecap
        r.ev_t = _dp(self.ev_t)
        r.ev_guard, r.ev_mode_before, r.ev_mode_after = _ip(self.ev_g), _ip(self.ev_mb), _ip(self.ev_ma)
        r.ev_count = abi.pointer_to(self.ev_count, LP, C.c_long)
        r.x_final, r.d_final, r.fail_x, r.y_final = _dp(self.xf), _dp(self.df), _dp(self.fx), _dp(self.yf)
        if outputs is not None:
            self.pk_sel = np.array([names[s] for s in outputs], dtype=np.intc)
            r.npeak, r.peak_sel = len(self.pk_sel), _ip(self.pk_sel)
        else:
            r.npeak, r.peak_sel = 0, None

    def events(self, cm) -> dict[str, int]:
        """The counts by event name (exact beyond the log's capacity)."""
        events: dict[str, int] = {}
        if self.r.n_events == 0:                 # every count is 0
            return events
        evnames = cm.event_names
        cnts = self.ev_count[: _tables(cm).ng * MAX_MODES]
        for i in cnts.nonzero()[0].tolist():       # in (guard, mode) order, as the loop over both was
            k, mb = divmod(i, MAX_MODES)
            nm = evnames.get((k, mb), f"guard{k}.mode{mb}")
            events[nm] = events.get(nm, 0) + int(cnts[i])
        return events

    def result(self, cm, opts: Options, sample: list[str], outputs, energy: bool, wall: float) -> Result:
        r = self.r
        tab = _tables(cm)
        ny, nd = tab.ny, tab.nd
        nlog = min(int(r.n_events), self.ecap)
        # copies of the logged part: a Result does not keep the whole event_cap buffers alive
        log = _EventLog(self.ev_t[:nlog].copy(), self.ev_g[:nlog].copy(), self.ev_mb[:nlog].copy(),
                        self.ev_ma[:nlog].copy(), cm.event_names)
        nout = int(r.n_out)
        xf, yf = self.xf.copy(), self.yf[:ny].copy()
        if not energy:
            # the energy states did not steer the step (the trailing ones were not even integrated):
            # their final values and the energy outputs at the end are not results of this run
            xf[tab.x_energy] = np.nan
            yf[tab.y_energy] = np.nan
        stats = {"steps": int(r.steps), "rejected": int(r.rejected), "rhs_calls": int(r.rhs_calls),
                 "events": int(r.n_events), "wall_s": wall, "step_budget": int(r.max_steps)}
        return Result(cm.name, opts.method, list(tab.out_names), self.pmax.copy(), self.pmin.copy(),
                      self.tmax.copy(), self.tmin.copy(), self.events(cm), log, stats, self.out_t[:nout].copy(),
                      self.out_y[:nout, : len(sample)].copy(), sample, yf, xf, self.df[:nd].copy(),
                      dict(cm.ir.meta), requested=outputs, energy_tracked=bool(energy), units=dict(tab.units))


def _raise_failure(cm, rc: int, buf: _Buffers, p, opts: Options, t0: float, x0, d0a, duration: float):
    """The IntegrationError of a run that stopped early: where, in which function, the C message
    with the output named, the state, and a hint (diagnose(), the cascade's events, the budget)."""
    r, fx, names = buf.r, buf.fx, cm.output_names
    nx, nd = cm.dims["nx"], cm.dims["nd"]
    msg = r.message.decode(errors="replace")
    state = {cm.state_names[i]: float(fx[i]) for i in range(nx)}
    worst = ", ".join(f"{k}={v:.6g}" for k, v in list(state.items())[: min(nx, 12)])
    hint = ""
    m_out = re.match(r"non-finite output (-?\d+)", msg) if r.fail_fn.decode() == "outputs" else None
    if m_out and 0 <= int(m_out.group(1)) < len(names):   # the output by name (the C side knows its index)
        msg = msg.replace(m_out.group(0), f"non-finite output '{names[int(m_out.group(1))]}'", 1)
    # a diverging state overflows an energy output before the state itself: the growth hint
    # applies then too (an output that is NaN at a sane state, sqrt of a negative, gets none)
    big = not bool(np.all(np.isfinite(fx))) or float(np.max(np.abs(fx), initial=0.0)) > 1e100
    if (m_out is None or big) and rc in (BG_ERR_NONFINITE, BG_ERR_STEPSIZE, BG_ERR_MAXSTEPS, BG_ERR_WALLTIME):
        dg = diagnose(cm, p, opts, float(r.fail_t), fx, buf.df[:nd],
                      x0, d0a if d0a is not None else cm.init_modes(t0, x0, p, np.zeros(max(cm.dims["nu"], 1))),
                      duration=duration)
        hint = f"; {dg['hint']}" + (f"; stiffest: {dg['stiffest']}" if dg["stiffest"] else "")
    elif rc == BG_ERR_CASCADE:
        hint = _cascade_hint(cm, msg, float(r.fail_t), buf.ev_t[: min(int(r.n_events), buf.ecap)], buf.ev_g,
                             buf.ev_mb)
    if rc in (BG_ERR_MAXSTEPS, BG_ERR_WALLTIME) and opts.method == "rk4":
        hint += f"; rk4 at dt = {opts.dt:.3g} s takes {math.ceil(duration / opts.dt)} grid steps for {duration:.6g} s"
    if rc == BG_ERR_MAXSTEPS and opts.max_steps == 0:
        hint += " (the budget is the default: set max_steps to allow more)"
    raise IntegrationError(f"{cm.name}: integration stopped at t = {r.fail_t:.9g} s in "
                           f"{r.fail_fn.decode()}: {msg} [{STATUS.get(rc, rc)}]{hint}; state: {worst}"
                           + (" ..." if nx > 12 else ""), t=r.fail_t, state=state,
                           function=r.fail_fn.decode())
