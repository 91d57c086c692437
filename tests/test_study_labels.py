"""Red team E (statistics, ground motions, fragility): the p-fractile's name follows
statistics.probability (F1), [[limits]] values are checked at load (F2), levels that print
alike are refused (F3), a lognormal fragility the counts do not determine says so (F4), the
compatibility grid (F5) and the band's lower limit (F6)."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO, write
from generator.common.errors import TopologyError
from generator.ensemble import stats, study
from generator.motions import simqke, spectra

# the oscillator of examples/networks/sdof.toml with its output named as a unit (m): units.md is written
SDOF = (REPO / "examples" / "networks" / "sdof.toml").read_text().replace('name = "disp"', 'name = "unit.u"')

STUDY = """
[study]
name = "lab"
topology = "sdof.toml"
levels = {levels}
outputs = ["unit.u"]

[records]
source = "simqke"
count = {count}
seed = 3
duration = 4.0

[statistics]
fit = "moments"
probability = {p}
{limits}
"""


def _study(tmp_path, levels="[0.2]", count=5, p="0.5", limits=""):
    write(tmp_path, "sdof.toml", SDOF)
    return write(tmp_path, "s.toml", STUDY.format(levels=levels, count=count, p=p, limits=limits))


def _limit(value):
    return f'[[limits]]\nname = "drift"\noutput = "unit.u"\nvalue = {value}\n'


def test_the_fractile_is_named_by_its_percent_and_gumbel90_stays():
    assert [stats.fractile_name(p) for p in (0.9, 0.5, 0.95, 0.975, 0.99, 0.1 + 0.8)] == \
        ["gumbel90", "gumbel50", "gumbel95", "gumbel97.5", "gumbel99", "gumbel90"]


def test_a_study_at_probability_05_calls_its_fractile_gumbel50_everywhere(tmp_path, monkeypatch):
    """p = 0.5 was printed 'gumbel90 (moments)' (units.md), 'gumbel90' (units.csv), 'gumbel90_m'
    (statistics.csv) and drawn as 'gumbel90': a "90 %" value below the mean."""
    out = tmp_path / "o"
    spec = study.load_study(_study(tmp_path))
    summ = study.run_study(spec, out, workers=1, quiet=True)
    x = np.array([r["peaks"]["unit.u"]["absmax"] for r in study.load_results(out)])
    assert len(x) == 5
    # the Gumbel-moments median: x_bar + (y_0.5 - 0.5772) sqrt(6)/pi s, y_0.5 = -ln(-ln 0.5) = 0.36651
    want = x.mean() + (-math.log(-math.log(0.5)) - 0.5772156649015329) * math.sqrt(6) / math.pi * x.std(ddof=1)
    cell = summ["statistics"][0]
    assert "gumbel90" not in cell and cell["gumbel50"] == pytest.approx(want, rel=2e-15)   # measured 0 to 2e-16
    assert cell["gumbel50"] < cell["mean"]
    saved = json.loads((out / "summary.json").read_text())
    assert saved["statistics"][0]["gumbel50"] == pytest.approx(want, rel=1e-12)
    assert "the 50 % value of each cell ('gumbel50')" in saved["fit_note"]
    md = (out / "tables" / "units.md").read_text()
    assert f"| 0.2 g | gumbel50 (moments) | {want * 100:.2f} | 5 |" in md
    rows = (out / "tables" / "units.csv").read_text().splitlines()
    assert rows[2] == f"0.2,gumbel50,{want * 100:.4f},5"
    head = (out / "tables" / "statistics.csv").read_text().splitlines()[0]
    assert head.endswith(",fit,gumbel50_m,gumbel_moments_m,gumbel_gumbel1958_m,gumbel_mle_m")
    for f in ("tables/units.md", "tables/units.csv", "tables/statistics.csv", "summary.json"):
        assert "gumbel90" not in (out / f).read_text(), f
    seen = []
    from generator.ensemble import report
    monkeypatch.setattr(report, "plot_peaks_vs_pga", lambda *a, **kw: seen.append(kw.get("stat")))
    study.figures(spec, summ, out)
    assert seen == ["gumbel50"]


@pytest.mark.parametrize("value, says", [('"abc"', "got 'abc'"), ("nan", "got nan"), ("true", "got True"),
                                         ("-1.0", "got -1.0"), ("0", "got 0"),
                                         ("51", "51 m is beyond any displacement limit")])
def test_a_limit_value_that_is_no_length_in_m_is_refused_at_load(tmp_path, value, says):
    """'abc' crashed (exit 3) after every analysis; 51 (cm meant) was never exceeded; nan was
    written as NaN; true compared as 1.0; -1 was exceeded at every level."""
    with pytest.raises(TopologyError) as ei:
        study.load_study(_study(tmp_path, limits=_limit(value)))
    msg = str(ei.value)
    assert "limits[0].value" in msg and says in msg and "s.toml" in msg and "\n" not in msg
    assert ("cm or mm" in msg) if value == "51" else ("absmax > value" in msg)


def test_the_cli_refuses_a_limit_in_cm_before_anything_is_written(tmp_path):
    s = _study(tmp_path, limits=_limit("46"))
    r = subprocess.run([sys.executable, "-m", "generator", "study", str(s), "-o", str(tmp_path / "o")],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 2 and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert "limits[0].value" in r.stderr and "(a limit in cm or mm?)" in r.stderr
    assert not (tmp_path / "o").exists()
    # a plausible one in m loads (0.46 m)
    assert study.load_study(_study(tmp_path, limits=_limit("0.46"))).limits[0]["value"] == 0.46


def test_a_limit_on_a_force_is_not_held_to_2_m():
    assert study.limit_value_problem(500.0, "A1-P1.force") is None
    assert study.limit_value_problem(500.0, "unit.A1", "kN") is None
    assert "2 m" in study.limit_value_problem(2.5, "P1.deformation")


def test_status_is_not_complete_when_the_statistics_stopped(tmp_path, monkeypatch):
    """A study stopped in aggregate (the old 'abc' limit) wrote no table and --status said done."""
    out = tmp_path / "o"
    spec = study.load_study(_study(tmp_path, count=1))

    def boom(*a, **kw):
        raise RuntimeError("stopped in the statistics")
    monkeypatch.setattr(study, "aggregate", boom)
    with pytest.raises(RuntimeError):
        study.run_study(spec, out, workers=1, quiet=True)
    text, complete = study.status(out)
    assert "done 1, missing 0, failed 0" in text and not complete
    assert "stopped while writing tables/" in text


def test_levels_that_print_alike_are_refused(tmp_path):
    """0.3 and 0.30000001 passed and gave two '0.3 g' blocks and task ids met twice."""
    with pytest.raises(TopologyError) as ei:
        study.load_study(_study(tmp_path, levels="[0.3, 0.30000001]"))
    assert "study.levels" in str(ei.value) and "'0.3 g'" in str(ei.value)
    assert study.load_study(_study(tmp_path, levels="[0.3, 0.31]")).levels == [0.3, 0.31]


def test_a_fragility_the_counts_do_not_determine_carries_a_note():
    one = stats.lognormal_fragility([0.3], [3], [10])
    # every point of the ridge has the saturated likelihood 3 ln 0.3 + 7 ln 0.7 = -6.108643
    assert one["loglik"] == pytest.approx(3 * math.log(0.3) + 7 * math.log(0.7), abs=2e-14)   # measured 1.8e-15
    assert "one level" in one["note"] and "P(exceed | 0.3 g) = 0.3 is determined" in one["note"]
    assert "not identifiable" in one["note"]
    lv = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    sep = stats.lognormal_fragility(lv, [0, 0, 0, 10, 10, 10], [10] * 6)
    assert "complete separation" in sep["note"] and "(0.3, 0.4) g" in sep["note"] and "beta -> 0" in sep["note"]
    assert 0.3 < sep["theta"] < 0.4 and sep["loglik"] == pytest.approx(0.0, abs=1e-9)   # measured -6.0e-11
    quasi = stats.lognormal_fragility(lv, [0, 0, 3, 10, 10, 10], [10] * 6)
    assert "quasi-complete separation" in quasi["note"]
    # overlapping counts determine the curve: no note (and the fit of the existing test stands)
    ok = stats.lognormal_fragility(lv, [0, 1, 3, 6, 9, 10], [10] * 6)
    assert "note" not in ok and ok["theta"] == pytest.approx(0.3400, rel=1e-3)    # measured 0.340019
    assert ok["beta"] == pytest.approx(0.3279, rel=1e-3)                           # measured 0.327854
    # neither end determines a median (red team P: every level exceeded read theta 0.0, a median of 0 g)
    none = stats.lognormal_fragility(lv, [0] * 6, [10] * 6)
    every = stats.lognormal_fragility(lv, [10] * 6, [10] * 6)
    assert none["theta"] is None and "median lies above the highest level, 0.6" in none["note"]
    assert every["theta"] is None and "median lies below the lowest level, 0.1" in every["note"]
    # not monotone (0, 10, 0): no separation note
    assert "note" not in stats.lognormal_fragility([0.1, 0.2, 0.3], [0, 10, 0], [10] * 3)


def test_compatibility_is_checked_on_300_periods_and_sees_the_dips_of_100():
    """100 periods missed dips between them (red team: seed 1 #04 of MOCT I 0.3 g, 0.9942 on 100,
    0.9763 on 3000)."""
    spec = spectra.moct2005(0.3, "I")
    recs = [r for r, _ in simqke.suite(spec, [1, 2, 3, 4])]
    c = simqke.compatibility(recs, spec)
    assert c["n_periods"] == 300 and len(c["periods"]) == 300
    assert c["periods"][0] == pytest.approx(0.05, rel=1e-12) and c["periods"][-1] == pytest.approx(4.0, rel=1e-12)
    assert "300 log-spaced periods" in c["criteria"]
    coarse = simqke.compatibility(recs, spec, n_periods=100)
    lo300, lo100 = c["records"][3]["min_ratio"], coarse["records"][3]["min_ratio"]
    assert lo100 == pytest.approx(0.99422, abs=1e-4)        # measured 0.994219 (the red team's 0.9942)
    # measured 0.978521; the red team's 3000 periods give 0.9763: 300 see most of the dip
    assert lo300 == pytest.approx(0.97852, abs=1e-4) and lo300 < lo100 - 0.01


def test_the_motions_summary_states_the_grid_and_the_band_limit(tmp_path):
    out = tmp_path / "m"
    r = subprocess.run([sys.executable, "-m", "generator", "motions", "--spectrum", "moct2005", "--soil", "I",
                        "--pga", "0.3", "--count", "1", "--seed", "1", "--duration", "8", "--no-plot", "-o", str(out)],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["suite"]["n_periods"] == 300 and s["suite"]["band_s"] == [0.05, 4.0]
    assert "nothing above f_max = 25 Hz" in s["suite"]["note"] and "below 0.05 s" in s["suite"]["note"]
    assert "300 periods" in r.stdout


def test_the_docs_state_the_band_the_grid_and_both_values_of_g():
    """physics.md 7.4 said 0.02-5 s on 100 periods (the code: 0.05-4 s); the README's one value of g
    beside records was PEER's 9.80665, while a PGA in g is 9.81 m/s^2 (F6, F7)."""
    from generator.common import constants
    phys = (REPO / "docs" / "physics.md").read_text()
    sec = phys[phys.index("### 7.4 Compatibility criteria"):phys.index("### Symbols (§7)")]
    lo, hi = simqke.SimqkeOptions().band
    assert f"{simqke.CHECK_PERIODS} log-spaced periods in\n{lo:g}-{hi:g} s" in sec and "0.02-5 s" not in sec
    assert "f_max` = 25 Hz" in sec and simqke.SimqkeOptions().f_max == 25.0
    readme = (REPO / "README.md").read_text()
    rec = readme[readme.index("* **Records**"):readme.index("* **Records**") + 600]
    assert constants.G == 9.81 and constants.G_STANDARD == 9.80665
    assert "9.80665 m/s²" in rec and "9.81 m/s²" in rec
    # the numbers the README quotes: 0.3 g at 9.81 in PEER's g, and the factor of --pga on an AT2 peak
    assert "0.300102 g" in rec and f"{0.3 * 9.81 / 9.80665:.6f}" == "0.300102"
    assert "1.000342" in readme and f"{9.81 / 9.80665:.6f}" == "1.000342"


def test_a_limit_on_a_named_output_in_kn_loads_and_is_judged_by_the_models_unit(tmp_path):
    """A review: a 300 kN limit on a named output (sdof's 'force', k*u in kN) was refused at load as
    '300 m is beyond any displacement limit' (every name but *.force, energy.*, *.dissipated was
    taken for a length). By its name alone a named output's kind is unknown: it loads; once the
    model is built its unit decides (300 kN stays, 300 on a named output in m is refused)."""
    text = SDOF.replace('[[outputs]]', '[[outputs]]\nname = "spring_force"\nexpr = "k*u"\nunit = "kN"\n\n[[outputs]]', 1)
    write(tmp_path, "sdof.toml", text)
    src = STUDY.format(levels="[0.2]", count=5, p="0.9", limits='[[limits]]\nname = "yield"\noutput = "spring_force"\n'
                       'value = 300.0\n').replace('outputs = ["unit.u"]', 'outputs = ["unit.u", "spring_force"]')
    spec = study.load_study(write(tmp_path, "s.toml", src))
    assert spec.limits[0]["value"] == 300.0
    assert study.limit_kind("spring_force") == "unknown" and study.limit_kind("spring_force", "kN") == "force"
    assert study.limit_value_problem(300.0, "spring_force", "kN") is None
    assert "beyond any displacement limit" in study.limit_value_problem(300.0, "spring_force", "m")
    assert "beyond any displacement limit" in study.limit_value_problem(3.0, "joint.A1-P1")


def test_two_limits_of_one_name_are_refused(tmp_path):
    """Two [[limits]] named alike (on different outputs) were taken, and summary.json held two
    entries 'seat A1' that no reader could tell apart (red team J)."""
    two = _limit("0.05") + _limit("0.08")
    with pytest.raises(TopologyError) as ei:
        study.load_study(_study(tmp_path, limits=two))
    msg = str(ei.value)
    assert "limits[1].name" in msg and "'drift' is given twice" in msg and "\n" not in msg
    assert study.load_study(_study(tmp_path, limits=_limit("0.05") + _limit("0.08").replace("drift", "seat")))


@pytest.mark.parametrize("name, refused", [("gal", True), ("GALS", True), ("lab", False), ("g", False)])
def test_a_study_named_like_an_acceleration_unit_is_refused_at_load(tmp_path, name, refused):
    """A study named 'gal' wrote '# study gal, level ...' at the head of its own records, which the
    record readers then refused as stating the accelerations in gal (review): refused when the
    study is read, naming the key; other names load."""
    f = _study(tmp_path)
    f.write_text(f.read_text().replace('name = "lab"', f'name = "{name}"'))
    if refused:
        with pytest.raises(TopologyError, match=r"study.name.*reads as the acceleration unit"):
            study.load_study(f)
    else:
        assert study.load_study(f).name == name
