"""The intermediate representation between the symbolic layer and the emitters.

Ordered index tables of the continuous states x, modes d, parameters p (user parameters
first, then derived constants that the model computes once from them), inputs u, guards g
and outputs y, plus the expression blocks of every function, all as sympy expressions in
*IR symbols* (``x[X_name]``, ``p[P_name]``, ...). The C emitter prints them, the CasADi
emitter translates them and :func:`evaluate` runs them in Python: the three backends read
one description.

State layout: ``[q (n), q' (n), internal element states, dissipated energy per dissipative
element, input energy]``; units m or rad, m/s or rad/s, the law's unit, kN m. Every energy state
comes after every other (dynamic) state, so that an integrator that leaves the energies out runs
its stage loops over a prefix of x (bg_model.x_energy flags them).
"""
from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass, field, fields, replace

import numpy as np
import sympy as sp

from ..describe.elements import (DELTA, DELTA_DOT, F_REQ, LAWS, NORMAL, NORMAL_ACTIVE, NORMAL_RATE, PARTNER_DOT, derived,
                                 partner_state, state)
from ..common.errors import TopologyError
from ..describe.bridge import COEFFICIENT_CHECK
from ..describe.expr import c_fragment, as_expr, language_text
from .mechanics import SymbolicModel, placeholder, vel
from ..build.meta import ABI_VERSION, RUNTIME_FIELDS
from ..describe.network import psym, qsym
from ..describe.source import axis_unit, unit_dims

LOCAL_D = sp.Symbol("D", real=True)
LOCAL_V = sp.Symbol("V", real=True)


cname = c_fragment     # a C identifier fragment from a display name


@dataclass(frozen=True)
class Entry:
    name: str
    unit: str = ""
    doc: str = ""
    default: float | None = None
    kind: str = ""
    macro: str = ""
    expr: sp.Expr | None = None        # derived parameters: expression of earlier parameters
    sym: sp.Symbol | None = None
    block: int | None = None           # element outputs: the index of their block in ModelIR.blocks


def expr_dims(e: sp.Expr, dims_of: dict) -> tuple | None:
    """The dimension (powers of t, m, s, as :func:`generator.describe.source.unit_dims`) of an
    expression of symbols whose dimensions ``dims_of`` gives (None: unknown): numbers are
    dimensionless, products add, numeric powers scale, a sum, a Piecewise, min and max need one
    dimension throughout, abs keeps it, any other function takes and gives a pure number. None
    where a symbol's dimension is unknown or the expression mixes dimensions."""
    def same(ds):
        ds = list(ds)
        if any(d is None for d in ds):
            return None
        return ds[0] if all(max(abs(a - b) for a, b in zip(d, ds[0])) < 1e-12 for d in ds) else None

    if e.is_number:                    # a number, pi, exp(1): no free symbol
        return (0.0, 0.0, 0.0)
    if e.is_Symbol:
        return dims_of.get(e)
    if e.is_Mul:
        ds = [expr_dims(a, dims_of) for a in e.args]
        return None if any(d is None for d in ds) else tuple(sum(c) for c in zip(*ds))
    if e.is_Pow:
        b, x = expr_dims(e.base, dims_of), e.exp
        if b is None:
            return None
        if x.is_Number:
            return tuple(float(x) * c for c in b)
        return (0.0, 0.0, 0.0) if b == (0.0, 0.0, 0.0) and expr_dims(x, dims_of) == (0.0, 0.0, 0.0) else None
    if e.is_Add or isinstance(e, (sp.Max, sp.Min)):
        return same(expr_dims(a, dims_of) for a in e.args)
    if isinstance(e, sp.Piecewise):
        return same(expr_dims(a.expr, dims_of) for a in e.args)
    if isinstance(e, sp.Abs):
        return expr_dims(e.args[0], dims_of)
    if isinstance(e, sp.Function):
        ok = all(expr_dims(a, dims_of) == (0.0, 0.0, 0.0) for a in e.args)
        return (0.0, 0.0, 0.0) if ok else None
    return None


# the units the derived constants most often have, by their dimension (t, m, s)
_NAMED_DIMS = {(1, 0, 0): "t", (1, 2, 0): "t m^2", (-1, 0, 0): "1/t", (-1, -2, 0): "1/(t m^2)", (1, 1, -2): "kN",
               (1, 2, -2): "kN m", (1, 0, -2): "kN/m", (1, 0, -1): "kN s/m", (1, 2, -1): "kN m s", (0, 1, 0): "m",
               (0, 0, 1): "s", (0, 0, -1): "1/s", (0, 1, -1): "m/s", (0, 1, -2): "m/s^2", (0, 0, 0): "-"}


def dims_unit(d: tuple) -> str:
    """A unit string of the dimension ``d`` (powers of t, m, s) in kN, m, s: a named one where
    there is one (t, kN/m, kN s/m, ...), else kN^a m^b s^c (t = kN s^2/m), read back by
    unit_dims to the same dimension."""
    key = tuple(round(c, 9) + 0.0 for c in d)
    for k, v in _NAMED_DIMS.items():
        if all(abs(a - b) < 1e-9 for a, b in zip(k, key)):
            return v
    T, M, S = key
    powers = [("kN", T), ("m", M - T), ("s", S + 2 * T)]
    num = [f"{u}^{p:g}" if p != 1 else u for u, p in powers if p > 1e-12]
    den = [f"{u}^{-p:g}" if p != -1 else u for u, p in powers if p < -1e-12]
    top = " ".join(num) or "1"
    return top if not den else f"{top}/{den[0]}" if len(den) == 1 else f"{top}/({' '.join(den)})"


@dataclass(frozen=True)
class Case:
    """One mode of one element: its force, state rates, dissipation rate, stored energy."""

    mode: int
    name: str
    force: sp.Expr
    rates: tuple[tuple[int, sp.Expr], ...]
    diss: sp.Expr | None
    energy: sp.Expr

    def written(self, sub: dict) -> Case:
        """This case with ``sub`` applied to its force, dissipation rate and energy."""
        return replace(self, force=self.force.xreplace(sub), energy=self.energy.xreplace(sub),
                       diss=self.diss.xreplace(sub) if self.diss is not None else None)


@dataclass(frozen=True)
class GuardCase:
    mode: int
    expr: sp.Expr
    event: str
    target: int
    resets: tuple[tuple[int, sp.Expr], ...]


@dataclass(frozen=True)
class GuardSlot:
    index: int
    element: str
    slot: int
    mode_index: int
    cases: tuple[GuardCase, ...]
    block: int = -1                    # the index of its element's block in ModelIR.blocks


@dataclass(frozen=True)
class Block:
    """The per-element code block shared by rhs and outputs."""

    name: str
    label: str
    law: str
    comment: str
    D: sp.Expr
    V: sp.Expr
    ground_rate: sp.Expr
    mode_index: int | None
    cases: tuple[Case, ...]
    R: sp.Symbol
    U: sp.Symbol
    init_mode: sp.Expr | None
    freq: sp.Expr | None = None       # constraint laws: the force that keeps Delta'' = 0
    diss_state: int | None = None     # x index of its dissipated energy (None: not tracked)


@dataclass(frozen=True)
class ModelIR:
    """The lowered model, built once by :func:`build` and never changed after (frozen; its
    tables are tuples). The fields of its run-time view (:data:`generator.build.meta.RUNTIME_FIELDS`,
    what :class:`generator.build.meta.MetaIR` reads back from the metadata JSON) come first."""

    name: str
    title: str
    n_user_params: int
    multi: bool
    supports: tuple[str, ...]
    states: tuple[Entry, ...]
    modes: tuple[Entry, ...]
    params: tuple[Entry, ...]
    inputs: tuple[Entry, ...]
    outputs: tuple[Entry, ...]
    meta: dict
    guards: tuple[GuardSlot, ...]
    blocks: tuple[Block, ...]
    accel: tuple[tuple[int, sp.Expr], ...]    # x index -> q'' expression (R symbols, p, u)
    qdot: tuple[tuple[int, int], ...]         # x index of q -> x index of q'
    ein_rate: sp.Expr
    init_state: tuple[sp.Expr, ...]           # of p
    n_coords: int
    ein_index: int | None                     # x index of the input energy (None: no energy states)
    _sstr_memo: dict = field(default_factory=dict, repr=False, compare=False)   # see _sstr

    @property
    def prefix(self) -> str:
        return self.name

    def dims(self) -> dict[str, int]:
        return {"nx": len(self.states), "nd": len(self.modes), "np": len(self.params),
                "nu": len(self.inputs), "ng": len(self.guards), "ny": len(self.outputs)}

    def symbol_table(self) -> dict[sp.Symbol, tuple[str, int]]:
        tab = {}
        for kind, lst in (("x", self.states), ("d", self.modes), ("p", self.params), ("u", self.inputs)):
            for i, e in enumerate(lst):
                tab[e.sym] = (kind, i)
        return tab

    def guard_mode_index(self) -> list[int]:
        return [g.mode_index for g in self.guards]

    def event_names(self) -> dict[tuple[int, int], str]:
        """(guard index, mode before) -> '<element label>.<event>'."""
        labels = {b.name: b.label for b in self.blocks}
        out = {}
        for g in self.guards:
            for c in g.cases:
                out[(g.index, c.mode)] = f"{labels[g.element]}.{c.event}"
        return out

    # --- serialisation -------------------------------------------------------------
    def _sstr(self, e) -> str:
        """sympy's string of an expression, memoised: the JSON is built for the hash and for the
        metadata, and printing large sums is the cost of a 200-span model."""
        memo = self._sstr_memo
        out = memo.get(e)
        if out is None:
            out = memo[e] = sp.sstr(e)
        return out

    def to_json_dict(self, with_defaults: bool = True) -> dict:
        sstr = self._sstr

        def ent(e: Entry):
            d = {"name": e.name, "unit": e.unit, "kind": e.kind}
            if e.doc:
                d["doc"] = e.doc
            if with_defaults and e.default is not None:
                d["default"] = e.default
            if e.expr is not None:
                d["expr"] = sstr(e.expr)
            return d
        return {
            "abi_version": ABI_VERSION,
            "name": self.name,
            "title": self.title,
            "dims": self.dims(),
            "n_user_params": self.n_user_params,
            "excitation": "multi" if self.multi else "uniform",
            "supports": list(self.supports),
            "states": [ent(e) for e in self.states],
            "modes": [{**ent(e), "values": e.doc.split(",") if e.doc else []} for e in self.modes],
            "params": [ent(e) for e in self.params],
            "inputs": [ent(e) for e in self.inputs],
            "guards": [{"index": g.index, "element": g.element, "slot": g.slot, "mode_index": g.mode_index,
                        "cases": [{"mode": c.mode, "event": c.event, "target": c.target,
                                   "expr": sstr(c.expr)} for c in g.cases]} for g in self.guards],
            "outputs": [ent(e) for e in self.outputs],
            "elements": [{"name": b.name, "label": b.label, "law": b.law,
                          "deformation": sstr(b.D), "mode_index": b.mode_index,
                          "modes": [{"mode": c.mode, "name": c.name, "force": sstr(c.force),
                                     "rates": [[i, sstr(r)] for i, r in c.rates],
                                     "energy": sstr(c.energy)} for c in b.cases]} for b in self.blocks],
            "accelerations": [[i, sstr(e)] for i, e in self.accel],
            "input_energy_rate": sstr(self.ein_rate),
        }

    def model_hash(self) -> str:
        """sha256 of the canonical IR without parameter defaults (a parameter change keeps the hash)."""
        s = json.dumps(self.to_json_dict(with_defaults=False), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(s.encode()).hexdigest()

    def metadata(self) -> dict:
        d = self.to_json_dict(with_defaults=True)
        d["model_hash"] = self.model_hash()
        d["meta"] = self.meta
        return d


# the run-time view reads these fields back from the metadata (generator.build.meta.MetaIR)
assert set(RUNTIME_FIELDS) <= {f.name for f in fields(ModelIR)}, "ModelIR lacks a field of MetaIR"


def _constraint_forces(pairs, constraints, sm, coords, n, psub, gsub, inv_of):
    """Replace F_REQ in every constraint block by the force that keeps its Delta'' at zero with
    all the other forces present, and put the constraint blocks last (they read the others' R)."""
    owners: dict[str, str] = {}
    for name, em in constraints.items():
        for q in em.B:
            if q in owners:
                raise TopologyError(f"elements '{owners[q]}' and '{name}' both use exact stick/slip friction on "
                                    f"'{q}': coupled stick constraints are not supported yet (use 'friction')",
                                    sm.network.name)
            owners[q] = name
    a_of_v = {}
    for s in sm.supports:
        a, v, _ = sm.ground[s]
        a_of_v[v] = a
    out_pairs = [p for p in pairs if p[0].name not in constraints]
    coord_index = {q: i for i, q in enumerate(coords)}
    for b, em in pairs:
        if b.name not in constraints:
            continue
        num = sp.Integer(0)
        Sw = sp.Integer(0)
        for q, c in em.B.items():
            k = coord_index[q]
            c = c.xreplace(psub)
            m = sm.network.masses[k]
            a_k = sp.Integer(0)
            for s in sm.supports:
                if sm.load[s][k] != 0:
                    a_k -= (sm.load[s][k] / m.value).xreplace(psub) * gsub[sm.ground[s][0]]
            others = sp.Integer(0)
            for b2, em2 in pairs:
                if b2.name != b.name and q in em2.B:
                    others += em2.B[q].xreplace(psub) * b2.R
            num += c * (a_k - inv_of(k) * others)
            Sw += c**2 * inv_of(k)
        gacc = as_expr(em.ground_rate).xreplace(a_of_v).xreplace(gsub)
        freq = (num + gacc) / Sw
        out_pairs.append((replace(b, cases=tuple(cs.written({F_REQ: freq}) for cs in b.cases), freq=freq), em))
    return out_pairs


def _no_heaviside(e: sp.Expr) -> sp.Expr:
    """Derivatives of Min/Max produce Heaviside; print it as a step (1 for a positive argument)."""
    return e.replace(sp.Heaviside, lambda *a: sp.Piecewise((1, sp.Gt(a[0], 0)), (0, True)))


def _reads(lm, *syms) -> bool:
    """True when a law's forces, rates, energies, guards or initial-mode rule read any of ``syms``."""
    exprs = [*lm.force, *(r for m in lm.rates for r in m), *lm.energy, lm.init_mode,
             *(g.expr for slot in lm.guards for g in slot if g is not None),
             *(r for slot in lm.guards for g in slot if g is not None for r in g.resets.values())]
    return any(as_expr(e).free_symbols & set(syms) for e in exprs)


def param_checks(net) -> list[dict]:
    """The domain of every law parameter and mass that depends on user parameters, as data
    (expression text over user parameter names, the domain key of elements.DOMAINS), so a
    compiled model re-checks them on every run-time parameter vector without sympy."""
    out, seen = [], set()
    for m in net.masses:
        if m.value.free_symbols:
            out.append({"what": f"mass of {m.name}", "expr": language_text(m.value), "domain": ">0"})
    # a network deformation's coefficients next (bridge._check_coefficients): a zero one makes the
    # carried mass m / b^2 of a law's damping ratio infinite, and its c NaN, a message that names
    # the law and not the deformation
    out.extend(dict(c) for c in net.run_checks if c["what"].startswith(COEFFICIENT_CHECK))
    for el in net.elements:
        specs = {p.name: p for p in LAWS[el.law].params}
        for k, v in el.params:
            spec = specs.get(k)
            if spec is None or not v.free_symbols or spec.domain == "finite":
                continue
            key = (el.law_name or el.name, k, sp.sstr(v))
            if key in seen:
                continue
            seen.add(key)
            out.append({"what": f"{k} ({spec.doc}) of law '{el.law_name or el.law}' ({el.display})",
                        "expr": language_text(v), "domain": spec.domain})
    seen_rc = {(c["expr"], c["domain"]) for c in out if c["what"].startswith(COEFFICIENT_CHECK)}
    for c in net.run_checks:
        k = (c["expr"], c["domain"])
        if k not in seen_rc:
            seen_rc.add(k)
            out.append(dict(c))
    return out


def period_span(sm: SymbolicModel) -> list[float] | None:
    """[shortest, longest] finite natural period (s, 3 significant digits) of the linearised model at
    the file's values, or None when there is none (a rigid-body mode only) or the modal analysis refuses the model."""
    try:
        T = [float(t) for t in sm.modal(rigid=True)[0] if math.isfinite(t)]
    except (TopologyError, ValueError, np.linalg.LinAlgError):
        return None
    # 3 significant digits: the metadata (and the model hash) must not follow LAPACK's last bits
    return [float(f"{min(T):.3g}"), float(f"{max(T):.3g}")] if T else None


def build(sm: SymbolicModel, energy: bool = True) -> ModelIR:
    """Build the IR of a derived model. ``energy=False`` leaves out the energy states.

    The steps, in the order that fixes every index (and so the generated code):
    coordinate states, user parameters, ground inputs, element blocks (each binds its law to
    parameter slots, adds its internal, mode and dissipated-energy entries, its cases and
    guards), constraint forces, the energy states (after every other state), accelerations,
    initial state, outputs, links of guards to blocks (:class:`_Lowering`)."""
    lw = _Lowering(sm, energy)
    lw.coordinate_states()
    lw.user_params()
    lw.ground_inputs()
    lw.energy_base = 2 * sm.n + sum(len(em.law.states) for em in sm.elements)
    for em in sm.elements:
        lw.element_block(em)
    lw.constraint_forces()
    lw.input_energy_state()
    lw.accelerations()
    lw.normal_rates()
    lw.initial_state()
    lw.outputs()
    lw.link_guards()
    return lw.finish()


class _Lowering:
    """The state of one IR build; each method is one named step of :func:`build`."""

    def __init__(self, sm: SymbolicModel, energy: bool):
        self.sm, self.net, self.energy = sm, sm.network, energy
        self.n, self.coords = sm.n, sm.coords
        self.coord_index = {q: i for i, q in enumerate(self.coords)}
        self.macros: dict[str, Entry] = {}
        self.state_index: dict = {}          # x symbol -> its index in the state table
        self.states: list[Entry] = []
        self.energy_states: list[Entry] = []    # dissipated energies, appended to states after every element
        self.energy_base = 0                    # x index of the first energy state (set by build)
        self.params: list[Entry] = []
        self._dims_of: dict | None = None          # p slot -> the dimension of its unit (_unit_of)
        self.rotations = {m.name for m in self.net.masses if m.kind == "rotation"}
        self.inputs: list[Entry] = []
        self.modes: list[Entry] = []
        self.outputs_: list[Entry] = []
        self.blocks: list[Block] = []
        self.guards: list[GuardSlot] = []
        self.state_init: dict[int, sp.Expr] = {}        # x index -> initial value (network symbols)
        self.constraints: dict[str, object] = {}        # element name -> its ElementModel (exact friction)
        self.pairs: list = []                           # (block, element model), in block order
        self.psub: dict = {}                            # network parameter symbol -> p slot
        self.gsub: dict = {}                            # ground-motion symbol -> u slot
        self.xsub: dict = {}                            # coordinate / velocity symbol -> x slot
        self.derived_cache: dict[str, sp.Symbol] = {}
        self.damping_of: dict[str, list[sp.Expr]] = {}  # element name -> its dashpot's force per mode
        self.states_of: dict[str, dict[str, sp.Symbol]] = {}   # element name -> {its law's state: x symbol}
        self.reset_sub: dict[str, dict] = {}            # element name -> {R of its normal: that force written out}
        self.normal_rate: dict = {}                     # Rdot_<normal> -> (its block, its force written out)
        self.used_names: set[str] = {p.name for p in self.net.params}
        self.n_user = 0
        self.ein_idx: int | None = None
        self.accel: list[tuple[int, sp.Expr]] = []
        self.ein = sp.Integer(0)
        self.init_state: list[sp.Expr] = []

    # --- tables -----------------------------------------------------------------------
    def mk(self, space: str, lst: list[Entry], name: str, **kw) -> Entry:
        """A new index-table entry. Its C macro is unique: derived constants live in their own
        space (``PD_``, so that they never meet a user parameter ``P_``) and are numbered on a
        clash among themselves; any other clash (two names that sanitise alike) is refused."""
        derived_slot = kw.get("kind") == "derived"
        macro = f"{'PD' if derived_slot else space.upper()}_{cname(name)}"
        if derived_slot:
            base, i = macro, 2
            while macro in self.macros:
                macro, i = f"{base}_{i}", i + 1
        elif macro in self.macros:
            other = self.macros[macro]
            raise TopologyError(f"'{other.name}' ({other.doc or other.kind}) and '{name}' "
                                f"({kw.get('doc') or kw.get('kind', space)}) would both be the C identifier "
                                f"{macro}; rename one", self.net.source or self.net.name)
        e = Entry(name=name, macro=macro, sym=sp.Symbol(f"{space}[{macro}]", real=True), **kw)
        self.macros[macro] = e
        if space == "x":
            self.state_index[e.sym] = len(lst) + (self.energy_base if lst is self.energy_states else 0)
        lst.append(e)
        return e

    def _unit_of(self, e: sp.Expr) -> str:
        """The unit of a derived constant ``e`` (in p slots) from the declared units of the
        parameters it reads (:func:`expr_dims`), '' where one of them has none or the expression
        mixes dimensions (red team: a pounding law's C, a friction's F and c had no unit in the
        header, the JSON and m_unit)."""
        if self._dims_of is None or len(self._dims_of) != len(self.params):
            self._dims_of = {ent.sym: unit_dims(ent.unit) if ent.unit.strip() else None for ent in self.params}
        d = expr_dims(e, self._dims_of)
        return "" if d is None else dims_unit(d)

    def to_param(self, expr: sp.Expr, name: str, unit: str = "", alt: str | None = None) -> sp.Expr:
        """Parameter expression -> a p symbol (plain parameter), a number, or a derived slot.

        Derived slots are named after the law instance (``pier.c``) when that name is free,
        else after the element (``pier_P1.c``); equal expressions share one slot."""
        e = as_expr(expr).xreplace(self.psub)
        if e.is_Number or e.is_Symbol:
            return e
        key = sp.srepr(e)
        if key not in self.derived_cache:
            if alt and alt not in self.used_names:
                name = alt
            self.used_names.add(name)
            ent = self.mk("p", self.params, name, unit=unit or self._unit_of(e), kind="derived", expr=e,
                          doc=f"derived: {sp.sstr(as_expr(expr))}")
            self.derived_cache[key] = ent.sym
        return self.derived_cache[key]

    def inv_of(self, i: int) -> sp.Expr:
        """1 / mass of coordinate i, as a derived slot (1/t or 1/(t m^2))."""
        m = self.net.masses[i]
        return self.to_param(1 / m.value, f"inv_{m.value}" if m.value.is_Symbol else f"inv_mass_{m.name}",
                             "1/t" if m.kind == "translation" else "1/(t m^2)")

    # --- the steps ----------------------------------------------------------------------
    def coordinate_states(self) -> None:
        """x = [q (m or rad), q' (m/s or rad/s), ...]."""
        for m in self.net.masses:
            self.mk("x", self.states, m.name, unit="rad" if m.kind == "rotation" else "m", kind="q", doc=m.label)
        for m in self.net.masses:
            self.mk("x", self.states, f"{m.name}_dot", unit="rad/s" if m.kind == "rotation" else "m/s",
                    kind="v", doc=f"velocity of {m.name}")
        n = self.n
        self.xsub = {qsym(q): self.states[i].sym for i, q in enumerate(self.coords)}
        self.xsub.update({vel(q): self.states[n + i].sym for i, q in enumerate(self.coords)})

    def user_params(self) -> None:
        frozen = dict(self.net.frozen or ())    # read only at load (a law's derived constant): changing
        for p in self.net.params:               # it in p does nothing, so it is not labelled "user"
            kind = "load_time" if p.name in frozen else "user"
            doc = p.doc if kind == "user" else f"{p.doc}; {frozen[p.name]}".strip("; ")
            self.mk("p", self.params, p.name, unit=p.unit, doc=doc, default=p.value, kind=kind)
        self.n_user = len(self.params)
        self.psub = {psym(p.name): self.params[i].sym for i, p in enumerate(self.net.params)}

    def ground_inputs(self) -> None:
        """u = [a_g] (uniform) or [a_s..., v_s..., u_s...] (multi-support)."""
        sm = self.sm
        for s in sm.supports:
            a = sm.ground[s][0]
            self.gsub[a] = self.mk("u", self.inputs, str(a), unit="m/s^2", kind="acceleration",
                                   doc=f"ground acceleration ({s})").sym
        if sm.multi:
            for k, unit, kind in ((1, "m/s", "velocity"), (2, "m", "displacement")):
                for s in sm.supports:
                    sym = sm.ground[s][k]
                    self.gsub[sym] = self.mk("u", self.inputs, str(sym), unit=unit, kind=kind,
                                             doc=f"ground {kind} ({s})").sym

    def element_block(self, em) -> None:
        """One element: its law bound to the parameter slots, its table entries, its block."""
        el = em.element
        ename = el.name
        lname = el.law_name or ename
        lm = em.law            # built once, by mechanics; bound here to the parameter slots
        loc: dict[sp.Symbol, sp.Expr] = dict(self.psub)
        # a compound parameter is in its law's declared unit (the law's formulas read it so), its
        # rotational counterpart where the element's deformation is a rotation: not the dimension of
        # the builder's expression, whose numbers may hide a unit (a review: the Caltrans backfill's
        # k = Ki w h / 1.7, 1.7 in m, read as kN; an exponent fitted in mm as kN/m^0.04)
        specs = {ps.name: ps.unit for ps in LAWS[el.law].params} if el.law in LAWS else {}
        rot = bool(el.deformation) and all(q in self.rotations for q, _ in el.deformation)
        for k, _ in el.params:          # compound parameters: a derived slot each (in their order)
            ph = placeholder(k)
            if ph in em.binding:
                unit = axis_unit(specs.get(k, ""), rot)
                loc[ph] = self.to_param(em.binding[ph], f"{ename}.{k}", unit=unit if unit_dims(unit) is not None else "",
                                        alt=f"{lname}.{k}")
        for dname, dexpr in lm.derived.items():
            loc[derived(dname)] = self.to_param(as_expr(dexpr).xreplace(loc), f"{ename}.{dname}",
                                                alt=f"{lname}.{dname}")
        st = {}
        for sname, sunit, sinit in lm.states:
            ent = self.mk("x", self.states, f"{ename}.{sname}", unit=sunit, kind="internal",
                          doc=f"{lm.law} state {sname} of {el.display}")
            st[state(sname)] = ent.sym
            self.state_init[len(self.states) - 1] = as_expr(sinit).xreplace(loc)
        mode_index = None
        if len(lm.modes) > 1:
            self.mk("d", self.modes, ename, kind="mode", doc=",".join(lm.modes))
            mode_index = len(self.modes) - 1
        D = em.deformation().xreplace(self.xsub).xreplace(self.gsub).xreplace(self.psub)
        V = em.deformation_rate().xreplace(self.xsub).xreplace(self.gsub).xreplace(self.psub)
        gr = em.ground_rate.xreplace(self.xsub).xreplace(self.gsub)     # an exact contact's: its normal turns

        normal = el.option("normal")        # a friction law's contact: its force, built before this one
        init_sub: dict = {}
        if normal is None and _reads(lm, NORMAL, NORMAL_ACTIVE, NORMAL_RATE):
            raise TopologyError(f"element '{el.display}': law '{lm.law}' is the tangential law of a contact point in "
                                "plan (plan.corner_friction), which reads the force of its contact; here it has no "
                                "contact", self.net.source or self.net.name, f"laws.{lname}" if el.law_name else None)
        if normal is not None:
            nb = next((b for b in self.blocks if b.name == normal), None)
            if nb is None:
                raise TopologyError(f"element '{el.display}': its normal force element '{normal}' is not an element "
                                    "listed before it", self.net.source or self.net.name)
            loc[NORMAL] = nb.R
            if _reads(lm, NORMAL_ACTIVE, NORMAL_RATE) or any(NORMAL in as_expr(r).free_symbols for sl in lm.guards
                                                              for g in sl if g is not None for r in g.resets.values()):
                active, active0, written = self._normal_of(el, nb)
                loc[NORMAL_ACTIVE] = active
                loc[NORMAL_RATE] = sp.Symbol(f"Rdot_{normal}", real=True)   # written out after the accelerations
                init_sub = {NORMAL_ACTIVE: active0}
                self.reset_sub[ename] = {nb.R: written}
                self.normal_rate[loc[NORMAL_RATE]] = (nb, written)
        self.states_of[ename] = {sname: st[state(sname)] for sname, _, _ in lm.states}
        loc.update(self._partner(el, lm))

        def localise(e: sp.Expr) -> sp.Expr:
            return as_expr(e).xreplace(loc).xreplace(st).xreplace({DELTA: LOCAL_D, DELTA_DOT: LOCAL_V})

        diss_idx = None
        if lm.dissipative and self.energy:
            ent = self.mk("x", self.energy_states, f"{ename}.dissipated", unit="kN m", kind="energy",
                          doc=f"energy dissipated by {el.display}")
            diss_idx = self.state_index[ent.sym]
            self.state_init[diss_idx] = sp.Integer(0)
        cases = self._cases(lm, st, localise, diss_idx is not None)
        if lm.damping is not None and not lm.constraint:
            self.damping_of[ename] = [localise(e) for e in lm.damping]
        self._guards(em, lm, st, localise, mode_index, diss_idx)
        init_mode = localise(as_expr(lm.init_mode).xreplace(init_sub)) if mode_index is not None else None
        rot = len(em.B) == 1 and self.net.mass(next(iter(em.B))).kind == "rotation"
        units = "Delta rad, R kN m" if rot else "Delta m, R kN"
        comment = f"{el.display}: {lm.law} on Delta = {sp.sstr(em.deformation())} [{units}]"
        self.blocks.append(Block(ename, el.display, lm.law, comment, D, V, gr, mode_index, tuple(cases),
                                 sp.Symbol(f"R_{ename}", real=True), sp.Symbol(f"U_{ename}", real=True), init_mode,
                                 diss_state=diss_idx))
        self.pairs.append((self.blocks[-1], em))
        if lm.constraint:
            self.constraints[ename] = em

    def _normal_of(self, el, nb: Block) -> tuple[sp.Expr, sp.Expr, sp.Expr]:
        """What a law reads of its normal element ``nb`` (option ``normal``) beyond its force R, in IR
        symbols: whether it touches (1 in a mode whose force is not identically 0, else 0: from its
        mode, and from its initial-mode rule for the initial mode) and its force written out per mode
        (for a jump, which computes no forces, and for the force's rate)."""
        src = self.net.source or self.net.name
        full = {LOCAL_D: nb.D, LOCAL_V: nb.V}
        forces = [cs.force.xreplace(full) for cs in nb.cases]
        if any(s.name.startswith(("R_", "F_req")) for f in forces for s in f.free_symbols):
            raise TopologyError(f"element '{el.display}': its normal element '{nb.name}' has a force that reads other "
                                "elements' forces (a contact law is needed there)", src)
        accel = {self.gsub[self.sm.ground[s][0]] for s in self.sm.supports}
        if any(s in accel for f in forces for s in f.free_symbols):
            raise TopologyError(f"element '{el.display}': its normal element '{nb.name}' has a force that reads a ground "
                                "acceleration, whose rate is not known (a contact law is needed there)", src)
        zero = [cs.mode for cs in nb.cases if cs.force == 0]
        if nb.mode_index is None:
            c = sp.Integer(0 if zero else 1)
            return c, c, forces[0]
        dsym = self.modes[nb.mode_index].sym

        def touching(m):
            return sp.Piecewise((0, sp.Or(*[sp.Eq(m, z) for z in zero])), (1, True)) if zero else sp.Integer(1)
        written = sp.Piecewise(*[(f, sp.Eq(dsym, cs.mode)) for cs, f in zip(nb.cases[:-1], forces)], (forces[-1], True))
        return touching(dsym), touching(nb.init_mode.xreplace(full)), written

    def normal_rates(self) -> None:
        """``Rdot_<normal>`` in the guards (a stick/slip contact's plastic slip rate reads the rate of its
        normal force): that force's total time derivative, sum over the states of dR/dx x', with x' the
        velocities, the accelerations (which read every element's force: the guards compute the forces
        first) and the normal element's own state rates in its mode."""
        if not self.normal_rate:
            return
        n = self.n
        accel = dict(self.accel)
        ground = {}             # multi-support: a support's displacement moves at its velocity, that at its acceleration
        if self.sm.multi:
            for s in self.sm.supports:
                a, v, d = (self.gsub[g] for g in self.sm.ground[s][:3])
                ground.update({d: v, v: a})
        sub = {}
        for sym, (nb, written) in self.normal_rate.items():
            rate = {i: self.states[n + i].sym for i in range(n)}
            rate.update(accel)
            for cs in nb.cases:
                for xi, r in cs.rates:
                    rate.setdefault(xi, {})[cs.mode] = r.xreplace({LOCAL_D: nb.D, LOCAL_V: nb.V})
            terms = [sp.diff(written, g) * r for g, r in ground.items() if g in written.free_symbols]
            for s in sorted(written.free_symbols, key=str):
                xi = self.state_index.get(s)
                if xi is None or xi not in rate:
                    continue
                r = rate[xi]
                if isinstance(r, dict):          # an internal state of the normal element: its rate in its mode
                    dsym = self.modes[nb.mode_index].sym
                    r = sp.Piecewise(*[(v, sp.Eq(dsym, m)) for m, v in r.items()], (0, True))
                terms.append(sp.diff(written, s) * r)
            sub[sym] = _no_heaviside(sp.Add(*terms))
        self.guards = [replace(g, cases=tuple(replace(gc, expr=gc.expr.xreplace(sub)) for gc in g.cases))
                       for g in self.guards]

    def dissipated(self, b: Block, em) -> sp.Expr:
        """The energy dissipated by block ``b`` (kN m): its dissipation state, less its stored energy U for
        a law whose state integrates the work (LawModel.work_dissipation)."""
        x = self.states[b.diss_state].sym
        return x - b.U if em.law.work_dissipation else x

    def _partner(self, el, lm) -> dict:
        """The law-local symbols of the element option ``partner`` (the other direction of one
        bearing, docs/plan.md section 4b): the partner's deformation rate, and its internal states
        (its block built before this one). Without the option the partner's rate is 0."""
        name = el.option("partner")
        if name is None:
            return {PARTNER_DOT: sp.Integer(0)}
        src = self.net.source or self.net.name
        other = next((em for em in self.sm.elements if em.name == name), None)
        if other is None or name == el.name:
            raise TopologyError(f"element '{el.display}': its partner '{name}' is not another element", src)
        if other.element.law != el.law or other.element.option("partner") != el.name:
            raise TopologyError(f"element '{el.display}': its partner '{name}' is not the other direction of the "
                                f"same bearing (a '{el.law}' element naming '{el.name}' as its partner)", src)
        if (el.option("component") or "x") == (other.element.option("component") or "x"):
            raise TopologyError(f"element '{el.display}': it and its partner '{name}' are both component "
                                f"'{el.option('component') or 'x'}' (one is x, the other y)", src)
        rate = other.deformation_rate().xreplace(self.xsub).xreplace(self.gsub).xreplace(self.psub)
        out = {PARTNER_DOT: rate}
        exprs = [*lm.force, *(r for m in lm.rates for r in m), *lm.energy, *(lm.power or ()), lm.init_mode,
                 *(g.expr for slot in lm.guards for g in slot if g is not None)]
        used = {s for e in exprs for s in as_expr(e).free_symbols if s.name.startswith("zp__")}
        if used and name not in self.states_of:
            raise TopologyError(f"element '{el.display}': its partner '{name}', whose states it reads, must be "
                                "listed before it", src)
        out.update({partner_state(n): x for n, x in self.states_of.get(name, {}).items()})
        return out

    def _cases(self, lm, st, localise, with_diss: bool) -> list[Case]:
        """Force, state rates, stored energy and (with the energy states) dissipation rate of each mode."""
        cases = []
        for mi, mname in enumerate(lm.modes):
            f = localise(lm.force[mi])
            rates = tuple((self.state_index[st[state(sn)]], localise(lm.rates[mi][si]))
                          for si, (sn, _, _) in enumerate(lm.states))
            U = localise(lm.energy[mi])
            diss = None
            if with_diss:
                # dissipation rate = R V - dU/dt, dU/dt = dU/dD V + sum dU/dz z'
                dU = sp.diff(U, LOCAL_D) * LOCAL_V
                for (xi, r) in rates:
                    dU += sp.diff(U, self.states[xi].sym) * r
                power = f * LOCAL_V if lm.power is None else localise(lm.power[mi])
                diss = power if lm.work_dissipation else power - dU   # work: the outputs subtract U
                diss = sp.expand(diss) if diss.count_ops() < 40 else diss
                diss = _no_heaviside(diss)
            cases.append(Case(mi, mname, f, rates, diss, U))
        return cases

    def _guards(self, em, lm, st, localise, mode_index, diss_idx=None) -> None:
        """The element's guard slots: per mode its guard, event, target mode and resets (a
        releasing guard, :attr:`Guard.release`, adds the stored energy it drops to the element's
        dissipated energy ``diss_idx``)."""
        n = self.n
        for si, slot in enumerate(lm.guards):
            gcases = []
            for mi, gd in enumerate(slot):
                if gd is None:
                    continue
                rsub = self.reset_sub.get(em.name, {})     # a jump computes no forces: the normal's written out
                resets = [(self.state_index[st[state(sn)]], localise(rexpr).xreplace(rsub))
                          for sn, rexpr in gd.resets.items()]
                if gd.project:
                    # v <- v - M^-1 B^T (B M^-1 B^T)^-1 Delta': the smallest (momentum-conserving) change
                    # (B = dDelta/dq at the current q for an exact deformation)
                    G = self.gradient(em)
                    Sw = sum((c ** 2 * self.inv_of(self.coord_index[q]) for q, c in G.items()), sp.Integer(0))
                    for q, c in G.items():
                        k = self.coord_index[q]
                        resets.append((n + k, self.states[n + k].sym - self.inv_of(k) * c * LOCAL_V / Sw))
                if gd.release and diss_idx is not None:
                    after = {self.states[xi].sym: e for xi, e in resets}      # the resets are simultaneous
                    drop = localise(lm.energy[mi]) - localise(lm.energy[gd.target]).xreplace(after)
                    if drop != 0:
                        resets.append((diss_idx, self.state_sym(diss_idx) + drop))
                gcases.append(GuardCase(mi, localise(gd.expr), gd.event, gd.target, tuple(resets)))
            self.guards.append(GuardSlot(len(self.guards), em.name, si,
                                         mode_index if mode_index is not None else -1, tuple(gcases)))

    def state_sym(self, i: int) -> sp.Symbol:
        """The x symbol of state index ``i`` (an energy state included before it joins the table)."""
        return self.states[i].sym if i < len(self.states) else self.energy_states[i - self.energy_base].sym

    def gradient(self, em) -> dict:
        """dDelta/dq of an element in IR symbols (parameters in p slots; an exact deformation's
        gradient also in the x slots of the coordinates)."""
        if em.exact is None:
            return {q: c.xreplace(self.psub) for q, c in em.B.items()}
        return {q: c.xreplace(self.xsub).xreplace(self.gsub).xreplace(self.psub) for q, c in em.gradient().items()}

    def constraint_forces(self) -> None:
        """Exact-friction blocks: F_REQ written out, the blocks moved last (see _constraint_forces)."""
        if not self.constraints:
            return
        if any(em.exact is not None for em in self.sm.elements):
            raise TopologyError("exact stick/slip friction (a constraint law) with exact kinematics is not supported "
                                "(its stick force takes a constant B): set small_rotations = true or use 'friction'",
                                self.net.source or self.net.name, "model.small_rotations")
        self.pairs = _constraint_forces(self.pairs, self.constraints, self.sm, self.coords, self.n, self.psub,
                                        self.gsub, self.inv_of)
        freq_of = {b.name: b.freq for b, _ in self.pairs if b.name in self.constraints}
        self.guards = [replace(g, cases=tuple(replace(gc, expr=gc.expr.xreplace({F_REQ: freq_of[g.element]}))
                                              for gc in g.cases)) if g.element in freq_of else g
                       for g in self.guards]
        self.blocks = [b for b, _ in self.pairs]

    def input_energy_state(self) -> None:
        """The energy states after every dynamic state: the dissipated energies, then the input energy."""
        assert len(self.states) == self.energy_base, "an element added a state outside element_block"
        self.states.extend(self.energy_states)
        if self.energy:
            self.ein_idx = len(self.states)
            self.mk("x", self.states, "energy.input", unit="kN m", kind="energy", doc="relative input energy")
            self.state_init[self.ein_idx] = sp.Integer(0)

    def accelerations(self) -> None:
        """q'' = -M^-1 (B^T R + M iota a_g) per coordinate, and the input-energy rate."""
        sm, n, psub, gsub = self.sm, self.n, self.psub, self.gsub
        # sums are collected as term lists and added once (an Add grown term by term is re-sorted
        # every time: quadratic in the number of elements)
        force_terms: list[list] = [[] for _ in range(n)]
        for b, em in self.pairs:
            for q, c in self.gradient(em).items():
                force_terms[self.coord_index[q]].append(c * b.R)
        force_sum = [sp.Add(*t) if t else sp.Integer(0) for t in force_terms]
        ein_terms = []
        for i, m in enumerate(self.net.masses):
            inv = self.inv_of(i)
            a = sp.Integer(0)
            for s in sm.supports:
                coeff = sm.load[s][i]
                if coeff != 0:
                    a -= (coeff / m.value) * gsub[sm.ground[s][0]]
                    ein_terms.append(-coeff.xreplace(psub) * gsub[sm.ground[s][0]] * self.states[n + i].sym)
            self.accel.append((n + i, as_expr(a).xreplace(psub) - inv * force_sum[i]))
        for b in self.blocks:
            if b.ground_rate != 0:
                ein_terms.append(b.R * b.ground_rate)
        self.ein = sp.Add(*ein_terms) if ein_terms else sp.Integer(0)

    def initial_state(self) -> None:
        self.init_state = [self.state_init[i].xreplace(self.psub) if i in self.state_init else sp.Integer(0)
                           for i in range(len(self.states))]

    def outputs(self) -> None:
        """Named outputs, coordinates, element deformations/forces/dissipation, energies."""
        sm, n, net, out, mk = self.sm, self.n, self.net, self.outputs_, self.mk
        states = self.states
        masses = {m.name: m for m in net.masses}
        for o in net.outputs:
            expr = sum((c * qsym(q) for q, c in o.combination), sp.Integer(0)) if o.exact is None else o.exact
            if net.plane == "plan":          # its own support terms (docs/plan.md section 12; none for one motion)
                expr += sp.Add(*[as_expr(c) * sm.ground[s][2] for s, c in o.ground])
            elif sm.multi and sum((c * masses[q].iota for q, c in o.combination), sp.Integer(0)) == 0:
                # a difference of positions (a joint's relative distance): of the absolute positions, so
                # the support motions of the two sides enter; a single coordinate stays relative to its ground
                for q, c in o.combination:
                    m = masses[q]
                    if m.iota:
                        expr += c * sm.ground[m.support][2]
            mk("y", out, o.name, unit=o.unit, doc=o.doc, kind="named",
               expr=expr.xreplace(self.xsub).xreplace(self.gsub).xreplace(self.psub))
        for i, m in enumerate(net.masses):
            mk("y", out, m.name, unit=states[i].unit, doc=f"{m.label}, relative displacement", kind="coordinate",
               expr=states[i].sym)
        for bi, (b, em) in enumerate(self.pairs):
            lm = em.law
            dunit = "rad" if any(masses[q].kind == "rotation" for q in em.B) and len(em.B) == 1 else "m"
            mk("y", out, f"{b.label}.deformation", unit=dunit, kind="deformation",
               doc=f"deformation of {b.label}", expr=LOCAL_D, block=bi)
            mk("y", out, f"{b.label}.force", unit=lm.force_unit if dunit == "m" else "kN m", kind="force",
               doc=f"force of {b.label}", expr=b.R, block=bi)
            if self.energy and lm.dissipative:
                mk("y", out, f"{b.label}.dissipated", unit="kN m", kind="energy",
                   doc=f"energy dissipated by {b.label}", expr=self.dissipated(b, em), block=bi)
        if self.energy:
            kin = sp.Add(*[m.value.xreplace(self.psub) * states[n + i].sym**2 / 2 for i, m in enumerate(net.masses)])
            strain = sp.Add(*[b.U for b in self.blocks])
            diss = sp.Add(*[self.dissipated(b, em) for b, em in self.pairs if b.diss_state is not None])
            mk("y", out, "energy.input", unit="kN m", kind="energy", doc="relative input energy",
               expr=states[self.ein_idx].sym)
            mk("y", out, "energy.kinetic", unit="kN m", kind="energy", doc="relative kinetic energy", expr=kin)
            mk("y", out, "energy.strain", unit="kN m", kind="energy", doc="stored strain energy", expr=strain)
            mk("y", out, "energy.dissipated", unit="kN m", kind="energy", doc="dissipated energy", expr=diss)
        self.force_parts()

    def force_parts(self) -> None:
        """<label>.restoring and <label>.damping of every element with a dashpot in parallel: the
        force without its dashpot (spring, hysteresis, backbone: what a column-shear or backfill
        capacity is compared with) and the dashpot's force; their sum is <label>.force. Listed after
        every other output, so the indices of the outputs that existed before them are unchanged."""
        out, mk = self.outputs_, self.mk
        masses = {m.name: m for m in self.net.masses}
        for bi, (b, em) in enumerate(self.pairs):
            damp = self.damping_of.get(b.name)
            if damp is None:
                continue
            full = {LOCAL_D: b.D, LOCAL_V: b.V}
            rest = []
            for cs, dm in zip(b.cases, damp):
                r = cs.force - dm
                if r.has(LOCAL_V):
                    r = sp.expand(r)
                if r.has(LOCAL_V):
                    raise AssertionError(f"law {b.law}: its restoring force depends on the deformation rate")
                rest.append(r.xreplace(full))
            damp = [dm.xreplace(full) for dm in damp]
            rot = any(masses[q].kind == "rotation" for q in em.B) and len(em.B) == 1
            unit = "kN m" if rot else em.law.force_unit

            def per_mode(vals):
                if b.mode_index is None or all(v == vals[0] for v in vals):
                    return vals[0]
                dsym = self.modes[b.mode_index].sym
                return sp.Piecewise(*[(v, sp.Eq(dsym, m)) for m, v in enumerate(vals[:-1])], (vals[-1], True))
            mk("y", out, f"{b.label}.restoring", unit=unit, kind="restoring", block=bi,
               doc=f"restoring force of {b.label} (its force without the parallel dashpot)", expr=per_mode(rest))
            mk("y", out, f"{b.label}.damping", unit=unit, kind="damping", block=bi,
               doc=f"force of the dashpot in parallel in {b.label} ({b.label}.force = restoring + damping)",
               expr=per_mode(damp))

    def link_guards(self) -> None:
        block_index = {b.name: i for i, b in enumerate(self.blocks)}
        self.guards = [replace(g, block=block_index[g.element]) for g in self.guards]

    def unused_user_params(self, meta: dict) -> list[str]:
        """User parameters that no expression of the model reads (a run-time value of one changes
        nothing: the CLI says so). The checks' expression texts count as reads (a seat)."""
        used: set = set()

        def add(e):
            if e is not None and hasattr(e, "free_symbols"):
                used.update(e.free_symbols)
        for e in self.params[self.n_user:]:
            add(e.expr)
        for b in self.blocks:
            for e in (b.D, b.V, b.ground_rate, b.init_mode, b.freq):
                add(e)
            for c in b.cases:
                for e in (c.force, c.diss, c.energy, *(r for _, r in c.rates)):
                    add(e)
        for g in self.guards:
            for c in g.cases:
                add(c.expr)
                for _, r in c.resets:
                    add(r)
        for _, e in self.accel:
            add(e)
        add(self.ein)
        for e in self.init_state:
            add(e)
        for o in self.outputs_:
            add(o.expr)
        # (the acceleration of gravity's own range check is no read: a network model that uses no g
        # still has it, and --set g changes nothing there)
        texts = [c.get("expr", "") for c in meta.get("param_checks", []) if c.get("domain") != "gravity"]
        texts += [c.get(k, "") for c in meta.get("seat_checks", []) for k in ("seat_expr", "aashto_expr")]
        named = set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", " ".join(texts)))
        return [e.name for e in self.params[: self.n_user] if e.sym not in used and e.name not in named]

    def finish(self) -> ModelIR:
        net, sm = self.net, self.sm
        meta = {k: v for k, v in net.meta}
        if net.seat_checks:
            meta["seat_checks"] = [dict(c) for c in net.seat_checks]
        meta["param_checks"] = param_checks(net)
        if net.frozen:
            meta["frozen_params"] = {k: why for k, why in net.frozen}
        floors: dict = {}
        zero = sm.zero_mechanisms(floors)
        if zero:
            meta["zero_mechanisms"] = zero
            meta["support_floors"] = floors
        unused = self.unused_user_params(meta)
        if unused:
            meta["unused_params"] = unused
        span = period_span(sm)
        if span is not None:
            meta["period_span_s"] = span
        return ModelIR(name=net.name, title=net.title, n_user_params=self.n_user, multi=sm.multi,
                       supports=tuple(sm.supports), states=tuple(self.states), modes=tuple(self.modes),
                       params=tuple(self.params), inputs=tuple(self.inputs), outputs=tuple(self.outputs_), meta=meta,
                       guards=tuple(self.guards), blocks=tuple(self.blocks), accel=tuple(self.accel),
                       qdot=tuple((i, self.n + i) for i in range(self.n)), ein_rate=self.ein,
                       init_state=tuple(self.init_state), n_coords=self.n, ein_index=self.ein_idx)


class PythonModel:
    """Evaluates the IR in Python through ``sympy.lambdify`` (an independent check of the
    printed C and the CasADi translation; slow, for tests and debugging)."""

    def __init__(self, ir: ModelIR):
        self.ir = ir
        self.syms = {}
        for kind, lst in (("x", ir.states), ("d", ir.modes), ("p", ir.params), ("u", ir.inputs)):
            for i, e in enumerate(lst):
                self.syms[e.sym] = (kind, i)
        self._cache = {}

    def _f(self, expr, extra=()):
        key = (sp.srepr(expr), tuple(str(s) for s in extra))
        if key not in self._cache:
            args = list(self.syms) + list(extra)
            self._cache[key] = (sp.lambdify(args, expr, modules="math"), args)
        return self._cache[key][0]

    def _vals(self, x, d, p, u):
        arr = {"x": x, "d": d, "p": p, "u": u}
        return [arr[k][i] for k, i in self.syms.values()]

    def _block(self, b, vals, d, env=None):
        D = self._f(b.D)(*vals)
        V = self._f(b.V)(*vals)
        m = int(d[b.mode_index]) if b.mode_index is not None else 0
        cs = next(c for c in b.cases if c.mode == m)
        env = env or {}
        rs = list(env)
        f = lambda e: self._f(e, (LOCAL_D, LOCAL_V, *rs))(*vals, D, V, *[env[s] for s in rs])  # noqa: E731
        out = {"D": D, "V": V, "R": f(cs.force), "U": f(cs.energy), "rates": [(i, f(r)) for i, r in cs.rates],
               "diss": f(cs.diss) if cs.diss is not None else None}
        return out

    def rhs(self, t, x, d, p, u):
        vals = self._vals(x, d, p, u)
        ir = self.ir
        xdot = [0.0] * len(ir.states)
        Rv = {}
        for b in ir.blocks:
            r = self._block(b, vals, d, Rv)
            Rv[b.R] = r["R"]
            for i, v in r["rates"]:
                xdot[i] = v
            if b.diss_state is not None:
                xdot[b.diss_state] = r["diss"]
        for i, j in ir.qdot:
            xdot[i] = x[j]
        rs = list(Rv)
        for i, e in ir.accel:
            xdot[i] = self._f(e, rs)(*vals, *[Rv[s] for s in rs])
        if ir.ein_index is not None:
            xdot[ir.ein_index] = self._f(ir.ein_rate, rs)(*vals, *[Rv[s] for s in rs])
        return xdot

    def outputs(self, t, x, d, p, u):
        vals = self._vals(x, d, p, u)
        ir = self.ir
        env = {}
        blk = {}
        for b in ir.blocks:
            r = self._block(b, vals, d, {k: v for k, v in env.items() if k.name.startswith("R_")})
            env[b.R], env[b.U] = r["R"], r["U"]
            blk[b.label] = r
        extra = list(env)
        y = []
        for o in ir.outputs:
            if o.kind == "deformation":
                y.append(blk[self.ir.blocks[o.block].label]["D"])
            else:
                y.append(self._f(o.expr, extra)(*vals, *[env[s] for s in extra]))
        return y

    def guards(self, t, x, d, p, u):
        vals = self._vals(x, d, p, u)
        Rv = {}
        for b in self.ir.blocks:
            Rv[b.R] = self._block(b, vals, d, dict(Rv))["R"]
        rs = list(Rv)
        out = []
        for g in self.ir.guards:
            b = self.ir.blocks[g.block]
            m = int(d[g.mode_index])
            gc = [c for c in g.cases if c.mode == m]
            if not gc:
                out.append(1.0)
                continue
            D, V = self._f(b.D)(*vals), self._f(b.V)(*vals)
            out.append(self._f(gc[0].expr, (LOCAL_D, LOCAL_V, *rs))(*vals, D, V, *[Rv[s] for s in rs]))
        return out

    def jump(self, k, t, x, d, p, u):
        g = self.ir.guards[k]
        b = self.ir.blocks[g.block]
        vals = self._vals(x, d, p, u)
        m = int(d[g.mode_index])
        gc = [c for c in g.cases if c.mode == m]
        if not gc:
            return -1, list(x), list(d)
        D, V = self._f(b.D)(*vals), self._f(b.V)(*vals)
        xn, dn = list(x), list(d)
        for xi, e in gc[0].resets:
            xn[xi] = self._f(e, (LOCAL_D, LOCAL_V))(*vals, D, V)
        dn[g.mode_index] = float(gc[0].target)
        return 0, xn, dn

    def derived(self, p_user):
        p = list(p_user) + [0.0] * (len(self.ir.params) - len(p_user))
        for i in range(self.ir.n_user_params, len(self.ir.params)):
            p[i] = self._f(self.ir.params[i].expr)(*self._vals([0.0] * len(self.ir.states),
                                                                [0.0] * len(self.ir.modes), p,
                                                                [0.0] * len(self.ir.inputs)))
        return p
