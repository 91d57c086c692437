"""Any SciPy ODE solver on a generated model, with the event rules of the C integrator.

``CompiledModel.simulate(record, method="scipy:LSODA")`` (any :func:`scipy.integrate.solve_ivp`
method: ``RK45``, ``RK23``, ``DOP853``, ``Radau``, ``BDF``, ``LSODA``) comes here. The solver
(a :class:`scipy.integrate.OdeSolver`, stepped one step at a time, as ``solve_ivp`` does inside)
integrates the generated right-hand side with the modes frozen; this module does what
``solve_ivp``'s ``events=`` cannot: the guards of the *current* modes, their arming, the
zero-start and grazing rules, cascades at one instant and the jump functions, exactly as
``runtime/bg_integrator.c`` (and docs/linking.md, "Event rules") states them:

- guards are sampled at ``n_scan`` interior points of each step's dense output and at its end;
  a guard that stays positive at three consecutive samples but whose parabola through them dips
  below 0 is looked for at the vertex (a brief excursion inside one scan interval);
- a guard fires when it falls to <= 0 after being > 0 since the last restart ("armed"); the
  crossing is located to ``event_tol`` (s) by Illinois on the dense output, the earliest of all
  candidates in the scan interval (lowest index on ties);
- at an event the jump of that guard is applied, then every other armed guard that is <= 0 at
  the event state (the cascade, at most ``max_cascade`` events at one instant); guards of the
  element that jumped are re-armed by their sign in the new mode; at the restart every
  positive guard is armed;
- a guard that is <= 0 at a restart is disarmed; negative at the first scan point of the next
  step it fires at the restart time itself, unless it rises into the new mode first (rate > 0 at
  the restart, positive at one of the probes th1 2^-i, i = 1..40: a grazing, then armed and
  located); a disarmed guard negative at a restart by more than the restart's uncertainty
  (rising, below -(rate x max(1 ns, 10 event_tol)) and below -64 rounding units of its terms)
  fires at once;
- the solver is restarted from the state after the jumps (a new OdeSolver object).

Step limit: every solve_ivp method checks its own events only at step ends; this driver scans
inside each step, but on the dense output of the solver, whose steps may be long where the
response is smooth. The driver therefore sets ``max_step`` to the record's interval (the native
DOPRI5 steps end at the record's samples too) unless ``hmax`` is smaller, and says so in
``Result.stats["max_step"]`` and ``Result.stats["note"]``. ``solve_ivp(DOP853)`` without a
step limit and without interior scans missed a 2 ms friction-band excursion of the reference
bridge (its history 46 % off).

Peaks: every tracked output is evaluated on the dense output at ``PEAK_POINTS`` interior points of
each step and at its end; where a sample is a local extremum of the last three, the extremum
between its neighbours is located on the dense output by Brent's bounded method (to a few ulps
of t). Times are those of the samples or located extrema. The peaks agree with the native
DOPRI5 ones to the tolerance of both solvers (tests/test_scipy_driver.py).

scipy is imported only when such a run is asked for.
"""
from __future__ import annotations

import ctypes as C
import math
import time

import numpy as np

from ..common import defaults
from ..common.errors import IntegrationError
from ..common.lazy import lazy
from . import abi
from .ground import GroundInput
from . import (SCIPY_PREFIX, SCIPY_SOLVERS, Result, _check_modes, _check_params, _check_record, _check_t0,
               check_options, check_outputs, initial_energy, resolved_atol, solver_name)

si = lazy("scipy.integrate")
scipy_optimize = lazy("scipy.optimize")

DP = C.POINTER(C.c_double)
SOLVERS = SCIPY_SOLVERS
PREFIX = SCIPY_PREFIX
PEAK_POINTS = 4               # interior output samples per step for the peaks (besides the end)
# the C integrator's own constants (runtime/bg_integrator.c, read from there: one home)
GRAZE_PROBES = abi.c_constant("BG_GRAZE_PROBES")        # probes th1 2^-i of a zero-start guard
NEWTON_FD = abi.c_constant("BG_NEWTON_FD")              # theta of the zero-start guard's rate
SIGN_DT = abi.c_constant("BG_SIGN_DT")                  # s: a restart guard within this of its surface
SIGN_ULPS = abi.c_constant("BG_SIGN_ULPS")              # ... or within this many rounding units of its terms
SIGN_FD = abi.c_constant("BG_SIGN_FD")                  # forward-difference step of the guard rate (last steps)
ILLINOIS_MAXIT = abi.c_constant("BG_ILLINOIS_MAXIT")    # Illinois iterations
ILLINOIS_TOL_MIN = abi.c_constant("BG_ILLINOIS_TOL_MIN")  # smallest theta tolerance
EPS = np.finfo(float).eps


class _Fns:
    """The model's functions through ctypes with preallocated buffers (a call costs ~2 us)."""

    def __init__(self, cm, p, d):
        P = cm.ir.prefix
        dims = cm.dims
        self.nx, self.ng, self.ny, self.nd, self.nu = dims["nx"], dims["ng"], dims["ny"], dims["nd"], dims["nu"]
        self._rhs = getattr(cm.lib, f"{P}_rhs")
        self._g = getattr(cm.lib, f"{P}_guards")
        self._y = getattr(cm.lib, f"{P}_outputs")
        self._jump = getattr(cm.lib, f"{P}_jump")
        self.p = np.ascontiguousarray(p, dtype=float)
        self.d = np.zeros(max(self.nd, 1))
        self.d[: self.nd] = d
        self.x = np.zeros(self.nx)
        self.u = np.zeros(max(self.nu, 1))
        self.xd = np.zeros(self.nx)
        self.gb = np.zeros(max(self.ng, 1))
        self.yb = np.zeros(max(self.ny, 1))
        self._px, self._pd, self._pp, self._pu = (a.ctypes.data_as(DP) for a in (self.x, self.d, self.p, self.u))
        self._pxd, self._pg, self._py = (a.ctypes.data_as(DP) for a in (self.xd, self.gb, self.yb))
        self.rhs_calls = 0

    def rhs(self, t, x, u):
        self.x[:] = x
        self.u[: len(u)] = u
        self.rhs_calls += 1
        rc = self._rhs(float(t), self._px, self._pd, self._pp, self._pu, self._pxd)
        if rc < 0:
            raise IntegrationError(f"rhs returned {rc} at t = {t:.9g} s", t=float(t))
        if rc > 0:
            return np.full(self.nx, np.nan)
        return self.xd.copy()

    def guards(self, t, x, u):
        self.x[:] = x
        self.u[: len(u)] = u
        if self._g(float(t), self._px, self._pd, self._pp, self._pu, self._pg) != 0:
            raise IntegrationError(f"guards failed at t = {t:.9g} s", t=float(t))
        return self.gb[: self.ng].copy()

    def outputs(self, t, x, u):
        self.x[:] = x
        self.u[: len(u)] = u
        rc = self._y(float(t), self._px, self._pd, self._pp, self._pu, self._py)
        return rc, self.yb[: self.ny].copy()

    def jump(self, k, t, x, u):
        xx = np.ascontiguousarray(x, dtype=float).copy()
        self.u[: len(u)] = u
        rc = self._jump(int(k), float(t), xx.ctypes.data_as(DP), self._pd, self._pp, self._pu)
        return rc, xx


class _Peaks:
    """Running max/min of the tracked outputs with the parabola-vertex refinement (re-evaluated
    on the dense output); the three-sample history is cleared at events."""

    def __init__(self, idx, ny, t0):
        self.idx = np.asarray(idx, dtype=int)
        self.pmax = np.full(ny, np.nan)
        self.pmin = np.full(ny, np.nan)
        self.tmax = np.full(ny, np.nan)
        self.tmin = np.full(ny, np.nan)
        self.pmax[self.idx] = -np.inf
        self.pmin[self.idx] = np.inf
        self.tmax[self.idx] = self.tmin[self.idx] = t0
        self.ht: list[float] = []
        self.hy: list[np.ndarray] = []

    def reset(self):
        self.ht, self.hy = [], []

    def _take(self, ts, Y):
        """Samples ts (k,) with outputs Y (k, n tracked)."""
        i = self.idx
        jm, jn = np.argmax(Y, axis=0), np.argmin(Y, axis=0)
        cols = np.arange(len(i))
        vm, vn = Y[jm, cols], Y[jn, cols]
        up = vm > self.pmax[i]
        self.pmax[i[up]] = vm[up]
        self.tmax[i[up]] = ts[jm[up]]
        dn = vn < self.pmin[i]
        self.pmin[i[dn]] = vn[dn]
        self.tmin[i[dn]] = ts[jn[dn]]

    def _refine(self, at, k, a, m, b, is_max):
        """The extremum of output k in (a, b) around the sample at m, located by Brent's bounded
        method on the dense output (``at``) to a few ulps of t; taken when it beats the peak."""
        sign = -1.0 if is_max else 1.0
        vals = {}

        def f(tv):
            yv = at(tv)
            if yv is None:
                return np.inf
            vals[tv] = yv[k]
            return sign * yv[k]
        tol = max(8 * EPS * max(abs(a), abs(b)), 1e-15)
        try:
            r = scipy_optimize.minimize_scalar(f, bounds=(a, b), method="bounded", options={"xatol": tol, "maxiter": 200})
        except ValueError:
            return
        if r.x in vals:
            val, tv = vals[r.x], float(r.x)
        else:
            return
        if is_max and val > self.pmax[k]:
            self.pmax[k], self.tmax[k] = val, tv
        if not is_max and val < self.pmin[k]:
            self.pmin[k], self.tmin[k] = val, tv

    def add(self, ts, ys, at=None):
        """Samples in time order (ts, ys: full output vectors); ``at(t)`` -> the outputs at t on the
        dense output, or None (no refinement)."""
        Y = np.array(ys)[:, self.idx]
        ts = np.asarray(ts, dtype=float)
        self._take(ts, Y)
        if at is not None:
            tt = np.concatenate([np.asarray(self.ht), ts])
            YY = np.vstack([np.array(self.hy).reshape(len(self.hy), len(self.idx)), Y]) if self.hy else Y
            if len(tt) >= 3:
                y0, y1, v = YY[:-2], YY[1:-1], YY[2:]
                ext = ((y1 > y0) & (y1 >= v)) | ((y1 < y0) & (y1 <= v))
                if ext.any():
                    h0 = (tt[1:-1] - tt[:-2])[:, None]
                    h1 = (tt[2:] - tt[1:-1])[:, None]
                    with np.errstate(divide="ignore", invalid="ignore"):
                        d1, d2 = (y1 - y0) / h0, (v - y1) / h1
                        aa = (d2 - d1) / (h0 + h1)
                        bb = (d1 * h1 + d2 * h0) / (h0 + h1)
                        off = -bb / (2.0 * aa)
                    ok = ext & (h0 > 0) & (h1 > 0) & (aa != 0.0) & np.isfinite(off) & (off > -h0) & (off < h1)
                    rows, cols = np.nonzero(ok)
                    for r_, c in zip(rows.tolist(), cols.tolist()):
                        self._refine(at, int(self.idx[c]), tt[r_], tt[r_ + 1], tt[r_ + 2],
                                     bool(y1[r_, c] > y0[r_, c]))
            self.ht = tt[-2:].tolist()
            self.hy = list(YY[-2:])
        else:
            self.ht = (self.ht + ts.tolist())[-2:]
            self.hy = (self.hy + list(Y))[-2:]


def integrate(cm, acc, dt_rec: float, p, opts, sample=None, x0=None, d0=None, t0: float = 0.0,
              outputs=None, energy=None):
    """Like :func:`generator.runtime.integrate`, with a SciPy solver (``opts.method`` =
    ``"scipy:<solver>"``). Returns the same :class:`generator.runtime.Result`."""
    try:
        getattr(si, "OdeSolver")
    except ImportError as e:      # pragma: no cover - scipy is a dependency of the test extra
        raise IntegrationError(f"method '{opts.method}' needs scipy (pip install scipy): {e}") from None
    run = _Run(cm, acc, dt_rec, p, opts, sample, x0, d0, t0, outputs, energy)
    run.start()
    while run.t < run.t1 - run.t_end_rel:
        run.step()
    return run.result()


class _Step:
    """One solver step from ``t`` to ``t_new`` (length ``h``) with its dense output: the state,
    the guards and the outputs inside it."""

    def __init__(self, run, t, t_new, x_new, dense, prev_dense):
        self.run, self.t, self.t_new, self.x_new, self.dense, self.prev = run, t, t_new, x_new, dense, prev_dense
        self.h = t_new - t

    def x_at(self, tt):
        return self.dense(min(max(tt, self.t), self.t_new))

    def y_on(self, tv):
        """The outputs at tv on this step's dense output or the previous step's (None: neither)."""
        dense, prev = self.dense, self.prev
        if dense.t_min <= tv <= dense.t_max:
            return self.run.outputs_at(tv, dense(tv))
        if prev is not None and prev.t_min <= tv <= prev.t_max:
            return self.run.outputs_at(tv, prev(tv))
        return None

    def gk(self, th, k):
        tt = self.t + th * self.h
        return self.run.g_at(tt, self.x_at(tt))[k]

    def illinois(self, k, a, fa, b, fb):
        """Root of guard k in (a, b] (theta) with fa > 0 >= fb: returns the right end."""
        side = 0
        h = self.h
        tol = max(self.run.event_tol / (h if h > 0 else 1.0), ILLINOIS_TOL_MIN)
        for _ in range(ILLINOIS_MAXIT):
            if b - a <= tol:
                break
            c = (a * fb - b * fa) / (fb - fa) if fb != fa else 0.5 * (a + b)
            if not (a < c < b):
                c = 0.5 * (a + b)
            fc = self.gk(c, k)
            if fc > 0.0:
                a, fa = c, fc
                if side == -1:
                    fb *= 0.5
                side = -1
            else:
                b, fb = c, fc
                if side == 1:
                    fa *= 0.5
                side = 1
        return b


class _Run:
    """One analysis with a SciPy solver and the C integrator's event rules (module docstring)."""

    def __init__(self, cm, acc, dt_rec, p, opts, sample, x0, d0, t0, outputs, energy):
        self.name = solver_name(opts.method)
        self.cm, self.opts = cm, opts
        dims = cm.dims
        self.nx, self.ng, self.ny, self.nd, nu = dims["nx"], dims["ng"], dims["ny"], dims["nd"], dims["nu"]
        # the native path's checks and reading of the columns (a plan model's one column: x only, said so)
        acc, dt_rec, duration = _check_record(cm, acc, dt_rec, opts)
        check_options(opts, duration)
        _check_t0(cm, t0, dt_rec, duration)
        self.names = names = cm.output_names
        self.sample, self.outputs, self.energy = check_outputs(cm, sample, outputs, energy)
        # the native path's checks of the parameter vector and the record's samples (review: the
        # driver's own check of a non-finite sample went with its record reader)
        p = _check_params(cm, p, acc, dt_rec, float(t0))
        self.t0 = t0 = float(t0)
        self.t1 = t0 + duration
        self.dt_rec = dt_rec
        self.rtol, self.atol = float(opts.rtol), resolved_atol(opts)
        self.max_step = dt_rec if not (opts.hmax > 0) else min(dt_rec, float(opts.hmax))
        self.n_scan = opts.n_scan if opts.n_scan is not None else defaults.N_SCAN
        self.npts = self.n_scan + 1
        self.event_tol = float(opts.event_tol)
        self.budget = int(opts.max_steps) if opts.max_steps > 0 else int(
            min(math.ceil(duration / (opts.h_floor or defaults.HEADER["BG_H_FLOOR"])) + 100000, 1e9))
        self.inp = GroundInput(acc, dt_rec, t0, bool(cm.ir.multi), nu)
        x = cm.init_state(p) if x0 is None else np.array(x0, dtype=float)
        if x.shape != (self.nx,) or not np.all(np.isfinite(x)):
            raise IntegrationError(f"{cm.name}: the initial state must be {self.nx} finite values")
        d = _check_modes(cm, d0) if d0 is not None else cm.init_modes(t0, x, p, self.inp(t0))
        self.energy0 = initial_energy(cm, t0, x, d, p, self.inp(t0)) if self.energy else None
        self.F = _Fns(cm, p, d)
        self.gm = [int(cm.model_struct.guard_mode[k]) for k in range(self.ng)]
        self.peaks = _Peaks([names.index(s) for s in self.outputs] if self.outputs is not None
                            else list(range(self.ny)), self.ny, t0)
        self.sel = [names.index(s) for s in self.sample]
        self.out_dt = float(opts.out_dt) if self.sample else 0.0
        self.out_t: list[float] = []
        self.out_y: list[np.ndarray] = []
        self.next_out = 0
        self.ev_log: list[tuple] = []
        self.events: dict[str, int] = {}
        self.stats = {"steps": 0, "rejected": 0, "events": 0}
        self.t, self.x = t0, x
        self.cascade, self.h_last, self.n_restarts = 0, self.max_step, 0
        self.t_end_rel = 1e-15 * (abs(self.t1) + 1.0)

    # --- the model on the run's input --------------------------------------------------
    def fail(self, msg, t, xs, fn="rhs"):
        cm = self.cm
        state = {cm.state_names[i]: float(xs[i]) for i in range(self.nx)}
        raise IntegrationError(f"{cm.name}: integration stopped at t = {t:.9g} s in {fn}: {msg} [{self.opts.method}]",
                               t=float(t), state=state, function=fn)

    def outputs_at(self, t, xs):
        rc, y = self.F.outputs(t, xs, self.inp(t))
        if rc != 0:
            if rc < 0:
                self.fail("outputs function failed", t, xs, "outputs")
            bad = int(np.flatnonzero(~np.isfinite(y))[0])
            self.fail(f"non-finite output '{self.names[bad]}' at t = {t:.17g} s", t, xs, "outputs")
        return y

    def g_at(self, t, xs):
        return self.F.guards(t, xs, self.inp(t))

    def sample_upto(self, t_end, dense, xs_now=None):
        if self.out_dt <= 0:
            return
        snap = 1e-9 * self.out_dt
        while True:
            ts = self.t0 + self.next_out * self.out_dt
            if ts > t_end + snap or ts > self.t1 + snap:
                break
            xs = xs_now if dense is None else dense(min(max(ts, dense.t_min), dense.t_max))
            y = self.outputs_at(ts, xs)
            self.out_t.append(ts)
            self.out_y.append(y[self.sel])
            self.next_out += 1

    def new_solver(self, t_start, x_start):
        F, inp = self.F, self.inp

        def fun(tt, xx):
            return F.rhs(tt, xx, inp(tt))
        return getattr(si, self.name)(fun, t_start, x_start, self.t1, vectorized=False, rtol=self.rtol,
                                      atol=self.atol, max_step=self.max_step)

    # --- the run -----------------------------------------------------------------------
    def start(self):
        """The start: outputs finite, rhs finite, guards armed by their sign."""
        t, x = self.t, self.x
        y_start = self.outputs_at(t, x)
        f0 = self.F.rhs(t, x, self.inp(t))
        if not np.all(np.isfinite(f0)):
            self.fail("right-hand side failed at the initial state", t, x)
        self.g0 = self.g_at(t, x)
        self.armed = self.g0 > 0.0
        self.peaks.add([t], [y_start])
        self.sample_upto(t, None, x)
        self.solver = self.new_solver(t, x)
        self.prev_dense = None
        self.g_hist = None          # (t, g) of the previous step's last interior sample (the dip rule)
        self.wall0 = time.perf_counter()

    def step(self):
        """One solver step: scanned for events, then accepted or cut at the earliest event."""
        t, x, st = self.t, self.x, self.stats
        if st["steps"] + st["rejected"] >= self.budget:
            self.fail(f"step budget of {self.budget} steps exhausted at t = {t:.9g} s", t, x, "bg_integrate")
        if self.opts.max_wall > 0 and time.perf_counter() - self.wall0 > self.opts.max_wall:
            self.fail(f"wall-clock limit of {self.opts.max_wall:g} s exceeded at t = {t:.9g} s", t, x, "bg_integrate")
        solver = self.solver
        msg = solver.step()
        if solver.status == "failed":
            self.fail(f"{self.name} failed: {msg}", t, x)
        t_new = float(solver.t)
        h = t_new - t
        if not (h > 0):
            self.fail(f"{self.name} made no progress (step {h:.3g} s)", t, x)
        x_new = np.array(solver.y, dtype=float)
        if not math.isfinite(float(np.sum(x_new))):
            self.fail("non-finite state after a step", t, x)
        sp_ = _Step(self, t, t_new, x_new, solver.dense_output(), self.prev_dense)
        found_k, found_th, loc_armed, g1, g_last_int = self.find_event(sp_)
        if found_k < 0:
            self.accept(sp_, loc_armed, g1, g_last_int)
        else:
            self.event(sp_, found_k, found_th, loc_armed)

    def find_event(self, sp_):
        """The scan of a step (bg_integrator.c find_event): (guard, theta, the arming after the
        scan, the guards at the step end, the last interior sample), guard -1 when none fires."""
        g0 = self.g0
        loc_armed = self.armed.copy()
        zs = {}
        found_k, found_th = -1, 2.0
        gprev, th_prev = g0, 0.0
        if self.g_hist is not None and self.g_hist[0] < sp_.t:
            th_pp, gpp = (self.g_hist[0] - sp_.t) / sp_.h, self.g_hist[1]
        else:
            th_pp, gpp = None, None
        g_last_int = g1 = None
        npts = self.npts
        for j in range(1, npts + 1):
            thj = j / npts
            tj = sp_.t + thj * sp_.h
            gcur = self.g_at(sp_.t_new, sp_.x_new) if j == npts else self.g_at(tj, sp_.x_at(tj))
            if j == npts:
                g1 = gcur
            if j == 1:
                found_k = self._zero_start(sp_, thj, gcur, loc_armed, zs)
                if found_k >= 0:
                    found_th = 0.0
                    break
            best, bestk = self._crossing(sp_, j, thj, th_prev, gprev, gcur, loc_armed, zs)
            if gpp is not None:
                best, bestk = self._dip(sp_, thj, th_prev, th_pp, gprev, gpp, gcur, loc_armed, best, bestk)
            if bestk >= 0:
                found_k, found_th = bestk, best
                break
            loc_armed |= gcur > 0.0
            if j < npts:
                g_last_int = (tj, gcur)
            th_pp, gpp = th_prev, gprev
            th_prev, gprev = thj, gcur
        return found_k, found_th, loc_armed, g1, g_last_int

    def _zero_start(self, sp_, thj, gcur, loc_armed, zs) -> int:
        """A disarmed guard <= 0 at the restart and < 0 at the first scan point: it fires at the
        restart (its index returned) unless it rises into the new mode first (a grazing: armed,
        its bracket kept in ``zs``); -1 when none fires."""
        g0 = self.g0
        for k in np.flatnonzero(~loc_armed & (g0 <= 0.0) & (gcur < 0.0)).tolist():
            rate = sp_.gk(NEWTON_FD * thj, k) - g0[k]
            grazed = None
            if rate > 0.0:
                hi, ghi = thj, gcur[k]
                for i in range(1, GRAZE_PROBES + 1):
                    th = thj * 2.0 ** -i
                    gv = sp_.gk(th, k)
                    if gv > 0.0:
                        grazed = (th, gv, hi, ghi)
                        break
                    hi, ghi = th, gv
            if grazed is not None:
                zs[k] = grazed
                loc_armed[k] = True
                continue
            return k
        return -1

    def _crossing(self, sp_, j, thj, th_prev, gprev, gcur, loc_armed, zs):
        """The earliest armed guard falling to <= 0 in (th_prev, thj]: (theta, guard) or (2, -1)."""
        best, bestk = 2.0, -1
        for k in np.flatnonzero(loc_armed & (gcur <= 0.0)).tolist():
            if j == 1 and k in zs:
                a, fa, b, fb = zs[k]
                root = sp_.illinois(k, a, fa, b, fb)
            elif gcur[k] == 0.0 and thj == 1.0:
                root = 1.0
            else:
                fa = gprev[k] if gprev[k] > 0.0 else 1e-300
                root = sp_.illinois(k, th_prev, fa, thj, gcur[k])
            if root < best:
                best, bestk = root, k
        return best, bestk

    def _dip(self, sp_, thj, th_prev, th_pp, gprev, gpp, gcur, loc_armed, best, bestk):
        """A guard positive at three samples whose parabola dips below 0 between them, looked for
        at the vertex; the earliest of it and (best, bestk)."""
        g0 = self.g0
        for k in np.flatnonzero(loc_armed & (gcur > 0.0) & (gprev < gpp) & (gprev <= gcur)).tolist():
            gp_, gc_, gq_ = gprev[k], gcur[k], gpp[k]
            h0, h1 = th_prev - th_pp, thj - th_prev
            if not (gp_ <= gc_ and gp_ > 0.0 and h0 > 0 and h1 > 0):
                continue
            d1, d2 = (gp_ - gq_) / h0, (gc_ - gp_) / h1
            aa = (d2 - d1) / (h0 + h1)
            bb = (d1 * h1 + d2 * h0) / (h0 + h1)
            if not (aa > 0.0) or gp_ - bb * bb / (4.0 * aa) > 0.0:
                continue
            tv = th_prev - bb / (2.0 * aa)
            if not (tv > max(th_pp, 0.0) and tv < thj):
                continue
            gv = sp_.gk(tv, k)
            if gv > 0.0:
                continue
            ta, ga = (th_pp, gq_) if tv < th_prev else (th_prev, gp_)
            ta = max(ta, 0.0)
            if ta == 0.0:
                ga = g0[k] if g0[k] > 0 else 1e-300
            root = sp_.illinois(k, ta, ga, tv, gv)
            if root < best or (root == best and k < bestk):
                best, bestk = root, k
        return best, bestk

    def accept(self, sp_, loc_armed, g1, g_last_int):
        """An ordinary step: samples, peaks, arming."""
        t, h, t_new, dense = sp_.t, sp_.h, sp_.t_new, sp_.dense
        self.sample_upto(t_new, dense)
        tts = [t + h * i / (PEAK_POINTS + 1) for i in range(1, PEAK_POINTS + 1)]
        X = dense(np.array(tts))
        ys = [self.outputs_at(tt, X[:, i]) for i, tt in enumerate(tts)] + [self.outputs_at(t_new, sp_.x_new)]
        self.peaks.add(tts + [t_new], ys, sp_.y_on)
        self.g_hist = g_last_int if g_last_int is not None else (t, self.g0)
        self.t, self.x, self.g0 = t_new, sp_.x_new, g1
        self.armed = loc_armed | (self.g0 > 0.0)
        self.prev_dense = dense
        self.stats["steps"] += 1
        self.h_last = h
        self.cascade = 0

    def event(self, sp_, kk, found_th, loc_armed):
        """An event at theta ``found_th`` of the step: the step cut there, the jumps (and the
        cascade and breakaways at that instant), a restarted solver."""
        t, h = sp_.t, sp_.h
        if found_th > 0.0:
            te = t + found_th * h
            xe = sp_.x_at(te)
            if not np.all(np.isfinite(xe)):
                self.fail("non-finite state at an event", t, self.x)
            self.sample_upto(te, sp_.dense)
            th_stop = found_th * (1.0 - 1e-12)
            tts = [t + h * i / (PEAK_POINTS + 1) for i in range(1, PEAK_POINTS + 1) if i / (PEAK_POINTS + 1) <= th_stop]
            ys = [self.outputs_at(tt, sp_.x_at(tt)) for tt in tts] + [self.outputs_at(te, xe)]  # old modes
            self.peaks.add(tts + [te], ys, sp_.y_on)
            if te != t:
                self.cascade = 0
            self.t, self.x = te, xe
            self.stats["steps"] += 1
            self.h_last = h
            self.armed = loc_armed       # (an event at the restart time itself keeps the arming it had)
        t, x = self.t, self.x
        x, self.g0, self.cascade = self.process_events(kk, t, x, self.cascade)
        self.peaks.reset()
        self.g_hist = None
        self.prev_dense = None
        while True:
            f0 = self.F.rhs(t, x, self.inp(t))
            if not math.isfinite(float(np.sum(f0))):
                self.fail("right-hand side failed after a jump", t, x)
            kb = self.breakaway(t, x, self.g0, f0)
            if kb < 0:
                break
            x, self.g0, self.cascade = self.process_events(kb, t, x, self.cascade)
        self.x = x
        if not np.any(~self.armed & (self.g0 < 0.0)):
            self.peaks.add([t], [self.outputs_at(t, x)])   # the settled restart state in its new modes
        self.solver = self.new_solver(t, x)
        self.n_restarts += 1

    def process_events(self, k0, t, x, cascade):
        """The jump of k0 at (t, x), then every due guard at the same instant (process_events)."""
        F, gm, armed, opts, cm = self.F, self.gm, self.armed, self.opts, self.cm
        u = self.inp(t)
        ge = self.g_at(t, x)
        due = armed & (ge <= 0.0)
        due[k0] = True
        while True:
            ks = np.flatnonzero(due)
            if ks.size == 0:
                break
            kk = int(ks[0])
            cascade += 1
            if cascade > opts.max_cascade:
                mb_ = int(F.d[gm[kk]]) if gm[kk] >= 0 else -1
                raise IntegrationError(f"{cm.name}: event cascade: more than {opts.max_cascade} events at t = "
                                       f"{t:.17g} s (last guard {kk} in mode {mb_}) [{opts.method}]", t=float(t))
            mi = gm[kk]
            mb = int(F.d[mi]) if mi >= 0 else -1
            rc, x = F.jump(kk, t, x, u)
            if rc < 0:
                self.fail(f"jump of guard {kk} failed (code {rc}) at t = {t:.17g} s", t, x, "jump")
            ma = int(F.d[mi]) if mi >= 0 else -1
            nm = cm.event_names.get((kk, mb), f"guard{kk}.mode{mb}")
            self.ev_log.append((float(t), kk, nm, mb, ma))
            if 0 <= mb:
                self.events[nm] = self.events.get(nm, 0) + 1
            self.stats["events"] += 1
            ge = self.g_at(t, x)
            for k in range(self.ng):
                if gm[k] == mi:
                    armed[k] = ge[k] > 0.0
                    due[k] = False
                else:
                    due[k] = armed[k] and ge[k] <= 0.0
        armed[ge > 0.0] = True
        return x, ge, cascade

    def breakaway(self, t, x, g0, f0):
        """The first disarmed guard that is negative at the restart beyond its uncertainty, or -1."""
        armed, F = self.armed, self.F
        cand = [k for k in range(self.ng) if not armed[k] and g0[k] < 0.0]
        if not cand:
            return -1
        dt_s = max(self.event_tol * 10.0, SIGN_DT)
        de = SIGN_FD * (self.h_last if 0.0 < self.h_last < 1.0 else 1.0)
        rate = (self.g_at(t + de, x + de * f0) - g0) / de
        terms = None
        for k in cand:
            rk = rate[k]
            if not (rk > 0.0) or not (-g0[k] > rk * dt_s):
                continue
            if terms is None:
                terms = np.abs(g0).copy()
                u = self.inp(t)
                for i in range(self.nx):
                    xi = x.copy()
                    xi[i] = 0.0
                    terms += np.abs(g0 - F.guards(t, xi, u))
                terms += np.abs(g0 - F.guards(t, x, self.inp.zero))
            if -g0[k] > SIGN_ULPS * EPS * terms[k]:
                return k
        return -1

    def result(self):
        """The Result of the run (the native path's layout; no rejected steps from scipy)."""
        cm, opts, name = self.cm, self.opts, self.name
        y_final = self.outputs_at(self.t, self.x)
        wall = time.perf_counter() - self.wall0
        pk = self.peaks
        x_final = self.x.copy()
        if not self.energy:
            kinds = [e.kind for e in cm.ir.states]
            x_final[[i for i, k in enumerate(kinds) if k == "energy"]] = np.nan
            y_final[[i for i, e in enumerate(cm.ir.outputs) if e.kind == "energy"]] = np.nan
        dt_rec, hmax = self.dt_rec, opts.hmax
        note = (f"{name} (scipy.integrate) with the bg_integrator event rules: guards scanned at {self.n_scan} "
                f"interior points of each step's dense output and at its end; max_step = {self.max_step:g} s (the "
                f"record's interval{', hmax' if hmax > 0 and hmax < dt_rec else ''}), since a solver whose steps "
                "outrun a brief guard excursion (a 2 ms friction-band crossing) misses it; scipy's solvers do not "
                "report rejected steps (0 here)")
        stats = self.stats
        stats.update({"rhs_calls": self.F.rhs_calls, "wall_s": wall, "step_budget": self.budget, "rejected": 0,
                      "max_step": self.max_step, "solver": name, "restarts": self.n_restarts, "note": note})
        ts = np.array(self.out_t, dtype=float)
        ys = np.array(self.out_y, dtype=float).reshape(len(self.out_t), len(self.sel))
        return Result(cm.name, opts.method, self.names, pk.pmax, pk.pmin, pk.tmax, pk.tmin, self.events, self.ev_log,
                      stats, ts, ys, self.sample, y_final, x_final, np.array(self.F.d[:self.nd]), dict(cm.ir.meta),
                      requested=self.outputs, energy_tracked=bool(self.energy),
                      units={e.name: e.unit for e in cm.ir.outputs}, energy_initial=self.energy0)
