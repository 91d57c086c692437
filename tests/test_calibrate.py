"""Calibration: known parameters recovered from a synthetic 'paper' that bridgegen itself
produced (with noise), and the validation split (a fitted cell never scores the fit)."""
import json
import math

import numpy as np
import pytest

from conftest import NETS, write
from generator.ensemble import calibrate as CA
from generator.ensemble import study
from generator.common.errors import StudyError

K0 = 3947.8417604357433    # kN/m (T = 1 s with m = 100 t)

STUDY = """
[study]
name = "sdof_cal"
topology = "{topo}"
levels = [0.1, 0.2, 0.4]
outputs = ["disp"]

[records]
source = "simqke"
count = 5               # the Gumbel rows need >= 5 records (stats.MIN_FIT_RECORDS; 3 before issue 21)
seed = 11
duration = 6.0
dt = 0.01

[integrator]
method = "dopri5"
rtol = 1e-7
"""


def _synthetic_paper(tmp_path, k_true, noise, seed=4):
    """Table 2 = the means, Table 3 = the Gumbel 90 % values of a bridgegen run at k_true,
    each multiplied by exp(N(0, noise))."""
    s = write(tmp_path, "cal.toml", STUDY.format(topo=str(NETS / "sdof.toml")))
    spec = study.load_study(s)
    spec.params = {"k": k_true}
    summ = study.run_study(spec, tmp_path / "truth", workers=1, quiet=True)
    rng = np.random.default_rng(seed)
    rows = []
    for st in summ["statistics"]:
        for table, stat in ((2, "mean"), (3, "gumbel90")):
            rows.append({"table": table, "pga_g": st["level"], "statistic": stat, "output": "disp",
                         "variant": "None", "value_cm": st[stat] * 100 * math.exp(noise * rng.standard_normal())})
    pf = write(tmp_path, "paper.json", json.dumps({"source": "synthetic", "rows": rows}))
    return s, pf


def test_recovers_a_known_stiffness_with_noise(tmp_path):
    """k_true = 1.7 K0, 3 % noise on the cells: the fit of the means alone, started at the
    centre of [K0/3, 3 K0], recovers k within 15 % (measured 1.8 %), the bootstrap interval
    contains it, and the held-out Gumbel rows agree within +-30 %."""
    k_true = 1.7 * K0
    s, pf = _synthetic_paper(tmp_path, k_true, 0.03)
    rep = CA.calibrate(s, [("k", K0 / 3, 3 * K0)], pf, tmp_path / "cal", fit_sel=[{"table": 2, "statistic": "mean"}],
                       val_sel=[{"table": 3}], workers=1, iters=30, bootstrap=100)
    k = rep["unknowns"]["k"]
    assert k["value"] == pytest.approx(k_true, rel=0.15)       # measured 1.8 % (SciPy, 5 records)
    lo, _, hi = k["bootstrap_5_50_95"]
    assert lo <= k_true * 1.02 and hi >= k_true * 0.98
    assert rep["fit"]["cells"] == 3 and rep["validation"]["cells"] == 3
    assert rep["validation"]["fraction_within_30pct"] == 1.0
    roles = {(r["table"], r["pga_g"], r["statistic"]): r["role"] for r in rep["residuals"]}
    assert sorted(roles.values()) == ["fit"] * 3 + ["validation"] * 3
    assert (tmp_path / "cal" / "calibration.md").is_file()


def test_validation_never_scores_a_fitted_cell(tmp_path):
    rows = [{"table": t, "pga_g": 0.1, "statistic": s, "output": "disp", "variant": "None", "value_cm": 1.0}
            for t in (2, 3) for s in ("mean", "gumbel90")]
    fit, val = CA.split_rows(rows, [{"table": 2, "statistic": "mean"}], [{"table": 3}, {"statistic": "gumbel90"}])
    assert len(fit) == 1 and len(val) == 3
    assert not {CA._key(r) for r in fit} & {CA._key(r) for r in val}
    with pytest.raises(StudyError, match="shares 1 cells with the fitted set"):
        CA.split_rows(rows, [{"table": 2}], [{"statistic": "mean"}])
    with pytest.raises(StudyError, match="no published cell matches"):
        CA.split_rows(rows, [{"table": 4}], [{"table": 3}])


def test_refusals():
    for bad in ("k", "k=1", "k=2:1", "k=0:1", "k=1:inf", "k=a:b"):
        with pytest.raises(StudyError, match="--fit"):
            CA.parse_fit(bad)
    assert CA.parse_fit("K_pier=20000:60000") == ("K_pier", 20000.0, 60000.0)


def test_bad_published_rows_are_one_line(tmp_path):
    s = write(tmp_path, "cal.toml", STUDY.format(topo=str(NETS / "sdof.toml")))
    bad = write(tmp_path, "bad.json", json.dumps({"rows": [{"table": 2, "pga_g": 0.1, "statistic": "mean",
                                                            "output": "disp", "variant": "None", "value_cm": -1}]}))
    with pytest.raises(StudyError, match=r"bad.json: not a table of published rows \(rows\[0\].value_cm: -1"):
        CA.calibrate(s, ["k=1000:9000"], bad, tmp_path / "o", workers=1)
    with pytest.raises(StudyError, match="cannot read the published rows"):
        CA.calibrate(s, ["k=1000:9000"], tmp_path / "missing.json", tmp_path / "o", workers=1)
    # review: a text PGA or a list table passed this check and raised a bare ValueError/TypeError later
    for field, value in (("pga_g", "x"), ("table", [2])):
        row = {"table": 2, "pga_g": 0.1, "statistic": "mean", "output": "disp", "variant": "None", "value_cm": 1.0,
               field: value}
        bad = write(tmp_path, f"bad_{field}.json", json.dumps({"rows": [row]}))
        with pytest.raises(StudyError, match=rf"not a table of published rows \(rows\[0\]\.{field}"):
            CA.calibrate(s, ["k=1000:9000"], bad, tmp_path / "o", workers=1)


def test_published_rows_the_study_cannot_answer_are_refused_before_it_runs(tmp_path):
    # an unknown output raised a bare KeyError after a whole study; an unknown variant scored NaN
    s = write(tmp_path, "cal.toml", STUDY.format(topo=str(NETS / "sdof.toml")))
    for field, value, words in (("output", "vel", r"rows\[1\]\.output: 'vel' is not an output of the study \(disp\)"),
                                ("variant", "L-C1", r"rows\[1\]\.variant: 'L-C1' is not a variant of the study \(None\)")):
        row = {"table": 2, "pga_g": 0.1, "statistic": "mean", "output": "disp", "variant": "None", "value_cm": 1.0}
        pf = write(tmp_path, f"p_{field}.json", json.dumps({"rows": [row, {**row, "pga_g": 0.2, field: value}]}))
        with pytest.raises(StudyError, match=words):
            CA.calibrate(s, ["k=1000:9000"], pf, tmp_path / "o", workers=1)
        assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("case", ["level", "statistic", "twice", "units", "no_set"])
def test_published_rows_at_a_level_or_statistic_the_study_lacks_or_twice_are_refused(tmp_path, case):
    """Red team: a row at 0.35 g (no level of the study) stopped the fit with a LinAlgError after every
    analysis (exit 3); a 'median' row or a row of table 7 was dropped from the fit and the
    validation without a word; one cell given three times (7, 7, 70 cm) was fitted three times
    (mu 0.022 for 0.045); "units": "m" was ignored. Each is refused before any analysis."""
    s = write(tmp_path, "cal.toml", STUDY.format(topo=str(NETS / "sdof.toml")))
    row = {"table": 2, "pga_g": 0.1, "statistic": "mean", "output": "disp", "variant": "None", "value_cm": 1.0}
    paper = {"level": ({"rows": [row, {**row, "pga_g": 0.35}]}, r"rows\[1\]\.pga_g: 0\.35 is not a level of the study "
                                                              r"\(0\.1, 0\.2, 0\.4 g\)"),
             "statistic": ({"rows": [row, {**row, "statistic": "median"}]},
                           r"rows\[1\]\.statistic: 'median' is not a statistic the study computes \(mean, gumbel90"),
             "twice": ({"rows": [row, {**row, "pga_g": 0.2}, {**row, "value_cm": 10.0}]},
                       r"rows\[2\] is the cell of rows\[0\] again"),
             "units": ({"rows": [row], "units": "m"}, r"units: 'm'; the published values are read in cm"),
             "no_set": ({"rows": [row, {**row, "table": 7}]}, r"1 published rows are in neither the fitted nor the "
                                                               r"validation set \(e\.g\. table 7")}[case]
    pf = write(tmp_path, "p.json", json.dumps(paper[0]))
    with pytest.raises(StudyError, match=paper[1]):
        CA.calibrate(s, ["k=1000:9000"], pf, tmp_path / "o", workers=1)
    assert not (tmp_path / "o").exists()


def test_published_90_percent_values_need_the_studys_probability_at_0_9(tmp_path):
    """Review: at statistics.probability 0.95 the study's 'gumbel90' column is its 95 % fractile; a
    published 90 % value is refused there with the remedy, and scored at 0.9."""
    import dataclasses
    spec = CA.S.load_study(write(tmp_path, "cal.toml", STUDY.format(topo=str(NETS / "sdof.toml"))))
    row = {"table": 2, "pga_g": 0.1, "statistic": "gumbel90", "output": "disp", "variant": "None", "value_cm": 1.0}
    pf = write(tmp_path, "p.json", json.dumps({"rows": [row]}))
    assert spec.probability == 0.9 and CA._read_paper(pf, spec)[0]["statistic"] == "gumbel90"
    with pytest.raises(StudyError, match=r"statistics.probability = 0.95: set it to 0.9"):
        CA._read_paper(pf, dataclasses.replace(spec, probability=0.95))


def test_a_null_variant_is_the_study_without_variants(tmp_path):
    """Red team: JSON null was refused for a study without variants; only the string "None" passed."""
    spec = CA.S.load_study(write(tmp_path, "cal.toml", STUDY.format(topo=str(NETS / "sdof.toml"))))
    row = {"table": 2, "pga_g": 0.1, "statistic": "mean", "output": "disp", "variant": None, "value_cm": 1.0}
    pf = write(tmp_path, "p.json", json.dumps({"rows": [row]}))
    assert [r["variant"] for r in CA._read_paper(pf, spec)] == ["None"]


def test_published_names_reach_the_report_escaped(tmp_path):
    s = {"cells": 1, "within_30pct": 1, "fraction_within_30pct": 1.0, "rms_log_ratio": 0.0, "median_ratio": 1.0}
    rep = {"study": "x", "optimizer": "scipy", "evaluations": 1, "wall_s": 0.0, "converged": True,
           "unknowns": {"k": {"value": 1.0, "bounds": [0.5, 2.0], "bootstrap_5_50_95": None, "at_bound": False}},
           "jacobian_singular_values": [1.0], "fit": s, "validation": s, "validation_by_set": {}, "bootstrap": 0,
           "residuals": [{"role": "fit", "table": "2|3", "pga_g": 0.1, "statistic": "mean\n| x |", "output": "a|b",
                          "variant": "<b>", "value_cm": 1.0, "ours_cm": 1.0, "log_ratio": 0.0}]}
    CA.write_report(rep, tmp_path)
    md = (tmp_path / "calibration.md").read_text().splitlines()
    row = next(ln for ln in md if ln.startswith("| fit | 2"))
    assert row == "| fit | 2\\|3 | 0.1 | mean \\| x \\| | a\\|b | &lt;b&gt; | 1.00 | 1.00 | +0.000 |", row


@pytest.mark.parametrize("optimizer", ["scipy", "builtin"])
def test_an_optimizer_stopped_by_its_budget_says_so(tmp_path, optimizer):
    """Found by the second red team: a calibration that ran out of evaluations reported its
    point as identified (and once outside its own bootstrap band) without a word. Three
    evaluations cannot converge from the centre of [K0/3, 3 K0] to 1.7 K0; thirty can."""
    k_true = 1.7 * K0
    s, pf = _synthetic_paper(tmp_path, k_true, 0.0)
    kw = dict(fit_sel=[{"table": 2, "statistic": "mean"}], val_sel=[{"table": 3}], workers=1, bootstrap=5,
              optimizer=optimizer)
    short = CA.calibrate(s, [("k", K0 / 3, 3 * K0)], pf, tmp_path / "short", iters=3, **kw)
    assert short["converged"] is False
    assert "NOT CONVERGED" in (tmp_path / "short" / "calibration.md").read_text()
    assert "only 5 bootstrap resamples" in CA._convergence_line(short)
    full = CA.calibrate(s, [("k", K0 / 3, 3 * K0)], pf, tmp_path / "full", iters=30, **kw)
    # measured 2.0e-4 (SciPy), 5.0e-3 (built-in, its simplex tolerance)
    assert full["converged"] is True and full["unknowns"]["k"]["value"] == pytest.approx(k_true, rel=0.05)


def test_gumbel_rows_of_too_few_records_are_refused(tmp_path):
    """Issue 21: a Gumbel fractile of 3 records is no statistic (stats.MIN_FIT_RECORDS = 5); a
    calibration selecting such rows is refused before anything is written."""
    s = write(tmp_path, "cal3.toml", STUDY.format(topo=str(NETS / "sdof.toml")).replace("count = 5", "count = 3"))
    rows = [{"table": 3, "pga_g": 0.1, "statistic": "gumbel90", "output": "disp", "variant": "None", "value_cm": 1.0},
            {"table": 2, "pga_g": 0.1, "statistic": "mean", "output": "disp", "variant": "None", "value_cm": 1.0}]
    pf = write(tmp_path, "p.json", json.dumps({"source": "synthetic", "rows": rows}))
    with pytest.raises(StudyError, match=r"p.json: 1 selected rows are Gumbel fractiles, but the study has 3 records "
                                         r"per level and a Gumbel fit needs at least 5"):
        CA.calibrate(s, [("k", K0 / 3, 3 * K0)], pf, tmp_path / "o", fit_sel=[{"table": 2}], val_sel=[{"table": 3}],
                     workers=1)
    assert not (tmp_path / "o").exists()


def test_bootstrap_zero_means_none(tmp_path, capsys):
    """Red team: `calibrate --bootstrap 0` was refused ("--bootstrap >= 1") although its help
    says "0: none". It now fits without a band: the value is still identified (noise-free
    paper at 1.7 K0; measured 2.0e-4 with 30 evaluations), the band is None in the JSON and
    '-' in the Markdown, and the convergence line says there is no band."""
    from generator import cli
    k_true = 1.7 * K0
    s, pf = _synthetic_paper(tmp_path, k_true, 0.0)
    out = tmp_path / "cal0"
    rc = cli.main(["calibrate", str(s), "--fit", f"k={K0 / 3}:{3 * K0}", "--paper", str(pf), "-o", str(out),
                   "--workers", "1", "--iterations", "30", "--bootstrap", "0"])
    assert rc == 0
    rep = json.loads((out / "calibration.json").read_text())
    k = rep["unknowns"]["k"]
    assert k["bootstrap_5_50_95"] is None and k["outside_bootstrap_band"] is False
    assert k["value"] == pytest.approx(k_true, rel=0.02)
    assert "no bootstrap" in capsys.readouterr().out
    assert "| k | " in (out / "calibration.md").read_text()
