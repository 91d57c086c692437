"""bridgegen: a symbolic-to-code model generator for the seismic analysis of multi-span bridges.

Pipeline: topology (TOML or Python) -> :mod:`generator.bridge` network -> Lagrange's
equations with sympy (:mod:`generator.mechanics`) -> IR (:mod:`generator.ir`) -> C through
jinja2 (:mod:`generator.emit_c`) or CasADi (:mod:`generator.emit_casadi`) -> cached build
(:mod:`generator.build`) -> shared C event integrator (:mod:`generator.runtime`).
Units: kN, m, s, t (tonne), rad.
"""
__version__ = "0.1.0"
