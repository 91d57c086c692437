"""Design spectra and response spectra (docs/physics.md sections 7.1 and 7.3).

Design spectra return pseudo-spectral acceleration S_a (m/s^2) at periods T (s), 5 %
damping unless stated. Response spectra use the Nigam & Jennings (1969) exact recursion,
over all periods at once (a small C kernel built through the model cache: eight periods
interleaved per pass, AVX2 where the CPU has it, the same bits either way; a NumPy fallback),
with step subdivision so that every period has at least 16 steps.
"""
from __future__ import annotations

import ctypes as C
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..build import compile as build
from ..common.constants import G  # noqa: E402 (m/s^2)
MOCT_SITE = {"I": 1.0, "II": 1.2, "III": 1.5, "IV": 2.0}
EC8 = {
    1: {"A": (1.00, 0.15, 0.40, 2.0), "B": (1.20, 0.15, 0.50, 2.0), "C": (1.15, 0.20, 0.60, 2.0),
        "D": (1.35, 0.20, 0.80, 2.0), "E": (1.40, 0.15, 0.50, 2.0)},
    2: {"A": (1.00, 0.05, 0.25, 1.2), "B": (1.35, 0.05, 0.25, 1.2), "C": (1.50, 0.10, 0.25, 1.2),
        "D": (1.80, 0.10, 0.30, 1.2), "E": (1.60, 0.05, 0.25, 1.2)},
}


@dataclass(frozen=True)
class Spectrum:
    """A target spectrum: ``sa(T)`` in m/s^2; ``pga`` in m/s^2; a description of the choices."""

    name: str
    pga: float
    func: object
    description: str = ""

    def sa(self, T) -> np.ndarray:
        return np.asarray(self.func(np.asarray(T, dtype=float)), dtype=float)


def moct2005(pga_g: float, soil: str = "I", damping: float = 0.05, ramp: bool = True) -> Spectrum:
    """Korean highway-bridge spectrum (MOCT 2005) in the AASHTO Division I-A form.

    C_s = 1.2 A S / T^(2/3) <= 2.5 A (<= 2.0 A for soil III/IV with A >= 0.3); T > 4 s:
    3 A S / T^(4/3); A = PGA/g. Project choice (docs/physics.md 7.1): a linear ramp from A g at
    T = 0 to 2.5 A g at T0 = 0.2 T_c, T_c = (0.48 S)^1.5, so that S_a(0) = PGA. A damping
    other than 5 % is corrected with the EN 1998-1 factor sqrt(10/(5 + xi%)) (>= 0.55), an
    assumption: the Korean text was not available.
    """
    if soil not in MOCT_SITE:
        raise ValueError(f"soil type '{soil}' is not one of {', '.join(MOCT_SITE)}")
    S = MOCT_SITE[soil]
    A = float(pga_g)
    cap = 2.0 * A if (soil in ("III", "IV") and A >= 0.3) else 2.5 * A
    Tc = (1.2 * S * A / cap) ** 1.5 if cap > 0 else 0.0
    T0 = 0.2 * Tc
    eta = max(np.sqrt(10.0 / (5.0 + 100.0 * damping)), 0.55) if damping != 0.05 else 1.0

    def f(T):
        T = np.maximum(np.asarray(T, dtype=float), 1e-12)
        cs = np.minimum(1.2 * A * S / T ** (2.0 / 3.0), cap)
        cs = np.where(T > 4.0, 3.0 * A * S / T ** (4.0 / 3.0), cs)
        if ramp:
            cs = np.where(T < T0, A + (cap * eta - A) * T / T0, cs * eta)
        else:
            cs = cs * eta
        return cs * G

    return Spectrum(f"moct2005-{soil}", A * G, f,
                    f"MOCT 2005 (AASHTO Div I-A form), soil {soil} (S={S}), A={A} g, plateau to T_c={Tc:.3f} s, "
                    f"ramp from PGA at T=0 to the plateau at T0={T0:.3f} s (project choice)")


def eurocode8(ag_g: float, ground: str = "A", kind: int = 1, damping: float = 0.05) -> Spectrum:
    """EN 1998-1 3.2.2.2 horizontal elastic spectrum, Type 1 or 2, ground A-E; a_g in g."""
    S, TB, TC, TD = EC8[kind][ground]
    ag = ag_g * G
    eta = max(np.sqrt(10.0 / (5.0 + 100.0 * damping)), 0.55)

    def f(T):
        T = np.asarray(T, dtype=float)
        return np.where(T <= TB, ag * S * (1 + T / TB * (2.5 * eta - 1)),
               np.where(T <= TC, 2.5 * ag * S * eta,
               np.where(T <= TD, 2.5 * ag * S * eta * TC / np.maximum(T, 1e-12),
                        2.5 * ag * S * eta * TC * TD / np.maximum(T, 1e-12) ** 2)))

    return Spectrum(f"ec8-type{kind}-{ground}", ag * S, f, f"EN 1998-1 Type {kind}, ground {ground}, a_g={ag_g} g")


def asce7(SDS: float, SD1: float, TL: float = 8.0) -> Spectrum:
    """ASCE 7 two-period design spectrum; S_DS, S_D1 in g; T_L in s."""
    T0, TS = 0.2 * SD1 / SDS, SD1 / SDS

    def f(T):
        T = np.maximum(np.asarray(T, dtype=float), 1e-12)
        return G * np.where(T < T0, SDS * (0.4 + 0.6 * T / T0),
                   np.where(T <= TS, SDS, np.where(T <= TL, SD1 / T, SD1 * TL / T**2)))

    return Spectrum("asce7", 0.4 * SDS * G, f, f"ASCE 7 S_DS={SDS} g, S_D1={SD1} g, T_L={TL} s")


def table(periods, sa_g) -> Spectrum:
    """User-supplied table (period s, S_a in g), log-log interpolation, flat beyond the ends."""
    Tp = np.asarray(periods, dtype=float)
    S = np.asarray(sa_g, dtype=float) * G
    order = np.argsort(Tp)
    Tp, S = Tp[order], S[order]
    if np.any(Tp <= 0) or np.any(S <= 0):
        raise ValueError("spectrum table needs positive periods and ordinates")

    def f(T):
        T = np.clip(np.asarray(T, dtype=float), Tp[0], Tp[-1])
        return np.exp(np.interp(np.log(T), np.log(Tp), np.log(S)))

    return Spectrum("table", float(S[0]), f, f"user table of {len(Tp)} points")


def applied_soil(spec: str, soil: str = "I") -> str | None:
    """The site class a target spectrum is built for: EC8 reads "I", every command's default
    (MOCT rock), as ground A; asce7 takes none (None); MOCT 2005 its own class."""
    if spec == "asce7":
        return None
    if spec in ("ec8-1", "ec8-2", "ec8"):
        return "A" if soil == "I" else soil
    return soil


def target(spec: str, pga_g: float, soil: str = "I", damping: float = 0.05) -> Spectrum:
    """A target spectrum by name: moct2005, ec8-1, ec8-2, asce7 (S_DS = 2.5 PGA, S_D1 = PGA)."""
    if spec == "moct2005":
        return moct2005(pga_g, soil, damping)
    if spec in ("ec8-1", "ec8-2", "ec8"):
        if soil not in ("A", "B", "C", "D", "E", "I"):
            raise ValueError(f"ground type '{soil}' is not one of A, B, C, D, E (Eurocode 8)")
        g = applied_soil(spec, soil)
        return eurocode8(pga_g / EC8[2 if spec == "ec8-2" else 1][g][0], g, 2 if spec == "ec8-2" else 1, damping)
    if spec == "asce7":
        # S_DS = 2.5 PGA and S_D1 = PGA are already the site's values: no site class enters, and one
        # given would be silently ignored ("I" is every command's default: not given)
        if soil != "I":
            raise ValueError(f"asce7 takes no site class (its S_DS = 2.5 PGA and S_D1 = PGA are the site's "
                             f"values); leave out soil '{soil}'")
        return asce7(2.5 * pga_g, pga_g)
    raise ValueError(f"unknown spectrum '{spec}' (moct2005, ec8-1, ec8-2, asce7)")


# ---------------------------------------------------------------------------------------
# Response spectrum
# ---------------------------------------------------------------------------------------

@lru_cache(maxsize=1)
def _kernel():
    src = (Path(__file__).resolve().parent.parent / "runtime" / "bg_spectrum.c").read_text()
    try:
        res = build.build_library("bg_spectrum", {"bg_spectrum.c": src}, ["bg_spectrum.c"])
        lib = build.load_library(res.path)
    except Exception:  # noqa: BLE001 - no compiler: fall back to NumPy
        return None
    f = lib.bg_nigam_jennings
    DP = C.POINTER(C.c_double)
    f.argtypes = [DP, C.c_long, C.c_double, DP, C.c_int, C.c_double, C.POINTER(C.c_int), DP, DP, DP, C.c_int]
    f.restype = C.c_int
    lib.bg_spectrum_simd_available.restype = C.c_int
    f.simd_available = bool(lib.bg_spectrum_simd_available())
    return f


def kernel_kind() -> str:
    """Which response-spectrum kernel this process computes with: "c" (bg_spectrum.c, built here;
    its SIMD and portable paths give the same bits) or "numpy" (no C compiler: the same spectra to
    about 1e-12, not the same bits, and about 1000 times slower)."""
    return "c" if _kernel() is not None else "numpy"


def subdivisions(periods: np.ndarray, dt: float) -> np.ndarray:
    """Sub-steps per sample so that every period has at least 16 steps (the peak of |x| inside a
    step is then refined with the quintic Hermite interpolant of x, x', x'')."""
    return np.maximum(1, np.ceil(16.0 * dt / np.asarray(periods))).astype(np.intc)


def _quintic_peak(h, x0, v0, a0, x1, v1, a1):
    """Vectorised twin of quintic_peak() in bg_spectrum.c."""
    s = v0 / (v0 - v1)
    for _ in range(8):
        s2, s3, s4 = s * s, s**3, s**4
        d1 = (x0 * (-30 * s2 + 60 * s3 - 30 * s4) + h * v0 * (1 - 18 * s2 + 32 * s3 - 15 * s4)
              + h * h * a0 * 0.5 * (2 * s - 9 * s2 + 12 * s3 - 5 * s4) + x1 * (30 * s2 - 60 * s3 + 30 * s4)
              + h * v1 * (-12 * s2 + 28 * s3 - 15 * s4) + h * h * a1 * 0.5 * (3 * s2 - 8 * s3 + 5 * s4))
        d2 = (x0 * (-60 * s + 180 * s2 - 120 * s3) + h * v0 * (-36 * s + 96 * s2 - 60 * s3)
              + h * h * a0 * 0.5 * (2 - 18 * s + 36 * s2 - 20 * s3) + x1 * (60 * s - 180 * s2 + 120 * s3)
              + h * v1 * (-24 * s + 84 * s2 - 60 * s3) + h * h * a1 * 0.5 * (6 * s - 24 * s2 + 20 * s3))
        ds = np.where(d2 != 0, d1 / np.where(d2 != 0, d2, 1.0), 0.0)
        s = np.clip(s - ds, 0.0, 1.0)
    s2, s3, s4, s5 = s * s, s**3, s**4, s**5
    return (x0 * (1 - 10 * s3 + 15 * s4 - 6 * s5) + h * v0 * (s - 6 * s3 + 8 * s4 - 3 * s5)
            + h * h * a0 * 0.5 * (s2 - 3 * s3 + 3 * s4 - s5) + x1 * (10 * s3 - 15 * s4 + 6 * s5)
            + h * v1 * (-4 * s3 + 7 * s4 - 3 * s5) + h * h * a1 * 0.5 * (s3 - 2 * s4 + s5))


def _nj_numpy(a, dt, periods, zeta, sub):
    out = {"sd": np.zeros(len(periods)), "sv": np.zeros(len(periods)), "psa": np.zeros(len(periods)),
           "sa_abs": np.zeros(len(periods))}
    for m in np.unique(sub):
        idx = np.nonzero(sub == m)[0]
        T = periods[idx]
        h = dt / m
        w = 2 * np.pi / T
        wd = w * np.sqrt(1 - zeta**2)
        E, S, Cc = np.exp(-zeta * w * h), np.sin(wd * h), np.cos(wd * h)
        r = zeta / np.sqrt(1 - zeta**2)
        a11, a12 = E * (r * S + Cc), E * S / wd
        a21, a22 = -w / np.sqrt(1 - zeta**2) * E * S, E * (Cc - r * S)
        t1, t2 = (2 * zeta**2 - 1) / (w**2 * h), 2 * zeta / (w**3 * h)
        b11 = E * ((t1 + zeta / w) * S / wd + (t2 + 1 / w**2) * Cc) - t2
        b12 = -E * (t1 * S / wd + t2 * Cc) - 1 / w**2 + t2
        b21 = E * ((t1 + zeta / w) * (Cc - r * S) - (t2 + 1 / w**2) * (wd * S + zeta * w * Cc)) + 1 / (w**2 * h)
        b22 = -E * (t1 * (Cc - r * S) - t2 * (wd * S + zeta * w * Cc)) - 1 / (w**2 * h)
        af = np.interp(np.arange((len(a) - 1) * m + 1) / m, np.arange(len(a)), a) if m > 1 else a
        x = np.zeros(len(T)); v = np.zeros(len(T))
        xm = np.zeros(len(T)); vm = np.zeros(len(T)); am = np.zeros(len(T))
        for i in range(len(af) - 1):
            xn = a11 * x + a12 * v + b11 * af[i] + b12 * af[i + 1]
            vn = a21 * x + a22 * v + b21 * af[i] + b22 * af[i + 1]
            cross = ((v > 0) & (vn <= 0)) | ((v < 0) & (vn >= 0))
            if np.any(cross):
                c = np.nonzero(cross)[0]
                acc0 = -af[i] - 2 * zeta * w[c] * v[c] - w[c] ** 2 * x[c]
                acc1 = -af[i + 1] - 2 * zeta * w[c] * vn[c] - w[c] ** 2 * xn[c]
                xp = np.abs(_quintic_peak(h, x[c], v[c], acc0, xn[c], vn[c], acc1))
                xm[c] = np.maximum(xm[c], xp)
            x, v = xn, vn
            np.maximum(xm, np.abs(x), out=xm)
            np.maximum(vm, np.abs(v), out=vm)
            np.maximum(am, np.abs(2 * zeta * w * v + w**2 * x), out=am)
        out["sd"][idx], out["sv"][idx], out["sa_abs"][idx] = xm, vm, am
        out["psa"][idx] = w**2 * xm
    return out


def response_spectrum(acc, dt: float, periods, damping: float = 0.05, backend: str = "auto",
                      sd_only: bool = False) -> dict:
    """Response spectrum of a record ``acc`` (m/s^2, step ``dt`` s) at ``periods`` (s):
    ``sd`` (m), ``sv`` (m/s, relative velocity), ``psa`` (pseudo-acceleration w^2 S_d, m/s^2),
    ``sa_abs`` (absolute acceleration, m/s^2).

    ``backend``: "auto" (C kernel, its AVX2 path where the CPU has it, else NumPy), "c"
    (C kernel, fastest path), "c-portable" (C kernel without SIMD), "numpy". The C paths give
    the same bits. ``sd_only``: only ``sd`` and ``psa`` are computed (about 10 % faster)."""
    a = np.ascontiguousarray(acc, dtype=float)
    T = np.ascontiguousarray(periods, dtype=float)
    sub = subdivisions(T, dt)
    k = _kernel() if backend in ("auto", "c", "c-portable") else None
    if k is None:
        out = _nj_numpy(a, dt, T, damping, sub)
        return {"sd": out["sd"], "psa": out["psa"]} if sd_only else out
    DP = C.POINTER(C.c_double)
    sd, sv, sa = np.zeros(len(T)), np.zeros(len(T)), np.zeros(len(T))
    k(a.ctypes.data_as(DP), len(a), dt, T.ctypes.data_as(DP), len(T), damping,
      sub.ctypes.data_as(C.POINTER(C.c_int)), sd.ctypes.data_as(DP),
      None if sd_only else sv.ctypes.data_as(DP), None if sd_only else sa.ctypes.data_as(DP),
      0 if backend == "c-portable" else -1)
    w = 2 * np.pi / T
    if sd_only:
        return {"sd": sd, "psa": w**2 * sd}
    return {"sd": sd, "sv": sv, "psa": w**2 * sd, "sa_abs": sa}


def simd_available() -> bool:
    """True when the C kernel runs its AVX2 path on this CPU."""
    k = _kernel()
    return bool(k is not None and k.simd_available)


def default_periods(n: int = 100, tmin: float = 0.02, tmax: float = 5.0) -> np.ndarray:
    return np.geomspace(tmin, tmax, n)
