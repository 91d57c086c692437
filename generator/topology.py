"""Topology descriptions: TOML files (stdlib ``tomllib``) or the same dict built in Python.

Two levels (see README, "Topology files"):

* ``level = "bridge"``: units (abutments, piers with footings), spans with the bearing law at
  each end, joints between adjacent spans or span and abutment, optional restrainers; built
  into a network by :mod:`generator.bridge`.
* ``level = "network"``: masses and elements with explicit deformations
  (``deformation = "u2 - u3 - L*theta4"``).

Both levels share ``[model]``, ``[parameters]`` (value, unit, doc), ``[laws]`` (named law
instances: ``type`` plus parameter bindings) and ``[variants.NAME]`` (parameter overrides
and law replacements, selected with ``--variant NAME``).

Every problem raises :class:`TopologyError` naming the file, the key (and the line where it
can be found) and what is wrong; unknown keys are errors, so typos never pass silently.
"""
from __future__ import annotations

import copy
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import sympy as sp

from .errors import TopologyError
from .expr import ExprError, c_fragment, name_problem, parse_expr
from .network import Network, Param

MODEL_KEYS = {"name", "title", "level", "excitation", "default_variant", "g", "description", "free_masses"}
PARAM_KEYS = {"value", "unit", "doc"}


@dataclass
class Source:
    """Where a description came from, for error messages."""

    file: str
    text: str = ""

    def line_of(self, key: str) -> int | None:
        """Best-effort line number of a dotted key such as ``units[1].cap_mass`` in the source."""
        if not self.text:
            return None
        lines = self.text.splitlines()
        tokens = re.findall(r"([A-Za-z0-9_\-]+)(?:\[(\d+)\])?", key)
        if not tokens:
            return None
        headers = []
        for i, ln in enumerate(lines):
            m = re.match(r"^\s*\[(\[?)\s*([^\]]+?)\s*\]", ln)
            if m:
                headers.append((i, m.group(2).replace('"', ""), bool(m.group(1))))
        start, end, rest = 0, len(lines), tokens
        for n in range(len(tokens), 0, -1):
            path = ".".join(t for t, _ in tokens[:n])
            idx = tokens[n - 1][1]
            hits = [h for h in headers if h[1] == path]
            if not hits:
                continue
            h = hits[int(idx)] if idx and int(idx) < len(hits) else hits[0]
            start = h[0]
            later = [x[0] for x in headers if x[0] > start]
            end = later[0] if later else len(lines)
            rest = tokens[n:]
            break
        for name, _ in reversed(rest):
            pat = re.compile(r"^\s*\"?" + re.escape(name) + r"\"?\s*=")
            for i in range(start, end):
                if pat.match(lines[i]):
                    return i + 1
        return start + 1 if start or rest != tokens else None

    def error(self, key: str, msg: str) -> TopologyError:
        line = self.line_of(key)
        k = f"{key}" + (f" (line {line})" if line else "")
        return TopologyError(msg, self.file, k)


def check_keys(src: Source, tbl: Any, allowed: set[str], path: str, required: tuple[str, ...] = ()) -> None:
    if not isinstance(tbl, dict):
        raise src.error(path, f"expected a table, got {type(tbl).__name__}")
    for k in tbl:
        if k not in allowed:
            hint = _closest(k, allowed)
            raise src.error(f"{path}.{k}" if path else k,
                            "unknown key" + (f" (did you mean '{hint}'?)" if hint else "")
                            + f"; allowed: {', '.join(sorted(allowed))}")
    for k in required:
        if k not in tbl:
            raise src.error(f"{path}.{k}" if path else k, "missing required key")


def _closest(word: str, options: set[str]) -> str | None:
    import difflib
    m = difflib.get_close_matches(word, sorted(options), n=1, cutoff=0.6)
    return m[0] if m else None


def check_ident(src: Source, name: Any, key: str, kind: str = "name") -> str:
    """``name`` when it follows the identifier rule of :mod:`generator.expr`, else a TopologyError."""
    why = name_problem(name, kind)
    if why:
        raise src.error(key, why)
    return name


def parse_linear_expr(src: Source, text: Any, key: str, allowed: dict[str, sp.Symbol]) -> sp.Expr:
    """A number or an expression of the ``allowed`` names, parsed as data (:func:`generator.expr.parse_expr`)."""
    try:
        return parse_expr(text, allowed)
    except ExprError as exc:
        raise src.error(key, str(exc)) from None


def read_toml(path: str | Path) -> tuple[dict, Source]:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TopologyError("file not found", str(path)) from None
    except OSError as exc:
        raise TopologyError(f"cannot read file: {exc.strerror}", str(path)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TopologyError(f"TOML syntax error: {exc}", str(path)) from None
    return data, Source(str(path), text)


def variants_of(data: dict) -> list[str]:
    return list(data.get("variants", {}).keys())


def apply_variant(data: dict, src: Source, variant: str | None) -> tuple[dict, str | None]:
    """Merge ``[variants.NAME]`` into the description; returns (merged data, variant used)."""
    variants = data.get("variants", {})
    if not isinstance(variants, dict):
        raise src.error("variants", "expected a table of variants")
    model = data.get("model", {})
    if variant is None:
        variant = model.get("default_variant") if isinstance(model, dict) else None
        if variant is None and variants:
            variant = next(iter(variants))
    if variant is None:
        return data, None
    seen: dict[str, str] = {}
    for vn in variants:
        why = name_problem(vn, "variant")
        if why:
            raise src.error(f"variants.{vn}", why)
        frag = c_fragment(vn)
        if frag in seen:
            raise src.error(f"variants.{vn}", f"variants '{seen[frag]}' and '{vn}' would both become the model "
                            f"name suffix '_{frag}'; rename one")
        seen[frag] = vn
    if variant not in variants:
        raise src.error("variants", f"unknown variant '{variant}'; defined: {', '.join(variants) or 'none'}")
    v = variants[variant]
    check_keys(src, v, {"parameters", "laws", "doc"}, f"variants.{variant}")
    out = copy.deepcopy({k: val for k, val in data.items() if k != "variants"})
    params = out.setdefault("parameters", {})
    vparams = v.get("parameters", {})
    if not isinstance(vparams, dict):
        raise src.error(f"variants.{variant}.parameters", "expected a table of parameter overrides")
    for name, val in vparams.items():
        key = f"variants.{variant}.parameters.{name}"
        if name not in params:
            raise src.error(key, f"overrides parameter '{name}', which [parameters] does not define")
        if isinstance(val, dict):
            check_keys(src, val, PARAM_KEYS, key)
            params[name] = {**params[name], **val}
        else:
            params[name] = {**params[name], "value": val}
    laws = out.setdefault("laws", {})
    vlaws = v.get("laws", {})
    if not isinstance(vlaws, dict):
        raise src.error(f"variants.{variant}.laws", "expected a table of law instances")
    for name, law in vlaws.items():
        if name not in laws:
            raise src.error(f"variants.{variant}.laws.{name}",
                            f"replaces law '{name}', which [laws] does not define; defined: {', '.join(laws) or 'none'}")
        laws[name] = law
    return out, variant


# units of other systems: bridgegen computes in kN, m, s, t and never converts a parameter
FOREIGN_UNITS = {"kg": "t", "N": "kN", "MN": "kN", "mm": "m", "cm": "m", "km": "m", "lb": "kN", "lbf": "kN",
                 "kip": "kN", "kips": "kN", "ft": "m", "in": "m", "inch": "m", "ms": "s", "min": "s", "h": "s",
                 "Pa": "kPa (kN/m^2)", "MPa": "kPa (kN/m^2)", "GPa": "kPa (kN/m^2)", "psi": "kPa", "ksi": "kPa",
                 "deg": "rad", "degree": "rad", "degrees": "rad", "g/cm": "t/m^3"}


def unit_problem(unit: str) -> str | None:
    """Why a parameter's unit string is not of bridgegen's system (kN, m, s, t, rad), or None."""
    for tok in re.findall(r"[A-Za-z]+", unit):
        if tok in FOREIGN_UNITS:
            return (f"unit '{unit}' uses '{tok}': bridgegen computes in kN, m, s, t and rad and converts nothing; "
                    f"give the value in {FOREIGN_UNITS[tok]}")
    return None


def parse_params(src: Source, data: dict) -> dict[str, Param]:
    raw = data.get("parameters", {})
    if not isinstance(raw, dict):
        raise src.error("parameters", "expected a table")
    out: dict[str, Param] = {}
    for name, spec in raw.items():
        key = f"parameters.{name}"
        check_ident(src, name, key)
        if isinstance(spec, (int, float)) and not isinstance(spec, bool):
            spec = {"value": spec}
        check_keys(src, spec, PARAM_KEYS, key, required=("value",))
        val = spec["value"]
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            raise src.error(f"{key}.value", "expected a number")
        if not math.isfinite(float(val)):
            raise src.error(f"{key}.value", f"expected a finite number, got {val!r}")
        for tk in ("unit", "doc"):
            if not isinstance(spec.get(tk, ""), str):
                raise src.error(f"{key}.{tk}", "expected a string")
        why = unit_problem(spec.get("unit", ""))
        if why:
            raise src.error(f"{key}.unit", why)
        out[name] = Param(name, float(val), spec.get("unit", ""), spec.get("doc", ""))
    return out


def model_name(data: dict, src: Source, variant: str | None) -> str:
    model = data.get("model")
    if model is None:
        raise src.error("model", "missing [model] table")
    check_keys(src, model, MODEL_KEYS, "model", required=("name",))
    name = check_ident(src, model["name"], "model.name", "model")
    for tk in ("title", "description", "default_variant"):
        if tk in model and not isinstance(model[tk], str):
            raise src.error(f"model.{tk}", "expected a string")
    if variant:
        name = f"{name}_{c_fragment(variant)}"
    return name


def load_dict(data: dict, file: str = "<python>", variant: str | None = None, text: str = "") -> Network:
    """Build the network of a description given as a dict (the parsed TOML)."""
    src = Source(file, text)
    if not isinstance(data, dict):
        raise TopologyError("description must be a table", file)
    check_keys(src, data, {"model", "parameters", "laws", "variants", "units", "spans", "joints",
                           "restrainers", "masses", "elements", "outputs", "supports"}, "")
    merged, used = apply_variant(data, src, variant)
    name = model_name(merged, src, used)
    level = merged["model"].get("level", "bridge")
    from dataclasses import replace
    free = merged["model"].get("free_masses", False)
    if not isinstance(free, bool):
        raise src.error("model.free_masses", "expected true or false")
    if free and level != "network":
        raise src.error("model.free_masses", "only network-level files may have masses that nothing holds")
    if level == "bridge":
        from .bridge import build_bridge
        return replace(build_bridge(merged, src, name, used), source=file)
    if level == "network":
        from .bridge import build_network_level
        return replace(build_network_level(merged, src, name, used), source=file, free_masses=free)
    raise src.error("model.level", f"unknown level '{level}'; use 'bridge' or 'network'")


def load(path: str | Path, variant: str | None = None) -> Network:
    """Load and validate a topology TOML file into a :class:`Network`."""
    data, src = read_toml(path)
    return load_dict(data, src.file, variant, src.text)
