"""Bridge builder: units, spans, bearings and joints -> the generic lumped network.

Coordinates (relative to the ground, or to the unit's own support for multi-support input):

* abutment ``A``: ``u_A`` (abutment-backfill mass, m)
* pier ``P``: ``u_P_cap`` (cap), and with a footing ``u_P_ftg`` (sway, m), ``th_P_ftg``
  (rocking, rad)
* span ``S``: ``u_S`` (rigid superstructure, m)

Elements: ``backfill_A`` (deformation ``n u_A``, positive into the backfill: n = -1 for a
left abutment, +1 for a right one), ``pier_P`` on ``u_cap - u_ftg - L th_ftg``,
``footing_sway_P`` on ``u_ftg``, ``footing_rocking_P`` on ``th_ftg``, one bearing per span
end on ``u_span - u_support``, ``joint_X_Y`` on ``u_left - u_right`` (relative distance,
positive when the two sides approach; pounding laws subtract the gap), and restrainers on the
opening ``u_right - u_left``.

A span belongs to the vibration unit of its first non-friction (fixed or elastomeric)
bearing, as in the paper (span 1 to A1, span 2 to P1, span 3 to P2).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import sympy as sp

from .elements import LAWS, RELATIONS, LoadContext, aashto_seat_length, derived_values
from .network import Element, Mass, Network, OutputDef, Param, psym, qsym
from ..common.constants import AASHTO_SEISMIC_FACTOR, G, G_MAX, G_MIN
from .expr import ExprError, as_expr, c_fragment, domain_problem, language_text, parse_float
from .source import (Source, check_ident, check_keys, dims_mismatch, parse_linear_expr, parse_params, unit_dims,
                     unit_mismatch, unit_problem)

FRICTION_LAWS = frozenset(n for n, law in LAWS.items() if law.movable)   # movable bearings: they do not own a span
NONE_LAW = "none"          # a joint or restrainer law type meaning "no element here" (e.g. a variant removes it)
UNIT_TYPES = {"abutment", "pier"}


class _Ctx:
    """Shared state while building: parameters (ordered) and their symbols."""

    def __init__(self, src: Source, data: dict):
        self.src = src
        self.params: dict[str, Param] = parse_params(src, data)
        self.laws: dict = data.get("laws", {})
        self.law_keys: dict = data.get("_law_keys", {})       # laws a variant replaced: their own table
        self.param_keys: dict = data.get("_param_keys", {})   # parameters a variant overrode: its own key
        self.param_unit_keys: dict = data.get("_param_unit_keys", {})   # ... and the unit it gave: that line
        if not isinstance(self.laws, dict):
            raise src.error("laws", "expected a table of named law instances")
        for ln in self.laws:
            check_ident(src, ln, f"laws.{ln}")
        self.default_cache: dict[tuple[str, str], sp.Expr] = {}
        self.geom_cache: dict[tuple, sp.Expr] = {}
        self.run_checks: list[dict] = []       # see Network.run_checks
        self.frozen: dict[str, str] = {}       # see Network.frozen
        self.claimed: dict[str, str] = {}      # generated coordinate/element name -> the key it came from
        if "g" in self.params:
            self._check_gravity(data)
        else:
            try:
                g = parse_float(data["model"].get("g", G))
            except ExprError as exc:
                raise src.error("model.g", str(exc)) from None
            if domain_problem(g, "gravity"):         # the one range rule (expr.DOMAINS), at run time too
                raise src.error("model.g", f"the acceleration of gravity (m/s^2) must lie in [{G_MIN:g}, {G_MAX:g}], "
                                f"got {g!r}")
            self.params["g"] = Param("g", g, "m/s^2", "acceleration of gravity")
        # on every run-time vector too (--set g=981, a C caller's p): the load-time rule above
        self.run_check("acceleration of gravity g (m/s^2)", psym("g"), "gravity")

    def _check_gravity(self, data: dict) -> None:
        """A ``[parameters]`` entry named ``g`` is the acceleration of gravity (m/s^2): the normal
        forces of the bearings' friction (N = g m) read it. A parameter of another meaning given that
        name changed them silently (a red team: a 0.05 m gap renamed ``g`` took the friction force
        from 147 to 0.75 kN, exit 0), and a ``[model] g`` beside it was ignored: both are refused."""
        gp = self.params["g"]
        key = data.get("_param_keys", {}).get("g", "parameters.g")      # a variant's override: its own key
        model = data.get("model", {})
        if isinstance(model, dict) and "g" in model:
            raise self.src.error("model.g", "the acceleration of gravity is given twice, as [model] g and as the "
                                 "parameter 'g': keep one (the parameter, to vary it per variant)")
        what = ("the parameter named 'g' is the acceleration of gravity (m/s^2; the friction normal forces "
                "N = g m read it)")
        advice = "if it is gravity, give it in m/s^2 (9.81); if it is another quantity, give it another name"
        why = unit_mismatch(gp.unit, "m/s^2", "translation")
        if why:
            raise self.src.error(f"{key}.unit" if key == "parameters.g" else key, f"{what}: {why}; {advice}")
        if domain_problem(gp.value, "gravity"):
            raise self.src.error(key, f"{what}, and {gp.value!r} is outside [{G_MIN:g}, {G_MAX:g}] m/s^2; {advice}")

    def claim(self, name: str, key: str, coordinate: bool = True) -> str:
        """Reserve a generated coordinate (and its velocity ``<name>_dot``) or element name.

        Two keys that generate the same C identifier are refused, naming both, instead of
        silently sharing one state. This is the builder's one name-clash rule: a parameter
        cannot clash with a coordinate, a velocity or a force (their symbols are of different
        kinds, :mod:`generator.describe.symbols`), and ``ir._Lowering.mk`` is the last check of
        every C identifier."""
        for n in ((name, f"{name}_dot") if coordinate else (name,)):
            c = c_fragment(n)
            if c in self.claimed:
                raise self.src.error(key, f"generates the name '{n}', which {self.claimed[c]} generates too; "
                                     "rename one")
            self.claimed[c] = key
        return name

    def syms(self) -> dict[str, sp.Symbol]:
        return {n: psym(n) for n in self.params}

    def value(self, expr: sp.Expr) -> float:
        """The number an expression of the parameters gives (NaN where it has none, e.g. an
        overflow: the domain checks then refuse it with its key)."""
        try:
            v = complex(expr.subs({psym(n): p.value for n, p in self.params.items()}).evalf())
        except (TypeError, ValueError, OverflowError, ZeroDivisionError, RecursionError):
            return float("nan")
        return v.real if v.imag == 0 and math.isfinite(v.real) else float("nan")

    def add_param(self, name: str, value: float, unit: str, doc: str) -> sp.Symbol:
        base, i = name, 2
        while name in self.params:
            name = f"{base}_{i}"
            i += 1
        self.params[name] = Param(name, float(value), unit, doc)
        return psym(name)

    def binding(self, val: Any, key: str, law_name: str, pname: str, unit: str,
                axis: str | None = "translation") -> sp.Expr:
        if isinstance(val, (int, float)) and not isinstance(val, bool):
            return self.add_param(f"{law_name}_{pname}", float(val), unit, f"{pname} of law {law_name}")
        e = parse_linear_expr(self.src, val, key, self.syms())
        self.check_unit(e, key, unit, axis)
        return e

    def check_unit(self, e: sp.Expr, key: str, unit: str, axis: str | None = "translation") -> None:
        """A parameter bound alone where ``unit`` is expected must be declared in a unit of that
        dimension (a weight in kN given as a mass is refused); an expression of parameters must
        have that dimension by their units (red team J: N = "m1/2", half a mass in t where a
        normal force in kN is expected, ran with a friction force 9.81 times too small), and may
        not add terms of different units ("k + m"). Not judged (:func:`_binding_dims`): an
        expression with a parameter of no stated unit, or with a constant that may carry a unit
        (a factor other than a half, a double ...: the Caltrans backfill's H/1.7 with 1.7 in m;
        a fit's (1/H)^0.96). A number added to terms takes their unit."""
        if isinstance(e, sp.Symbol) and e.name in self.params:
            why = unit_mismatch(self.params[e.name].unit, unit, axis)
            if why:
                # the unit's own line: a variant's override that states it (red team J: the base's was named)
                pkey = self.param_unit_keys.get(e.name, f"parameters.{e.name}.unit")
                raise self.src.error(pkey, f"parameter '{e.name}' is used at {key}, where "
                                     f"{unit} is expected, but {why}")
            return
        if isinstance(e, sp.Symbol) or e.is_number:
            return
        d = _binding_dims(e, self.params)
        if d == "mixed":
            raise self.src.error(key, f"'{language_text(e)}' adds terms of different units (by its parameters' "
                                 f"units); {unit} is expected here")
        alts = dims_mismatch(d, unit, axis) if d is not None else None
        if alts:
            name = _UNIT_NAMES.get(tuple(round(x, 9) + 0.0 for x in d)) or \
                " ".join(f"{b}^{x:g}" for b, x in zip(("t", "m", "s"), d) if x) or "-"
            raise self.src.error(key, f"'{language_text(e)}' is in {name} by its parameters' units, where {alts} "
                                 "is expected")

    def geometry(self, val: Any, key: str, owner: str, pname: str) -> sp.Expr:
        """A length (m) of the layout bound once per (owner, name, value): a literal becomes one
        parameter however often it is read (a pier height serves the footing lever arm and the
        seat check)."""
        ck = (owner, pname, repr(val))
        if ck not in self.geom_cache:
            self.geom_cache[ck] = self.binding(val, key, owner, pname, "m")
        return self.geom_cache[ck]

    def run_check(self, what: str, expr: sp.Expr, domain: str) -> None:
        """Replay a load-time check on every run-time parameter vector (when it depends on any)."""
        if as_expr(expr).free_symbols:
            self.run_checks.append({"what": what, "expr": language_text(expr), "domain": domain})

    def freeze(self, expr: sp.Expr, why: str) -> None:
        """The parameters of ``expr`` are consumed when the file is loaded (``why``)."""
        for s in sorted(as_expr(expr).free_symbols, key=str):
            self.frozen.setdefault(str(s), why)

    def law(self, law_name: Any, key: str, supplied: dict[str, sp.Expr], carried: sp.Expr | None = None,
            allow_none: bool = False, axis: str | None = "translation"):
        """Resolve a named law instance -> (law type, {param: expr}, options).

        ``supplied`` holds values the builder derives (masses, normal force); ``carried`` is
        the mass the element carries, used when damping is given as a ratio ``zeta``. The law's
        own rules run as its hooks (:attr:`generator.describe.elements.Law.prepare` and ``check``).
        """
        tbl, lkey = self._law_table(law_name, key)
        ltype = tbl["type"]
        if ltype == NONE_LAW:
            check_keys(self.src, tbl, {"type", "doc"}, lkey)
            if not allow_none:
                raise self.src.error(key, f"law '{law_name}' is of type 'none', which only joints and restrainers may "
                                     "use (a bearing without force is type 'free')")
            return NONE_LAW, {}, {}
        if ltype not in LAWS:
            raise self.src.error(f"{lkey}.type", f"unknown law type '{ltype}'; known: {', '.join(sorted(LAWS))}, none")
        law = LAWS[ltype]
        pnames = {p.name for p in law.params}
        extra = {"type", "doc"}
        ratio_damped = "c" in pnames and "zeta" not in pnames
        if ratio_damped:
            extra |= {"zeta", "mass"}
        check_keys(self.src, tbl, pnames | {k for k, _ in law.options} | extra, lkey)
        opts = self._law_options(law, tbl, lkey)
        opts["__law_name__"] = law_name
        out = self._law_params(law, tbl, lkey, law_name, supplied, ratio_damped and "c" not in tbl and "zeta" in tbl,
                               axis)
        lctx = self._load_context(ltype, law_name, lkey, tbl)
        if law.prepare is not None:
            law.prepare(out, opts, lctx)
        if ratio_damped and "c" not in tbl and "zeta" in tbl:
            out["c"] = self._ratio_damping(law, out, opts, tbl, lkey, law_name, carried, axis)
        self.check_domains(law, out, tbl, lkey)
        if law.check is not None:
            law.check(out, opts, lctx)
        return ltype, out, opts

    def _law_table(self, law_name: Any, key: str) -> tuple[dict, str]:
        """(the table of a named law instance, its key) with its ``type`` present."""
        if not isinstance(law_name, str) or law_name not in self.laws:
            raise self.src.error(key, f"unknown law instance '{law_name}'; [laws] defines: "
                                 f"{', '.join(self.laws) or 'none'}")
        tbl = self.laws[law_name]
        lkey = self.law_keys.get(law_name, f"laws.{law_name}")
        if not isinstance(tbl, dict) or "type" not in tbl:
            raise self.src.error(f"{lkey}.type", "missing required key")
        return tbl, lkey

    def _law_options(self, law, tbl: dict, lkey: str) -> dict[str, str]:
        opts = {}
        for oname, allowed in law.options:
            v = tbl.get(oname, allowed[0])
            if v not in allowed:
                raise self.src.error(f"{lkey}.{oname}", f"'{v}' is not one of {', '.join(allowed)}")
            opts[oname] = v
        return opts

    def _law_params(self, law, tbl: dict, lkey: str, law_name: str, supplied: dict, ratio_c: bool,
                    axis: str | None = "translation") -> dict:
        """{param: expr}: the table's bindings, then the builder's ``supplied`` values, then the
        law's defaults (made parameters ``<law>_<param>``, once per instance); ``ratio_c``: the
        dashpot comes from a damping ratio later."""
        out: dict[str, sp.Expr] = {}
        for spec in law.params:
            k = f"{lkey}.{spec.name}"
            if spec.name in tbl:
                out[spec.name] = self.binding(tbl[spec.name], k, law_name, spec.name, spec.unit, axis)
            elif spec.name in supplied:
                out[spec.name] = supplied[spec.name]
        # the law's defaults first: the checks and calibrations below read every parameter
        for spec in law.params:
            if spec.name in out or spec.optional or (ratio_c and spec.name == "c"):
                continue
            if spec.default is None and (law_name, spec.name) not in self.default_cache:
                raise self.src.error(f"{lkey}.{spec.name}", f"missing parameter '{spec.name}' ({spec.doc}, "
                                     f"{spec.unit}) of law type '{law.name}'")
            out[spec.name] = self.made_param(law_name, spec.name, spec.default, spec.unit, spec.doc)
        return out

    def made_param(self, law_name: str, pname: str, value: float, unit: str, doc: str) -> sp.Expr:
        """The parameter ``<law_name>_<pname>`` the builder makes for a law instance, made once."""
        if (law_name, pname) not in self.default_cache:
            self.default_cache[(law_name, pname)] = self.add_param(f"{law_name}_{pname}", value, unit, doc)
        return self.default_cache[(law_name, pname)]

    def _load_context(self, ltype: str, law_name: str, lkey: str, tbl: dict) -> LoadContext:
        return LoadContext(ltype, law_name, lkey, frozenset(tbl), self.value, self.src.error, self.run_check,
                           self.freeze, lambda pname, v, unit, doc: self.made_param(law_name, pname, v, unit, doc))

    def _ratio_damping(self, law, out: dict, opts: dict, tbl: dict, lkey: str, law_name: str,
                       carried: sp.Expr | None, axis: str | None = "translation") -> sp.Expr:
        """c = 2 zeta sqrt(k m) of a law damped by a ratio (kN s/m): the table's ``mass`` or the
        carried one, the law's ``k`` or its initial stiffness."""
        zeta = self.binding(tbl["zeta"], f"{lkey}.zeta", law_name, "zeta", "-")
        if "mass" in tbl:
            m = self.binding(tbl["mass"], f"{lkey}.mass", law_name, "mass", "t", axis)
        elif carried is not None:
            m = carried
        else:
            raise self.src.error(f"{lkey}.mass", "damping given as a ratio needs the carried mass here")
        if "k" in out:
            kk = out["k"]
        else:   # a law that derives its stiffness (e.g. footing_soil): its initial stiffness
            lm = law.build({**out, "c": sp.Integer(0)}, opts)
            kk = as_expr(lm.k0).xreplace(derived_values(lm))
        z = self.value(zeta)
        if not 0 <= z < 1:
            raise self.src.error(self.param_key(tbl["zeta"], f"{lkey}.zeta"),
                                 f"damping ratio zeta = {z!r} must be in [0, 1)")
        return 2 * zeta * sp.sqrt(kk * m)

    def param_key(self, binding: Any, key: str) -> str:
        """The key to blame for a bad value: the parameter a binding names, else the binding."""
        if isinstance(binding, str) and binding.strip() in self.params:
            return f"{self.param_keys.get(binding.strip(), 'parameters.' + binding.strip())}.value"
        return key

    def check_domains(self, law, out: dict[str, sp.Expr], tbl: dict, lkey: str) -> None:
        """Every bound parameter of a law inside its declared domain (elements.DOMAINS), then the
        law's RELATIONS between them."""
        for spec in law.params:
            if spec.name not in out:
                continue
            try:
                v = self.value(out[spec.name])
            except (TypeError, ValueError):
                v = float("nan")
            why = domain_problem(v, spec.domain)
            if why:
                where = self.param_key(tbl.get(spec.name), f"{lkey}.{spec.name}") if spec.name in tbl else lkey
                raise self.src.error(where, f"{spec.name} ({spec.doc}, {spec.unit}) of law '{lkey.rsplit('.', 1)[-1]}' {why}")
        for rel in RELATIONS.get(law.name, ()):
            if not all(p.name in out for p in law.params if not p.optional):
                continue
            vals = {k: self.value(v) for k, v in out.items()}
            if domain_problem(float(rel.expr(vals)), rel.domain):
                where = f"{lkey}.{rel.key}"
                if rel.key in tbl:
                    where = self.param_key(tbl.get(rel.key), where)
                raise self.src.error(where, f"{rel.refusal(vals)} (law '{lkey.rsplit('.', 1)[-1]}')")
            self.run_check(f"{rel.what} of law '{lkey.rsplit('.', 1)[-1]}'", rel.expr(out), rel.domain)

    def mass_expr(self, val: Any, key: str, unit: str = "t") -> sp.Expr:
        """A mass (t), or with ``unit = "t m^2"`` a rotary inertia, of a coordinate."""
        if isinstance(val, (int, float)) and not isinstance(val, bool):
            if val <= 0:
                raise self.src.error(key, f"mass must be positive, got {val}")
            return self.add_param(key.replace(".", "_").replace("[", "_").replace("]", ""), float(val), unit,
                                  "mass" if unit == "t" else "rotary inertia")
        e = parse_linear_expr(self.src, val, key, self.syms())
        self.check_unit(e, key, unit)
        v = self.value(e)
        if not v > 0:
            pname = str(val) if isinstance(val, str) and val in self.params else None
            where = f"parameters.{pname}.value" if pname else key
            raise self.src.error(where, f"mass must be positive, got {v!r}")
        return e


def _element(name, law, deformation, params, opts, label, group, support=None, ctx=None, key="") -> Element:
    if ctx is not None:
        ctx.claim(name, key, coordinate=False)
    dterms = tuple((q, as_expr(c)) for q, c in deformation.items() if c != 0)
    opts = dict(opts)
    law_name = opts.pop("__law_name__", "")
    return Element(name=name, law=law, deformation=dterms, params=tuple(params.items()),
                   options=tuple(sorted(opts.items())), label=label, group=group, support=support,
                   law_name=law_name)


def _finish(ctx: _Ctx, name: str, masses, elements, outputs, data, variant, excitation, supports) -> Network:
    model = data["model"]
    meta = (("variant", variant or ""), ("level", model.get("level", "bridge")))
    return Network(name=name, masses=tuple(masses), elements=tuple(elements),
                   params=tuple(ctx.params.values()), outputs=tuple(outputs),
                   excitation=excitation, supports=tuple(supports),
                   title=str(model.get("title", "")), meta=meta, run_checks=tuple(ctx.run_checks),
                   frozen=tuple(sorted(ctx.frozen.items())))


def _excitation(src: Source, model: dict) -> str:
    exc = model.get("excitation", "uniform")
    if exc not in ("uniform", "multi"):
        raise src.error("model.excitation", f"'{exc}' is not 'uniform' or 'multi'")
    return exc


@dataclass
class _Layout:
    """What build_bridge has made so far (each step below adds to it, in the order of the file)."""

    multi: bool
    n_units: int
    masses: list[Mass] = field(default_factory=list)
    elements: list[Element] = field(default_factory=list)
    outputs: list[OutputDef] = field(default_factory=list)
    unit_by_name: dict[str, dict] = field(default_factory=dict)
    support_mass: dict[str, str] = field(default_factory=dict)     # unit -> coordinate that bearings rest on
    span_owner: dict[str, str] = field(default_factory=dict)       # span -> the unit it belongs to
    span_q: dict[str, str] = field(default_factory=dict)           # span -> its coordinate
    span_extra: dict[str, dict] = field(default_factory=dict)      # span -> seat, length, key
    bearing_specs: list = field(default_factory=list)              # (index, span, [left, right unit], laws)
    mass_of: dict[str, sp.Expr] = field(default_factory=dict)      # coordinate -> its mass (t, t m^2)

    def sup(self, unit: str) -> str:
        """The support whose ground drives ``unit`` (multi-support: its own)."""
        return unit if self.multi else "ground"

    def owned(self, unit: str) -> list[str]:
        """The spans that belong to ``unit``."""
        return [s for s, o in self.span_owner.items() if o == unit]


def build_bridge(data: dict, src: Source, name: str, variant: str | None) -> Network:
    """Bridge level -> network (see module docstring)."""
    ctx = _Ctx(src, data)
    excitation = _excitation(src, data["model"])
    units, spans = data.get("units"), data.get("spans")
    if not isinstance(units, list) or not units:
        raise src.error("units", "a bridge needs a non-empty [[units]] array")
    if not isinstance(spans, list) or not spans:
        raise src.error("spans", "a bridge needs a non-empty [[spans]] array")
    for k in ("masses", "elements"):
        if k in data:
            raise src.error(k, "network-level key in a bridge-level file (set model.level = 'network')")
    lay = _Layout(multi=excitation == "multi", n_units=len(units))
    for i, u in enumerate(units):       # masses first (elements that depend on carried mass come after the spans)
        _unit_masses(ctx, lay, i, u)
    for i, s in enumerate(spans):
        _span(ctx, lay, i, s)
    lay.mass_of = {m.name: m.value for m in lay.masses}
    for uname, u in lay.unit_by_name.items():     # unit elements, now the carried masses are known
        if u["type"] == "abutment":
            _abutment_elements(ctx, lay, uname, u)
        else:
            _pier_elements(ctx, lay, uname, u)
    seat_checks = _bearings(ctx, lay)
    carried = {un for ends in (sp_[2] for sp_ in lay.bearing_specs) for un in ends}
    for un, u in lay.unit_by_name.items():
        if un not in carried:
            raise src.error(f"units[{u['index']}].name", f"unit '{un}' carries no span: every unit holds a span end")
    _pairs(ctx, lay, data)
    # coordinates unit by unit (the unit's spans first, then its own masses), as docs/physics.md 1.5
    order = {u: i for i, u in enumerate(lay.unit_by_name)}
    lay.masses.sort(key=lambda m: (order[m.unit_name], 0 if m.name in lay.span_q.values() else 1))
    supports = tuple(lay.unit_by_name) if lay.multi else ("ground",)
    net = _finish(ctx, name, lay.masses, lay.elements, lay.outputs, data, variant, excitation, supports)
    return replace(net, seat_checks=tuple(seat_checks))


def _unit_masses(ctx: _Ctx, lay: _Layout, i: int, u: Any) -> None:
    """The masses of unit ``i``: an abutment's backfill mass, or a pier's cap (and footing)."""
    src, key = ctx.src, f"units[{i}]"
    if not isinstance(u, dict):
        raise src.error(key, "expected a table")
    utype = u.get("type")
    if utype not in UNIT_TYPES:
        raise src.error(f"{key}.type", f"unknown unit type '{utype}'; use one of: {', '.join(sorted(UNIT_TYPES))}")
    if utype == "abutment":
        check_keys(src, u, {"name", "type", "mass", "backfill", "foundation", "side", "doc"}, key,
                   required=("name", "mass", "backfill"))
    else:
        check_keys(src, u, {"name", "type", "cap_mass", "pier", "height", "footing", "doc"}, key,
                   required=("name", "cap_mass", "pier"))
    uname = check_ident(src, u["name"], f"{key}.name")
    if uname in lay.unit_by_name:
        raise src.error(f"{key}.name", f"duplicate unit name '{uname}'")
    lay.unit_by_name[uname] = {"index": i, **u}
    if utype == "abutment":
        q = ctx.claim(f"u_{uname}", f"{key}.name")
        lay.masses.append(Mass(q, ctx.mass_expr(u["mass"], f"{key}.mass"), "translation", lay.sup(uname),
                               f"abutment-backfill {uname}", uname))
        lay.support_mass[uname] = q
        return
    q = ctx.claim(f"u_{uname}_cap", f"{key}.name")
    lay.masses.append(Mass(q, ctx.mass_expr(u["cap_mass"], f"{key}.cap_mass"), "translation", lay.sup(uname),
                           f"pier cap {uname}", uname))
    lay.support_mass[uname] = q
    ftg = u.get("footing", "fixed")
    if ftg != "fixed":
        fk = f"{key}.footing"
        check_keys(src, ftg, {"mass", "inertia", "sway", "rocking"}, fk, required=("mass", "inertia", "sway", "rocking"))
        ctx.claim(f"u_{uname}_ftg", f"{key}.name")
        ctx.claim(f"th_{uname}_ftg", f"{key}.name")
        lay.masses.append(Mass(f"u_{uname}_ftg", ctx.mass_expr(ftg["mass"], f"{fk}.mass"), "translation",
                               lay.sup(uname), f"footing {uname} (sway)", uname))
        lay.masses.append(Mass(f"th_{uname}_ftg", ctx.mass_expr(ftg["inertia"], f"{fk}.inertia", "t m^2"), "rotation",
                               lay.sup(uname), f"footing {uname} (rocking, t m^2)", uname))


def _span(ctx: _Ctx, lay: _Layout, i: int, s: Any) -> None:
    """Span ``i``: its ends, its owner (the unit of its first bearing that holds it), its mass, its seats."""
    src, key = ctx.src, f"spans[{i}]"
    if not isinstance(s, dict):
        raise src.error(key, "expected a table")
    check_keys(src, s, {"name", "mass", "left", "right", "bearings", "seat", "length", "doc"}, key,
               required=("name", "mass", "left", "right", "bearings"))
    sname = check_ident(src, s["name"], f"{key}.name")
    if sname in lay.unit_by_name or sname in lay.span_q:
        raise src.error(f"{key}.name", f"duplicate name '{sname}'")
    ends = _span_ends(ctx, lay, key, sname, s)
    b = s["bearings"]
    if not (isinstance(b, list) and len(b) == 2):
        raise src.error(f"{key}.bearings", "expected [left bearing law, right bearing law]")
    btypes = []
    for j, bl in enumerate(b):
        if bl not in ctx.laws:
            raise src.error(f"{key}.bearings[{j}]", f"unknown law instance '{bl}'")
        btypes.append(ctx.laws[bl].get("type"))
    fixed = [j for j in (0, 1) if btypes[j] not in FRICTION_LAWS]
    if not fixed:
        raise src.error(f"{key}.bearings", f"span '{sname}' has movable (friction or free) bearings at both ends: "
                        "it would be unsupported in the linearised model; make one end fixed or elastomeric")
    owner = ends[fixed[0]]
    lay.span_owner[sname] = owner
    q = ctx.claim(f"u_{sname}", f"{key}.name")
    lay.span_q[sname] = q
    lay.masses.append(Mass(q, ctx.mass_expr(s["mass"], f"{key}.mass"), "translation", lay.sup(owner),
                           f"span {sname}", owner))
    lay.bearing_specs.append((i, sname, ends, b))
    seat = s.get("seat")
    if seat is not None:
        seats_ = seat if isinstance(seat, list) else [seat, seat]
        if len(seats_) != 2:
            raise src.error(f"{key}.seat", "expected a seat length (m) or [left, right]")
        for sv in seats_:
            se = ctx.geometry(sv, f"{key}.seat", sname, "seat")
            if not ctx.value(se) > 0:           # NaN too (an expression without a real value)
                raise src.error(f"{key}.seat", "seat length must be positive")
            ctx.run_check(f"seat length of span {sname} (m)", se, ">0")
    length = s.get("length")
    if length is not None:
        # the span length enters only the AASHTO seat length: a negative or zero one ran and gave a
        # smaller, non-conservative required seat (red team I: L_span = -35 m, N 0.221 m for 0.340).
        # A number is checked as it is (binding it would add a parameter to a span without a seat
        # check, and change its model: review); an expression of parameters at run time too.
        if isinstance(length, (int, float)) and not isinstance(length, bool):
            if not (length > 0 and math.isfinite(length)):
                raise src.error(f"{key}.length", "span length must be positive (m)")
        else:
            Ld = ctx.geometry(length, f"{key}.length", sname, "length")
            if not ctx.value(Ld) > 0:
                raise src.error(ctx.param_key(length, f"{key}.length"), "span length must be positive (m)")
            ctx.run_check(f"length of span {sname} (m)", Ld, ">0")
    lay.span_extra[sname] = {"seat": seat, "length": s.get("length"), "key": key}


def _span_ends(ctx: _Ctx, lay: _Layout, key: str, sname: str, s: dict) -> list[str]:
    """[left unit, right unit] of a span: existing neighbours in the order of [[units]]."""
    src = ctx.src
    ends = []
    for side in ("left", "right"):
        un = s[side]
        if un not in lay.unit_by_name:
            raise src.error(f"{key}.{side}", f"span '{sname}' rests on unit '{un}', which does not exist; "
                            f"units: {', '.join(lay.unit_by_name)}")
        ends.append(un)
    if ends[0] == ends[1]:
        raise src.error(f"{key}.right", f"span '{sname}' rests twice on unit '{ends[0]}'")
    il, ir_ = lay.unit_by_name[ends[0]]["index"], lay.unit_by_name[ends[1]]["index"]
    if ir_ == il - 1:
        raise src.error(f"{key}.left", f"span '{sname}' has left = '{ends[0]}' and right = '{ends[1]}', but "
                        f"'{ends[0]}' comes after '{ends[1]}' in [[units]] (units are listed along the bridge, left "
                        f"to right): swap left and right")
    if ir_ != il + 1:
        raise src.error(f"{key}.right", f"span '{sname}' rests on '{ends[0]}' and '{ends[1]}', which are not "
                        "neighbours in [[units]] (units are listed along the bridge, left to right)")
    return ends


def _abutment_elements(ctx: _Ctx, lay: _Layout, uname: str, u: dict) -> None:
    """An abutment's backfill (and foundation) on n u_A (n = -1 left, +1 right) and its unit output."""
    src, key = ctx.src, f"units[{u['index']}]"
    owned = lay.owned(uname)
    side = u.get("side")
    where = "left" if u["index"] == 0 else ("right" if u["index"] == lay.n_units - 1 else None)
    if where is None:
        raise src.error(f"{key}.type", f"abutment '{uname}' is not at an end of the bridge (units are "
                        "listed left to right; abutments come first and last)")
    if side is None:
        side = where
    if side not in ("left", "right"):
        raise src.error(f"{key}.side", f"'{side}' is not 'left' or 'right'")
    if side != where:
        raise src.error(f"{key}.side", f"abutment '{uname}' is the {where} end of the bridge, not '{side}' "
                        "(the side sets which way the backfill is pushed)")
    n = -1 if side == "left" else 1
    q = f"u_{uname}"
    ltype, P, O = ctx.law(u["backfill"], f"{key}.backfill", {"m": lay.mass_of[q]})
    lay.elements.append(_element(f"backfill_{uname}", ltype, {q: n}, P, O, f"backfill.{uname}", "abutment",
                                 lay.sup(uname), ctx, f"{key}.name"))
    if "foundation" in u:      # piles or footing of the abutment, in parallel with the backfill
        ltype, P, O = ctx.law(u["foundation"], f"{key}.foundation", {"m": lay.mass_of[q]}, lay.mass_of[q])
        lay.elements.append(_element(f"foundation_{uname}", ltype, {q: n}, P, O, f"foundation.{uname}",
                                     "abutment", lay.sup(uname), ctx, f"{key}.foundation"))
    lay.outputs.append(OutputDef(f"unit.{uname}", ((lay.span_q[owned[0]], 1),) if owned else ((q, 1),), "m",
                                 f"displacement of unit {uname} relative to its ground"))


def _pier_elements(ctx: _Ctx, lay: _Layout, uname: str, u: dict) -> None:
    """A pier on u_cap (fixed base) or u_cap - u_ftg - L th_ftg (on a footing, whose sway and
    rocking elements follow the pier), and its unit output."""
    src, key = ctx.src, f"units[{u['index']}]"
    cap = f"u_{uname}_cap"
    own = lay.owned(uname)
    carried = lay.mass_of[cap] + sum((lay.mass_of[lay.span_q[s]] for s in own), sp.Integer(0))
    ftg = u.get("footing", "fixed")
    footing_elements = []
    if ftg == "fixed":
        deform = {cap: 1}
    else:
        if "height" not in u:
            raise src.error(f"{key}.height", "a pier on a footing needs the lever arm 'height' (m)")
        L = ctx.geometry(u["height"], f"{key}.height", uname, "height")
        if not ctx.value(L) > 0:
            raise src.error(ctx.param_key(u["height"], f"{key}.height"),
                            f"pier height must be positive, got {ctx.value(L)!r} m")
        ctx.run_check(f"height of pier {uname} (the footing rotation's lever arm, m)", L, ">0")
        uf, th = f"u_{uname}_ftg", f"th_{uname}_ftg"
        deform = {cap: 1, uf: -1, th: -L}
        ltype, P, O = ctx.law(ftg["sway"], f"{key}.footing.sway", {}, carried + lay.mass_of[uf])
        footing_elements.append(_element(f"footing_sway_{uname}", ltype, {uf: 1}, P, O, f"footing_sway.{uname}",
                                         "footing", lay.sup(uname), ctx, f"{key}.name"))
        ltype, P, O = ctx.law(ftg["rocking"], f"{key}.footing.rocking", {}, lay.mass_of[th] + carried * L**2,
                              axis="rotation")
        footing_elements.append(_element(f"footing_rocking_{uname}", ltype, {th: 1}, P, O,
                                         f"footing_rocking.{uname}", "footing", lay.sup(uname), ctx, f"{key}.name"))
    ltype, P, O = ctx.law(u["pier"], f"{key}.pier", {}, carried)
    lay.elements.append(_element(f"pier_{uname}", ltype, deform, P, O, f"pier.{uname}", "pier", lay.sup(uname), ctx,
                                 f"{key}.name"))
    lay.elements.extend(footing_elements)
    lay.outputs.append(OutputDef(f"unit.{uname}", ((lay.span_q[own[0]], 1),) if own else ((cap, 1),), "m",
                                 f"displacement of unit {uname} relative to its ground"))


def _bearings(ctx: _Ctx, lay: _Layout) -> list[dict]:
    """One bearing per span end on u_span - u_support; the unseating checks of the movable ones
    (docs/physics.md 10.1)."""
    seat_checks = []
    for i, sname, ends, b in lay.bearing_specs:
        q = lay.span_q[sname]
        for j, (un, bl) in enumerate(zip(ends, b)):
            supplied = {"N": sp.Rational(1, 2) * lay.mass_of[q] * psym("g")}
            ltype, P, O = ctx.law(bl, f"spans[{i}].bearings[{j}]", supplied)
            lay.elements.append(_element(f"bearing_{sname}_{un}", ltype, {q: 1, lay.support_mass[un]: -1}, P, O,
                                         f"bearing.{sname}.{un}", "bearing", None, ctx, f"spans[{i}].bearings[{j}]"))
            if ltype in FRICTION_LAWS:
                seat_checks.append(_seat_check(ctx, lay, sname, ends, j, un))
    return seat_checks


def _seat_check(ctx: _Ctx, lay: _Layout, sname: str, ends: list[str], j: int, un: str) -> dict:
    """The unseating check of the movable bearing of span ``sname`` on unit ``un``: the seat,
    span length and pier heights as expressions of the parameters (the run evaluates them with
    its own parameter values: a --set of a seat or a height reaches the check) and as the
    numbers of the file (m)."""
    ex = lay.span_extra[sname]
    chk = {"bearing": f"bearing.{sname}.{un}", "output": f"bearing.{sname}.{un}.deformation"}
    if ex["seat"] is not None:
        sv = ex["seat"][j] if isinstance(ex["seat"], list) else ex["seat"]
        se = ctx.geometry(sv, f"{ex['key']}.seat", sname, "seat")
        chk["seat"], chk["seat_expr"] = ctx.value(se), sp.sstr(se)
    if ex["length"] is not None:
        Ld = ctx.geometry(ex["length"], f"{ex['key']}.length", sname, "length")
        piers = [lay.unit_by_name[u] for u in ends if lay.unit_by_name[u]["type"] == "pier"]
        hts = [ctx.geometry(pu["height"], f"units[{pu['index']}].height", pu["name"], "height")
               for pu in piers if "height" in pu]
        here = lay.unit_by_name[un]
        Hc = (ctx.geometry(here["height"], f"units[{here['index']}].height", un, "height")
              if here["type"] == "pier" and "height" in here
              else (sp.Add(*hts) / len(hts) if hts else sp.Integer(0)))
        N = as_expr(aashto_seat_length(Ld, Hc))
        chk["aashto_N"], chk["aashto_expr"] = ctx.value(N), sp.sstr(N)
        chk["aashto_required"] = AASHTO_SEISMIC_FACTOR * chk["aashto_N"]
    return chk


class _Neighbours:
    """Who is next to whom along the bridge: spans (from their left unit to their right unit)
    and the abutments they rest on."""

    def __init__(self, ctx: _Ctx, lay: _Layout):
        self.ctx, self.lay = ctx, lay
        self.span_ends = {sn: ends for _, sn, ends, _ in lay.bearing_specs}

    def adjacent(self, a, b) -> bool:
        """Neighbours along the bridge: consecutive spans on one unit, or a span and the abutment it rests on."""
        se = self.span_ends
        if a in se and b in se:
            return se[a][1] == se[b][0] or se[b][1] == se[a][0]
        span, abut = (a, b) if a in se else (b, a)
        return span in se and abut in se[span]

    def left_of(self, a, b) -> bool:
        """a lies left of its neighbour b (the order of [[units]])."""
        se = self.span_ends
        if a in se and b in se:
            return se[a][1] == se[b][0]
        if a in se:
            return se[a][1] == b
        return se[b][0] == a

    def side_of(self, ref, key) -> tuple[str, str]:
        """(coordinate, unit) of one side of a joint or restrainer."""
        lay = self.lay
        if ref in lay.span_q:
            return lay.span_q[ref], lay.span_owner[ref]
        if ref in lay.unit_by_name and lay.unit_by_name[ref]["type"] == "abutment":
            return lay.support_mass[ref], ref
        raise self.ctx.src.error(key, f"'{ref}' is neither a span nor an abutment unit")


def _pairs(ctx: _Ctx, lay: _Layout, data: dict) -> None:
    """Joints (on u_left - u_right, the relative distance, positive when the sides approach)
    and restrainers (on the opening u_right - u_left)."""
    src = ctx.src
    nb = _Neighbours(ctx, lay)
    pair_names: set[str] = set()
    for kind in ("joints", "restrainers"):
        lst = data.get(kind, [])
        if not isinstance(lst, list):
            raise src.error(kind, "expected an array of tables")
        for i, jt in enumerate(lst):
            key = f"{kind}[{i}]"
            allowed = {"between", "law", "gap", "doc"} if kind == "joints" else {"between", "law", "doc"}
            check_keys(src, jt, allowed, key, required=("between", "law"))
            bt = jt["between"]
            if not (isinstance(bt, list) and len(bt) == 2):
                raise src.error(f"{key}.between", "expected [left, right]")
            (ql, ul), (qr, ur) = nb.side_of(bt[0], f"{key}.between[0]"), nb.side_of(bt[1], f"{key}.between[1]")
            if bt[0] == bt[1]:
                raise src.error(f"{key}.between", f"'{bt[0]}' twice: a {kind[:-1]} joins two sides")
            if not nb.adjacent(bt[0], bt[1]):
                raise src.error(f"{key}.between", f"'{bt[0]}' and '{bt[1]}' are not neighbours along the bridge "
                                "(a joint is between consecutive spans or a span and the abutment it rests on)")
            if not nb.left_of(bt[0], bt[1]):
                # the order fixes the sign of the deformation (a joint's distance is positive when the
                # sides approach, a restrainer's opening when they part): reversed, the pounding or the
                # cable would act on the wrong side, silently
                raise src.error(f"{key}.between", f"'{bt[0]}' lies right of '{bt[1]}': write between = "
                                f"[\"{bt[1]}\", \"{bt[0]}\"] (left first, in the order of [[units]])")
            if ul == ur:   # two spans of one unit: name the joint after the spans
                ul, ur = bt[0], bt[1]
            supplied = {"m1": lay.mass_of[ql], "m2": lay.mass_of[qr]}
            if kind == "joints":
                ltype, P, O = _joint_law(ctx, jt, key, f"joint_{ul}_{ur}", supplied)
                nm, lab, deform, group = f"joint_{ul}_{ur}", f"joint.{ul}-{ur}", {ql: 1, qr: -1}, "joint"
            else:
                ltype, P, O = ctx.law(jt["law"], f"{key}.law", supplied, allow_none=True)
                nm, lab, deform, group = f"restrainer_{ul}_{ur}", f"restrainer.{ul}-{ur}", {ql: -1, qr: 1}, "restrainer"
            if nm in pair_names:
                raise src.error(key, f"a second {kind[:-1]} between '{bt[0]}' and '{bt[1]}'")
            pair_names.add(nm)
            if ltype != NONE_LAW:
                lay.elements.append(_element(nm, ltype, deform, P, O, lab, group, None, ctx, key))
            if kind == "joints":
                lay.outputs.append(OutputDef(lab, ((ql, 1), (qr, -1)), "m",
                                             f"relative distance {ul}-{ur}, positive when approaching"))


def _joint_law(ctx: _Ctx, jt: dict, key: str, owner: str, supplied: dict):
    """The law of a joint, with its gap given in the joint or in the law (not both, m >= 0)."""
    src = ctx.src
    ltbl = ctx.laws.get(jt["law"]) if isinstance(jt["law"], str) else None
    if "gap" in jt and isinstance(ltbl, dict) and "gap" in ltbl:
        # the law table's gap won and the joint's own was dropped without a word
        lk = ctx.law_keys.get(jt["law"], f"laws.{jt['law']}")
        raise src.error(f"{key}.gap", f"the joint gives a gap and its law '{jt['law']}' binds one too "
                        f"({lk}.gap): give the gap in one place")
    if "gap" in jt:
        gexpr = ctx.binding(jt["gap"], f"{key}.gap", owner, "gap", "m")
        if ctx.value(gexpr) < 0:
            gname = jt["gap"] if isinstance(jt["gap"], str) and jt["gap"] in ctx.params else None
            raise src.error(f"parameters.{gname}.value" if gname else f"{key}.gap",
                            f"gap must not be negative, got {ctx.value(gexpr)!r}")
        supplied["gap"] = gexpr
    ltype, P, O = ctx.law(jt["law"], f"{key}.law", supplied, allow_none=True)
    if "gap" in jt and ltype != NONE_LAW and "gap" not in {p.name for p in LAWS[ltype].params}:
        raise src.error(f"{key}.gap", f"law type '{ltype}' of '{jt['law']}' does not use a gap; "
                        "remove the key or use a pounding law")
    if "gap" in P and ctx.value(P["gap"]) < 0:
        raise src.error(f"{key}.gap", "gap must not be negative")
    return ltype, P, O


def _element_masses(deform: dict[str, sp.Expr], masses: list) -> dict[str, sp.Expr]:
    """The masses a network element's law is given for its deformation Delta = sum b_i q_i:
    ``m``, the mass Delta carries (the reduced mass 1 / sum b_i^2 / m_i: a force F on Delta
    accelerates it by F sum b_i^2 / m_i), the carried mass of a damping ratio (c = 2 zeta
    sqrt(k m): the critical damping of the element on its masses alone); ``m1`` the first
    coordinate's m_1 / b_1^2 and ``m2`` the rest's (1e30 t, a rigid wall, for one coordinate),
    so that a pounding law's m1 m2 / (m1 + m2) is that same m. A mass and its coefficient in
    t and m/m (m/rad for a rotation in t m^2): the order of [[masses]] and of the deformation's
    terms does not matter (red team J: m was the first mass declared, its coefficient ignored,
    so zeta on 'u1 - u2' gave 2 zeta sqrt(k m1), 'L*th' 2 zeta sqrt(k J), L times too much)."""
    inv = {q: b ** 2 / next(mm.value for mm in masses if mm.name == q) for q, b in deform.items()}
    qs = list(deform)
    total = sum(inv.values(), sp.Integer(0))
    rest = sum((inv[q] for q in qs[1:]), sp.Integer(0))
    return {"m": 1 / total, "m1": 1 / inv[qs[0]], "m2": 1 / rest if len(qs) > 1 else sp.Float(1e30)}


#: the start of the text of a deformation coefficient's run-time check (derive.ir.param_checks runs
#: these right after the masses)
COEFFICIENT_CHECK = "square of the coefficient of"


def _check_coefficients(src: Source, ctx: _Ctx, key: str, element: str, deform: dict[str, sp.Expr]) -> None:
    """A deformation's coefficient written with parameters ('a*u') must not be 0 (nor infinite)
    at their values: the term is then no term, and the carried mass of a damping ratio, m / b^2,
    is infinite (the refusal read 'c of law ... is nan', naming the law, not the deformation).
    Checked at load and, as b^2 > 0, on every run-time parameter vector."""
    for q, b in deform.items():
        if not as_expr(b).free_symbols:
            continue
        v = ctx.value(b)
        if not (math.isfinite(v) and v != 0.0):
            raise src.error(key, f"the coefficient {language_text(b)} of {q} is {v!r} at the parameter values; "
                                 "it must be a finite non-zero number (drop the term instead)")
        ctx.run_check(f"{COEFFICIENT_CHECK} {q} in the deformation of element {element}", b ** 2, ">0")


def _linear_in(src: Source, key: str, text: Any, ctx: _Ctx, coords: dict[str, sp.Symbol]) -> dict[str, sp.Expr]:
    """coordinate -> coefficient of a linear, offset-free combination of the coordinates."""
    expr = parse_linear_expr(src, text, key, {**ctx.syms(), **coords})
    out = {}
    for q, s in coords.items():
        c = sp.diff(expr, s)
        if c.free_symbols & set(coords.values()):
            raise src.error(key, f"'{text}' is not linear in the coordinates")
        if c != 0:
            out[q] = c
    rest = sp.expand(expr - sum((c * coords[q] for q, c in out.items()), sp.Integer(0)))
    if rest != 0:
        raise src.error(key, f"'{text}' has a constant term ({rest}); put offsets such as gaps into the law parameters")
    if not out:
        raise src.error(key, f"'{text}' involves no coordinate")
    return out


_UNIT_NAMES = {(0, 1, 0): "m", (1, 1, -2): "kN", (1, 2, -2): "kN m", (0, 1, -1): "m/s", (1, 0, 0): "t"}


#: the numbers a binding's product may hold as pure factors (halves, doubles, thirds: 'm1/2' is a
#: mass); any other factor may carry a unit (the Caltrans backfill's H/1.7, 1.7 in m; '100*sqrt(a)'
#: a mass of 100 t), and the product is not judged
SIMPLE_FACTOR_MAX = 4


def _simple_factor(c) -> bool:
    """True for a number p/q with |p|, |q| <= SIMPLE_FACTOR_MAX (0.5 and 2.0 too)."""
    r = sp.nsimplify(c, rational=True) if isinstance(c, sp.Float) else c
    return bool(r.is_Rational) and abs(r.p) <= SIMPLE_FACTOR_MAX and r.q <= SIMPLE_FACTOR_MAX


def _binding_dims(e: sp.Expr, params: dict, judge_numbers: bool = True):
    """The dimension (powers of t, m, s) of an expression of numbers and parameters, by the
    parameters' units; None when a parameter has no stated unit or it holds a function; "mixed"
    when it adds terms of different dimensions.

    ``judge_numbers`` (a law's binding, a mass, a length: :meth:`_Ctx.check_unit`): a number added
    to terms takes their unit ('L_span - 2' is in m), and a product with a number other than a
    simple factor (:data:`SIMPLE_FACTOR_MAX`), whose number may carry a unit, or a power that is
    not a small fraction (a fit's (1/H)^0.96) is not judged (None). Else (an output's coefficient,
    :func:`_coef_dims`) every number is a pure number."""
    if e.is_number:
        return (0.0, 0.0, 0.0)
    if isinstance(e, sp.Symbol):
        p = params.get(e.name)
        return unit_dims(p.unit) if p is not None and p.unit.strip() else None
    if isinstance(e, sp.Mul):
        if judge_numbers and any(a.is_number and not _simple_factor(a) for a in e.args):
            return None
        parts = [_binding_dims(a, params, judge_numbers) for a in e.args if not a.is_number]
        if "mixed" in parts:
            return "mixed"
        return None if any(d is None for d in parts) else tuple(map(sum, zip((0.0, 0.0, 0.0), *parts)))
    if isinstance(e, sp.Pow) and (e.exp.is_Rational and e.exp.q <= 2 if judge_numbers else e.exp.is_number):
        d = _binding_dims(e.base, params, judge_numbers)
        return d if d is None or d == "mixed" else tuple(float(e.exp) * x for x in d)
    if isinstance(e, sp.Add):
        parts = [_binding_dims(a, params, judge_numbers) for a in e.args if not (judge_numbers and a.is_number)]
        if "mixed" in parts:
            return "mixed"
        known = [d for d in parts if d is not None]
        if any(max(abs(x - y) for x, y in zip(d, known[0])) > 1e-9 for d in known):
            return "mixed"
        return known[0] if known and len(known) == len(parts) else None
    return None


def _coef_dims(c: sp.Expr, ctx: _Ctx):
    """The dimension (powers of t, m, s) of an output's coefficient made of numbers and parameters
    with units, None when a parameter's unit is not stated or the terms disagree."""
    d = _binding_dims(c, ctx.params, judge_numbers=False)
    return None if d == "mixed" else d


def _output_unit(src: Source, key: str, o: dict, comb, masses, ctx: _Ctx) -> str:
    """The unit of a ``[[outputs]]`` combination: from its coordinates (m or rad) and its
    coefficients' parameters; a given ``unit`` must agree with it. Unknown ('') when a
    coefficient's parameter has no unit and none is given."""
    kinds = {m.name: m.kind for m in masses}
    dims = set()
    for q, c in comb:
        d = _coef_dims(as_expr(c), ctx)
        if d is None:
            dims = None
            break
        dims.add(tuple(round(x + (1 if kinds.get(q) == "translation" else 0) * (j == 1), 9)
                       for j, x in enumerate(d)))
    given = o.get("unit")
    why = unit_problem(given) if given is not None else None
    if why:
        raise src.error(f"{key}.unit", why)
    if dims is not None and len(dims) > 1:
        raise src.error(f"{key}.expr", f"'{o['expr']}' adds terms of different units (translations in m and "
                        f"rotations in rad, or coefficients of different units)")
    if not dims:
        return given if given is not None else ""
    d = next(iter(dims))
    rot = all(kinds.get(q) == "rotation" for q, _ in comb)
    if d == (0, 0, 0):
        name = "rad" if rot else "-"
    else:
        name = _UNIT_NAMES.get(d) or " ".join(f"{b}^{x:g}" for b, x in zip(("t", "m", "s"), d) if x)
    if given is None:
        return name
    gd = unit_dims(given)
    if gd is None or any(abs(x - y) > 1e-9 for x, y in zip(gd, d)):
        raise src.error(f"{key}.unit", f"'{given}' is not the unit of '{o['expr']}', which is {name}")
    return given


def _axis_of(deform: dict, masses) -> str | None:
    """The axis of a network element's deformation for its law's units: "translation" or
    "rotation" when every coordinate is of that kind with a pure-number coefficient, else None
    (a lever arm such as u1 - L*th: its law's units are not checked against one axis)."""
    kinds = {m.name: m.kind for m in masses}
    ks = {kinds.get(q) for q in deform}
    if len(ks) != 1 or not all(as_expr(c).is_number for c in deform.values()):
        return None
    return "rotation" if ks == {"rotation"} else "translation"


def build_network_level(data: dict, src: Source, name: str, variant: str | None) -> Network:
    """Network level: ``[[masses]]``, ``[[elements]]`` with explicit deformations, ``[[outputs]]``."""
    ctx = _Ctx(src, data)
    excitation = _excitation(src, data["model"])
    for k in ("units", "spans", "joints", "restrainers"):
        if k in data:
            raise src.error(k, "bridge-level key in a network-level file (set model.level = 'bridge')")
    raw_m = data.get("masses")
    if not isinstance(raw_m, list) or not raw_m:
        raise src.error("masses", "a network needs a non-empty [[masses]] array")
    masses = []
    for i, m in enumerate(raw_m):
        key = f"masses[{i}]"
        check_keys(src, m, {"name", "mass", "kind", "support", "doc"}, key, required=("name", "mass"))
        q = check_ident(src, m["name"], f"{key}.name")
        if q in ctx.params or any(x.name == q for x in masses):
            raise src.error(f"{key}.name", f"name '{q}' is already used")
        ctx.claim(q, f"{key}.name")
        for tk in ("doc",):
            if not isinstance(m.get(tk, ""), str):
                raise src.error(f"{key}.{tk}", "expected a string")
        kind = m.get("kind", "translation")
        if kind not in ("translation", "rotation"):
            raise src.error(f"{key}.kind", f"'{kind}' is not 'translation' or 'rotation'")
        support = m.get("support", "ground")
        check_ident(src, support, f"{key}.support")
        masses.append(Mass(q, ctx.mass_expr(m["mass"], f"{key}.mass", "t" if kind == "translation" else "t m^2"), kind,
                           support if excitation == "multi" else "ground", str(m.get("doc", q)), support))
    coords = {m.name: qsym(m.name) for m in masses}
    elements = []
    for i, e in enumerate(data.get("elements", [])):
        key = f"elements[{i}]"
        check_keys(src, e, {"name", "law", "deformation", "support", "label", "doc"}, key,
                   required=("name", "law", "deformation"))
        en = check_ident(src, e["name"], f"{key}.name")
        if any(x.name == en for x in elements):
            raise src.error(f"{key}.name", f"duplicate element name '{en}'")
        label = check_ident(src, e.get("label", en), f"{key}.label", "output")
        deform = _linear_in(src, f"{key}.deformation", e["deformation"], ctx, coords)
        _check_coefficients(src, ctx, f"{key}.deformation", en, deform)
        supplied = _element_masses(deform, masses)
        ltype, P, O = ctx.law(e["law"], f"{key}.law", supplied, supplied["m"], axis=_axis_of(deform, masses))
        support = e.get("support")
        if support is not None:
            check_ident(src, support, f"{key}.support")
        elements.append(_element(en, ltype, deform, P, O, label, "element",
                                 support if excitation == "multi" else None, ctx, f"{key}.name"))
    outputs = []
    for i, o in enumerate(data.get("outputs", [])):
        key = f"outputs[{i}]"
        check_keys(src, o, {"name", "expr", "unit", "doc"}, key, required=("name", "expr"))
        oname = check_ident(src, o["name"], f"{key}.name", "output")
        if any(x.name == oname for x in outputs):
            raise src.error(f"{key}.name", f"duplicate output name '{oname}'")
        if oname in coords:     # every coordinate is an output already (red team Q: the refusal named no key)
            raise src.error(f"{key}.name", f"'{oname}' is the name of a coordinate, which is an output already "
                                           f"(its displacement); give this output another name")
        for tk in ("unit", "doc"):
            if not isinstance(o.get(tk, ""), str):
                raise src.error(f"{key}.{tk}", "expected a string")
        comb = tuple(_linear_in(src, f"{key}.expr", o["expr"], ctx, coords).items())
        outputs.append(OutputDef(oname, comb, _output_unit(src, key, o, comb, masses, ctx), o.get("doc", "")))
    supports = tuple(sorted({m.support for m in masses})) if excitation == "multi" else ("ground",)
    return _finish(ctx, name, masses, elements, outputs, data, variant, excitation, supports)
