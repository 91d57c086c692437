"""The IR as CasADi functions (SX), and CasADi's own C code adapted to the bridgegen ABI.

The same IR expressions as the C emitter, translated node by node into CasADi SX. The
functions keep the ABI names and argument order: ``rhs(t, x, d, p, u) -> xdot``,
``guards``, ``outputs``, ``init_modes(t, x, p, u) -> d``, ``jump_k(t, x, d, p, u) ->
(x', d', ok)``, ``derived(p) -> p``, ``init_state(p) -> x``. They give automatic
derivatives (e.g. :func:`jacobians`) and can be saved with ``Function.save``.
Mode switches become ``if_else`` chains on ``d``.
"""
from __future__ import annotations

import json
import os
import tempfile

import casadi as ca
import sympy as sp

from ..describe.expr import ExprError, as_expr, number_double
from .c_code import RUNTIME_DIR, constant_error, context, environment

from ..derive.ir import LOCAL_D, LOCAL_V, ModelIR


class Translator:
    """sympy expression -> CasADi SX, with a symbol environment and memoisation."""

    def __init__(self, env: dict):
        self.env = dict(env)
        self.memo: dict = {}

    def __call__(self, e):
        e = as_expr(e)
        key = e
        if key in self.memo:
            return self.memo[key]
        out = self._tr(e)
        self.memo[key] = out
        return out

    def _tr(self, e):
        if e in self.env:
            return self.env[e]
        if e.is_Symbol:
            raise KeyError(f"symbol {e} is not an argument of the function")
        if e is sp.true or e == sp.true:
            return ca.SX(1)
        if e is sp.false or e == sp.false:
            return ca.SX(0)
        if e.is_Number or isinstance(e, sp.NumberSymbol):
            # the same correctly rounded double as the C emitter (pi, E included; a constant
            # without a finite double is refused there and here alike)
            return ca.SX(number_double(e))
        a = [self(x) for x in e.args] if not isinstance(e, sp.Piecewise) else None
        if isinstance(e, sp.Add):
            out = a[0]
            for x in a[1:]:
                out = out + x
            return out
        if isinstance(e, sp.Mul):
            out = a[0]
            for x in a[1:]:
                out = out * x
            return out
        if isinstance(e, sp.Pow):
            b, ex = e.args
            if ex == sp.Rational(1, 2):
                return ca.sqrt(a[0])
            if ex == -1:
                return 1 / a[0]
            if ex.is_Integer and 2 <= int(ex) <= 4:
                out = a[0]
                for _ in range(int(ex) - 1):
                    out = out * a[0]
                return out
            return a[0] ** a[1]
        funcs = {sp.exp: ca.exp, sp.log: ca.log, sp.sin: ca.sin, sp.cos: ca.cos, sp.tan: ca.tan,
                 sp.tanh: ca.tanh, sp.Abs: ca.fabs, sp.sign: ca.sign}
        for f, g in funcs.items():
            if isinstance(e, f):
                return g(a[0])
        if isinstance(e, sp.Max):
            out = a[0]
            for x in a[1:]:
                out = ca.fmax(out, x)
            return out
        if isinstance(e, sp.Min):
            out = a[0]
            for x in a[1:]:
                out = ca.fmin(out, x)
            return out
        if isinstance(e, sp.Piecewise):
            out = None
            for val, cond in reversed(e.args):
                v = self(val)
                out = v if cond == sp.true or out is None else ca.if_else(self(cond), v, out)
            return out
        rel = {sp.StrictGreaterThan: lambda x, y: x > y, sp.GreaterThan: lambda x, y: x >= y,
               sp.StrictLessThan: lambda x, y: x < y, sp.LessThan: lambda x, y: x <= y,
               sp.Equality: lambda x, y: x == y, sp.Unequality: lambda x, y: x != y}
        for r, g in rel.items():
            if isinstance(e, r):
                return g(a[0], a[1])
        if isinstance(e, sp.And):
            out = a[0]
            for x in a[1:]:
                out = ca.logic_and(out, x)
            return out
        if isinstance(e, sp.Or):
            out = a[0]
            for x in a[1:]:
                out = ca.logic_or(out, x)
            return out
        if isinstance(e, sp.Not):
            return ca.logic_not(a[0])
        raise NotImplementedError(f"no CasADi translation for {type(e).__name__}: {e}")


def _chain(dm, pairs):
    """if_else chain over mode values: pairs [(mode, expr)]; a mode value none of them has (a
    fraction, one past the last) is NaN, as the C model refuses it (red team 5: it took the last
    pair, 876 m/s^2 away from C's answer)."""
    out = ca.SX(float("nan"))
    for m, v in reversed(pairs):
        out = ca.if_else(dm == m, v, out)
    return out


def _graphs(ir: ModelIR) -> dict[str, tuple]:
    """The SX graph of every function, built once: name -> (inputs, input names, outputs, output
    names); :func:`_functions` wraps them as Functions under a prefix."""
    dims = ir.dims()
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", dims["nx"])
    d = ca.SX.sym("d", dims["nd"])
    p = ca.SX.sym("p", dims["np"])
    u = ca.SX.sym("u", dims["nu"])
    env = {}
    for kind, vec, lst in (("x", x, ir.states), ("d", d, ir.modes), ("p", p, ir.params), ("u", u, ir.inputs)):
        for i, e in enumerate(lst):
            env[e.sym] = vec[i]
    base = Translator(env)
    xdot = [None] * dims["nx"]
    Rs, Us = {}, {}
    blocks_env = {}
    for b in ir.blocks:
        D, V = base(b.D), base(b.V)
        loc = Translator({**env, **Rs, LOCAL_D: D, LOCAL_V: V})   # constraint laws read earlier forces
        dm = d[b.mode_index] if b.mode_index is not None else None
        def per_mode(getter):
            vals = [(cs.mode, loc(getter(cs))) for cs in b.cases]
            return vals[0][1] if dm is None else _chain(dm, vals)
        Rs[b.R] = per_mode(lambda cs: cs.force)
        Us[b.U] = per_mode(lambda cs: cs.energy)
        for k, (xi, _) in enumerate(b.cases[0].rates):
            xdot[xi] = per_mode(lambda cs, k=k: cs.rates[k][1])
        if b.diss_state is not None:
            xdot[b.diss_state] = per_mode(lambda cs: cs.diss)
        blocks_env[b.name] = (D, V, loc)
    full = Translator({**env, **Rs, **Us})
    for i, j in ir.qdot:
        xdot[i] = x[j]
    for i, e in ir.accel:
        xdot[i] = full(e)
    if ir.ein_index is not None:
        xdot[ir.ein_index] = full(ir.ein_rate)
    for i in range(dims["nx"]):
        if xdot[i] is None:
            xdot[i] = ca.SX(0)
    fx = {}
    args = [t, x, d, p, u]
    names = ["t", "x", "d", "p", "u"]
    fx["rhs"] = (args, names, [ca.vertcat(*xdot)], ["xdot"])
    # outputs
    y = []
    for o in ir.outputs:
        if o.kind in ("deformation",):
            y.append(blocks_env[ir.blocks[o.block].name][0])
        else:
            y.append(full(o.expr))
    fx["outputs"] = (args, names, [ca.vertcat(*y) if y else ca.SX(0, 1)], ["y"])
    # guards and jumps
    g = []
    jumps = []
    for gs in ir.guards:
        b = ir.blocks[gs.block]
        D, V, loc = blocks_env[b.name]
        dm = d[gs.mode_index]
        # a guard may read any element's force, as the C guards function computes them all first (a stick/slip
        # corner's plastic slip rate reads the accelerations, docs/plan.md section 4): the forces of the blocks
        # after this one too, where it reads one (else its own translator, the graph unchanged)
        if any(s in Rs and s not in loc.env for gc in gs.cases for s in gc.expr.free_symbols):
            loc = Translator({**env, **Rs, LOCAL_D: D, LOCAL_V: V})
        # the guard's own modes, 1 (inactive) in the element's other modes, NaN for a mode value
        # outside them, as the rhs (red team Q: 1 there, the C guards' old default)
        own = {gc.mode: loc(gc.expr) for gc in gs.cases}
        g.append(_chain(dm, [(m, own.get(m, ca.SX(1.0))) for m in range(len(b.cases))]))
        xn = [x[i] for i in range(dims["nx"])]
        dn = [d[i] for i in range(dims["nd"])]
        ok = ca.SX(0)
        newmode = dm
        for gc in gs.cases:
            cond = dm == gc.mode
            ok = ca.if_else(cond, 1, ok)
            newmode = ca.if_else(cond, gc.target, newmode)
            for xi, rexpr in gc.resets:
                xn[xi] = ca.if_else(cond, loc(rexpr), xn[xi])
        dn[gs.mode_index] = newmode
        jumps.append((f"jump_{gs.index}", (args, names, [ca.vertcat(*xn), ca.vertcat(*dn), ok],
                                            ["x_new", "d_new", "ok"])))
    fx["guards"] = (args, names, [ca.vertcat(*g) if g else ca.SX(0, 1)], ["g"])
    for key, spec in jumps:
        fx[key] = spec
    # init modes
    dinit = [None] * dims["nd"]
    for b in ir.blocks:
        if b.mode_index is not None:
            D, V, loc = blocks_env[b.name]
            dinit[b.mode_index] = loc(b.init_mode)
    fx["init_modes"] = ([t, x, p, u], ["t", "x", "p", "u"], [ca.vertcat(*dinit) if dinit else ca.SX(0, 1)], ["d"])
    # derived parameters (in order, each may use the ones before)
    pv = [p[i] for i in range(dims["np"])]
    tr = Translator(dict(env))
    for i in range(ir.n_user_params, dims["np"]):
        e = ir.params[i]
        pv[i] = tr(e.expr)
        tr.env[e.sym] = pv[i]
        tr.memo.clear()
    fx["derived"] = ([p], ["p"], [ca.vertcat(*pv)], ["p_full"])
    x0 = [base(v) for v in ir.init_state]
    fx["init_state"] = ([p], ["p"], [ca.vertcat(*x0)], ["x0"])
    return fx


def _functions(graphs: dict[str, tuple], prefix: str) -> dict[str, ca.Function]:
    """The graphs of :func:`_graphs` as CasADi Functions named ``<prefix><name>``."""
    return {k: ca.Function(f"{prefix}{k}", args, outs, names, onames)
            for k, (args, names, outs, onames) in graphs.items()}


def build_functions(ir: ModelIR, prefix: str = "") -> dict[str, ca.Function]:
    """The model's functions (rhs, outputs, guards, jump_<k>, init_modes, derived, init_state)."""
    return _functions(_graphs(ir), prefix)


def public_functions(ir: ModelIR, prefix: str = "", graphs: dict | None = None) -> dict[str, ca.Function]:
    """The model as CasADi Functions (what :meth:`bridgegen.build.model.CompiledModel.casadi` returns).

    Argument layouts (every argument a column vector, all doubles):

    * ``t`` -- time, s (scalar; the model is autonomous, it is there for the ABI);
    * ``x`` (nx) -- the states in the order of ``model.state_names``: q (n coordinates, m or rad),
      q' (n), the element internal states, then the energies (dissipated per element, input);
    * ``d`` (nd) -- the element modes (integers stored as doubles; ``model.ir.modes[i].doc`` lists
      the mode names of mode variable i, value = position);
    * ``p`` (np) -- the FULL parameter vector: user parameters in ``model.param_names`` order, then
      the derived constants. Build it with ``model.params({...})`` or ``derived(p_user_padded)``;
      a user vector without its derived constants gives wrong numbers;
    * ``u`` (nu) -- the ground motion inputs (``a_g`` in m/s^2; multi-support: accelerations,
      velocities, displacements of each support).

    Functions: ``rhs(t, x, d, p, u) -> xdot``; ``outputs(t, x, d, p, u) -> y`` (``model.output_names``);
    ``guards(t, x, d, p, u) -> g`` (an event where a guard of the current mode falls to 0);
    ``jump(k, t, x, d, p, u) -> (x_new, d_new, ok)`` (guard k fired: the new state and modes; ok = 1
    when guard k has a case in the current mode, else 0 and nothing changes) and the per-guard
    ``jump_<k>(t, x, d, p, u)``; ``init_modes(t, x, p, u) -> d``; ``derived(p) -> p_full``;
    ``init_state(p) -> x0``. Mode switches are ``if_else`` on ``d``: derivatives are those of the
    current mode (inside a mode the force is smooth). ``graphs``: the model's graphs when the
    caller has built them (:func:`render_files` wraps one set twice)."""
    fx = _functions(graphs if graphs is not None else _graphs(ir), prefix)
    ks = sorted((int(k[5:]), f) for k, f in fx.items() if k.startswith("jump_"))
    t, x, d, p, u = (ca.MX.sym(n, fx["rhs"].size1_in(i)) for i, n in enumerate(["t", "x", "d", "p", "u"]))
    k = ca.MX.sym("k")
    if ks:
        cond = ca.Function.conditional(f"{prefix}jump_k", [f for _, f in ks],
                                       ca.Function(f"{prefix}jump_none", [t, x, d, p, u], [x, d, ca.MX(0)],
                                                   ["t", "x", "d", "p", "u"], ["x_new", "d_new", "ok"]))
        out = cond(k, t, x, d, p, u)
    else:
        out = [x, d, ca.MX(0)]
    fx["jump"] = ca.Function(f"{prefix}jump", [k, t, x, d, p, u], list(out), ["k", "t", "x", "d", "p", "u"],
                             ["x_new", "d_new", "ok"])
    return fx


def saved_text(f: ca.Function) -> str:
    """What ``f.save(path)`` writes (CasADi's file format, printable ASCII, deterministic), as text
    for the generated file set (``casadi.Function.load`` reads it back)."""
    fd, tmp = tempfile.mkstemp(suffix=".casadi")
    os.close(fd)
    try:
        f.save(tmp)
        with open(tmp, "rb") as fh:
            return fh.read().decode("ascii")
    finally:
        os.unlink(tmp)


# the Functions written serialized (Function.save) beside the CasADi C, in this order
SERIALIZED = ["rhs", "outputs", "guards", "jump", "init_modes", "derived", "init_state"]
# the Functions whose Jacobians the CasADi C carries (``jac_<name>``: casadi.external finds them)
WITH_JACOBIAN = ["rhs", "outputs", "guards"]


def jacobians(ir: ModelIR) -> dict[str, ca.Function]:
    """Jacobians of the right-hand side with respect to the states and the parameters."""
    f = build_functions(ir)["rhs"]
    t, x, d, p, u = (ca.SX.sym(n, f.size1_in(i)) for i, n in enumerate(["t", "x", "d", "p", "u"]))
    xd = f(t, x, d, p, u)
    return {"dfdx": ca.Function("dfdx", [t, x, d, p, u], [ca.jacobian(xd, x)]),
            "dfdp": ca.Function("dfdp", [t, x, d, p, u], [ca.jacobian(xd, p)])}


def render_files(ir: ModelIR) -> tuple[dict[str, str], list[str]]:
    """Files of the CasADi backend: header (same ABI), CasADi C, adapter, bind, integrator."""
    P = ir.prefix
    try:
        graphs = _graphs(ir)            # once: the CasADi C and the serialized public Functions share them
    except ExprError as exc:
        raise constant_error(ir, exc) from None
    fx = _functions(graphs, f"{P}_cg_")
    cg = ca.CodeGenerator(f"{P}_cg.c", {"with_header": False, "casadi_int": "long long int",
                                         "casadi_real": "double"})
    keys = ["derived", "init_state", "rhs", "guards", "init_modes", "outputs"] + \
        [k for k in fx if k.startswith("jump_")]
    for k in keys:
        cg.add(fx[k])
    for k in WITH_JACOBIAN:
        cg.add(fx[k].jacobian())      # jac_<name>: casadi.external gives its Jacobian without enable_fd
    code = cg.dump()
    code = "/* " + f"{P}_cg.c - generated by CasADi for bridgegen (model hash {ir.model_hash()}). Do not edit. */\n" + code
    env = environment()
    ctx = context(ir)
    info = {}
    for k in keys:
        f = fx[k]
        info[k] = {"key": k, "cname": f.name(), "sz_arg": f.sz_arg(), "sz_res": f.sz_res(), "sz_iw": f.sz_iw(),
                   "sz_w": f.sz_w()}
    jk = [k for k in keys if k.startswith("jump_")]
    dims = ir.dims()
    called = [k for k in keys if not ((k == "guards" and dims["ng"] == 0) or (k == "init_modes" and dims["nd"] == 0))]
    ctx.update({"mode_counts": [len(e.doc.split(",")) if e.doc else 1 for e in ir.modes],
                "nws": 0,     # no memo variants of the CasADi rhs
                "nl_out": None,   # nor of its outputs
                "cg_functions": [info[k] for k in keys], "cg_called": [info[k] for k in called], "cg": info,
                "jump_keys": jk,
                "jump_sz_arg": max([info[k]["sz_arg"] for k in jk] or [5]),
                "jump_sz_res": max([info[k]["sz_res"] for k in jk] or [3])})
    files = {
        f"{P}.h": env.get_template("model.h.j2").render(**ctx),
        f"{P}_cg.c": code,
        f"{P}_casadi.c": env.get_template("casadi_adapter.c.j2").render(**ctx),
        f"{P}_bind.c": env.get_template("bind.c.j2").render(**ctx),
        f"{P}.json": json.dumps(ir.metadata(), indent=1) + "\n",
        "bg_integrator.h": (RUNTIME_DIR / "bg_integrator.h").read_text(),
        "bg_integrator.c": (RUNTIME_DIR / "bg_integrator.c").read_text(),
        "CMakeLists.txt": env.get_template("casadi_CMakeLists.txt.j2").render(
            **ctx, cg_names=[info[k]["cname"] for k in keys], jac_names=[f"jac_{info[k]['cname']}" for k in WITH_JACOBIAN]),
    }
    pub = public_functions(ir, prefix=f"{P}_", graphs=graphs)
    for k in SERIALIZED:
        files[f"{P}_casadi/{k}.casadi"] = saved_text(pub[k])
    return files, [f"{P}_casadi.c", f"{P}_cg.c", f"{P}_bind.c", "bg_integrator.c"]
