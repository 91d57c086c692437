"""Wave passage: one record pair at every support of a plan model, delayed by the support's
position along the bridge over an apparent wave speed (``bridgegen motions --wave-speed``,
docs/plan.md section 12).

The ground motion at unit ``U`` (position ``x_U`` m along the deck axis) is the pair
``(x(t - d_U), y(t - d_U))`` with ``d_U = (x_U - min x) / c`` s, ``c`` the apparent speed (m/s)
of the wave along the bridge: the support nearest the source (the smallest position) moves first.
Modelled: the time lag of a travelling wave, nothing else -- no loss of coherency (every
support's motion is the same waveform), no site effects (no amplification or filtering of soil
under a support), no attenuation with distance, no vertical motion. The record is padded with
zeros at the start of each delayed column (the ground at rest until the wave arrives) and at the
end of every column (each has the whole waveform), so it lasts ``T + max d`` and every support
ends at the same ground velocity and displacement.

A delay is applied exactly for the band-limited signal the samples stand for (a phase shift of
the discrete Fourier transform of the zero-padded column), not rounded to a sample: a column
delayed by a whole number of samples is the pair's samples moved, to round-off. Positions come
from the topology (each span's length, the spans laid end to end from the left unit of the first
span; the joint gaps, centimetres, are not counted) or are given (``--positions A1=0,P1=30``).
Units: m, s, m/s, accelerations m/s^2.
"""
from __future__ import annotations

import math
import re

import numpy as np

from ..common.errors import RecordError, TopologyError
from ..common.lazy import lazy
from ..describe.expr import ExprError, parse_float
from . import simqke
from .records import PLAN_COMPONENTS, Record

topology = lazy("..describe.topology", __package__)     # sympy: only when positions come from a topology


def parse_positions(text: str, key: str = "--positions") -> dict[str, float]:
    """``"A1=0,P1=30.5,A2=91"`` -> {unit: position m}: names once each, finite numbers, at least two
    units; a TopologyError naming ``key`` otherwise."""
    out: dict[str, float] = {}
    for part in str(text).split(","):
        m = re.fullmatch(r"\s*([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(\S+)\s*", part)
        if not m:
            raise TopologyError(f"expected UNIT=metres, got {part.strip()[:40]!r} (e.g. A1=0,P1=30,A2=60)", None, key)
        name, val = m.group(1), m.group(2)
        try:
            x = parse_float(val)            # a plain ASCII decimal, finite (never evaluated)
        except ExprError:
            raise TopologyError(f"the position of {name} is not a finite number of metres: {val[:20]!r}", None,
                                key) from None
        if name in out:
            raise TopologyError(f"unit {name} is given twice", None, key)
        out[name] = x
    if len(out) < 2:
        raise TopologyError("wave passage needs at least two supports' positions", None, key)
    return out


def topology_positions(path: str, variant: str | None = None) -> dict[str, float]:
    """{unit: position m along the deck axis} of a plan topology: the left unit of the first span
    at 0, each span's right unit at its left unit's position plus the span's length (as the model
    reads it, after the variant). A chain model, a unit no span reaches, or spans that do not
    follow each other is a TopologyError naming the file and key."""
    data, src = topology.read_toml(path)
    net = topology.load_dict(data, src.file, variant, src.text)
    if getattr(net, "plane", None) != "plan":
        raise TopologyError(f"wave passage makes records for a plan model ([model] plane = \"plan\"), "
                            f"this one is a chain", path, "model.plane")
    merged, _ = topology.apply_variant(data, src, variant)
    length = {s[0]: float(s[1]) for s in dict(net.meta).get("plan_spans", ())}
    units = [str(u.get("name")) for u in merged.get("units", []) if isinstance(u, dict)]
    pos: dict[str, float] = {}
    for i, s in enumerate(merged.get("spans", [])):
        left, right, name = str(s.get("left")), str(s.get("right")), str(s.get("name"))
        if not pos:
            pos[left] = 0.0
        if left not in pos:
            raise TopologyError(f"span {name} starts at {left}, which no span before it reaches: give the "
                                f"positions with --positions", path, f"spans[{i}].left")
        pos[right] = pos[left] + length[name]
    missing = [u for u in units if u not in pos]
    if missing:
        raise TopologyError(f"unit {missing[0]} is not an end of any span: give the positions with "
                            f"--positions", path, "units")
    return {u: pos[u] for u in units}


def delays(positions: dict[str, float], speed: float) -> dict[str, float]:
    """{unit: delay s} = (position - the smallest position) / speed; an infinite speed: 0 everywhere."""
    if not (isinstance(speed, (int, float)) and speed > 0) or math.isnan(speed):
        raise TopologyError(f"the apparent wave speed is a positive number of m/s, got {speed!r}", None,
                            "--wave-speed")
    x0 = min(positions.values())
    return {u: (0.0 if math.isinf(speed) else (x - x0) / speed) for u, x in positions.items()}


def length_problem(positions: dict[str, float], speed: float, duration: float, dt: float) -> str | None:
    """Why records of ``duration`` s every ``dt`` s, padded by the largest delay of ``positions`` at
    ``speed``, are too long for a record (:func:`generator.motions.simqke.check_options`), or None.
    Without it --positions A1=0,A2=1e9 at 1 m/s asked for 1e11 samples (an internal error)."""
    d = max(delays(positions, speed).values())
    why = simqke.check_options(duration + d, dt)
    return f"the largest delay, {d:.6g} s, makes records of {duration + d:.6g} s: {why}" if why else None


def delay_column(a: np.ndarray, dt: float, d: float, n_out: int) -> np.ndarray:
    """``a`` (samples every ``dt`` s) delayed by ``d`` s >= 0, ``n_out`` samples: the band-limited
    shift (the DFT of ``a`` zero-padded past ``n_out`` plus its length, times exp(-i w d)), zero at
    the samples a step or more before ``d``; a zero delay is ``a`` itself followed by zeros."""
    a = np.asarray(a, dtype=float)
    out = np.zeros(n_out)
    if d == 0.0:
        out[:a.size] = a
        return out
    n_fft = 1 << int(math.ceil(math.log2(n_out + a.size)))     # room on both sides: no wrap-round of the tails
    spec = np.fft.rfft(a, n_fft)
    w = 2.0 * math.pi * np.fft.rfftfreq(n_fft, dt)
    spec *= np.exp(-1j * w * d)
    spec[-1] = spec[-1].real if n_fft % 2 == 0 else spec[-1]    # the Nyquist term of a real signal is real
    out = np.fft.irfft(spec, n_fft)[:n_out]
    # at rest until one step before the wave arrives (the ringing of the interpolation); the sample within
    # a step before the arrival is the band-limited signal's, between the rest and the first sample
    out[:int(math.floor(d / dt + 1e-9))] = 0.0
    return out


def wave_passage(pair: Record, positions: dict[str, float], speed: float, order: list[str] | None = None) -> Record:
    """The multi-support plan record of ``pair`` (a Record '# t x y') under wave passage: columns
    ``U.x``, ``U.y`` per unit of ``positions`` (in ``order``, default the positions' order), each
    the pair delayed by the unit's :func:`delays`; length ``n + ceil(max d / dt)`` samples."""
    if pair.acc.ndim != 2 or pair.acc.shape[1] != 2 or (pair.supports and list(pair.supports) != PLAN_COMPONENTS):
        raise RecordError(f"{pair._where()}: wave passage delays a pair (x, y) of a plan model's record")
    why = length_problem(positions, speed, pair.duration, pair.dt)
    if why:
        raise RecordError(f"{pair._where()}: wave passage: {why}")
    d = delays(positions, speed)
    units = list(order or positions)
    n_pad = int(math.ceil(max(d.values()) / pair.dt - 1e-9)) if d else 0
    n_out = pair.n + n_pad
    cols, names = [], []
    for u in units:
        for k, comp in enumerate(PLAN_COMPONENTS):
            cols.append(delay_column(pair.acc[:, k], pair.dt, d[u], n_out))
            names.append(f"{u}.{comp}")
    return Record(np.column_stack(cols), pair.dt, pair.t0, pair.name, names, pair.path)
