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
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import sympy as sp

from .elements import LAWS
from .errors import TopologyError
from .network import Network, Param, is_identifier, psym

_EXPR_OK = re.compile(r"^[A-Za-z0-9_+\-*/(). eE]*$")
_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_VARIANT_OK = re.compile(r"^[A-Za-z0-9_\-]+$")

MODEL_KEYS = {"name", "title", "level", "excitation", "default_variant", "g", "description"}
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


def check_ident(src: Source, name: Any, key: str) -> str:
    if not isinstance(name, str) or not is_identifier(name):
        raise src.error(key, f"'{name}' is not a valid identifier (letters, digits, _; not starting with a digit)")
    return name


def parse_linear_expr(src: Source, text: Any, key: str, allowed: dict[str, sp.Symbol]) -> sp.Expr:
    """Parse an arithmetic expression of known names safely (no eval of arbitrary code)."""
    if isinstance(text, bool):
        raise src.error(key, "expected a number or an expression, got a boolean")
    if isinstance(text, (int, float)):
        return sp.Float(repr(float(text))) if isinstance(text, float) else sp.Integer(text)
    if not isinstance(text, str) or not text.strip():
        raise src.error(key, "expected a number or an expression string")
    if not _EXPR_OK.match(text):
        raise src.error(key, f"expression '{text}' contains characters other than names, numbers and + - * / ( )")
    for tok in _TOKEN.findall(text):
        if tok in ("e", "E") or re.fullmatch(r"[eE]\d*", tok):
            if tok not in allowed:
                continue
        if tok not in allowed:
            raise src.error(key, f"unknown name '{tok}' in '{text}'")
    try:
        from sympy.parsing.sympy_parser import parse_expr
        expr = parse_expr(text, local_dict=dict(allowed), global_dict={"Integer": sp.Integer,
                          "Float": sp.Float, "Rational": sp.Rational, "Symbol": sp.Symbol}, evaluate=True)
    except Exception as exc:  # noqa: BLE001 - parser errors vary by sympy version
        raise src.error(key, f"cannot parse expression '{text}': {exc.__class__.__name__}") from None
    return sp.sympify(expr)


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
    if variant not in variants:
        raise src.error("variants", f"unknown variant '{variant}'; defined: {', '.join(variants) or 'none'}")
    if not _VARIANT_OK.match(variant):
        raise src.error(f"variants.{variant}", "variant names use letters, digits, '_' and '-'")
    v = variants[variant]
    check_keys(src, v, {"parameters", "laws", "doc"}, f"variants.{variant}")
    out = copy.deepcopy({k: val for k, val in data.items() if k != "variants"})
    params = out.setdefault("parameters", {})
    for name, val in v.get("parameters", {}).items():
        key = f"variants.{variant}.parameters.{name}"
        if name not in params:
            raise src.error(key, f"overrides parameter '{name}', which [parameters] does not define")
        if isinstance(val, dict):
            check_keys(src, val, PARAM_KEYS, key)
            params[name] = {**params[name], **val}
        else:
            params[name] = {**params[name], "value": val}
    laws = out.setdefault("laws", {})
    for name, law in v.get("laws", {}).items():
        laws[name] = law
    return out, variant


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
        out[name] = Param(name, float(val), str(spec.get("unit", "")), str(spec.get("doc", "")))
    return out


def model_name(data: dict, src: Source, variant: str | None) -> str:
    model = data.get("model")
    if model is None:
        raise src.error("model", "missing [model] table")
    check_keys(src, model, MODEL_KEYS, "model", required=("name",))
    name = check_ident(src, model["name"], "model.name")
    if variant:
        name = f"{name}_{re.sub(r'[^A-Za-z0-9_]', '_', variant)}"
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
    if level == "bridge":
        from .bridge import build_bridge
        return build_bridge(merged, src, name, used)
    if level == "network":
        from .bridge import build_network_level
        return build_network_level(merged, src, name, used)
    raise src.error("model.level", f"unknown level '{level}'; use 'bridge' or 'network'")


def load(path: str | Path, variant: str | None = None) -> Network:
    """Load and validate a topology TOML file into a :class:`Network`."""
    data, src = read_toml(path)
    return load_dict(data, src.file, variant, src.text)
