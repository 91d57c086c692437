"""Lagrange's equations of a lumped network, derived with sympy (docs/physics.md section 1).

``T = 1/2 sum m_i (q_i' + iota_i u_g,s(i)')^2``, ``V = sum_linear U_e(Delta_e)``,
``D = 1/2 sum_linear c_e Delta_e'^2`` and the generalised forces of the other elements by
virtual work, ``Q_j = -sum_e R_e dDelta_e/dq_j``. Lagrange's equations

    d/dt(dT/dq_j') - dT/dq_j + dV/dq_j + dD/dq_j' = Q_j

give the equations of motion; from them we extract the mass matrix M (Hessian of T), the
stiffness K and damping C of the linear elements, the deformation map B (Delta = B q) and
the load vectors of the ground motions (``-dEOM/da_g = M iota``).

An element may carry an exact, nonlinear deformation Delta(q) (``Element.exact``: a plan model
with ``small_rotations = false``, docs/plan.md section 2). Its generalised force is then
``Q_j = -R dDelta/dq_j`` with the gradient at the current q, its rate ``sum_j dDelta/dq_j q_j'``,
and it is treated as a nonlinear element whatever its law (never in the constant K, C); B holds
its gradient at rest, so the linearised model (K0, C0, modes, the support check) is that of the
small-rotation model. Every derivative is taken
element by element, so the work grows linearly with the network; M is never inverted
symbolically and nothing large is simplified.

Coordinates are relative to the ground (uniform excitation) or to the unit's own support
(multi-support, unit-relative form of docs/physics.md section 1.4): elements joining two units
then carry the support-displacement difference in their deformation.
"""
from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass, field

import numpy as np
import sympy as sp
from sympy.printing.latex import LatexPrinter

from ..describe.expr import as_expr

from ..describe.elements import DELTA, LAWS, LawModel, derived_values
from ..common.errors import TopologyError, printable
from ..describe.network import Element, Network, psym, qsym
from ..describe.symbols import AccelerationSymbol, CoordSymbol, VelocitySymbol


def vel(q: str) -> sp.Symbol:
    """The velocity q' of coordinate ``q`` (its own kind: a mass named ``<q>_dot`` is not it)."""
    return VelocitySymbol(f"{q}_dot")


def acc(q: str) -> sp.Symbol:
    """The acceleration q'' of coordinate ``q`` (its own kind: a mass named ``<q>_ddot`` is not it)."""
    return AccelerationSymbol(f"{q}_ddot")


def ground_symbols(support: str, multi: bool) -> tuple[sp.Symbol, sp.Symbol, sp.Symbol]:
    """(acceleration, velocity, displacement) symbols of a support's ground motion."""
    sfx = f"_{support}" if multi else ""
    return (sp.Symbol(f"a_g{sfx}", real=True), sp.Symbol(f"v_g{sfx}", real=True),
            sp.Symbol(f"u_g{sfx}", real=True))


STIFF_REL = 1e-12     # an element below this fraction of the stiffest one's stiffness at rest holds nothing


@dataclass
class ElementModel:
    """An element with its law and kinematics.

    The law is built once (:func:`instantiate`), in law-local symbols: each parameter that is a
    number or a plain network parameter enters as itself, each compound parameter expression as
    a placeholder ``b__<param>`` bound in ``binding``, each derived constant as ``c__<name>``.
    This layer writes both out (:meth:`written_out`); the IR binds the same law to its parameter
    slots instead (:func:`generator.derive.ir.build`).
    """

    element: Element
    law: LawModel
    B: dict[str, sp.Expr]              # coordinate -> dDelta/dq
    ground: sp.Expr                    # support-displacement part of Delta (0 for uniform input)
    ground_rate: sp.Expr               # its rate
    R: sp.Symbol                       # the element's resisting force (symbol in the EOM)
    binding: dict = field(default_factory=dict)    # placeholder b__<param> -> its network expression
    exact: sp.Expr | None = None       # the exact deformation Delta(q) (nonlinear kinematics); B its gradient at rest

    @property
    def name(self) -> str:
        return self.element.name

    def written_out(self, expr) -> sp.Expr:
        """A law expression in network symbols: derived constants and placeholders written out."""
        sub = self.__dict__.get("_derived_sub")
        if sub is None:
            sub = self.__dict__["_derived_sub"] = derived_values(self.law)
        e = as_expr(expr)
        if sub:
            e = e.xreplace(sub)
        return e.xreplace(self.binding) if self.binding else e

    @property
    def k0(self) -> sp.Expr:
        """Initial (linearised) stiffness, kN/m or kN m/rad, in network symbols."""
        return self.written_out(self.law.k0)

    @property
    def c0(self) -> sp.Expr:
        """Initial (linearised) damping, kN s/m or kN m s/rad, in network symbols."""
        return self.written_out(self.law.c0)

    @property
    def linear(self) -> bool:
        """Whether the element enters V and D of Lagrange's equations (a linear law on a linear
        deformation); every other element is a force R acting through dDelta/dq."""
        return self.law.linear and self.exact is None

    def gradient(self) -> dict[str, sp.Expr]:
        """coordinate -> dDelta/dq: B, or for an exact deformation its gradient (expressions of
        the coordinates), in the order of B and then of the coordinates only the exact form has."""
        if self.exact is None:
            return self.B
        g = self.__dict__.get("_gradient")
        if g is None:
            syms = sorted((s for s in self.exact.free_symbols if isinstance(s, CoordSymbol)), key=str)
            names = list(self.B) + [s.name for s in syms if s.name not in self.B]
            g = self.__dict__["_gradient"] = {q: sp.diff(self.exact, qsym(q)) for q in names}
        return g

    def deformation(self) -> sp.Expr:
        if self.exact is not None:
            return self.exact + self.ground
        return sum((c * qsym(q) for q, c in self.B.items()), sp.Integer(0)) + self.ground

    def deformation_rate(self) -> sp.Expr:
        return sum((c * vel(q) for q, c in self.gradient().items()), sp.Integer(0)) + self.ground_rate


@dataclass
class SymbolicModel:
    """The derived, inspectable model (sympy objects)."""

    network: Network
    coords: list[str]
    elements: list[ElementModel]
    T: sp.Expr
    V: sp.Expr
    D: sp.Expr
    eom: list[sp.Expr]                 # residuals: EOM_j = 0
    M: sp.Matrix
    K: sp.Matrix                       # linear elements
    C: sp.Matrix
    K0: sp.Matrix                      # linearised: every element at its initial stiffness
    C0: sp.Matrix
    B: sp.Matrix                       # rows: elements, columns: coordinates
    load: dict[str, sp.Matrix]         # support -> M iota_s (the a_g coefficient vector)
    supports: list[str]
    ground: dict[str, tuple[sp.Symbol, sp.Symbol, sp.Symbol]]
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.coords)

    @property
    def multi(self) -> bool:
        return self.network.excitation == "multi"

    def influence(self, support: str | None = None) -> list[sp.Expr]:
        """Influence vector iota (1 translation, 0 rotation) of a support (uniform: the only one)."""
        s = support or self.supports[0]
        L = self.load[s]
        return [sp.simplify(L[i] / self.M[i, i]) if L[i] != 0 else sp.Integer(0) for i in range(self.n)]

    def values(self, overrides: dict[str, float] | None = None) -> dict[sp.Symbol, float]:
        vals = {psym(p.name): sp.Float(p.value) for p in self.network.params}
        for k, v in (overrides or {}).items():
            vals[psym(k)] = sp.Float(float(v))
        return vals

    def numeric(self, mat: sp.Matrix, overrides: dict[str, float] | None = None) -> np.ndarray:
        vals = self.values(overrides)
        out = np.zeros(mat.shape)
        for (i, j), v in mat.todok().items():
            out[i, j] = float(v) if v.is_Number else float(v.xreplace(vals))
        return out

    def element_stiffness(self, em: ElementModel, vals: dict | None = None) -> float:
        """The element's stiffness at rest (kN/m, kN m/rad): its initial stiffness k0, for a
        linear law the curvature of its stored energy at Delta = 0."""
        return _float_or_0(_stiffness_expr(em), self.values() if vals is None else vals)

    def stiff(self, vals: dict) -> dict:
        """element -> whether it has stiffness at rest: more than STIFF_REL of the stiffest
        element's (a 1e-12 kN/m abutment beside 1e5 kN/m holds nothing; 1e4 beside 1e13 does)."""
        return _stiff_of({id(em): self.element_stiffness(em, vals) for em in self.elements})

    def zero_mechanisms(self, floors: dict | None = None) -> dict[str, str]:
        """user parameter -> the coordinate left unsupported when that parameter alone is 0 (a
        stiffness whose element is the only support of a mass; the load refuses such a layout,
        and a run-time value 0 must be refused the same way: red team 5, ``--set k1=0`` ran and
        u1 drifted 1.43 m). Only parameters whose 0 takes some element's stiffness at rest away
        are tried; combinations of zeros are not. ``floors`` (filled when given): parameter -> the
        largest value below the file's at which the mass is still unsupported (a stiffness of
        1e-15 kN/m beside 1e4 holds nothing either: :meth:`stiff`), found by bisection in
        log10(value / file value) to 1e-4 decades."""
        if self.n == 0 or self.network.free_masses:
            return {}
        base = self.values()
        k_expr = {id(em): _stiffness_expr(em) for em in self.elements}
        ks0 = {i: _float_or_0(k, base) for i, k in k_expr.items()}
        stiff0 = _stiff_of(ks0)
        out = {}

        # the geometry rows of the elements at the file's values: an element whose B does not
        # read the parameter tried keeps its row (the same floats), only the others are evaluated
        base_rows = self._b_rows(base)
        b_free = {id(em): set().union(*(as_expr(c).free_symbols for c in em.B.values())) for em in self.elements}

        def unsupported(prm, hit, v: float) -> list:
            vals = dict(base)
            vals[psym(prm.name)] = sp.Float(v)
            stiff = _stiff_of({**ks0, **{i: _float_or_0(k_expr[i], vals) for i in hit}})
            if stiff == stiff0:
                return []
            rows = {i: r for i, r in base_rows.items() if psym(prm.name) not in b_free[i]}
            return self.mechanisms(stiff=stiff, vals=vals, rows=rows)
        for prm in self.network.params:
            s = psym(prm.name)
            hit = [i for i, k in k_expr.items() if s in k.free_symbols]
            if not float(prm.value) > 0 or not hit:
                continue
            mech = unsupported(prm, hit, 0.0)
            if not mech:
                continue
            out[prm.name] = mech[0][0]
            if floors is not None:
                lo, hi = -300.0, 0.0            # decades below the file's value: unsupported at lo, not at hi
                if not unsupported(prm, hit, float(prm.value) * 10.0 ** lo):
                    floors[prm.name] = 0.0
                    continue
                while hi - lo > 1e-4:
                    mid = 0.5 * (lo + hi)
                    lo, hi = (mid, hi) if unsupported(prm, hit, float(prm.value) * 10.0 ** mid) else (lo, mid)
                floors[prm.name] = float(prm.value) * 10.0 ** lo
        return out

    def _b_rows(self, vals: dict, only=None) -> dict:
        """id(element) -> its geometry row B (in coordinates) at the values ``vals``, for the
        elements ``only`` (all when None)."""
        index = {q: i for i, q in enumerate(self.coords)}
        rows = {}
        for em in self.elements if only is None else only:
            r = np.zeros(self.n)
            for q, c in em.B.items():
                r[index[q]] = float(as_expr(c).xreplace(vals))
            rows[id(em)] = r
        return rows

    def mechanisms(self, constraints: bool = True, overrides: dict[str, float] | None = None,
                   stiff: dict | None = None, vals: dict | None = None,
                   rows: dict | None = None) -> list[tuple[str, np.ndarray]]:
        """The displacement patterns that no element with stiffness resists (the null space of the
        linearised K), found from the geometry alone: the rows of B of the elements with a
        positive stiffness at rest (and, with ``constraints``, of the exact-friction interfaces,
        rigid while stuck), columns and rows scaled to unit length, so that a very stiff element
        (1e13 kN/m beside 1e4) is no mechanism (red team: the eigenvalues of K relative to the
        largest flagged one). Per pattern: its dominant coordinate and the vector (in coordinates).
        ``vals`` (the values, instead of the file's with ``overrides``) and ``rows`` (the rows of
        some elements at those values, :meth:`_b_rows`) spare :meth:`zero_mechanisms` the work."""
        if self.n == 0:
            return []
        vals = self.values(overrides) if vals is None else vals
        stiff = self.stiff(vals) if stiff is None else stiff
        used = [em for em in self.elements if (constraints and em.law.constraint) or stiff[id(em)]]
        known = rows or {}
        fresh = self._b_rows(vals, [em for em in used if id(em) not in known])
        rows = []
        for em in used:
            r = known[id(em)] if id(em) in known else fresh[id(em)]
            if np.any(r):
                rows.append(r / np.linalg.norm(r))
        S = np.array(rows) if rows else np.zeros((1, self.n))
        cn = np.linalg.norm(S, axis=0)
        Sc = S / np.where(cn > 0, cn, 1.0)[None, :]
        _, sv, Vt = np.linalg.svd(Sc, full_matrices=True)
        sv = np.concatenate([sv, np.zeros(self.n - len(sv))]) if len(sv) < self.n else sv[: self.n]
        tol = 1e-9 * max(1.0, float(sv.max()) if sv.size else 1.0)
        # the mass named: of those the pattern moves, one held by an element without stiffness at
        # rest (exact friction, a gap, a backfill: where the support is missing), else the largest
        soft = {q for em in self.elements if not stiff[id(em)] for q in em.B}
        out = []
        for k in np.nonzero(sv <= tol)[0]:
            v = Vt[k] / np.where(cn > 0, cn, 1.0)          # back to coordinates
            a = np.abs(Vt[k])
            moved = [i for i in np.argsort(-a, kind="stable") if a[i] > 0.1 * a.max()]
            i = next((i for i in moved if self.coords[i] in soft), moved[0])
            out.append((self.coords[int(i)], v / np.max(np.abs(v))))
        return out

    def check_supported(self) -> None:
        """Refuse a layout with a mass that nothing holds (a mechanism of the linearised model
        in which a stuck exact-friction interface counts as rigid, :meth:`mechanisms`): such a
        model would run and drift, giving plausible-looking nonsense. Every command derives
        through here, so simulate refuses what inspect refuses."""
        if self.network.free_masses:
            return          # declared in the file: free bodies (impact tests, a block thrown at a wall)
        m = np.diag(self.numeric(self.M))
        if self.n == 0 or np.any(~np.isfinite(m)) or np.any(m <= 0):
            return          # the builder reports bad masses with their keys
        mech = self.mechanisms(constraints=True)
        if mech:
            q = mech[0][0]
            mass = self.network.mass(q)
            held_by = [em for em in self.elements if q in em.B]
            if any(em.element.group == "abutment" for em in held_by):
                laws = ", ".join(sorted({em.element.law for em in held_by if em.element.group == "abutment"}))
                how = (f"its backfill ({laws}) has no stiffness at rest; give unit '{mass.unit_name or q}' "
                       "a `foundation` law (piles or a footing, in parallel with the backfill), e.g. "
                       "foundation = \"abut_piles\" with [laws.abut_piles] type = \"kelvin\"")
            else:
                how = ("add a spring, bearing or footing (an abutment: a `foundation` law on its unit, in parallel "
                       "with the backfill)")
            raise TopologyError(f"mass '{q}' ({mass.label or 'mass'}) is not supported: no element with stiffness "
                                f"holds it (the linearised model has a zero-frequency mode); {how} "
                                "(or declare [model] free_masses = true for free bodies)",
                                self.network.source or self.network.name)

    def rigid_note(self, q: str, overrides: dict[str, float] | None = None) -> str:
        """What holds coordinate ``q`` of a zero-frequency mode of the linearised model."""
        stiff = self.stiff(self.values(overrides))
        held = [em for em in self.elements if q in em.B]
        soft = [em.element.display for em in held if not stiff[id(em)]]
        if any(em.law.constraint for em in held):
            return (f"'{q}' is held only by {', '.join(soft)} (no stiffness at rest: exact friction is rigid "
                    "only while stuck, so the linearised model has a rigid-body mode)")
        return f"'{q}' is held by no element with stiffness at rest" + (f" ({', '.join(soft)})" if soft else "")

    def modal(self, overrides: dict[str, float] | None = None, rigid: bool = False):
        """Natural periods (s, descending) and mode shapes (columns, max |.| = 1) of the
        linearised model (abutments passive and undegraded, gaps open, bearings free,
        piers elastic). A zero-frequency (rigid-body) mode, :meth:`mechanisms` without the
        stuck interfaces (a block held only by friction), is refused naming its mass, or with
        ``rigid`` returned first with the period inf."""
        Mn = self.numeric(self.M, overrides)
        Kn = self.numeric(self.K0, overrides)
        m = np.diag(Mn)
        where = self.network.source or self.network.name
        if np.any(m <= 0):
            raise TopologyError("mass matrix is not positive definite", where)
        s = 1.0 / np.sqrt(m)
        A = Kn * s[:, None] * s[None, :]
        w2, V = np.linalg.eigh(A)
        mech = self.mechanisms(constraints=False, overrides=overrides)     # at this run's values
        if mech and not rigid:
            raise TopologyError(f"the linearised model has a zero-frequency mode: "
                                f"{self.rigid_note(mech[0][0], overrides)}", where)
        w2 = np.where(np.arange(len(w2)) < len(mech), 0.0, w2)    # eigh sorts ascending: the rigid ones first
        if np.any(w2[len(mech):] <= 0):
            k = len(mech) + int(np.argmin(w2[len(mech):]))
            raise TopologyError(f"the linearised stiffness is not positive definite (a mode dominated by "
                                f"'{self.coords[int(np.argmax(np.abs(V[:, k])))]}' has w^2 = {w2[k]:.3g} 1/s^2)", where)
        phi = V * s[:, None]
        phi = phi / np.max(np.abs(phi), axis=0)[None, :]
        for k in range(phi.shape[1]):
            i = int(np.argmax(np.abs(phi[:, k])))
            if phi[i, k] < 0:
                phi[:, k] *= -1
        with np.errstate(divide="ignore"):
            periods = np.where(w2 > 0, 2 * math.pi / np.sqrt(np.maximum(w2, 1e-300)), math.inf)
        order = np.argsort(-periods, kind="stable")
        return periods[order], phi[:, order]


def _ground_terms(el: Element, B: dict[str, sp.Expr], net: Network, multi: bool, gsyms) -> tuple[sp.Expr, sp.Expr]:
    """Support-motion part of an element's deformation (unit-relative coordinates). A plan model
    gives it per element (``Element.ground``, docs/plan.md section 12: empty for one uniform motion
    of two components); its coefficients may hold the coordinates (an exact contact's normal), the
    rate is then the partial rate through the ground motion (``derive`` folds such a part into the
    exact deformation, so that its gradient reaches the generalised forces)."""
    if net.plane == "plan":
        disp = sp.Add(*[as_expr(c) * gsyms[s][2] for s, c in el.ground])
        rate = sp.Add(*[as_expr(c) * gsyms[s][1] for s, c in el.ground])
        return disp, rate
    if not multi:
        return sp.Integer(0), sp.Integer(0)
    masses = {m.name: m for m in net.masses}
    gsum = sum((c * masses[q].iota for q, c in B.items()), sp.Integer(0))
    own = el.support or masses[next(iter(B))].support
    disp, rate = sp.Integer(0), sp.Integer(0)
    for q, c in B.items():
        m = masses[q]
        if m.iota:
            disp += c * gsyms[m.support][2]
            rate += c * gsyms[m.support][1]
    disp -= gsum * gsyms[own][2]
    rate -= gsum * gsyms[own][1]
    return sp.expand(disp), sp.expand(rate)


def _time_derivative(expr: sp.Expr, chain: dict) -> sp.Expr:
    """d/dt of an expression of the coordinates, velocities and ground motions; ``chain`` maps
    each such symbol to its time derivative (only the symbols in ``expr`` are visited, so the
    cost does not grow with the number of coordinates)."""
    terms = [sp.diff(expr, s) * chain[s] for s in expr.free_symbols if s in chain]
    return sp.Add(*terms) if terms else sp.Integer(0)


def placeholder(param: str) -> sp.Symbol:
    """Law-local symbol standing for a compound parameter expression (see :class:`ElementModel`)."""
    return sp.Symbol(f"b__{param}", real=True)


def instantiate(el: Element) -> tuple[LawModel, dict]:
    """Build an element's law, the one time it is built: (law model, placeholder binding).

    Numbers and plain parameters are passed as themselves (a law may look at a number, e.g.
    the Gazetas formulas at which side of a footing is longer), compound expressions as
    placeholders, so the symbolic layer and the IR read the same law expressions."""
    law = LAWS[el.law]
    P, binding = {}, {}
    for k, v in el.params:
        v = as_expr(v)
        if v.is_Number or v.is_Symbol:
            P[k] = v
        else:
            P[k] = placeholder(k)
            binding[P[k]] = v
    try:
        lm = law.build(P, dict(el.options))
    except KeyError as exc:
        raise TopologyError(f"element '{el.display}': law '{el.law}' misses parameter {exc}") from None
    return lm, binding


def derive(net: Network) -> SymbolicModel:
    """Derive the equations of motion of a network (see module docstring)."""
    t0 = time.perf_counter()
    coords = [m.name for m in net.masses]
    index = {q: i for i, q in enumerate(coords)}
    multi = net.excitation == "multi"
    supports = list(net.supports)
    gsyms = {s: ground_symbols(s, multi) for s in supports}
    n = len(coords)

    # the chain rule of d/dt: q -> q', q' -> q'', u_g -> v_g, v_g -> a_g
    Q_SYM = {q: qsym(q) for q in coords}
    V_SYM = {q: vel(q) for q in coords}
    A_SYM = {q: acc(q) for q in coords}
    chain = {Q_SYM[q]: V_SYM[q] for q in coords}
    chain.update({V_SYM[q]: A_SYM[q] for q in coords})
    for a, v, u in gsyms.values():
        chain[v] = a
        chain[u] = v

    # kinetic energy and its Lagrange terms, mass by mass (sums collected, then added once:
    # growing an Add term by term re-sorts it every time, quadratic in the span count)
    T_terms = []
    lag_T = [sp.Integer(0)] * n
    for i, m in enumerate(net.masses):
        a, v, _ = gsyms[m.support]
        Ti = m.value * (V_SYM[m.name] + m.iota * v) ** 2 / 2
        T_terms.append(Ti)
        lag_T[i] = _time_derivative(sp.diff(Ti, V_SYM[m.name]), chain) - sp.diff(Ti, Q_SYM[m.name])
    T = sp.Add(*T_terms)

    emodels: list[ElementModel] = []
    V_terms, D_terms = [], []
    lag_V = [sp.Integer(0)] * n
    lag_D = [sp.Integer(0)] * n
    Q = [sp.Integer(0)] * n
    for el in net.elements:
        for q, _ in el.deformation:
            if q not in index:
                raise TopologyError(f"element '{el.display}' uses unknown coordinate '{q}'", net.name)
        B = {q: as_expr(c) for q, c in el.deformation}
        lm, binding = instantiate(el)
        g, gr = _ground_terms(el, B, net, multi, gsyms)
        exact = el.exact
        if exact is not None and g != 0:     # Delta(q, u_g): the gradient in q holds the ground part's
            exact, g = exact + g, sp.Integer(0)
        em = ElementModel(el, lm, B, g, gr, sp.Symbol(f"R_{el.name}", real=True), binding, exact=exact)
        emodels.append(em)
        if em.exact is not None:
            for q in em.gradient():
                if q not in index:
                    raise TopologyError(f"element '{el.display}' uses unknown coordinate '{q}'", net.name)
        if em.linear:
            delta = em.deformation()
            rate = em.deformation_rate()
            Ue = em.written_out(lm.energy[0]).subs(DELTA, delta)
            De = em.c0 * rate**2 / 2
            V_terms.append(Ue)
            D_terms.append(De)
            for q in B:
                lag_V[index[q]] += sp.factor_terms(sp.diff(Ue, Q_SYM[q]))
                lag_D[index[q]] += sp.factor_terms(sp.diff(De, V_SYM[q]))
        else:
            for q, c in em.gradient().items():
                Q[index[q]] += -em.R * c
    V = sp.Add(*V_terms) if V_terms else sp.Integer(0)
    D = sp.Add(*D_terms) if D_terms else sp.Integer(0)
    lin = [lag_T[j] + lag_V[j] + lag_D[j] for j in range(n)]
    eom = [lin[j] - Q[j] for j in range(n)]
    t1 = time.perf_counter()

    # extract the linear operators, row by row over the symbols each row contains (from the rows
    # without the element forces Q: with constant B those hold no coordinate, with an exact
    # deformation R dDelta/dq does, and is no part of the constant K)
    M = sp.zeros(n, n)
    K = sp.zeros(n, n)
    C = sp.zeros(n, n)
    load = {s: sp.zeros(n, 1) for s in supports}
    role = {}
    for q in coords:
        role[A_SYM[q]] = (M, index[q])
        role[Q_SYM[q]] = (K, index[q])
        role[V_SYM[q]] = (C, index[q])
    for i, r in enumerate(lin):
        fs = r.free_symbols
        for sym in fs:          # only the symbols of this row: linear in the number of elements
            if sym in role:
                mat, j = role[sym]
                mat[i, j] = sp.expand(sp.diff(r, sym))
        for s in supports:
            a = gsyms[s][0]
            if a in fs:
                load[s][i] = sp.expand(sp.diff(r, a))
    if any(i != j for (i, j) in M.todok()):       # the nonzero entries only, not n^2 reads
        raise TopologyError("the mass matrix is not diagonal: only lumped masses are supported", net.name)
    Bm = sp.zeros(len(emodels), n)
    K0, C0 = K.copy(), C.copy()
    for e, em in enumerate(emodels):
        for q, c in em.B.items():
            Bm[e, index[q]] = c
        if not em.linear:
            k0, c0 = em.k0, em.c0
            for qa, ca in em.B.items():
                for qb, cb in em.B.items():
                    if k0 != 0:
                        K0[index[qa], index[qb]] += k0 * ca * cb
                    if c0 != 0:
                        C0[index[qa], index[qb]] += c0 * ca * cb
    t2 = time.perf_counter()
    sm = SymbolicModel(net, coords, emodels, T, V, D, eom, M, K, C, K0, C0, Bm, load, supports, gsyms,
                       {"lagrange_s": t1 - t0, "extract_s": t2 - t1})
    sm.check_supported()
    return sm


# ---------------------------------------------------------------------------------------
# Inspection
# ---------------------------------------------------------------------------------------

def _eom_equation(sm: SymbolicModel, j: int) -> sp.Eq:
    r = sm.eom[j]
    rhs = sp.Integer(0)
    for s in sm.supports:
        a = sm.ground[s][0]
        rhs -= sm.load[s][j] * a
    return sp.Eq(r + rhs, rhs, evaluate=False)


def _stiffness_expr(em) -> sp.Expr:
    """An element's stiffness at rest as an expression of the parameters (kN/m, kN m/rad): its
    initial stiffness k0, for a linear law the curvature of its stored energy at Delta = 0."""
    return as_expr(sp.diff(em.written_out(em.law.energy[0]), DELTA, 2).subs(DELTA, 0) if em.law.linear else em.k0)


def _float_or_0(k: sp.Expr, vals: dict) -> float:
    """An element's stiffness at rest at these values (kN/m ...), 0 where it is not a number."""
    try:
        return float(k.xreplace(vals))
    except (TypeError, ValueError):
        return 0.0


def _stiff_of(ks: dict) -> dict:
    """element id -> whether its stiffness at rest ``ks[id]`` holds anything: more than STIFF_REL
    of the stiffest element's (a 1e-12 kN/m abutment beside 1e5 kN/m holds nothing; 1e4 beside
    1e13 does)."""
    kmax = max([k for k in ks.values() if math.isfinite(k)] + [0.0])
    return {k: (v > STIFF_REL * kmax if kmax > 0 else False) for k, v in ks.items()}


def inspect_data(sm: SymbolicModel, overrides: dict[str, float] | None = None) -> dict:
    """Numbers at the file's parameter values (the JSON of ``bridgegen inspect``)."""
    periods, shapes = sm.modal(overrides, rigid=True)
    infl = [[float(v) for v in sm.influence(s)] for s in sm.supports]
    rigid = (sm.mechanisms(constraints=False, overrides=overrides)
             if not all(math.isfinite(t) for t in periods) else [])
    data = {
        "model": sm.network.name,
        "dofs": sm.coords,
        "dof_units": ["rad" if m.kind == "rotation" else "m" for m in sm.network.masses],
        "M": sm.numeric(sm.M, overrides).tolist(),
        "K": sm.numeric(sm.K0, overrides).tolist(),
        "C": sm.numeric(sm.C0, overrides).tolist(),
        "K_linear_elements": sm.numeric(sm.K, overrides).tolist(),
        "C_linear_elements": sm.numeric(sm.C, overrides).tolist(),
        "B": sm.numeric(sm.B, overrides).tolist(),
        "influence": infl[0] if len(infl) == 1 else infl,
        "supports": sm.supports,
        # a rigid-body mode (a block held only by friction) has no period: null, frequency 0
        "periods": [float(t) if math.isfinite(t) else None for t in periods],
        "frequencies_hz": [float(1 / t) for t in periods],
        "mode_shapes": shapes.T.tolist(),
        "rigid_body_modes": [{"mode": k + 1, "dominant": q, "note": sm.rigid_note(q, overrides)}
                             for k, (q, _) in enumerate(rigid)],     # modes 1..r: their period is inf
        "elements": [{"name": em.name, "label": em.element.display, "law": em.element.law,
                      "deformation": str(em.deformation()), "modes": em.law.modes}
                     for em in sm.elements],
        "notes": "K and C are the linearised matrices (every element at its initial stiffness: abutments "
                 "passive and undegraded, gaps open, movable bearings free, piers elastic); "
                 "K_linear_elements/C_linear_elements hold the linear elements only.",
    }
    return data


def _fmt_matrix(A: np.ndarray, names: list[str]) -> str:
    w = max(len(n) for n in names)
    rows = []
    for i, n in enumerate(names):
        rows.append(f"  {n:<{w}} " + " ".join(f"{v:11.4g}" for v in A[i]))
    return "\n".join(rows)


def inspect_text(sm: SymbolicModel) -> str:
    net = sm.network
    out = [f"model {net.name}: {printable(net.title)}".rstrip(": "), ""]
    out.append(f"coordinates ({sm.n}), relative to the {'unit supports' if sm.multi else 'ground'}:")
    for m in net.masses:
        out.append(f"  {m.name:<14} {m.kind:<11} mass {m.value}  ({printable(m.label)})")
    out.append("")
    out.append("elements (deformation, law):")
    for em in sm.elements:
        out.append(f"  {em.element.display:<22} Delta = {em.deformation()}   law {em.element.law}"
                   + (f" modes {', '.join(em.law.modes)}" if len(em.law.modes) > 1 else ""))
        for k, v in em.element.params:
            out.append(f"      {k} = {v}")
    out.append("")
    out.append("equations of motion (Lagrange; rotations as θ, rad):")
    for j in range(sm.n):
        out.append(f"  [{_readable(sm, sm.coords[j])}]  {_readable(sm, sp.sstr(_eom_equation(sm, j)))}")
    names = sm.coords
    out += ["", "M (t, t m^2):", _fmt_matrix(sm.numeric(sm.M), names)]
    out += ["", "K linearised (kN/m, kN/rad, kN m/rad):", _fmt_matrix(sm.numeric(sm.K0), names)]
    out += ["", "C linearised (kN s/m ...):", _fmt_matrix(sm.numeric(sm.C0), names)]
    for s in sm.supports:
        out += ["", f"influence vector ({s}): " + ", ".join(str(v) for v in sm.influence(s))]
    periods, shapes = sm.modal(rigid=True)
    rigid = (sm.mechanisms(constraints=False)
             if not all(math.isfinite(t) for t in periods) else [])
    out += ["", "natural periods of the linearised model:"]
    for k, T in enumerate(periods):
        i = int(np.argmax(np.abs(shapes[:, k])))
        if k < len(rigid):
            out.append(f"  mode {k + 1:2d}: rigid body (zero frequency), dominant {rigid[k][0]}: "
                       f"{sm.rigid_note(rigid[k][0])}")
            continue
        out.append(f"  mode {k + 1:2d}: T = {T:8.4f} s  f = {1 / T:8.3f} Hz  dominant {sm.coords[i]}")
    return "\n".join(out) + "\n"


def _readable(sm: SymbolicModel, text: str) -> str:
    """Text with rotation coordinates written as θ (``th_P1_ftg`` -> ``θ_P1_ftg``, ``theta4`` -> ``θ4``),
    their rates included (``θ_P1_ftg_dot``)."""
    for m in sm.network.masses:
        if m.kind != "rotation":
            continue
        q = m.name
        shown = "θ" + q[2:] if q.startswith("th_") else ("θ" + q[5:] if q.startswith("theta") else "θ_" + q)
        text = re.sub(rf"\b{re.escape(q)}(?=(_dot|_ddot)?\b)", shown, text)
    return text


def latex_parts(name: str) -> tuple[str, str]:
    """(base, subscript) of a symbol's LaTeX: ``u_S1`` -> (u, S1), ``u1`` -> (u, 1) (trailing digits
    are a subscript: the red team read ``\\dot{u1}``), ``e_imp`` -> (e, \\mathrm{imp}); a Greek name
    (``zeta``, ``th`` of a rotation aside) its letter, a base of several letters upright
    (``\\mathrm{gap}``, not the product g a p), a subscript word upright too."""
    base, _, sub = name.partition("_")
    m = re.fullmatch(r"([A-Za-z]+?)(\d+)", base) if not sub else None
    if m:
        base, sub = m.group(1), m.group(2)
    if base in _GREEK:
        base = "\\" + base
    elif len(base) > 1:
        base = r"\mathrm{%s}" % base
    parts = [r"\mathrm{%s}" % w if len(w) > 1 and w.isalpha() else w for w in sub.split("_")] if sub else []
    return base, r"\,".join(parts)


_GREEK = {"alpha", "beta", "gamma", "Gamma", "delta", "Delta", "epsilon", "varepsilon", "zeta", "eta", "theta", "Theta",
          "vartheta", "iota", "kappa", "lambda", "Lambda", "mu", "nu", "xi", "Xi", "pi", "Pi", "rho", "varrho", "sigma",
          "Sigma", "tau", "upsilon", "Upsilon", "phi", "Phi", "varphi", "chi", "psi", "Psi", "omega", "Omega"}


def latex_symbol(name: str, accent: str = "", rotation: bool = False) -> str:
    """The LaTeX of one symbol name (:func:`latex_parts`), with ``accent`` (``dot``, ``ddot``); a
    rotation's ``th`` (``rotation``) is theta."""
    base, sub = latex_parts(name)
    if rotation and name.partition("_")[0] in ("th", "theta"):
        base = r"\theta"
    if accent:
        base = rf"\{accent}{{{base}}}"
    return f"{base}_{{{sub}}}" if sub else base


class _Latex(LatexPrinter):
    """sympy's LaTeX with Euler's number upright, ``\\mathrm{e}``, and exp(x) as ``\\exp(x)``: a
    parameter named e (a restitution) stays the italic e (red team: log(e) of the restitution read
    as log of Euler's number, 1)."""

    def _print(self, expr, **kwargs):
        if expr is sp.E:                   # Exp1 prints itself (its own _latex) before any _print_ method
            return r"\mathrm{e}"
        return super()._print(expr, **kwargs)

    def _print_ExpBase(self, expr, exp=None):
        tex = r"\exp{\left(%s \right)}" % self._print(expr.args[0])
        return self._do_exponent(tex, exp)


def latex(expr, names: dict) -> str:
    """LaTeX of an expression or a matrix, its symbols named by ``names`` (symbol -> LaTeX)."""
    return _Latex({"symbol_names": names}).doprint(expr)


def latex_names(symbols, coords=(), rot=()) -> dict:
    """symbol -> LaTeX of every parameter, input and state symbol in ``symbols`` (by its name), and
    of each coordinate in ``coords`` (name, q, q', q'') with its dots; a rotation's ``th`` is theta."""
    names = {}
    for s in symbols:
        n = s.name
        if "." in n:                           # an element's internal state: its element and its name
            a, b = n.split(".", 1)
            names[s] = r"\mathrm{%s}_{\mathrm{%s}}" % (a.replace("_", r"\_"), b.replace("_", r"\_"))
        else:
            names[s] = latex_symbol(n)
    for name, q, v, a in coords:
        for sym, accent in ((q, ""), (v, "dot"), (a, "ddot")):
            names[sym] = latex_symbol(name, accent, name in rot)
    return names


def _latex_names(sm: SymbolicModel) -> dict:
    rot = {m.name for m in sm.network.masses if m.kind == "rotation"}
    free = set()
    for e in [*sm.eom, sm.M, sm.K0, sm.C0, sm.B]:
        free |= e.free_symbols
    coords = [(q, qsym(q), vel(q), acc(q)) for q in sm.coords]
    done = {s for _, *syms in coords for s in syms}
    return latex_names(sorted((s for s in free if s not in done), key=str), coords, rot)


def inspect_latex(sm: SymbolicModel, standalone: bool = False) -> str:
    """The equations of motion and M, K, C, B in LaTeX; ``standalone``: a compilable document."""
    body = _latex_body(sm)
    if not standalone:
        return body
    return ("\\documentclass{article}\n\\usepackage{amsmath}\n\\usepackage[margin=1.5cm,landscape]{geometry}\n"
            "\\allowdisplaybreaks\n\\begin{document}\n\\section*{Equations of motion of "
            + sm.network.name.replace("_", "\\_") + "}\n" + body + "\\end{document}\n")


def _latex_body(sm: SymbolicModel) -> str:
    out = ["% equations of motion of " + sm.network.name, r"\begin{align}"]
    lines = []
    names = _latex_names(sm)
    for j in range(sm.n):
        eq = _eom_equation(sm, j)
        lines.append(latex(eq.lhs, names) + " &= " + latex(eq.rhs, names))
    out.append(" \\\\\n".join(lines))
    out.append(r"\end{align}")
    out.append(r"\[ M = " + latex(sm.M, names) + r" \]")
    out.append(r"\[ K = " + latex(sm.K0, names) + r" \]")
    out.append(r"\[ C = " + latex(sm.C0, names) + r" \]")
    out.append(r"\[ B = " + latex(sm.B, names) + r" \]")
    return "\n".join(out) + "\n"


def inspect_json(sm: SymbolicModel, overrides=None) -> str:
    return json.dumps(inspect_data(sm, overrides), indent=2) + "\n"
