"""Standalone C from the IR, rendered through the jinja2 templates in ``templates/``.

All decisions are taken here; the templates only loop over the prepared lists. Output is
deterministic: sorted/declaration order everywhere, our own CSE temporaries (``t0, t1, ...``
per block), floats printed with ``repr``, no dates, paths or versions.
"""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import jinja2
import sympy as sp
from sympy.core.mul import _keep_coeff
from sympy.printing.c import C99CodePrinter
from sympy.printing.precedence import precedence

from ..describe.expr import DOMAIN_C, DOMAIN_TEXT, ExprError, as_expr, number_double, parse_expr
from ..common import constants, resources
from ..common.errors import TopologyError
from ..common.io import _umask as io_umask, make_locked_tempdir, remove_abandoned, write_atomic as _write_atomic
from . import escape
from ..derive.ir import ABI_VERSION, LOCAL_D, LOCAL_V, ModelIR
from ..runtime import abi

TEMPLATE_DIR = resources.template_dir()
RUNTIME_DIR = resources.runtime_dir()


def double_literal(v: float) -> str:
    """The C99 double literal of a finite double: Python's repr (the shortest decimal that
    reads back as the same double; C compilers round decimal literals correctly), with '.0'
    added to an integral one so that it is never an int literal."""
    r = repr(float(v))
    return r if ("." in r or "e" in r) else r + ".0"


class BGPrinter(C99CodePrinter):
    """C99 printer: small integer powers as products, fmin/fmax.

    Every numeric constant (Integer, Rational, Float, pi, E and the other number symbols)
    is printed as one exact double literal, its correctly rounded double
    (:func:`generator.describe.expr.number_double`): never an int literal (a C int literal of 2^64 or
    more is truncated: ``u*2**64`` printed as 18446744073709551616 gave 0), never a macro
    that C99 does not define (``M_E``). A constant without a finite double of the normal
    range raises :class:`generator.describe.expr.ExprError`."""

    def _print_Number(self, expr):
        return double_literal(number_double(expr))

    _print_Float = _print_Integer = _print_Rational = _print_Number
    _print_Zero = _print_One = _print_NegativeOne = _print_Half = _print_Number
    _print_NumberSymbol = _print_Pi = _print_Exp1 = _print_Number
    _print_GoldenRatio = _print_EulerGamma = _print_Catalan = _print_TribonacciConstant = _print_Number

    def _print_Infinity(self, expr):
        raise ExprError("an infinite constant reached the generated code")

    _print_NegativeInfinity = _print_ComplexInfinity = _print_NaN = _print_Infinity

    def _print_Pow(self, expr):
        b, e = expr.base, expr.exp
        bs = self.parenthesize(b, 60)
        if e.is_Integer:
            k = int(e)
            if k == 1:
                return self._print(b)
            if 2 <= k <= 4:
                return "(" + "*".join([bs] * k) + ")"
            if k == -1:
                return f"(1.0/{bs})"
            if -4 <= k <= -2:
                return "(1.0/(" + "*".join([bs] * (-k)) + "))"
        if e == sp.Rational(1, 2):
            return f"sqrt({self._print(b)})"
        if e == -sp.Rational(1, 2):
            return f"(1.0/sqrt({self._print(b)}))"
        if e == sp.Rational(3, 2):
            return f"({bs}*sqrt({self._print(b)}))"
        return f"pow({self._print(b)}, {self._print(e)})"

    def _print_Max(self, expr):
        args = [self._print(a) for a in expr.args]
        out = args[0]
        for a in args[1:]:
            out = f"fmax({out}, {a})"
        return out

    def _print_Min(self, expr):
        args = [self._print(a) for a in expr.args]
        out = args[0]
        for a in args[1:]:
            out = f"fmin({out}, {a})"
        return out

    def _print_sign(self, expr):
        a = self._print(expr.args[0])
        return f"(double)(({a} > 0) - ({a} < 0))"

    def _print_Abs(self, expr):
        return f"fabs({self._print(expr.args[0])})"

    def _print_And(self, expr):
        return " && ".join(f"({self._print(a)})" for a in expr.args)

    def _print_Or(self, expr):
        return " || ".join(f"({self._print(a)})" for a in expr.args)

    def _print_Piecewise(self, expr):
        out = None
        for val, cond in reversed(expr.args):
            v = self._print(val)
            if cond == sp.true:
                out = v
            else:
                out = f"(({self._print(cond)}) ? ({v}) : ({out if out is not None else 'NAN'}))"
        return out


PRINTER = BGPrinter({"strict": False})

#: the functions whose C is a libm call (with the powers that are not printed as products)
_CALLS = (sp.exp, sp.log, sp.sin, sp.cos, sp.tan, sp.sinh, sp.cosh, sp.tanh, sp.asin, sp.acos, sp.atan,
          sp.atan2, sp.erf)


def _is_call(e) -> bool:
    """True when the C of ``e`` is a libm call (pow, sqrt, exp, ...): what is worth memoising."""
    if isinstance(e, sp.Pow):
        x = e.exp
        return not (x.is_Integer and 1 <= abs(int(x)) <= 4)
    return isinstance(e, _CALLS)


class MemoPlan:
    """The memo slots of the internal rhs variants (``<m>_rhs_memo``, ``<m>_rhs_dynamic_memo``):
    every libm call of the rhs whose arguments depend only on the parameters and at most one
    element history state (``kind`` ``internal``: a backfill's xm, constant in its inside modes)
    is read from the run's workspace ``ws`` when that state has the value of the call's last
    evaluation at that call site (2 doubles per site: the key and the value; keys NaN at the
    start of a run, the parameters fixed through it). The memo replaces only the call's text by
    a ternary on the same value, so every other operation is the pure rhs's, in the same order:
    the same rates bit for bit (issue 26: 0.18 backfill pow calls per rhs call instead of 2)."""

    def __init__(self, ir: ModelIR, start: int = 0):
        self.tab = ir.symbol_table()
        self.states = ir.states
        self.nslot = start           # the first slot of this plan (the outputs' follow the rhs's)

    def key(self, deps: set) -> str | None:
        """The C of the memo key of a call with these base symbols ('' : parameters only), or
        None when the call cannot be memoised."""
        key = ""
        for s in deps:
            kind, idx = self.tab.get(s, (None, 0))
            if kind == "p":
                continue
            if kind != "x" or self.states[idx].kind != "internal" or key:
                return None
            key = f"x[{self.states[idx].macro}]"
        return key

    def sites(self, repl, exprs) -> dict:
        """{call node: (key C, slot)} of one CSE'd set of statements (``repl`` the temporaries,
        ``exprs`` the reduced targets): the outermost memoisable calls."""
        base: dict = {}

        def deps(e) -> set:
            out: set = set()
            for s in e.free_symbols:
                out |= base.get(s, {s})
            return out
        for sym, val in repl:
            base[sym] = deps(val)
        found: dict = {}
        for e in [v for _, v in repl] + list(exprs):
            it = sp.preorder_traversal(as_expr(e))
            for node in it:
                if node in found:
                    it.skip()
                elif _is_call(node):
                    key = self.key(deps(node))
                    if key is not None:
                        found[node] = (key, self.nslot)
                        self.nslot += 1
                        it.skip()
        return found


class ConstPool:
    """The parameter-only values of one memo variant of the rhs, computed once per run into its
    workspace (the parameters are fixed through a run, the workspace NaN at its start): slot 0
    of the block is the flag (NaN: not filled yet), the values follow, read as ``wc[k]`` (the
    template points ``wc`` at the block). Each value is the C text that the pure function
    evaluates in place, as one operand (a whole parameter-only node, or the leading factors of
    a product, which C multiplies first): the same double, so the same rates bit for bit."""

    def __init__(self, ir: ModelIR):
        self.tab = ir.symbol_table()
        self.values: list[str] = []
        self._slot: dict[str, int] = {}     # text -> its index in values (one lookup, not a list scan)

    def is_param(self, e) -> bool:
        """True for a parameter-only expression worth a slot: not an atom (a number or one
        parameter is read as it is), not a condition."""
        if not isinstance(e, sp.Expr) or e.is_Atom or isinstance(e, sp.Piecewise) or not e.free_symbols:
            return False
        return all(self.tab.get(s, (None, 0))[0] == "p" for s in e.free_symbols)

    def slot(self, text: str) -> str:
        i = self._slot.get(text)
        if i is None:
            i = self._slot[text] = len(self.values)
            self.values.append(text)
        return f"wc[{i + 1}]"


class MemoPrinter(BGPrinter):
    """:class:`BGPrinter` with the calls of :meth:`MemoPlan.sites` read from the workspace ws;
    with a :class:`ConstPool` its parameter-only operands too."""

    def __init__(self, sites: dict, pool: ConstPool | None = None):
        super().__init__({"strict": False})
        self.memo_sites = sites
        self.pool = pool
        self.hits: dict[int, str] = {}      # slot -> the shared hit test of its key (_shared_hits)

    def _print_Mul(self, expr, **kw):
        """A product whose leading printed factors (the sign included: C reads ``-a*b*c`` as
        ``((-a)*b)*c``) are parameters only: those factors from the pool, the rest as printed."""
        pool = self.pool
        if pool is None:
            return super()._print_Mul(expr, **kw)
        prec = precedence(expr)
        c0, e = expr.as_coeff_Mul()
        sign = "-" if c0 < 0 else ""
        body = _keep_coeff(-c0, e) if c0 < 0 else expr
        args = list(body.as_ordered_factors())
        if any(a.is_commutative and a.is_Pow and a.exp.is_Rational and a.exp.is_negative for a in args):
            return super()._print_Mul(expr, **kw)        # a quotient: printed as it is
        k = 0
        while k < len(args) and (args[k].is_Number or pool.is_param(args[k]) or pool.tab.get(args[k], ("",))[0] == "p"):
            k += 1
        if k == len(args) or k + (1 if sign else 0) < 2:
            return super()._print_Mul(expr, **kw)
        head = sign + "*".join(PRINTER.parenthesize(a, prec) for a in args[:k])
        return "*".join([pool.slot(head)] + [self.parenthesize(a, prec) for a in args[k:]])

    def _print(self, expr, **kw):
        if self.pool is not None and self.pool.is_param(expr):
            return self.pool.slot(PRINTER._print(expr))
        site = self.memo_sites.get(expr) if isinstance(expr, sp.Basic) else None
        if site is None:
            return super()._print(expr, **kw)
        key, k = site
        inner = super()._print(expr, **kw)
        kt = key or "0.0"
        hit = self.hits.get(k, f"{kt} == ws[{2 * k}]")
        return f"({hit} ? ws[{2 * k + 1}] : (ws[{2 * k}] = {kt}, ws[{2 * k + 1}] = {inner}))"


#: the plain printer's text of the expressions printed lately (expression -> C), at most
#: PRINTED_KEEP, emptied after each model (:func:`context`): a model's blocks are printed by several functions (rhs, outputs, forces, the
#: dynamic rhs), the same expression each time; the printer is deterministic and holds no state,
#: so the text is the same (1274 distinct of 2120 printed for won2008_plan skew30). The memo
#: printers number their slots as they print and are not cached.
_PRINTED: dict = {}
PRINTED_KEEP = 20000


def c(expr: sp.Expr, where: str | None = None, printer: BGPrinter = PRINTER) -> str:
    """The C of one expression; ``where`` (the C target it is assigned to) is named when a
    constant of it has no double (:class:`ExprError`)."""
    try:
        e = as_expr(expr)
        if printer is not PRINTER:
            return printer.doprint(e)
        text = _PRINTED.get(e)
        if text is None:
            text = printer.doprint(e)
            if len(_PRINTED) >= PRINTED_KEEP:
                _PRINTED.clear()
            _PRINTED[e] = text
        return text
    except ExprError as exc:
        if where is None:
            raise
        raise ExprError(f"{where}: {exc}") from None


def constant_error(ir: ModelIR, exc: ExprError):
    """The one-line refusal of a model whose derived expressions combine to a constant the
    C cannot hold (the expressions of the file are checked where they are read)."""
    return TopologyError(f"the derived equations need a constant outside the range of a double ({exc}); "
                         "rescale the model's units or parameters", f"model '{ir.name}'")


#: sympy's common subexpressions of the expression sets eliminated lately ((expressions, prefix)
#: -> (replacements, reduced)), at most CSE_KEEP, emptied after each model: the blocks of a model are eliminated once for
#: each function that prints them (rhs, outputs, forces, the memo variants); sp.cse is
#: deterministic, so the result is the same. Read only by cse_lines, which does not change it.
_CSE: dict = {}
CSE_KEEP = 4000


def _cse(exprs: tuple, prefix: str):
    key = (exprs, prefix)
    hit = _CSE.get(key)
    if hit is None:
        hit = sp.cse(list(exprs), symbols=sp.numbered_symbols(prefix), optimizations=None, order="canonical")
        if len(_CSE) >= CSE_KEEP:
            _CSE.clear()
        _CSE[key] = hit
    return hit


def cse_lines(assign: list[tuple[str, sp.Expr]], indent: str, prefix: str = "t", drop: frozenset = frozenset(),
              memo: MemoPlan | None = None, memo_full: bool = False, pool: ConstPool | None = None) -> list[str]:
    """C statements for ``target = expr`` assignments after common-subexpression elimination.
    The targets in ``drop`` are left out after the elimination, with the temporaries only they
    use: the other statements are those of the full set, character for character (the rhs
    without the energy rates computes the forces and rates as the full rhs does, bit for bit).
    With ``memo`` the calls it finds are read from the workspace ws (:class:`MemoPlan`); with
    ``memo_full`` its slots are those of the full set (the dropped statements' calls take their
    slots too), so that the statements kept read the same slots as the full set's; with ``pool``
    (with ``memo`` only: the rhs memo variants, whose slots no other function reads) its
    parameter-only operands are read from the pool (:class:`ConstPool`), and the call sites of
    one key share one hit test (:func:`_shared_hits`)."""
    if not assign:
        return []
    exprs = [as_expr(e) for _, e in assign]
    repl, red = _cse(tuple(exprs), prefix)
    where = ", ".join(t for t, _ in assign)
    kept = [(target, e) for (target, _), e in zip(assign, red) if target not in drop]
    sites = memo.sites(repl, red) if memo is not None and memo_full else None
    if drop:
        need = set().union(*(as_expr(e).free_symbols for _, e in kept)) if kept else set()
        live = []
        for sym, val in reversed(repl):
            if sym in need:
                live.append((sym, val))
                need |= val.free_symbols
        repl = live[::-1]
    if memo is None:
        pr = PRINTER
    else:
        pr = MemoPrinter(sites if sites is not None else memo.sites(repl, [e for _, e in kept]), pool)
    lines = []
    if pool is not None:
        lines = _shared_hits(pr, [v for _, v in repl] + [e for _, e in kept], indent)
    lines += [f"{indent}const double {sym} = {c(val, where, pr)};" for sym, val in repl]
    for target, e in kept:
        lines.append(f"{indent}{target} = {c(e, target, pr)};")
    return lines


def _shared_hits(pr: MemoPrinter, exprs: list, indent: str) -> list[str]:
    """One hit test for the call sites of one key in one set of statements (a case body): the
    key compared with the key slot of its first site, once, before the statements. Each site
    still stores the key and its value on a miss, and every site of the body is evaluated at
    every run of it (no site under a condition: else nothing is shared), so after each run every
    site holds its value at the key in the first site's slot: the same hits, the same values.
    Only for the rhs memo variants (no other function reads their slots)."""
    groups: dict[str, list[int]] = {}
    for key, k in pr.memo_sites.values():
        if key:
            groups.setdefault(key, []).append(k)
    shared = sorted((key, ks) for key, ks in groups.items() if len(ks) > 1)
    if not shared or any(as_expr(e).has(sp.Piecewise, sp.And, sp.Or, sp.ITE) for e in exprs):
        return []
    lines = []
    for j, (key, ks) in enumerate(shared):
        lines.append(f"{indent}const int hit{j} = {key} == ws[{2 * min(ks)}];")
        pr.hits.update({k: f"hit{j}" for k in ks})
    return lines


def _uses(exprs, sym) -> bool:
    return any(sym in as_expr(e).free_symbols for e in exprs)


def linear_in_states(ir: ModelIR, expr, support_displacements: bool = False, tab: dict | None = None) -> bool:
    """True when ``expr`` is affine in the states x with coefficients of the parameters only
    (no time, mode or input): its rate is then the same combination of the state rates, which
    the integrator uses to locate the output's extrema by a cubic Hermite at the step ends.
    With ``support_displacements`` the ground displacements of a multi-support model count as
    states too (their rates, the ground velocities, are inputs)."""
    if expr is None:
        return False
    expr = as_expr(expr)
    tab = ir.symbol_table() if tab is None else tab
    xs = set()
    for s in expr.free_symbols:
        kind, idx = tab.get(s, (None, 0))
        if kind == "x" or (kind == "u" and support_displacements and ir.inputs[idx].kind == "displacement"):
            xs.add(s)
        elif kind != "p":
            return False
    if expr.has(sp.Piecewise, sp.Abs, sp.sign, sp.Max, sp.Min, sp.Heaviside):
        return False
    # affine by its form (sums, and products with one affine factor in x): most outputs, without
    # differentiating; what the form does not show (an x that cancels) is judged by the derivatives
    return _affine_form(expr, xs) or all(not (sp.diff(expr, s).free_symbols & xs) for s in xs)


def _affine_form(e, xs: set) -> bool:
    """True when ``e`` is affine in the symbols ``xs`` by its form alone: free of them, one of
    them, a sum of such terms, or a product whose one factor with them is; False says nothing."""
    if not (e.free_symbols & xs):
        return True
    if e in xs:
        return True
    if e.is_Add:
        return all(_affine_form(a, xs) for a in e.args)
    if e.is_Mul:
        with_x = [a for a in e.args if a.free_symbols & xs]
        return len(with_x) == 1 and _affine_form(with_x[0], xs)
    return False


def block_force(ir: ModelIR, b):
    """The force of element block ``b`` as one expression of the states and parameters when the
    law gives it the same expression in every mode (a Kelvin element, a linear spring, a
    bilinear pier: the hysteretic part is a state), with D and V substituted; else None (a
    force that switches with the mode: pounding, friction, a backfill's branches)."""
    forces = [as_expr(cs.force).xreplace({LOCAL_D: b.D, LOCAL_V: b.V}) for cs in b.cases]
    if not forces or any(sp.expand(f - forces[0]) != 0 for f in forces[1:]):
        return None
    return forces[0]


def output_linear_flags(ir: ModelIR) -> list[int]:
    """1 for every output affine in x (named combinations, coordinates, element deformations
    that are, the forces and their restoring and damping parts of a law whose force is one affine
    expression in every mode (a linear spring or dashpot, a Kelvin element, a bilinear pier),
    the energy quadratures and their sums), 2 for one affine in x and the ground displacements
    of a multi-support model (a joint distance, an element joining two units), else 0 (forces
    that switch with the mode or are nonlinear, kinetic and strain energies). Element
    deformations are judged on the block's D, forces on the law's force in every mode
    (:func:`block_force`), everything else on the output's expression."""
    tab = ir.symbol_table()
    flags = []
    for o in ir.outputs:
        if o.kind == "deformation":
            e = ir.blocks[o.block].D if o.block is not None else None
        elif o.kind == "force":
            e = block_force(ir, ir.blocks[o.block]) if o.block is not None else None
        else:            # named, coordinate, restoring, damping, energy: the expression written to y
            e = o.expr
        if e is None:
            flags.append(0)
        elif linear_in_states(ir, e, tab=tab):
            flags.append(1)
        elif ir.multi and linear_in_states(ir, e, support_displacements=True, tab=tab):
            flags.append(2)
        else:
            flags.append(0)
    return flags


def guard_linear_flags(ir: ModelIR) -> list[int]:
    """1 for every guard slot whose expression in every mode is affine in x with coefficients of
    the parameters only (the element's D and V substituted), else 0 (e.g. a guard on the stuck
    force of a constraint law, which reads the other elements' forces)."""
    tab = ir.symbol_table()
    flags = []
    for g in ir.guards:
        b = ir.blocks[g.block]
        flags.append(int(all(linear_in_states(ir, as_expr(gc.expr).xreplace({LOCAL_D: b.D, LOCAL_V: b.V}), tab=tab)
                             for gc in g.cases)))
    return flags


def affine_rates(ir: ModelIR) -> set[int]:
    """The states whose rate is affine in the states with parameter coefficients in every mode:
    the kinematic copies x' = v and the element states' rates that are (a pier's z' = V or 0,
    a backfill's xm' = +-V or 0). At a finite state such a rate is finite unless it overflows,
    which the integrator's checks of the states at every step end find (the memo variants of the
    rhs check only the other rates)."""
    tab = ir.symbol_table()
    rows = {i for i, _ in ir.qdot}
    for b in ir.blocks:
        per: dict[int, list] = {}
        for cs in b.cases:
            for i, r in cs.rates:
                per.setdefault(i, []).append(as_expr(r).xreplace({LOCAL_D: b.D, LOCAL_V: b.V}))
        rows |= {i for i, rs in per.items()
                 if len(rs) == len(b.cases) and all(linear_in_states(ir, r, tab=tab) for r in rs)}
    return rows


def energy_targets(ir: ModelIR) -> frozenset:
    """The rhs targets ``xdot[X_...]`` of the energy quadrature states (what the dynamic rhs
    leaves out)."""
    return frozenset(f"xdot[{e.macro}]" for e in ir.states if e.kind == "energy")


def _add_case(cases: list[dict], cs, lines: list[str]) -> None:
    """A mode's case of an element block: modes with the same statements share one case body
    (``case 1: case 2:``)."""
    same = next((k for k in cases if k["lines"] == lines), None)
    if same is not None:
        same["label"] += f" case {cs.mode}:"
        same["name"] += f", {cs.name}"
    else:
        cases.append({"mode": cs.mode, "label": f"case {cs.mode}:", "name": cs.name, "lines": lines})


def _block_ctx(ir: ModelIR, b, what: str, dynamic: bool = False, memo: MemoPlan | None = None,
               pool: ConstPool | None = None) -> dict:
    """what: 'rhs' (forces, state rates, dissipation) or 'out' (forces and energies); with
    ``dynamic`` the rhs block without the rates of the energy states; with ``memo`` the calls
    of :class:`MemoPlan` read from the workspace, with ``pool`` its parameter-only operands
    (:class:`ConstPool`)."""
    cases = []
    drop = energy_targets(ir) if dynamic else frozenset()
    used = []
    for cs in b.cases:
        assign = [(str(b.R), cs.force)]
        if what == "rhs":
            assign += [(f"xdot[{ir.states[i].macro}]", r) for i, r in cs.rates]
            if cs.diss is not None:
                assign.append((f"xdot[{ir.states[b.diss_state].macro}]", cs.diss))
            used += [e for t, e in assign if t not in drop]
        else:
            assign.append((str(b.U), cs.energy))
        lines = cse_lines(assign, "            " if b.mode_index is not None else "        ", drop=drop, memo=memo,
                          pool=pool)
        _add_case(cases, cs, lines)
    pr = {} if pool is None else {"printer": MemoPrinter({}, pool)}
    if what == "out":   # outputs report D and V of every element
        pre = [f"        const double D = {c(b.D)};  /* deformation */",
               f"        const double V = {c(b.V)};  /* deformation rate */",
               "        (void)D; (void)V;"]
    else:
        pre = []
        if _uses(used, LOCAL_D):
            pre.append(f"        const double D = {c(b.D, **pr)};  /* deformation */")
        if _uses(used, LOCAL_V):
            pre.append(f"        const double V = {c(b.V, **pr)};  /* deformation rate */")
    mode = f"d[{ir.modes[b.mode_index].macro}]" if b.mode_index is not None else None
    return {"comment": b.comment, "pre": pre, "mode": mode, "cases": cases, "R": str(b.R), "U": str(b.U),
            "name": b.name}



def _guard_blocks(ir: ModelIR):
    """The guards function's blocks, and whether a guard reads element forces (a constraint
    law's guards read the other elements' forces: they are computed first)."""
    rsyms = {b.R for b in ir.blocks}
    guard_needs_forces = any(gc.expr.free_symbols & rsyms for g in ir.guards for gc in g.cases)
    guard_blocks = []
    for g in ir.guards:
        b = ir.blocks[g.block]
        exprs = [gc.expr for gc in g.cases]
        pre = []
        if _uses(exprs, LOCAL_D):
            pre.append(f"        const double D = {c(b.D)};")
        if _uses(exprs, LOCAL_V):
            pre.append(f"        const double V = {c(b.V)};")
        cases = [{"mode": gc.mode, "name": f"{b.cases[gc.mode].name} -> {b.cases[gc.target].name} ({gc.event})",
                  "lines": cse_lines([(f"g[{g.index}]", gc.expr)], "            " if g.mode_index >= 0 else "        ")}
                 for gc in g.cases]
        mode = f"d[{ir.modes[g.mode_index].macro}]" if g.mode_index >= 0 else None
        # the element's modes in which this slot has no guard: inactive (1); a mode value outside the
        # element's modes returns -1, as the rhs does (red team Q: the guards gave 1, inactive, and 0)
        own = {gc.mode for gc in g.cases}
        inactive = [m for m in range(len(b.cases)) if m not in own]
        guard_blocks.append({"index": g.index, "comment": f"{b.label} slot {g.slot}", "pre": pre, "mode": mode,
                             "cases": cases, "inactive": inactive})
    return guard_blocks, guard_needs_forces


def _jump_cases(ir: ModelIR):
    """The jump function's cases, one per guard slot and mode."""
    jump_cases = []
    for g in ir.guards:
        b = ir.blocks[g.block]
        cases = []
        for gc in g.cases:
            lines = []
            exprs = [e for _, e in gc.resets]
            if _uses(exprs, LOCAL_D):
                lines.append(f"            const double D = {c(b.D)};")
            if _uses(exprs, LOCAL_V):
                lines.append(f"            const double V = {c(b.V)};")
            tmp = []
            for j, (xi, e) in enumerate(gc.resets):
                lines.append(f"            const double r{j} = {c(e)};")
                tmp.append(f"            x[{ir.states[xi].macro}] = r{j};")
            lines += tmp
            lines.append(f"            d[{ir.modes[g.mode_index].macro}] = {gc.target};")
            cases.append({"mode": gc.mode, "name": f"{gc.event}: {b.cases[gc.mode].name} -> {b.cases[gc.target].name}",
                          "lines": lines})
        jump_cases.append({"index": g.index, "comment": f"{b.label} slot {g.slot}",
                           "mode": f"d[{ir.modes[g.mode_index].macro}]" if g.mode_index >= 0 else None,
                           "cases": cases})
    return jump_cases


def _init_modes(ir: ModelIR):
    """The initial-mode rule of every element with modes, as C lines."""
    init_modes = []
    for b in ir.blocks:
        if b.mode_index is None:
            continue
        e = b.init_mode
        init_modes.append(f"    {{ /* {b.label} */")
        if _uses([e], LOCAL_D):
            init_modes.append(f"        const double D = {c(b.D)};")
        if _uses([e], LOCAL_V):
            init_modes.append(f"        const double V = {c(b.V)};")
        init_modes.append(f"        d[{ir.modes[b.mode_index].macro}] = {c(e)};")
        init_modes.append("    }")

    return init_modes


def _accel_lines(ir: ModelIR, printer: BGPrinter = PRINTER) -> list[str]:
    """The rhs lines of the accelerations (each with its comment), printed with ``printer``."""
    acc = []
    for i, e in ir.accel:
        st = ir.states[i]
        rate = escape.c_comment(f"{st.name}: {st.doc}, its rate [{(st.unit + '/s').replace('/s/s', '/s^2')}]")
        acc.append(f"    /* {rate} */")
        acc.append(f"    xdot[{st.macro}] = {c(e, st.macro, printer)};")
    return acc


def _output_lines(ir: ModelIR, printer=None) -> tuple[list[str], dict[int, list[str]]]:
    """The named-output lines and, per block, the element-output lines written after it
    (deformation D, force R, the rest printed) of ``<m>_outputs``; ``printer``: expr -> the
    printer of that expression (the memo variant's, which reads the workspace), None: the plain."""
    named: list[str] = []
    post: dict[int, list[str]] = {i: [] for i in range(len(ir.blocks))}
    for o in ir.outputs:
        pr = {} if printer is None else {"printer": printer(o.expr)}
        if o.block is None:
            named.append(f"    y[{o.macro}] = {c(o.expr, o.macro, **pr)};")
        elif o.kind == "deformation":
            post[o.block].append(f"        y[{o.macro}] = D;")
        elif o.kind == "force":
            post[o.block].append(f"        y[{o.macro}] = {ir.blocks[o.block].R};")
        else:                    # the element's dissipated energy, or its restoring and damping parts
            post[o.block].append(f"        y[{o.macro}] = {c(o.expr, None, **pr)};")
    return named, post


def _memo_outputs(ir: ModelIR, plan: MemoPlan) -> tuple[list[dict], list[str]]:
    """The blocks and named-output lines of ``<m>_outputs_memo``: those of ``<m>_outputs`` (see
    :func:`context`) with the calls of :class:`MemoPlan` read from the workspace, the element
    outputs written after a block (restoring and damping parts, dissipated energies) and the
    named ones each printed with its own sites (the backfill's restoring part reads K(xm))."""
    blocks = [_block_ctx(ir, b, "out", memo=plan) for b in ir.blocks]
    named, post = _output_lines(ir, lambda e: MemoPrinter(plan.sites([], [e])))
    return [dict(blk, post=post[i]) for i, blk in enumerate(blocks)], named


def _nl_needs(ir: ModelIR, nl: list) -> tuple[set, set]:
    """The blocks whose force R and energy U the outputs ``nl`` read (a force output its block's
    R, an expression the R and U symbols in it, a force those of the blocks it reads, e.g. a
    friction law's normal force), as two sets of block indices."""
    rsym = {b.R: i for i, b in enumerate(ir.blocks)}
    usym = {b.U: i for i, b in enumerate(ir.blocks)}
    need_r: set = set()
    need_u: set = set()
    for o in nl:
        if o.block is not None and o.kind == "force":
            need_r.add(o.block)
        elif o.block is None or o.kind != "deformation":
            free = as_expr(o.expr).free_symbols
            need_r |= {rsym[s] for s in free if s in rsym}
            need_u |= {usym[s] for s in free if s in usym}
    todo = sorted(need_r | need_u)
    while todo:                  # the forces and energies of a block read other blocks' forces
        i = todo.pop()
        b = ir.blocks[i]
        exprs = [cs.force for cs in b.cases] if i in need_r else []
        exprs += [cs.energy for cs in b.cases] if i in need_u else []
        for e in exprs:
            for s in as_expr(e).free_symbols:
                if s in rsym and rsym[s] not in need_r:
                    need_r.add(rsym[s])
                    todo.append(rsym[s])
    return need_r, need_u


def _nl_outputs(ir: ModelIR, start: int, nslot: int, flags: list[int]) -> dict | None:
    """The context of ``<m>_outputs_nl_memo`` (None when every output or none is flagged linear):
    ``<m>_outputs_memo`` for the outputs not flagged linear only, with the statements they need
    (the forces and energies of the blocks they read, :func:`_nl_needs`), each statement that of
    ``<m>_outputs_memo`` character for character and reading its workspace slots (the plan replayed
    from ``start``, every call site of the full function numbered as there, ``nslot`` its end):
    the same values bit for bit in the same y slots. What the integrator calls inside a step,
    where only these outputs are read (their peaks); ``slots`` the outputs it writes. ``flags``:
    :func:`output_linear_flags` of the model."""
    nl = [o for o, f in zip(ir.outputs, flags) if f == 0]
    if not nl or len(nl) == len(ir.outputs):
        return None
    need_r, need_u = _nl_needs(ir, nl)
    plan = MemoPlan(ir, start=start)
    blocks = []
    for i, b in enumerate(ir.blocks):
        drop = frozenset(([] if i in need_r else [str(b.R)]) + ([] if i in need_u else [str(b.U)]))
        cases = []
        for cs in b.cases:        # as _block_ctx(ir, b, "out", memo=plan): the same slots
            lines = cse_lines([(str(b.R), cs.force), (str(b.U), cs.energy)],
                              "            " if b.mode_index is not None else "        ",
                              drop=drop, memo=plan, memo_full=True)
            _add_case(cases, cs, lines)
        blocks.append((i, b, cases, i in need_r or i in need_u))
    named, post = _output_lines(ir, lambda e: MemoPrinter(plan.sites([], [e])))
    if plan.nslot != nslot:
        raise AssertionError(f"outputs_nl_memo: the replayed memo plan ends at {plan.nslot}, not {nslot}")
    macros = {o.macro for o in nl}

    def mine(lines):
        return [ln for ln in lines if ln.strip().split(" = ", 1)[0][2:-1] in macros]
    out = []
    for i, b, cases, needed in blocks:
        lines = mine(post[i])
        if not needed and not lines:
            continue
        mode = f"d[{ir.modes[b.mode_index].macro}]" if b.mode_index is not None and needed else None
        out.append({"comment": b.comment, "mode": mode, "cases": cases if needed else [], "post": lines,
                    "pre": [f"        const double D = {c(b.D)};  /* deformation */",
                            f"        const double V = {c(b.V)};  /* deformation rate */",
                            "        (void)D; (void)V;"]})
    return {"blocks": out, "named": mine(named), "slots": [o.macro for o in nl],
            "R": [b.R for i, b in enumerate(ir.blocks) if i in need_r],
            "U": [b.U for i, b in enumerate(ir.blocks) if i in need_u]}


def param_checks(ir: ModelIR) -> list[dict]:
    """The topology's load-time checks on the user parameters, as C over ``p[]`` for
    ``<prefix>_check_params`` (meta.c.j2): every law parameter and mass in its declared domain
    (``ir.meta["param_checks"]``, expressions of the user parameters) and every parameter read
    only when the file is loaded at its load-time value, the rules ``simulate --set`` applies, so
    that a C program, the FMU or another solver refuses what bridgegen refuses."""
    U = ir.prefix.upper()
    user = ir.params[:ir.n_user_params]
    # the expressions are the language's text (expr.language_text, ir.param_checks), read back here
    syms = {e.name: sp.Symbol(f"p[{U}_{e.macro}]", real=True) for e in user}
    out = []
    for chk in ir.meta.get("param_checks", []):
        expr = parse_expr(chk["expr"], syms)
        out.append({"what": chk["what"], "text": chk["expr"], "c": c(expr), "cond": DOMAIN_C[chk["domain"]],
                    "must": DOMAIN_TEXT[chk["domain"]]})
    # a parameter read only at load (a constant of the FMU's modelDescription.xml) set anyway: a
    # run-time value would change nothing, so it is refused, as --set refuses it
    for e in user:
        why = ir.meta.get("frozen_params", {}).get(e.name)
        if why is not None:
            out.append({"what": f"parameter '{e.name}' (read only when the file is loaded: {why})",
                        "text": e.name, "c": f"p[{U}_{e.macro}]", "cond": f"v == {double_literal(float(e.default))}",
                        "must": f"its load-time value {float(e.default)!r} (a run-time value would change nothing)"})
    # a stiffness that alone holds a mass: at (or below its floor) the mass is unsupported, as the load refuses
    macro = {e.name: e.macro for e in user}
    floors = ir.meta.get("support_floors") or {}
    for n, q in (ir.meta.get("zero_mechanisms") or {}).items():
        if n in macro:
            floor = float(floors.get(n, 0.0))
            out.append({"what": f"parameter '{n}' (mass '{q}' held by it alone)", "text": n, "c": f"p[{U}_{macro[n]}]",
                        "cond": f"v > {double_literal(floor)}",
                        "must": f"above {floor:.3g} (else mass '{q}' is unsupported: a zero-frequency mode, the run "
                                "would drift)"})
    return out


def context(ir: ModelIR) -> dict:
    """The flat template context of one model. The caches of printed text and eliminated
    subexpressions (:data:`_PRINTED`, :data:`_CSE`) serve the functions of this one model and are
    emptied after it: a study building many layouts keeps no expressions of the earlier ones."""
    try:
        return _context(ir)
    finally:
        _PRINTED.clear()
        _CSE.clear()


def _context(ir: ModelIR) -> dict:
    P = ir.prefix
    U = P.upper()
    dims = ir.dims()

    def entries(lst, kind):
        return [{"index": i, "macro": e.macro, "name": e.name, "unit": e.unit, "doc": e.doc, "kind": e.kind}
                for i, e in enumerate(lst)]

    derived = [f"    p[{e.macro}] = {c(e.expr, e.macro)};" for e in ir.params[ir.n_user_params:]]
    init_state = [f"    x[{ir.states[i].macro}] = {c(v, ir.states[i].macro)};" for i, v in enumerate(ir.init_state)]

    rhs_blocks = [_block_ctx(ir, b, "rhs") for b in ir.blocks]
    out_blocks = [_block_ctx(ir, b, "out") for b in ir.blocks]
    rhs_tail = [f"    xdot[{ir.states[i].macro}] = x[{ir.states[j].macro}];" for i, j in ir.qdot]
    acc = _accel_lines(ir)
    acc_dyn = list(acc)             # the dynamic rhs: no input energy rate
    if ir.ein_index is not None:
        acc.append("    /* relative input energy [kN m/s] */")
        acc.extend(cse_lines([(f"xdot[{ir.states[ir.ein_index].macro}]", ir.ein_rate)], "    ", "e"))
    # outputs: element-local ones are written inside the blocks
    out_named, elem_out = _output_lines(ir)
    for i, blk in enumerate(out_blocks):
        blk["post"] = elem_out[i]
    rhs_dyn_blocks = [dict(_block_ctx(ir, b, "rhs", dynamic=True), post=[]) for b in ir.blocks]
    # the internal memo variants: one plan (slot numbering) each; none when no call qualifies
    plan_full, plan_dyn = MemoPlan(ir), MemoPlan(ir)
    pool_full, pool_dyn = ConstPool(ir), ConstPool(ir)
    memo_blocks = [dict(_block_ctx(ir, b, "rhs", memo=plan_full, pool=pool_full), post=[]) for b in ir.blocks]
    memo_dyn_blocks = [dict(_block_ctx(ir, b, "rhs", dynamic=True, memo=plan_dyn, pool=pool_dyn), post=[])
                       for b in ir.blocks]
    memo_accel = _accel_lines(ir, MemoPrinter({}, pool_full)) + acc[len(acc_dyn):]   # the input energy rate as in rhs
    memo_dyn_accel = _accel_lines(ir, MemoPrinter({}, pool_dyn))
    plan_out = MemoPlan(ir, start=max(plan_full.nslot, plan_dyn.nslot))
    memo_out_blocks, memo_named = _memo_outputs(ir, plan_out)
    # the workspace: the call sites' keys and values (rhs, then outputs), then each rhs memo
    # variant's block of parameter-only operands (ConstPool: a flag, then the values)
    nws = 2 * plan_out.nslot
    memo_base = nws
    memo_dyn_base = memo_base + (1 + len(pool_full.values) if pool_full.values else 0)
    if nws:
        nws = memo_dyn_base + (1 + len(pool_dyn.values) if pool_dyn.values else 0)
    energy_zero = [f"    xdot[{e.macro}] = 0.0;" for e in ir.states if e.kind == "energy"]
    n_dynamic = sum(1 for e in ir.states if e.kind != "energy")
    affine = affine_rates(ir)      # the memo variants check the other rates (see model.c.j2)
    if any(e.kind == "energy" for e in ir.states[:n_dynamic]):
        raise AssertionError(f"model '{ir.name}': an energy state before a dynamic one (ir.build puts them last)")
    for blk in rhs_blocks:
        blk["post"] = []
    force_blocks = [dict(blk, post=[]) for blk in out_blocks]

    guard_blocks, guard_needs_forces = _guard_blocks(ir)
    jump_cases = _jump_cases(ir)
    y_linear = output_linear_flags(ir)
    init_modes = _init_modes(ir)

    return {
        "name": P, "NAME": U, "title": ir.title, "hash": ir.model_hash(), "abi_version": ABI_VERSION,
        "dims": dims, "n_user_params": ir.n_user_params,
        "states": entries(ir.states, "x"), "modes": entries(ir.modes, "d"), "params": entries(ir.params, "p"),
        "inputs": entries(ir.inputs, "u"), "outputs": entries(ir.outputs, "y"),
        "guards": [{"index": g.index, "name": f"{next(b.label for b in ir.blocks if b.name == g.element)}"
                    f"#{g.slot}", "mode_index": g.mode_index} for g in ir.guards],
        "derived": derived, "init_state": init_state,
        "R": [b.R for b in ir.blocks], "Us": [b.U for b in ir.blocks],
        "rhs_blocks": rhs_blocks, "rhs_tail": rhs_tail, "accel": acc,
        "rhs_dyn_blocks": rhs_dyn_blocks, "accel_dyn": acc_dyn, "energy_zero": energy_zero, "n_dynamic": n_dynamic,
        "memo_blocks": memo_blocks, "memo_dyn_blocks": memo_dyn_blocks, "memo_out_blocks": memo_out_blocks,
        "memo_named": memo_named,
        "memo_accel": memo_accel, "memo_dyn_accel": memo_dyn_accel,
        "memo_consts": pool_full.values, "memo_dyn_consts": pool_dyn.values,
        "memo_base": memo_base, "memo_dyn_base": memo_dyn_base,
        "memo_check": [i for i in range(len(ir.states)) if i not in affine],
        "memo_dyn_check": [i for i in range(n_dynamic) if i not in affine],
        "nws": nws,
        "nl_out": _nl_outputs(ir, max(plan_full.nslot, plan_dyn.nslot), plan_out.nslot, y_linear),
        "out_blocks": out_blocks, "out_named": out_named,
        "guard_blocks": guard_blocks, "jump_cases": jump_cases, "init_modes": init_modes,
        "guard_needs_forces": guard_needs_forces, "force_blocks": force_blocks,
        "multi": ir.multi, "multi_flag": 1 if ir.multi else 0, "nsup": len(ir.supports),
        "support_names": list(ir.supports), "support_list": ", ".join(ir.supports),
        "n_named": sum(1 for o in ir.outputs if o.kind == "named"),
        "defaults": [repr(float(e.default)) for e in ir.params[:ir.n_user_params]],
        "y_linear": y_linear,
        "x_energy": [1 if e.kind == "energy" else 0 for e in ir.states],
        "g_linear": guard_linear_flags(ir),
        "abi_prototypes": abi.prototypes(P), "bind_prototypes": abi.prototypes(P, abi.BIND_FUNCTIONS),
        "checks": param_checks(ir),
    }


def environment() -> jinja2.Environment:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATE_DIR)), undefined=jinja2.StrictUndefined,
                             trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True,
                             autoescape=False)
    env.filters.update(escape.FILTERS)    # free text reaches the C only through these
    return env


# The uniformity rule of generator/motions/records.py (_uniform, _read_text_fast): a step may
# differ from the first by STEP_REL_TOL dt + STEP_ABS_TOL s. tests/test_emit.py checks that the
# driver and the Python reader accept and refuse the same records at this boundary.
from ..motions.records import (BARE_UNITS, DT_MAX, DT_MIN, OTHER_UNITS, PLAIN_PAIR_HEADER, PLAN_COMPONENTS,  # noqa: E402
                               RECORD_LIMIT, SI_UNITS, STEP_ABS_TOL, STEP_REL_TOL, TIME_LABELS, UNIT_LABELS,
                               UNIT_STOP_WORDS, UNIT_TOPIC_PREFIXES, UNIT_TOPIC_WORDS, UNIT_WORDS)   # (one home)


def driver_constants() -> dict[str, str]:
    """The Python CLI's limits that the generated driver ``main_<model>.c`` applies too (and the
    time labels of a record's header line)."""
    return {"g": repr(constants.G), "max_pga": double_literal(constants.MAX_PGA), "record_limit": str(int(RECORD_LIMIT)),
            "step_rel_tol": repr(STEP_REL_TOL), "step_abs_tol": repr(STEP_ABS_TOL),
            "dt_min": repr(DT_MIN), "dt_max": repr(DT_MAX), "time_labels": list(TIME_LABELS),
            "other_units": list(OTHER_UNITS), "unit_stop_words": list(UNIT_STOP_WORDS),
            "si_units": list(SI_UNITS), "unit_words": list(UNIT_WORDS), "bare_units": list(BARE_UNITS),
            "unit_labels": list(UNIT_LABELS), "unit_topic_words": list(UNIT_TOPIC_WORDS),
            "unit_topic_prefixes": list(UNIT_TOPIC_PREFIXES), "plan_components": list(PLAN_COMPONENTS),
            "plain_pair_header": PLAIN_PAIR_HEADER}


def render_files(ir: ModelIR) -> dict[str, str]:
    """Relative path -> file text of the C model folder."""
    env = environment()
    try:
        ctx = context(ir)
    except ExprError as exc:
        raise constant_error(ir, exc) from None
    P = ir.prefix
    files = {
        f"{P}.h": env.get_template("model.h.j2").render(**ctx),
        f"{P}.c": env.get_template("model.c.j2").render(**ctx),
        f"{P}_bind.c": env.get_template("bind.c.j2").render(**ctx),
        f"main_{P}.c": env.get_template("main.c.j2").render(**ctx, **driver_constants()),
        "CMakeLists.txt": env.get_template("CMakeLists.txt.j2").render(**ctx),
        f"{P}.json": json.dumps(ir.metadata(), indent=1, sort_keys=False) + "\n",
        "bg_integrator.h": (RUNTIME_DIR / "bg_integrator.h").read_text(),
        "bg_integrator.c": (RUNTIME_DIR / "bg_integrator.c").read_text(),
    }
    return files


def write_atomic(path: Path, text: str) -> None:
    """Atomic write of a generated file (:func:`generator.common.io.write_atomic`, not fsynced)."""
    _write_atomic(path, text, durable=False)


def write_folder(files: dict[str, str], out: Path) -> list[Path]:
    """Write ``files`` ({relative path: text}) under ``out``. A new folder appears whole or not
    at all: it is filled as a locked temporary beside it (:func:`generator.common.io.make_locked_tempdir`)
    and renamed into place, so an interrupted ``generate`` leaves no partial folder (a killed
    one leaves a temporary that the next write into the same parent removes). Into an
    existing folder each file is written atomically."""
    out = Path(out)
    if os.path.lexists(out):
        written = []
        for rel in sorted(files):
            p = out / rel
            write_atomic(p, files[rel])
            written.append(p)
        return written
    out.parent.mkdir(parents=True, exist_ok=True)
    remove_abandoned(out.parent, f".{out.name}.*.partial")
    try:
        part, fd = make_locked_tempdir(out.parent, f".{out.name}.", ".partial")
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror or str(exc), str(out)) from None
    try:
        for rel in sorted(files):
            try:
                write_atomic(part / rel, files[rel])
            except OSError as exc:      # named by the file the user asked for, not the temporary folder
                raise OSError(exc.errno, exc.strerror or str(exc), str(out / rel)) from None
        os.chmod(part, 0o777 & ~io_umask())
        os.rename(part, out)
    except BaseException:
        shutil.rmtree(part, ignore_errors=True)
        raise
    finally:
        os.close(fd)
    return [out / rel for rel in sorted(files)]

