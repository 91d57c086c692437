"""Fragility of a bridge class (generator/ensemble/fragility.py, issue 17).

Sampling (LHS strata, marginals, Iman-Conover rank correlations), the PSDM regression against
a synthetic data set with known coefficients, the series system against the closed form for
independent components, a class whose samples are all identical against the same bridge
written by hand and run directly, resume and Dask/pool against serial, one model build per
layout, bad class files as one line.
"""
from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from generator.ensemble import fragility as F
from generator.ensemble import fragility_cli
from generator.common.errors import StudyError, TopologyError

REPO = Path(__file__).resolve().parent.parent
EXAMPLE = REPO / "examples" / "class_msss" / "class.toml"


def example_data() -> dict:
    return tomllib.loads(EXAMPLE.read_text())


@pytest.fixture(scope="module")
def recs(tmp_path_factory):
    """Two short SIMQKE records (8 s, dt 0.01 s) at 0.3 g and 0.5 g as text files."""
    from generator.motions import simqke, spectra
    from generator.motions.records import write_text
    d = tmp_path_factory.mktemp("recs")
    for i, pga in enumerate((0.3, 0.5)):
        rec, _ = simqke.generate(spectra.target("asce7", pga), 40 + i, simqke.SimqkeOptions(duration=8.0, dt=0.01))
        write_text(d / f"r{i}.txt", rec, f"test record {pga} g")
    return d


def small_class(tmp_path, recs, spans=(2, 2), dists=True, lawsets=("steel",), count=40, chunk=10, factors=(1.0, 2.0),
                weights=None) -> F.FragilityClass:
    d = example_data()
    d["layout"]["spans"] = list(spans)
    d["layout"]["span_weights"] = [1.0] * (spans[1] - spans[0] + 1)
    d["lawsets"] = {k: v for k, v in d["lawsets"].items() if k in lawsets}
    for c in d["components"].values():
        for ls in list(c.get("lawsets", {})):
            if ls not in lawsets:
                del c["lawsets"][ls]
    if not dists:
        d.pop("distributions")
        d.pop("correlations")
    for k, w in (weights or {}).items():
        d["lawsets"][k]["weight"] = w
    d["records"] = {"source": "files", "path": str(recs), "pattern": "*.txt", "factors": list(factors)}
    d["analysis"] = {"count": count, "quick": count, "seed": 3, "chunk": chunk}
    d["statistics"] = {"bootstrap": 20, "mc": 4000, "im_range": [0.05, 3.0]}
    return F.load_class(tmp_path / "class.toml", d)


def _cells(line: str) -> int:
    """Cells of a Markdown table row: '|' not escaped by a backslash separates them."""
    n, i = 0, 0
    while i < len(line):
        if line[i] == "\\":
            i += 2
            continue
        n += line[i] == "|"
        i += 1
    return n - 1


def assert_tables_well_formed(text: str, where: str) -> None:
    """Every row of every Markdown table has as many cells as its '---' line."""
    lines = text.splitlines()
    for k, ln in enumerate(lines):
        if ln.startswith("|---"):
            width = ln.count("|") - 1
            j = k - 1
            while j >= 0 and lines[j].startswith("|"):
                j -= 1
            m = k + 1
            while m < len(lines) and lines[m].startswith("|"):
                m += 1
            for row in lines[j + 1:k] + lines[k + 1:m]:
                assert _cells(row) == width, (where, row)


def test_markdown_table_header_cells_are_escaped():
    # the header "beta_D|IM" holds a '|': unescaped it would make a third column
    t = F._md([["component", "beta_D|IM"], ["a|b", 0.5]])
    assert t.splitlines()[0] == "| component | beta_D\\|IM |"
    assert_tables_well_formed(t, "_md")


# --------------------------------------------------------------------------- sampling

def test_lhs_one_point_per_stratum_and_marginals():
    rng = np.random.default_rng(5)
    n = 2000
    U = F.lhs_uniform(n, 3, rng)
    for j in range(3):       # exactly one point in each of the n strata: the Latin property
        assert sorted(np.floor(U[:, j] * n).astype(int)) == list(range(n))
    ln = F.Dist("x", "lognormal", 0.04, 0.5)
    x = ln.ppf(U[:, 0])
    # LHS median of a lognormal: the stratum holding 0.5 pins it; measured rel. error 4.0e-5
    assert abs(np.median(x) / 0.04 - 1) < 4e-4
    assert abs(np.std(np.log(x)) / 0.5 - 1) < 1e-2          # measured 1.0e-3
    tn = F.Dist("z", "normal", 0.045, 0.0125, (0.02, 0.07))
    z = tn.ppf(U[:, 1])
    assert z.min() >= 0.02 and z.max() <= 0.07
    # truncated normal mean, closed form: mu + s (phi(a) - phi(b)) / (Phi(b) - Phi(a)); symmetric here -> 0.045
    from statistics import NormalDist
    nd = NormalDist()
    a, b = (0.02 - 0.045) / 0.0125, (0.07 - 0.045) / 0.0125
    phi = lambda t: math.exp(-t * t / 2) / math.sqrt(2 * math.pi)
    var = 0.0125**2 * (1 + (a * phi(a) - b * phi(b)) / (nd.cdf(b) - nd.cdf(a)))
    assert abs(np.mean(z) - 0.045) < 1e-6                  # measured 6e-8
    assert abs(np.var(z) / var - 1) < 4e-4                 # measured 4.1e-5
    un = F.Dist("u", "uniform", 660.0, 2070.0)
    w = un.ppf(U[:, 2])
    assert abs(np.mean(w) - 1365.0) < 0.07                 # measured 0.0074


def test_iman_conover_rank_correlation_keeps_marginals():
    rng = np.random.default_rng(9)
    n = 2000
    X = np.column_stack([F.Dist("a", "lognormal", 6e4, 0.2).ppf(F.lhs_uniform(n, 1, rng)[:, 0]),
                         F.Dist("b", "uniform", 0.0, 1.0).ppf(F.lhs_uniform(n, 1, rng)[:, 0]),
                         F.Dist("c", "normal", 1.0, 0.1).ppf(F.lhs_uniform(n, 1, rng)[:, 0])])
    T = np.array([[1.0, 0.5, -0.3], [0.5, 1.0, 0.0], [-0.3, 0.0, 1.0]])
    Y = F.iman_conover(X, T, rng)
    for j in range(3):
        assert np.array_equal(np.sort(X[:, j]), np.sort(Y[:, j]))     # the same values: marginals exact
    R = F.rank_corr(Y)
    assert np.max(np.abs(R - T)) < 0.15        # measured 0.015 (the method's sampling error ~ 1/sqrt(n))
    assert np.max(np.abs(F.rank_corr(X) - np.eye(3))) < 0.15    # before: independent (measured 0.015)


def test_class_samples_follow_the_file(tmp_path, recs):
    fc = small_class(tmp_path, recs, spans=(2, 3), count=400)
    S = F.sample_class(fc, 400)
    names = S["names"]
    i, j = names.index("K_bent"), names.index("Fy_bent")
    # measured 0.033 at n = 400 (sampling noise ~ 1/sqrt(n) = 0.05); 4.5x, so that 0.5 is still told from 0
    assert abs(F.rank_corr(S["params"][:, [i, j]])[0, 1] - 0.5) < 0.15
    assert set(S["spans"]) == {2, 3} and abs(np.mean(S["spans"] == 2) - 0.5) < 0.01   # strata: exactly 200 each
    rec = F.pair_records(S["u_record"], 4)
    counts = np.bincount(rec, minlength=4)
    assert counts.min() >= 99 and counts.max() <= 101      # Latin pairing: n / n_rec each, +-1


# --------------------------------------------------------------------------- statistics

def test_psdm_regression_recovers_known_coefficients():
    rng = np.random.default_rng(11)
    n = 4000
    im = np.exp(rng.uniform(math.log(0.05), math.log(1.5), n))
    a, b, beta = -3.2, 0.85, 0.4
    d = np.exp(a + b * np.log(im) + beta * rng.standard_normal(n))
    p = F.fit_psdm(im, d)
    assert abs(p.b - b) < 4 * p.se_b and abs(p.a - a) < 4 * p.se_a     # measured 0.81 and 0.02 standard errors
    assert abs(p.beta / beta - 1) < 0.1                                # measured 0.013
    # standard error of the slope, closed form beta / sqrt(Sxx)
    assert p.se_b == pytest.approx(p.beta / math.sqrt(np.sum((np.log(im) - np.log(im).mean()) ** 2)), rel=1e-12)
    exact = F.fit_psdm(im, np.exp(a + b * np.log(im)))                  # noise-free data: the line itself
    assert exact.a == pytest.approx(a, abs=1e-10) and exact.b == pytest.approx(b, abs=1e-10)
    lo, hi = p.band(np.array([0.3]), 0.9)
    assert lo[0] < math.exp(a + b * math.log(0.3)) < hi[0]


def test_component_fragility_closed_form():
    p = F.PSDM(a=-3.0, b=0.8, beta=0.4, n=100, xbar=0.0, sxx=1.0, se_a=0.0, se_b=0.0)
    med, beta = F.component_fragility(p, 0.02, 0.3)
    # median demand equals the capacity median at the median IM: exp(a) med^b = 0.02
    assert math.exp(-3.0) * med**0.8 == pytest.approx(0.02, rel=1e-12)
    assert beta == pytest.approx(0.5 / 0.8, rel=1e-12)


def test_system_of_independent_components_against_closed_form():
    ps = [F.PSDM(-3.0, 0.8, 0.4, 100, 0, 1, 0, 0), F.PSDM(-2.0, 1.1, 0.5, 100, 0, 1, 0, 0),
          F.PSDM(0.5, 1.0, 0.3, 100, 0, 1, 0, 0)]
    caps = [(0.02, 0.3), (0.05, 0.6), (1.4, 0.5)]
    ims = np.geomspace(0.05, 2.0, 12)
    P = F.system_curve(ps, caps, np.eye(3), ims, 200000, np.random.default_rng(2))
    Pi = [F.ncdf(np.log(ims / m) / s) for m, s in (F.component_fragility(p, *c) for p, c in zip(ps, caps))]
    closed = 1 - np.prod([1 - x for x in Pi], axis=0)
    assert np.max(np.abs(P - closed)) < 0.02       # measured 0.0023 (MC std <= 0.0011 at 2e5 samples)
    # a demand that falls with the IM takes the general (loop) path of system_curve: same closed form
    ps3 = ps[:2] + [F.PSDM(-4.0, -0.5, 0.3, 100, 0, 1, 0, 0)]
    caps3 = caps[:2] + [(0.01, 0.4)]
    P3 = F.system_curve(ps3, caps3, np.eye(3), ims, 200000, np.random.default_rng(4))
    Pi3 = [F.ncdf((p.a + p.b * np.log(ims) - math.log(c[0])) / math.hypot(p.beta, c[1])) for p, c in zip(ps3, caps3)]
    assert np.max(np.abs(Pi3[0] - Pi[0])) < 1e-12           # the closed form of an increasing demand, both ways
    assert np.max(np.abs(P3 - (1 - np.prod([1 - x for x in Pi3], axis=0)))) < 0.003    # measured 0.00026
    # fully correlated demands, deterministic capacities, equal slopes and dispersions: P_sys = max_i P_i
    ps2 = [F.PSDM(-3.0, 1.0, 0.4, 100, 0, 1, 0, 0), F.PSDM(-2.5, 1.0, 0.4, 100, 0, 1, 0, 0)]
    caps2 = [(0.02, 0.0), (0.05, 0.0)]
    P2 = F.system_curve(ps2, caps2, np.ones((2, 2)), ims, 200000, np.random.default_rng(3))
    Pmax = np.max([F.ncdf(np.log(ims / m) / s) for m, s in (F.component_fragility(p, *c)
                                                             for p, c in zip(ps2, caps2))], axis=0)
    assert np.max(np.abs(P2 - Pmax)) < 0.02        # measured 0.0017
    assert np.max(np.abs(P2 - (1 - np.prod([1 - F.ncdf(np.log(ims / m) / s) for m, s in
                  (F.component_fragility(p, *c) for p, c in zip(ps2, caps2))], axis=0)))) > 0.05   # measured 0.088


def test_system_states_are_nested_and_their_medians_rise():
    """Issue 21: each state was its own series system (own components, own random numbers), so a
    component with only a 'complete' state (B, median IM 0.369 g) put the class's complete median
    below its slight one (A: 0.32 g). Now a component in a heavier state is in the lighter ones
    too: closed form for independent demands and exact capacities, curves nested at every IM."""
    from types import SimpleNamespace
    pa, pb = F.PSDM(-3.0, 0.8, 0.4, 100, 0, 1, 0, 0), F.PSDM(-2.0, 1.0, 0.3, 100, 0, 1, 0, 0)
    comps = [F.Component("A", "pier_ductility", {"*": {"slight": (0.02, 0.0), "moderate": (0.05, 0.0)}}, {"*": ""}),
             F.Component("B", "joint_opening", {"*": {"complete": (0.05, 0.0)}}, {"*": ""})]
    fc = SimpleNamespace(components=comps, states=list(F.DEFAULT_STATES))
    grid = np.geomspace(0.02, 3.0, 60)
    out = F._system_medians(fc, [pa, pb], np.eye(2), grid, 200000, np.random.default_rng(5), None)
    cdf = lambda p, c: F.ncdf((p.a + p.b * np.log(grid) - math.log(c)) / p.beta)
    Pas, Pam, Pbc = cdf(pa, 0.02), cdf(pa, 0.05), cdf(pb, 0.05)
    closed = {"slight": 1 - (1 - Pas) * (1 - Pbc), "moderate": 1 - (1 - Pam) * (1 - Pbc), "complete": Pbc}
    assert set(out) == {"slight", "moderate", "complete"}          # no component defines 'extensive' or above it
    for s, P in closed.items():
        assert np.max(np.abs(out[s][1] - P)) < 0.015, s            # measured 0.0018, 0.0008, 0.0013
    assert np.all(out["slight"][1] >= out["moderate"][1]) and np.all(out["moderate"][1] >= out["complete"][1])
    meds = [out[s][0][0] for s in ("slight", "moderate", "complete")]
    assert meds[0] < meds[1] < meds[2], meds                       # measured 0.260, 0.365, 0.369
    assert meds[2] == pytest.approx(0.05 * math.e**2, rel=1e-3)    # B alone: measured 4.4e-5 off
    assert F.order_problem({s: out[s][0] for s in out}, fc.states) == ""
    assert "slight 0.454 >= moderate 0.227" in F.order_problem({"slight": (0.454, 0.5), "moderate": (0.227, 0.5)},
                                                                  fc.states)


def test_lognormal_fit_of_a_lognormal_curve():
    ims = np.geomspace(0.02, 3, 60)
    P = F.ncdf(np.log(ims / 0.31) / 0.55)
    med, beta = F.fit_lognormal_curve(ims, P)
    assert med == pytest.approx(0.31, rel=1e-12) and beta == pytest.approx(0.55, rel=1e-12)    # measured 2e-16


# --------------------------------------------------------------------------- runner

HAND_TWO_SPAN = {
    "units": [{"name": "A1", "type": "abutment", "side": "left", "mass": "m_A", "backfill": "backfill"},
              {"name": "P1", "type": "pier", "cap_mass": "m_cap", "pier": "bent", "height": "H_col",
               "footing": "fixed"},
              {"name": "A2", "type": "abutment", "side": "right", "mass": "m_A", "backfill": "backfill"}],
    "spans": [{"name": "S1", "mass": "m_deck*L_span", "left": "A1", "right": "P1",
               "bearings": ["steel_fixed", "steel_rocker"]},
              {"name": "S2", "mass": "m_deck*L_span", "left": "P1", "right": "A2",
               "bearings": ["steel_fixed", "steel_rocker"]}],
    "joints": [{"between": ["A1", "S1"], "gap": "gap_abut", "law": "pounding"},
               {"between": ["S1", "S2"], "gap": "gap_deck", "law": "pounding"},
               {"between": ["S2", "A2"], "gap": "gap_abut", "law": "pounding"}],
}


def test_identical_samples_reproduce_the_bridge_run_directly(tmp_path, recs):
    """No distributions, two spans, steel: every analysis is the hand-written two-span bridge of
    the same parameters under its record; the demands equal those computed here from a direct
    simulate of that bridge."""
    from generator.build.model import compile_network
    from generator.motions.records import read_record
    from generator.runtime import Options
    from generator.describe.topology import load_dict
    fc = small_class(tmp_path, recs, dists=False, count=8, chunk=4)
    s = F.run_class(fc, tmp_path / "out", 8, workers=1, quiet=True, statistics=False)
    assert s["n_builds"] == 1 and s["failed"] == 0
    P = F.plan(fc, 8, tmp_path / "out")
    res = F.load_results(tmp_path / "out", P)
    d = example_data()
    bridge = {"model": {"name": "hand_two_span", "level": "bridge"}, "parameters": d["parameters"],
              "laws": d["laws"], **HAND_TWO_SPAN}
    cm = compile_network(load_dict(bridge), energy=False)
    pv = {k: v["value"] for k, v in d["parameters"].items()}
    joints = [n for n in cm.output_names if n.startswith("joint.") and n.count(".") == 1]
    assert len(joints) == 3, joints          # A1|S1, S1|S2, S2|A2 (named after the units that own the sides)
    seen = set()
    for r, a in zip(res, P["analyses"]):
        rec = read_record(a["record_file"])
        out = cm.simulate(rec.acc * a["factor"], rec.dt, Options(rtol=1e-6))
        pk = {n: out.peak(n) for n in cm.output_names}
        dy = pv["Fy_bent"] / pv["K_bent"]
        want = {"columns": pk["pier.P1.deformation"]["absmax"] / dy,
                "fixed_bearings": max(pk["bearing.S1.A1.deformation"]["absmax"], pk["bearing.S2.P1.deformation"]["absmax"]),
                "expansion_bearings": max(pk["bearing.S1.P1.deformation"]["absmax"],
                                          pk["bearing.S2.A2.deformation"]["absmax"]),
                "abutment_passive": max(pk["backfill.A1.deformation"]["max"], pk["backfill.A2.deformation"]["max"], 0),
                "abutment_active": max(-pk["backfill.A1.deformation"]["min"], -pk["backfill.A2.deformation"]["min"], 0),
                "unseating": max(-pk[j]["min"] for j in joints)}
        for k, v in want.items():
            assert r["demands"][k] == pytest.approx(v, rel=1e-12, abs=1e-300), k    # measured: 0 (equal bits)
        assert r["ims"]["PGA"] == pytest.approx(rec.pga * a["factor"] / 9.81, rel=1e-12)
        seen.add((a["record_file"], a["factor"]))
    assert len(seen) >= 3                # the pairing used several records and factors


def test_sa_t1_uses_each_samples_own_period(tmp_path, recs):
    import scipy.linalg
    from generator.motions.records import read_record
    from generator.motions.spectra import response_spectrum
    fc = small_class(tmp_path, recs, spans=(2, 3), count=6, chunk=6)
    P = F.plan(fc, 6, tmp_path / "out")
    res = F.run_chunk(P["chunks"][0])["results"]
    periods = set()
    for a, r in zip(P["analyses"], res):
        sm = P["models"][a["layout"]]["_cm"].symbolic
        w2 = scipy.linalg.eigh(sm.numeric(sm.K0, a["overrides"]), sm.numeric(sm.M, a["overrides"]), eigvals_only=True)
        T1 = 2 * math.pi / math.sqrt(w2.min())
        assert a["T1"] == pytest.approx(T1, rel=1e-14)      # measured 9e-16 (SciPy's generalised eigh)
        rec = read_record(a["record_file"])
        sa = response_spectrum(rec.acc * a["factor"], rec.dt, np.array([T1]))["psa"][0] / 9.81
        assert r["ims"]["Sa(T1)"] == pytest.approx(sa, rel=1e-13)      # measured 1.2e-14
        periods.add(round(T1, 6))
    assert len(periods) == 6            # sampled parameters: every bridge its own period


def test_one_build_per_layout_parameters_at_run_time(tmp_path, recs):
    fc = small_class(tmp_path, recs, spans=(2, 3), lawsets=("steel", "elastomeric"), count=20, chunk=20)
    P = F.plan(fc, 20, tmp_path / "out")
    layouts = {(a["spans"], a["lawset"]) for a in P["analyses"]}
    assert P["n_builds"] == len(layouts) == 4 and len(P["models"]) == 4
    assert len({json.dumps(a["overrides"], sort_keys=True) for a in P["analyses"]}) == 20


def _results(out, fc, n):
    return [{k: r[k] for k in ("i", "fingerprint", "demands", "ims")} for r in F.load_results(out, F.plan(fc, n, out))]


def test_resume_equals_an_uninterrupted_run(tmp_path, recs):
    fc = small_class(tmp_path, recs, spans=(2, 3), count=40, chunk=10)
    full = tmp_path / "full"
    F.run_class(fc, full, 40, workers=1, quiet=True, statistics=False)
    part = tmp_path / "part"
    s1 = F.run_class(fc, part, 40, workers=1, quiet=True, statistics=False, max_chunks=2)   # "interrupted"
    assert s1["stored"] == 20
    with pytest.raises(StudyError, match="already holds a fragility store"):
        F.run_class(fc, part, 40, workers=1, quiet=True, statistics=False)
    chunks = sorted((part / "store" / "chunks").glob("*.json"))
    chunks[0].write_text(chunks[0].read_text()[:100])          # a torn file is recomputed, not trusted
    s2 = F.run_class(fc, part, 40, workers=1, quiet=True, statistics=False, resume=True)
    assert s2["chunks_kept"] == 1 and s2["new_analyses"] == 30
    assert _results(part, fc, 40) == _results(full, fc, 40)
    log = (part / "store" / "computed.log").read_text().split("\n")
    fps = [ln.split()[0] for ln in log if ln.strip() and not ln.startswith("record")]
    assert len(fps) == 5 and len(set(fps)) == 4                 # 4 chunks; only the torn one ran twice


def test_dask_and_pool_equal_serial(tmp_path, recs):
    pytest.importorskip("dask.distributed")
    fc = small_class(tmp_path, recs, spans=(2, 3), count=24, chunk=6)
    F.run_class(fc, tmp_path / "serial", 24, workers=1, quiet=True, statistics=False)
    F.run_class(fc, tmp_path / "dask", 24, dask="local-threads", quiet=True, statistics=False)
    F.run_class(fc, tmp_path / "pool", 24, workers=2, quiet=True, statistics=False)
    ref = _results(tmp_path / "serial", fc, 24)
    assert len(ref) == 24
    assert _results(tmp_path / "dask", fc, 24) == ref
    assert _results(tmp_path / "pool", fc, 24) == ref


def test_statistics_and_reports_of_a_small_class(tmp_path, recs):
    fc = small_class(tmp_path, recs, spans=(2, 3), count=60, chunk=20)
    s = F.run_class(fc, tmp_path / "out", 60, workers=1, quiet=True)
    g = s["groups"]["steel"]
    for st, v in g["system"].items():
        comps = [c[st]["median"] for c in g["component"].values() if st in c]
        # series system: P_sys >= max_i P_i at every IM, so its median is at most the smallest component median
        assert v["median"] <= min(comps) * 1.02, st
        assert v["band"][0] <= v["median"] * 1.05 and v["band"][1] >= v["median"] * 0.95
    meds = [g["system"][st]["median"] for st in fc.states]
    assert meds == sorted(meds)         # slight < moderate < extensive < complete
    for f in ("fragility.csv", "fragility.md", "psdm.csv", "convergence.csv", "residual_correlation_steel.csv"):
        assert (tmp_path / "out" / "tables" / f).stat().st_size > 100
    rows = (tmp_path / "out" / "tables" / "fragility.csv").read_text().splitlines()
    assert len(rows) == 1 + sum(len(c) for c in g["component"].values()) + len(g["system"])
    # issue 21: the report carries the caveats of docs/fragility.md, with this run's numbers
    md = (tmp_path / "out" / "fragility.md").read_text()
    assert "## Caveats" in md
    for f in [tmp_path / "out" / "fragility.md", *(tmp_path / "out" / "tables").glob("*.md")]:
        assert_tables_well_formed(f.read_text(), f.name)
    # the sufficiency note names the folder it read, not examples/records_real
    assert f"metadata.csv, if any, of {recs}" in md and "records_real" not in md
    # issue 27: the share of assumed capacity values, counted here from the class file's own marks
    vals = [v for c in example_data()["components"].values() for v in c.values() if isinstance(v, dict) and "median" in v]
    n_vals = 2 * len(vals)
    a, n = F.assumed_share(fc)
    assert n == n_vals and 0 < a < n and f"{a} of the {n} capacity values (medians and dispersions) are assumed" in md
    m = g["system"]["slight"]["median"]
    # the tornado's base is the reported system median (it came from another draw: 0.0611 g vs 0.0606 g)
    base = "Base: " + ", ".join(f"{st} {g['system'][st]['median']:.3g} g" for st in fc.states if st in g["system"])
    assert base + "." in md, (base, md[md.find("Base:"):][:200])
    assert f"median is {m:.3g} g PGA, {m / 0.24:.2f}-{m / 0.19:.2f} x the 0.19-0.24 g PGA" in md
    assert "| unseating | every law set | assumed |" in md and "| fixed_bearings | every law set | mixed |" in md
    assert "median (g)" in md and "band (g)" in md
    head = rows[0].split(",")
    assert head[3] == "median PGA (g)" and head[5:7] == ["90 % band low (g)", "90 % band high (g)"]
    assert head[-1] == "capacity unit" and rows[1].endswith(",-") and any(r.endswith(",m") for r in rows)
    conv = (tmp_path / "out" / "tables" / "convergence.csv").read_text().splitlines()[0]
    assert conv == "group,analyses,slight (g),moderate (g),extensive (g),complete (g)"


def test_figure_axes_name_the_intensity_unit(tmp_path, recs, monkeypatch):
    """Issue 21: the fragility figures' PGA axes had no unit."""
    pytest.importorskip("matplotlib")
    import matplotlib.axes
    labels = []
    orig = matplotlib.axes.Axes.set_xlabel
    monkeypatch.setattr(matplotlib.axes.Axes, "set_xlabel", lambda self, t, *a, **k: (labels.append(t),
                                                                                      orig(self, t, *a, **k))[1])
    fc = small_class(tmp_path, recs, spans=(2, 2), count=20, chunk=20)
    F.run_class(fc, tmp_path / "out", 20, workers=1, quiet=True)
    pga = [t for t in labels if t.startswith("PGA")]
    assert pga and all(t == "PGA (g)" for t in pga), labels


@pytest.mark.slow
def test_example_quick_run(tmp_path):
    """The example's --quick run end to end (200 analyses, 8 layouts; ~25 s on two cores)."""
    fc = F.load_class(EXAMPLE)
    s = F.run_class(fc, tmp_path / "q", fc.quick_count, workers=2, quiet=True)
    assert s["n_builds"] == 8 and s["failed"] == 0
    assert set(s["groups"]) == {"steel", "elastomeric"}


# --------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("edit, key, words", [
    (lambda d: d["distributions"]["G_pad"].update(type="beta"), "distributions.G_pad.type", "unknown distribution"),
    (lambda d: d["distributions"].update(nope={"type": "uniform", "low": 0, "high": 1}), "distributions.nope",
     "does not define"),
    (lambda d: d["distributions"]["H_col"].update(high=1.0), "distributions.H_col.high", "below low"),
    (lambda d: d["correlations"].update(matrix=[[1.0, 1.2], [1.2, 1.0]]), "correlations.matrix", "symmetric"),
    (lambda d: d["layout"].update(spans=[1, 4]), "layout.spans", "2 <= min"),
    (lambda d: d["components"]["columns"].update(demand="curvature"), "components.columns.demand", "unknown demand"),
    (lambda d: d["intensity"].update(measures=["PGA", "SA(1.0)"]), "intensity.measures", "unknown intensity"),
    (lambda d: d["lawsets"]["steel"].update(fixed="nope"), "lawsets.steel.fixed", "unknown law instance"),
    (lambda d: d["components"]["columns"].update(lawsets={"concrete": {}}), "components.columns.lawsets.concrete",
     "unknown law set"),
    # issue 21 item 14: the SIMQKE rules of `bridgegen motions` (simqke.check_options) for class files
    (lambda d: d["records"].update(duration=1e6), "records.duration", "a record needs 100 to"),
    (lambda d: d["records"].update(dt=0.5), "records.dt", "too coarse"),
    # issue 21: capacities out of damage-state order (slight above moderate) were run and written
    (lambda d: d["components"]["columns"]["slight"].update(median=2.0), "components.columns.moderate.median",
     "not above the slight median 2"),
    (lambda d: d["components"]["abutment_active"]["extensive"].update(median=0.0379),
     "components.abutment_active.extensive.median", "must increase with the damage state"),
    (lambda d: d["components"]["fixed_bearings"]["lawsets"]["elastomeric"]["complete"].update(median=0.1),
     "components.fixed_bearings.lawsets.elastomeric.complete.median", "not above the extensive median"),
    # issue 21: a repeated state name was blamed on components.columns.moderate ("unknown key")
    (lambda d: d["damage_states"].update(names=["slight", "slight", "extensive", "complete"]),
     "damage_states.names", "damage state 'slight' is named twice"),
    # issue 21: counts without an upper bound ran 80 s into MemoryError (exit 3)
    (lambda d: d["statistics"].update(mc=100_000_000_000), "statistics.mc", "at most 1,000,000"),
    (lambda d: d["statistics"].update(bootstrap=10**9), "statistics.bootstrap", "at most 100,000"),
    (lambda d: d["analysis"].update(count=10**12), "analysis.count", "at most 1,000,000"),
    (lambda d: d["analysis"].update(quick=10**12), "analysis.quick", "at most 1,000,000"),
    (lambda d: d["analysis"].update(chunk=10**8), "analysis.chunk", "at most 10,000"),
    (lambda d: d["records"].update(count=10**9), "records.count", "at most 10,000"),
    # red team: bearing capacities in mm in a file in m (medians of 7024 g printed), a ductility in percent
    (lambda d: d["components"]["fixed_bearings"]["complete"].update(median=255.0),
     "components.fixed_bearings.complete.median", "capacity 255 m is beyond any bearing of a bridge (at most 2 m)"),
    (lambda d: d["components"]["columns"]["complete"].update(median=150.0), "components.columns.complete.median",
     "a percentage?"),
    # red team: a level twice was accepted (a study refuses it)
    (lambda d: d["records"].update(levels=[0.05, 0.1, 0.1, 0.3]), "records.levels", "a level is listed twice"),
])
def test_bad_class_is_one_line_naming_key_and_line(tmp_path, edit, key, words):
    d = example_data()
    edit(d)
    with pytest.raises(TopologyError) as ei:
        F.load_class(EXAMPLE, d, EXAMPLE.read_text())
    msg = str(ei.value)
    assert "\n" not in msg and str(EXAMPLE) in msg and key in msg and words in msg, msg


def test_bad_class_file_exit_code_2(tmp_path, capsys):
    bad = tmp_path / "c.toml"
    bad.write_text(EXAMPLE.read_text().replace('type = "lognormal"\nmedian = 0.04', 'type = "weibull"\nmedian = 0.04'))
    assert fragility_cli.main([str(bad), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "distributions.mu_rocker.type (line" in err and "weibull" in err, err
    assert not (tmp_path / "o").exists()          # nothing written


def test_params_never_evaluated(tmp_path):
    d = example_data()
    d["laws"]["steel_fixed"]["k"] = "__import__('os').system('echo hi')"
    with pytest.raises(TopologyError, match="is not allowed"):
        F.load_class(EXAMPLE, d, EXAMPLE.read_text())


def test_a_files_source_takes_record_files_only_and_reads_them_before_running(tmp_path):
    """Without a pattern the folder's checksums and READMEs were analyses (red team, as in the
    study runner); a broken record now stops the load naming it, before any analysis."""
    from generator.common.errors import BridgegenError
    recs = tmp_path / "recs"
    recs.mkdir()
    t = np.arange(0.0, 2.0, 0.01)
    for i in range(2):
        (recs / f"r{i}.txt").write_text("".join(f"{float(x)!r} {float(np.sin(3 * x + i))!r}\n" for x in t))
    (recs / "r0.txt.sha256").write_text("0" * 64 + "\n")
    (recs / "README.md").write_text("records\n")
    d = example_data()
    d["records"] = {"source": "files", "path": str(recs), "factors": [1.0]}
    cls = F.load_class(tmp_path / "class.toml", d)
    assert [Path(f).name for f in cls.records["files"]] == ["r0.txt", "r1.txt"]
    (recs / "r1.txt").write_text("0.0 1.0\n0.01 oops\n")
    with pytest.raises(BridgegenError, match=r"r1.txt: line 2"):
        F.load_class(tmp_path / "class.toml", d)


# --------------------------------------------------------------------------- issue 21 (red team, last round)

def test_a_bad_metadata_table_is_refused_at_load(tmp_path, recs):
    # it was read only at report time, after every analysis, leaving half-written tables
    folder = tmp_path / "recs"
    folder.mkdir()
    for p in recs.iterdir():
        (folder / p.name).write_bytes(p.read_bytes())
    (folder / "metadata.csv").write_text("file,magnitude\nr0.txt,6.5\nr1.txt,abc\n")
    with pytest.raises(TopologyError) as ei:
        small_class(tmp_path, folder)
    msg = str(ei.value)
    assert "\n" not in msg and "metadata.csv" in msg and "row 3" in msg and "magnitude" in msg, msg


def test_analyses_above_the_maximum_refused_before_the_folder(tmp_path, capsys):
    """--analyses 1e12 ended in MemoryError (exit 3) and left the output folder."""
    out = tmp_path / "fa"
    assert fragility_cli.main([str(EXAMPLE), "-o", str(out), "--analyses", "1000000000000"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--analyses: at most 1,000,000" in err, err
    assert not out.exists()


def test_record_factors_above_any_earthquake_refused_at_load(tmp_path, recs):
    """factors = [100, 1e6] ran every analysis into a misleading unit advice, then 'only 0
    successful analyses' naming no key: the largest factor x the record's PGA must stay <= 5 g."""
    with pytest.raises(TopologyError) as ei:
        small_class(tmp_path, recs, count=20, chunk=20, factors=[100.0, 1e6])
    msg = str(ei.value)
    # r0.txt is the 0.3 g record: 1e6 x 0.3 g = 3e5 g
    assert "records.factors" in msg and "r0.txt" in msg and "above the 5 g" in msg and "\n" not in msg, msg
    # a factor that keeps the 0.5 g record at 5 g passes; one that lifts it just above is refused
    small_class(tmp_path, recs, count=20, chunk=20, factors=[1.0, 9.9])
    with pytest.raises(TopologyError, match="records.factors"):
        small_class(tmp_path, recs, count=20, chunk=20, factors=[10.5])


def test_a_law_set_group_below_the_minimum_is_refused_before_any_analysis(tmp_path, recs):
    """[lawsets.elastomeric] weight = 0.25 with 12 analyses gave it 3, and its PSDMs were fitted
    from n = 3 with tight bands; weight 0.08 ran every analysis, then stopped naming no key."""
    for w, n in ((0.25, 12), (0.08, 20)):
        fc = small_class(tmp_path, recs, spans=(2, 2), lawsets=("steel", "elastomeric"), count=n, chunk=n,
                         weights={"elastomeric": w})
        assert F.groups_of(fc) == ["steel", "elastomeric"]
        S = F.sample_class(fc, n)
        n_el = int(np.sum(np.array(S["lawset_names"])[S["lawset"]] == "elastomeric"))
        assert n_el < F.MIN_ANALYSES                      # the plan already shows it: 3 and 1 (LHS strata)
        out = tmp_path / f"o{w}"
        with pytest.raises(TopologyError) as ei:
            F.run_class(fc, out, n, workers=1, quiet=True)
        msg = str(ei.value)
        assert "lawsets.elastomeric.weight" in msg and f"gets {n_el} of the {n} analyses" in msg, msg
        assert not out.exists()                           # refused before any analysis or folder
    # equal weights and 40 analyses: 20 each, accepted
    fc = small_class(tmp_path, recs, spans=(2, 2), lawsets=("steel", "elastomeric"), count=40)
    F.check_group_counts(fc, 40)


def test_a_distribution_that_leaves_a_laws_domain_is_refused_before_any_record(tmp_path, recs):
    """Red team: zeta_str ~ normal(0.045, 0.05) without truncation (18 % of it below 0) ran; the
    analyses of the negative samples failed at run time and the curves were fitted on the rest,
    exit 0. Its 1e-6 quantile (-0.1926) is checked against the laws' domains when the layouts are
    built, before any record: refused naming distributions.zeta_str, nothing left behind. The
    example's truncation [0.02, 0.07] passes the same check."""
    fc = small_class(tmp_path, recs, count=20, chunk=20)
    z = next(d for d in fc.dists if d.name == "zeta_str")
    z.b, z.truncate = 0.05, None            # std 0.05 (Dist: a mean, b std)
    out = tmp_path / "o"
    with pytest.raises(TopologyError) as ei:
        F.run_class(fc, out, 20, workers=1, quiet=True)
    msg = str(ei.value)
    assert "distributions.zeta_str" in msg and "reaches -0.19267" in msg and "it must be in [0, 1)" in msg, msg
    assert not out.exists()
    ok = small_class(tmp_path, recs, count=20, chunk=20)
    models = F.build_layouts(ok, [(2, "steel")], tmp_path / "s")
    base = {k: float(v["value"]) if isinstance(v, dict) else float(v) for k, v in ok.data["parameters"].items()}
    F.check_distribution_domains(ok, models, base)        # the example's distributions: inside


def _synthetic(fc, n, group, seed=4):
    """n successful results of law set ``group``: ln D = ln 0.01 + 1.2 ln PGA + 0.3 eps (every demand)."""
    rng = np.random.default_rng(seed)
    res = []
    for i, pga in enumerate(np.geomspace(0.1, 1.5, n)):
        d = {c.name: float(0.01 * pga**1.2 * math.exp(0.3 * rng.standard_normal())) for c in fc.components}
        res.append({"i": i, "demands": d, "ims": {m[0]: float(pga) for m in fc.measures}, "lawset": group,
                    "spans": 2, "T1": 0.5})
    return res


def test_a_group_whose_successful_analyses_fell_below_the_minimum_is_flagged(tmp_path, recs):
    """Failures can still leave a group under the minimum after the run: the report says so."""
    fc = small_class(tmp_path, recs, count=20, chunk=20)
    A = F.analyse(fc, _synthetic(fc, 6, "steel"), "steel")
    assert A["n"] == 6 and A["too_few"]
    s = F.report(fc, [A], tmp_path / "out", {"n_builds": 1})
    assert s["groups"]["steel"]["too_few"] is True
    md = (tmp_path / "out" / "fragility.md").read_text()
    assert "Too few analyses: 6 successful < 10" in md
    A2 = F.analyse(fc, _synthetic(fc, 12, "steel"), "steel")
    assert not A2["too_few"]


def test_residual_correlation_of_a_resample_without_spread_warns_nothing():
    """A bootstrap resample with a zero-spread residual column made np.corrcoef divide by zero
    (RuntimeWarning on the terminal): that column is taken as uncorrelated, explicitly."""
    import warnings
    rng = np.random.default_rng(2)
    R = np.column_stack([rng.standard_normal(30), rng.standard_normal(30), np.zeros(30)])
    R[:, 1] += 0.6 * R[:, 0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        C = F.residual_corr(R)
        im = np.geomspace(0.1, 1.0, 30)
        D = np.column_stack([0.01 * im * np.exp(R[:, 0]), 0.02 * im * np.exp(R[:, 1]), np.full(30, 1e-9)])
        _ps, C2 = F._fit_all(None, im, D)                 # the third demand floored everywhere: no spread
        assert math.isnan(F.fit_lognormal_curve([0.1, 0.2, 0.3], [0.5, 0.5, 0.5])[0])   # flat: no divide
    ref = np.corrcoef(R[:, :2], rowvar=False)[0, 1]
    assert abs(C[0, 1] - ref) < 1e-12                      # the same as corrcoef where defined
    assert C[0, 2] == C[1, 2] == 0.0 and np.all(np.diag(C) == 1.0)
    assert np.all(np.isfinite(C2)) and C2[0, 2] == 0.0 and C2[2, 2] == 1.0


def test_peaks_figure_of_too_few_records_draws_the_means_labelled_base():
    """generator/ensemble/report.py: with n = 3 < 5 records the peaks figures were empty panels titled
    'gumbel90 peak (cm)', the legend 'None'."""
    from generator.ensemble import report
    nan = float("nan")
    table = {(None, g, o): {"mean": 0.01 * g * (i + 1), "gumbel90": nan, "n": 3}
             for g in (0.2, 0.4) for i, o in enumerate(("unit.P1", "unit.P2"))}
    P = report.peaks_series(table, ["unit.P1", "unit.P2"])
    assert P["stat"] == "mean" and P["note"] == "; no Gumbel fit: n = 3 < 5"
    xs, ys = P["series"]["unit.P2"]["base"]
    assert xs == [0.2, 0.4] and ys == pytest.approx([0.4, 0.8])     # 0.01 x 0.2 x 2 m = 0.4 cm
    # with Gumbel values the statistic stays, and variants keep their names
    t2 = {("N-L", g, "unit.P1"): {"mean": 0.01, "gumbel90": 0.02 * g, "n": 10} for g in (0.2, 0.4)}
    P2 = report.peaks_series(t2, ["unit.P1"])
    assert P2["stat"] == "gumbel90" and P2["note"] == "" and P2["series"]["unit.P1"]["N-L"][1] == pytest.approx([0.4, 0.8])
    pytest.importorskip("matplotlib")
    import matplotlib.figure
    seen = []
    orig = matplotlib.figure.Figure.savefig
    def grab(self, *a, **k):
        ax = self.axes[0]
        seen.append((ax.get_ylabel(), [ln.get_label() for ln in ax.lines], [list(ln.get_ydata()) for ln in ax.lines]))
        return orig(self, *a, **k)
    import tempfile
    matplotlib.figure.Figure.savefig = grab
    try:
        with tempfile.TemporaryDirectory() as d:
            report.plot_peaks_vs_pga(table, ["unit.P1", "unit.P2"], Path(d) / "p.png")
    finally:
        matplotlib.figure.Figure.savefig = orig
    ylabel, labels, ys = seen[0]
    assert ylabel.startswith("mean peak (cm)") and "n = 3 < 5" in ylabel and labels == ["base"]
    assert ys[0] == pytest.approx([0.2, 0.4])


def test_ctrl_c_and_a_killed_worker_stop_a_class_as_they_stop_a_study(tmp_path, recs, monkeypatch):
    """The one engine: Ctrl-C is Interrupted (finished chunks stored, --resume continues), a
    worker process that dies is one StudyError line, as in a study."""
    from generator.common.errors import Interrupted
    fc = small_class(tmp_path, recs, spans=(2, 2), count=20, chunk=5)
    real, n = F.run_chunk, {"k": 0}

    def chunk(c, shipped=None):
        n["k"] += 1
        if n["k"] == 3:
            raise KeyboardInterrupt
        return real(c, shipped)
    monkeypatch.setattr(F, "run_chunk", chunk)
    with pytest.raises(Interrupted, match="--resume continues"):
        F.run_class(fc, tmp_path / "o", 20, workers=1, quiet=True, statistics=False)
    assert len(list((tmp_path / "o" / "store" / "chunks").glob("*.json"))) == 2
    monkeypatch.setattr(F, "run_chunk", real)
    s = F.run_class(fc, tmp_path / "o", 20, workers=1, quiet=True, statistics=False, resume=True)
    assert s["chunks_kept"] == 2 and s["new_analyses"] == 10 and s["stored"] == 20
    monkeypatch.setattr(F, "run_chunk", _die_in_worker)
    with pytest.raises(StudyError, match="a worker process died") as e:
        F.run_class(fc, tmp_path / "o2", 20, workers=2, quiet=True, statistics=False)
    assert "\n" not in str(e.value)


def _die_in_worker(c, shipped=None):
    import os
    import signal
    os.kill(os.getpid(), signal.SIGKILL)


def test_the_system_median_is_where_its_curve_crosses_one_half():
    """Red team P: a series system of two lognormal components (medians 0.2 and 0.3 g, beta 0.5
    and 0.4, independent) is not lognormal; the free probit regression put its "median" where the
    curve read 0.44-0.46. The exact curve is 1 - (1 - P1)(1 - P2); its 50 % point, solved by
    bisection here, is the reported median to the grid's interpolation (measured 1.5e-4 relative on
    60 points), and the curve at the reported median is 0.5 (measured 1.5e-4); the free
    regression's median reads 0.453 on the curve."""
    ims = np.geomspace(0.02, 3, 60)
    P1, P2 = (F.ncdf(np.log(ims / m) / b) for m, b in ((0.2, 0.5), (0.3, 0.4)))
    P = 1 - (1 - P1) * (1 - P2)
    med, beta = F.fit_lognormal_curve(ims, P)
    sysP = lambda x: 1 - (1 - F.ncdf(math.log(x / 0.2) / 0.5)) * (1 - F.ncdf(math.log(x / 0.3) / 0.4))   # noqa: E731
    lo, hi = 0.02, 3.0
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if sysP(mid) < 0.5 else (lo, mid)
    assert med == pytest.approx(lo, rel=1.5e-3), (med, lo)
    assert abs(sysP(med) - 0.5) < 1.5e-3
    # the free regression's median was well off the curve's 50 % (the old estimator, by hand)
    ok = (P > 0.005) & (P < 0.995)
    y = np.array([F._ND.inv_cdf(float(p)) for p in P[ok]])
    slope, icpt = np.polyfit(np.log(ims[ok]), y, 1)
    assert abs(sysP(math.exp(-icpt / slope)) - 0.5) > 0.02          # measured 0.047
    assert 0.3 < beta < 0.6
