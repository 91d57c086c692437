"""Sensitivity of a study: the linear SDOF's peak displacement against the closed form (the
response spectrum of the same records), the designs, the store reuse and the refusals."""
import json
import math

import numpy as np
import pytest

from conftest import NETS, write
from generator.ensemble import sensitivity as SE
from generator.ensemble import study
from generator.common.errors import StudyError, TopologyError

K0 = 3947.8417604357433    # kN/m, T = 1 s with m = 100 t (examples/networks/sdof.toml)

SDOF_STUDY = """
[study]
name = "sdof_sens"
topology = "{topo}"
levels = [0.3]
outputs = ["disp"]

[records]
source = "simqke"
count = 2
seed = 5
duration = 6.0
dt = 0.01

[integrator]
method = "dopri5"
rtol = 1e-8
atol = 1e-10
"""


def _study(tmp_path):
    return write(tmp_path, "sdof_study.toml", SDOF_STUDY.format(topo=str(NETS / "sdof.toml")))


def _sd_mean(out, spec, T):
    """Closed form: mean over the study's records of the spectral displacement S_d(T, 5 %) (m)."""
    from generator.motions import spectra
    from generator.motions.records import read_record
    sd = []
    for i in range(int(spec.records["count"])):
        r = read_record(study.record_path(out, spec, 0, i)).scaled_to_pga(spec.levels[0])
        sd.append(spectra.response_spectrum(r.acc, r.dt, [T], 0.05)["sd"][0])
    return float(np.mean(sd))


def test_sdof_oat_and_factorial_against_the_spectrum(tmp_path):
    """One at a time: k x 0.5 and x 2, m x 2: the cell ratio to the baseline equals the ratio of
    the spectral displacements at T = 2 pi sqrt(m/k) (the damper is 5 % of critical at any m,
    k). Factorial: m x 2 with k x 2 keeps T, so the cell stays (ratio 1). The elasticity is the
    secant d ln S_d / d ln k."""
    s = _study(tmp_path)
    out = tmp_path / "sens"
    rep = SE.run_sensitivity(s, [f"k={K0 / 2!r},{K0 * 2!r}", "m=200.0"], out, "oat", workers=1)
    spec = study.load_study(s)
    runs = out / "runs"
    sd1 = _sd_mean(runs, spec, 1.0)
    cell = "0.3g disp"          # issue 21: a study without variants labelled its cells "None 0.3g disp"
    assert rep["baseline"]["cells"][cell] == pytest.approx(sd1, rel=3e-7)     # measured 3.0e-8
    fk = rep["factors"]["k"]["per_value"]
    for v, T in ((K0 / 2, math.sqrt(2)), (K0 * 2, math.sqrt(0.5))):
        want = _sd_mean(runs, spec, T) / sd1
        got = fk[str(v)]["ratio"][cell]
        assert got == pytest.approx(want, rel=3e-7)                              # measured 2.5e-8
        assert fk[str(v)]["elasticity"][cell] == pytest.approx(math.log(want) / math.log(v / K0), rel=5e-7)  # 5.4e-8
    fm = rep["factors"]["m"]["per_value"]["200.0"]["ratio"][cell]
    assert fm == pytest.approx(_sd_mean(runs, spec, math.sqrt(2)) / sd1, rel=3e-7)       # measured 2.1e-8
    # every setting and report file written; a rerun computes nothing
    for f in ("sensitivity.json", "sensitivity.md", "tornado.csv", "elasticities.csv"):
        assert (out / f).is_file()
    md = (out / "sensitivity.md").read_text()
    assert "None" not in md and f"| {cell} (" in md.replace("most affected cell", "")   # the tornado's worst cell
    n_log = len((runs / "store" / "computed.log").read_text().splitlines())
    SE.run_sensitivity(s, [f"k={K0 * 2!r}", "m=200.0"], out, "factorial", workers=1)
    log = (runs / "store" / "computed.log").read_text().splitlines()
    assert len(log) == n_log + 2          # only the new combination (m 200, k 2 K0): 2 records
    both = json.loads((out / "settings" / "003.json").read_text())
    assert both["setting"] == {"k": K0 * 2, "m": 200.0}
    assert both["cells"][cell] == pytest.approx(sd1, rel=3e-7)                    # same period (3e-8)


def test_lhs_design_is_stratified():
    """A Latin hypercube: each of n strata of every numeric range holds exactly one point
    (log-uniform strata for a positive range)."""
    f1, f2 = SE.parse_vary("a=1.0,100.0"), SE.parse_vary("b=-1.0,1.0")
    f1.baseline, f2.baseline = 10.0, 0.0
    pts = SE.design([f1, f2], "lhs", samples=10, seed=3)[1:]
    a = sorted(math.log10(p["a"]) / 2 for p in pts)
    b = sorted((p["b"] + 1) / 2 for p in pts)
    for xs in (a, b):
        assert [int(x * 10) for x in xs] == list(range(10))


def test_refusals(tmp_path):
    with pytest.raises(StudyError, match="expected NAME=v1,v2"):
        SE.parse_vary("K_pier")
    with pytest.raises(StudyError, match="finite numbers"):
        SE.parse_vary("K_pier=1,abc")
    with pytest.raises(StudyError, match="is repeated"):
        SE.parse_vary("K_pier=1,1")
    s = _study(tmp_path)
    with pytest.raises(StudyError, match="no parameter named 'nope'"):
        SE.run_sensitivity(s, ["nope=1.0"], tmp_path / "o", workers=1)
    with pytest.raises(StudyError, match="no law 'spring_damper' .* has a key 'history'"):
        SE.run_sensitivity(s, ["laws.spring_damper.history=separate"], tmp_path / "o2", workers=1)
    # review: varied records values skipped the study file's rules (a count of -3 reached the runner)
    from generator.common.errors import BridgegenError
    with pytest.raises(BridgegenError, match=r"--vary records.count=-3.*records.count.*positive integer"):
        SE.run_sensitivity(s, ["records.count=-3,2"], tmp_path / "o3", workers=1)
    # issue 21: the SIMQKE length rules of `bridgegen motions` (simqke.check_options) for varied values too
    # (duration = 1e6 grew until the kernel killed it; dt = 0.5 raised an IndexError in a worker)
    with pytest.raises(BridgegenError, match=r"records.dt.*too coarse"):
        SE.run_sensitivity(s, ["records.dt=0.5"], tmp_path / "o5", workers=1)
    with pytest.raises(BridgegenError, match=r"--vary records.duration=1000000.0.*records.duration.*1e\+08 samples"):
        SE.run_sensitivity(s, ["records.duration=1e6"], tmp_path / "o4", workers=1)
    assert not (tmp_path / "o4").exists() and not (tmp_path / "o5").exists()
    # issue 21: an error in an edited setting named the temporary copy OUT/topologies/sdof_<hash>.toml
    with pytest.raises(StudyError) as ei:
        SE.run_sensitivity(s, ["laws.spring_damper.k=nope"], tmp_path / "o6", workers=1)
    msg = str(ei.value)
    assert msg.startswith(f"{NETS / 'sdof.toml'} with --vary laws.spring_damper.k=nope: key 'laws.spring_damper.k': "
                          f"unknown name 'nope'"), msg
    assert "topologies" not in msg and "(line" not in msg, msg
    # red team: a bad edit in a later factor was refused only when its setting came, after the earlier
    # settings had run and written runs/ and settings/: every setting is read before any runs
    with pytest.raises(StudyError) as ei:
        SE.run_sensitivity(s, ["k=3000,4000", "laws.spring_damper.k=nope"], tmp_path / "o7", workers=1)
    assert "laws.spring_damper.k=nope" in str(ei.value), str(ei.value)
    assert not (tmp_path / "o7" / "runs").exists() and not (tmp_path / "o7" / "settings").exists()
    # red team P: a seed next to the base seed re-ran the same records (record i is drawn with seed + i):
    # seed 6 against 5 with 2 records shares one; 7 shares none
    with pytest.raises(StudyError, match=r"--vary records.seed: .*seeds 5 and 6 draw 1 of their 2 records"):
        SE.run_sensitivity(s, ["records.seed=6"], tmp_path / "o9", workers=1)
    assert not (tmp_path / "o9").exists()
    # review R: one at a time a seed's setting runs at the base count (2): seed 8 against 5 is new records
    # even beside a records.count=10 setting; crossed with it in a design it is not
    base_seeds = lambda design: SE.run_sensitivity(s, ["records.count=10", "records.seed=8"], tmp_path / f"o_{design}",   # noqa: E731
                                                   design_kind=design, workers=1, quiet=True)
    assert base_seeds("oat")["n_settings"] == 3
    with pytest.raises(StudyError, match=r"seeds 5 and 8 draw 7 of their 10 records .* at 1 level give"):
        base_seeds("factorial")
    # red team P: --reading applied won2008's calibrated values to any study (calibrate refused it)
    with pytest.raises(StudyError, match=r"--reading: readings belong to the won2008 reproduction, not to study 'sdof_sens'"):
        SE.run_sensitivity(s, ["k=3000"], tmp_path / "o10", workers=1, reading="best")
    assert not (tmp_path / "o10").exists()
    with pytest.raises(TopologyError, match=r"--vary zeta=-0.5"):       # a parameter's value too (review)
        SE.run_sensitivity(s, ["k=3000,4000", "zeta=-0.5,0.05"], tmp_path / "o8", workers=1)
    assert not (tmp_path / "o8" / "runs").exists() and not (tmp_path / "o8" / "settings").exists()


def test_a_cell_without_a_positive_value_has_no_ratio_and_no_warning():
    """Issue 21: NumPy's empty-mean warning reached the terminal (and NaN the report) when a
    non-numeric factor's level had no positive value in a cell (a peak of 0 at every setting)."""
    import warnings
    f = SE.Factor("laws.a", "edit", ["@b", "@c"], baseline="@b")
    results = [{"setting": {}, "cells": {"x": 0.0, "y": 2.0}},
               {"setting": {"laws.a": "@c"}, "cells": {"x": 0.0, "y": 3.0}}]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = SE._regress(f, results, ["x", "y"])
    assert r["level_ratio"]["@c"] == {"x": None, "y": pytest.approx(1.5, rel=1e-12)}
    assert r["tornado"] == {"y": [1.0, pytest.approx(1.5, rel=1e-12)]}


def test_the_tornado_bar_spans_the_varied_values_not_the_baseline():
    """Red team: `--vary mu=0.03,0.07` (baseline 0.05) reported ratio_min 1.0000 and span 0.052,
    but the ratio at mu=0.03 is 1.0038: the baseline's 1 was always in the bar. The bar is
    now over the varied values (span ln(1.0534/1.0038) = 0.0482); a single value still runs
    from the baseline's 1; a level design's bar leaves out the baseline level too."""
    f = SE.Factor("mu", "param", [0.03, 0.07], baseline=0.05)
    f.numeric = True
    results = [{"setting": {}, "cells": {"c": 2.0}},
               {"setting": {"mu": 0.03}, "cells": {"c": 2.0 * 1.0038}},
               {"setting": {"mu": 0.07}, "cells": {"c": 2.0 * 1.0534}}]
    r = SE.analyse([f], results, "oat")["factors"]["mu"]
    assert r["tornado"]["c"] == [pytest.approx(1.0038, rel=1e-12), pytest.approx(1.0534, rel=1e-12)]
    assert r["span"] == pytest.approx(math.log(1.0534 / 1.0038), rel=1e-12)       # 0.0482, was 0.0520
    one = SE.analyse([SE.Factor("mu", "param", [0.07], baseline=0.05)], results[::2], "oat")["factors"]["mu"]
    assert one["tornado"]["c"] == [1.0, pytest.approx(1.0534, rel=1e-12)]
    g = SE.Factor("laws.a", "edit", ["@c", "@d"], baseline="@b")
    lv = [{"setting": {}, "cells": {"y": 2.0}}, {"setting": {"laws.a": "@c"}, "cells": {"y": 2.2}},
          {"setting": {"laws.a": "@d"}, "cells": {"y": 3.0}}]
    assert SE._regress(g, lv, ["y"])["tornado"]["y"] == [pytest.approx(1.1, rel=1e-12), pytest.approx(1.5, rel=1e-12)]


def test_a_setting_whose_analyses_all_fail_is_reported_and_exits_1(tmp_path):
    """Red team P: --vary mu=1e300 failed all 35 analyses and read 'mu: span 0.000', exit 0, with
    nothing in the report: a factor with no effect. Now the failed settings are listed in
    sensitivity.md and on stderr and the command exits 1, as a study with failed analyses does;
    a setting that runs keeps exit 0."""
    from conftest import cli
    s = _study(tmp_path)
    r = cli("sensitivity", str(s), "--vary", "k=1e300", "-o", str(tmp_path / "bad"), "-q")
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert "k=1e+300: 2 analyses failed (every one" in r.stderr, r.stderr
    md = (tmp_path / "bad" / "sensitivity.md").read_text()
    assert "## Failed analyses" in md and "* k=1e+300: 2 failed (every analysis)" in md, md
    rep = json.loads((tmp_path / "bad" / "sensitivity.json").read_text())
    assert rep["failed"] == [{"id": 1, "label": "k=1e+300", "n_failed": 2, "all": True}]
    r = cli("sensitivity", str(s), "--vary", "k=3000", "-o", str(tmp_path / "ok"), "-q")
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "ok" / "sensitivity.json").read_text())["failed"] == []


def test_a_second_run_into_the_same_folder_leaves_no_setting_of_the_first(tmp_path):
    """Red team P: a 6-setting run, then a 2-setting one into the same folder, left 002-005.json of
    the first beside the second's report (rescoring OUT/settings/*.json mixed the two runs)."""
    s = _study(tmp_path)
    out = tmp_path / "o"
    SE.run_sensitivity(s, ["k=3000,4000,5000"], out, workers=1, quiet=True)
    assert sorted(p.name for p in (out / "settings").iterdir()) == ["000.json", "001.json", "002.json", "003.json"]
    rep = SE.run_sensitivity(s, ["zeta=0.1"], out, workers=1, quiet=True)
    assert rep["n_settings"] == 2
    assert sorted(p.name for p in (out / "settings").iterdir()) == ["000.json", "001.json"]
    assert json.loads((out / "settings" / "001.json").read_text())["setting"] == {"zeta": 0.1}


def test_a_setting_past_the_rk4_stable_step_fails_alone(tmp_path):
    """Review R: the up-front RK4 step check of a study ended a whole sensitivity run at its first
    setting past the stable step (k = 1e8 kN/m on the sdof at dt = 5 ms: exit 2, no report). The
    setting's analyses fail, are listed, and the others are reported (exit 1), as before the
    check; a study of that setting alone is refused up front."""
    from conftest import cli
    s = _study(tmp_path)
    s.write_text(s.read_text().replace('method = "dopri5"', 'method = "rk4"\ndt = 0.005'))
    r = cli("sensitivity", str(s), "--vary", "k=3000,1e8", "-o", str(tmp_path / "o"), "-q")
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert "k=100000000.0: 2 analyses failed (every one" in r.stderr, r.stderr
    rep = json.loads((tmp_path / "o" / "sensitivity.json").read_text())
    assert rep["n_settings"] == 3 and [x["label"] for x in rep["failed"]] == ["k=100000000.0"]
