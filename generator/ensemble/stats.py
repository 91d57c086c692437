"""Extreme-value statistics of peak responses (docs/physics.md section 8) and fragility fits.

Gumbel type I (largest values) fitted by the method of moments (default), Gumbel's
finite-sample method and maximum likelihood; the p-fractile (90 % by default) of each.
Every result names the fit that produced it. With 10 samples the fits differ by more than
many of the model differences of interest (K = 1.30 against 1.85 for moments against
Gumbel's method): reports say so, with the real count.

A Gumbel fit needs at least :data:`MIN_FIT_RECORDS` = 5 values; below that the fractiles are
not computed (NaN, and the tables print ``n/a (n=2 < 5)``). Why 5: the fit estimates two
parameters, and its scale alpha comes from the sample standard deviation, whose relative
standard error for Gumbel data is about sqrt((kurtosis - 1) / (4 n)) = sqrt(1.1 / n) (kurtosis
5.4): 74 % at n = 2, 61 % at 3, 52 % at 4, 47 % at 5, 33 % at 10. At 5 the 90 % fractile
(mean + 1.30 s for the moments fit) is still uncertain by about a third of the spread of the
records, the largest uncertainty a table can carry and still rank models; fewer values give a
number that only looks like a statistic (issue 21: a study with 2 records printed a
"Gumbel 90 %").
"""
from __future__ import annotations

import math

import numpy as np

EULER = 0.5772156649015329
FITS = ("moments", "gumbel1958", "mle")


def reduced_variate(p: float) -> float:
    return -math.log(-math.log(p))


def gumbel_moments(x) -> tuple[float, float]:
    """(u, alpha) by the method of moments with the sample standard deviation (n - 1)."""
    x = np.asarray(x, dtype=float)
    s = float(np.std(x, ddof=1)) if len(x) > 1 else 0.0
    a = math.sqrt(6) * s / math.pi
    return float(np.mean(x)) - EULER * a, a


def gumbel_finite_sample(x) -> tuple[float, float]:
    """(u, alpha) by Gumbel's (1958) method: reduced-variate mean and std of the plotting
    positions i/(n+1) (y_n = 0.4952, sigma_n = 0.9496 for n = 10)."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    y = -np.log(-np.log(np.arange(1, n + 1) / (n + 1)))
    yn, sn = float(np.mean(y)), float(np.std(y))
    s = float(np.std(x, ddof=1)) if n > 1 else 0.0
    a = s / sn if sn > 0 else 0.0
    return float(np.mean(x)) - yn * a, a


def gumbel_mle(x) -> tuple[float, float]:
    """(u, alpha) by maximum likelihood: alpha = mean - sum x e^(-x/a) / sum e^(-x/a) (solved),
    u = -a ln(mean e^(-x/a)); the data are shifted by min(x) inside the exponentials."""
    x = np.asarray(x, dtype=float)
    if len(x) < 2 or np.ptp(x) == 0:
        return float(np.mean(x)), 0.0
    m = float(np.min(x))
    xs = x - m
    mean = float(np.mean(x))

    def f(a):
        w = np.exp(-xs / a)
        return a - (mean - float(np.sum(x * w) / np.sum(w)))

    lo, hi = 1e-12 * max(1.0, np.ptp(x)), 10.0 * np.ptp(x) + 1e-300
    # f is increasing in a: bracket, then bisect
    while f(hi) < 0:
        hi *= 2
    a = hi
    for _ in range(200):
        a = 0.5 * (lo + hi)
        if f(a) > 0:
            hi = a
        else:
            lo = a
        if hi - lo < 1e-14 * hi:
            break
    w = np.exp(-xs / a)
    u = m - a * math.log(float(np.mean(w)))
    return u, a


def fractile_name(p: float = 0.9) -> str:
    """The name of the p-fractile column (tables, CSVs, summary.json, the figures' statistic):
    ``gumbel90`` at the default p = 0.9 (a name other checks and the reproduction read), else the
    percentage, ``gumbel50``, ``gumbel95``, ``gumbel97.5`` (red team: p = 0.5 was printed as
    ``gumbel90 (moments)``, a "90 %" value below the mean)."""
    return f"gumbel{round(float(p) * 100, 6):.10g}"


def gumbel_fractile(x, p: float = 0.9, fit: str = "moments") -> float:
    u, a = {"moments": gumbel_moments, "gumbel1958": gumbel_finite_sample, "mle": gumbel_mle}[fit](x)
    return u + reduced_variate(p) * a


MIN_FIT_RECORDS = 5      # values a Gumbel fit needs (module docstring: why 5)


def too_few(n: int) -> str:
    """The table text of a fit not made for lack of values, '' when ``n`` is enough."""
    return f"n/a (n={n} < {MIN_FIT_RECORDS})" if n < MIN_FIT_RECORDS else ""


def pct(x) -> str:
    """A fraction as a percentage, 'n/a' when it has no value (0 of 0 cells printed 'nan%')."""
    return f"{x:.0%}" if isinstance(x, (int, float)) and math.isfinite(x) else "n/a"


def summarize(x, p: float = 0.9) -> dict:
    """Mean, standard deviation and the p-fractile of every Gumbel fit of a sample; the fits
    are NaN below :data:`MIN_FIT_RECORDS` values, and every statistic NaN for no value (without
    NumPy's empty-slice warnings)."""
    x = np.asarray(x, dtype=float)
    n = int(len(x))
    nan = math.nan
    out = {"n": n, "mean": float(np.mean(x)) if n else nan, "std": float(np.std(x, ddof=1)) if n > 1 else (0.0 if n else nan),
           "min": float(np.min(x)) if n else nan, "max": float(np.max(x)) if n else nan, "p": p}
    for fit in FITS:
        out[f"gumbel_{fit}"] = gumbel_fractile(x, p, fit) if n >= MIN_FIT_RECORDS else nan
    return out


def _phi(z):
    return 0.5 * (1 + np.vectorize(math.erf)(np.asarray(z) / math.sqrt(2)))


def lognormal_fragility(levels, n_exceed, n_total) -> dict:
    """Maximum-likelihood lognormal fragility P(exceed | level) = Phi(ln(level/theta)/beta)
    from exceedance counts per intensity level (deterministic grid search, then refinement)."""
    x = np.asarray(levels, dtype=float)
    k = np.asarray(n_exceed, dtype=float)
    n = np.asarray(n_total, dtype=float)
    # neither end determines a median: theta null (JSON) in both cases, the note says on which side of
    # the levels it lies (red team P: every level exceeded read theta 0.0, a median of 0 g, where no
    # exceedance read null)
    if k.sum() == 0:
        return {"theta": None, "beta": None,
                "note": f"no exceedance at any level: the median lies above the highest level, {x.max():g}"}
    if (n - k).sum() == 0:
        return {"theta": None, "beta": None,
                "note": f"exceeded at every level: the median lies below the lowest level, {x.min():g}"}

    def ll(lt, b):
        pr = np.clip(_phi((np.log(x) - lt) / b), 1e-12, 1 - 1e-12)
        return float(np.sum(k * np.log(pr) + (n - k) * np.log(1 - pr)))

    lts = np.linspace(math.log(x.min()) - 2, math.log(x.max()) + 2, 81)
    bs = np.linspace(0.05, 2.0, 40)
    best = max((ll(a, b), a, b) for a in lts for b in bs)
    _, a, b = best
    da, db = lts[1] - lts[0], bs[1] - bs[0]
    for _ in range(40):
        cand = [(ll(a + i * da, max(0.01, b + j * db)), a + i * da, max(0.01, b + j * db))
                for i in (-1, 0, 1) for j in (-1, 0, 1)]
        nb = max(cand)
        if nb[1:] == (a, b):
            da, db = da / 2, db / 2
        _, a, b = nb
    out = {"theta": math.exp(a), "beta": b, "loglik": ll(a, b)}
    why = unidentified(x, k, n)
    if why:
        out["note"] = why
    return out


def unidentified(levels, k, n) -> str:
    """Why a lognormal fit of exceedance counts ``k`` of ``n`` at ``levels`` has no unique maximum
    of the likelihood ('' when it has one), with what the data do and do not determine (red team:
    one level, 3/10, gave theta 0.521, beta 1.05, one point of a ridge of equally good pairs; a
    complete separation gave beta at the search's floor, 0.01, both without a note). Called with
    at least one exceedance and one non-exceedance."""
    o = np.argsort(np.asarray(levels, dtype=float))
    x, k, n = (np.asarray(v, dtype=float)[o] for v in (levels, k, n))
    if len(x) == 1:
        return (f"one level ({x[0]:g} g, {k[0]:g}/{n[0]:g} exceed): only P(exceed | {x[0]:g} g) = "
                f"{k[0] / n[0]:.3g} is determined; the median theta and the dispersion beta are not identifiable "
                f"(every pair with Phi(ln({x[0]:g}/theta)/beta) = {k[0] / n[0]:.3g} fits equally well): theta and "
                f"beta here are one point of that ridge")
    part = np.flatnonzero((k > 0) & (k < n))
    if len(part) > 1:
        return ""
    if len(part) == 0:                  # every level 0/n or n/n: monotone with one switch?
        hit = np.flatnonzero(k == n)
        j = int(hit[0])
        if np.all(k[:j] == 0) and np.all(k[j:] == n[j:]):
            return (f"complete separation: no exceedance up to {x[j - 1]:g} g, every record exceeds from "
                    f"{x[j]:g} g: beta -> 0, not determined (its value is where the search stopped) and the median "
                    f"theta lies anywhere in ({x[j - 1]:g}, {x[j]:g}) g; only that interval is determined")
        return ""
    j = int(part[0])                    # one level in between, all below 0/n and all above n/n
    if np.all(k[:j] == 0) and np.all(k[j + 1:] == n[j + 1:]):
        return (f"quasi-complete separation: no exceedance below {x[j]:g} g, every record exceeds above it, "
                f"{k[j]:g}/{n[j]:g} at {x[j]:g} g: beta -> 0, not determined (its value is where the search stopped) "
                f"and theta is about {x[j]:g} g")
    return ""


DEMAND_FLOOR = 1e-6        # demands below this (m or -) are floored before the logarithm


def residuals(p, im, d) -> np.ndarray:
    """ln-demand residuals of a PSDM ``p`` (attributes ``a``, ``b``: ln D = a + b ln IM) at the
    intensities ``im`` and demands ``d`` (demands below :data:`DEMAND_FLOOR` floored). One
    definition for the fragility fits and the IM comparison."""
    return np.log(np.maximum(np.asarray(d, float), DEMAND_FLOOR)) - p.a - p.b * np.log(np.asarray(im, float))
