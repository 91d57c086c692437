"""Studies: statistics, resumable store, failures, process pool and Dask, the reproduction's conclusions."""
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import REPO, write
from generator.ensemble import stats, store, study
from generator.reproductions import won2008
from generator.common.errors import RecordError, StudyError, TopologyError

STUDY = """
[study]
name = "small"
topology = "{topo}"
variants = ["N-L", "L-C2"]
levels = [0.2, 0.5]
outputs = ["unit.A1", "unit.P1", "joint.A1-P1"]

[records]
source = "{source}"
{records}

[integrator]
method = "dopri5"
rtol = 1e-6

[[limits]]
name = "gap"
output = "joint.A1-P1"
value = 0.05

[[histories]]
variant = "N-L"
level = 0.5
record = 1
"""


def small_study(tmp_path, count=3, source="simqke", records=None):
    rec = records or f"count = {count}\nseed = 7\nduration = 10.0"
    return write(tmp_path, "s.toml", STUDY.format(topo=str(REPO / "examples/won2008/bridge.toml"), source=source,
                                                 records=rec))


def test_gumbel_statistics_against_hand_values_and_scipy():
    from scipy.stats import gumbel_r
    x = np.array([3.1, 4.7, 2.2, 5.9, 3.8, 4.1, 6.3, 2.9, 3.5, 4.4])
    m, s = x.mean(), x.std(ddof=1)
    assert stats.gumbel_fractile(x, 0.9, "moments") == pytest.approx(m + 1.3046 * s, rel=1e-4)
    assert stats.gumbel_fractile(x, 0.9, "gumbel1958") == pytest.approx(m + 1.8483 * s, rel=2e-4)
    y = -np.log(-np.log(np.arange(1, 11) / 11))
    assert y.mean() == pytest.approx(0.4952, abs=1e-4) and y.std() == pytest.approx(0.9496, abs=1e-4)
    u, a = stats.gumbel_mle(x)
    loc, scale = gumbel_r.fit(x)
    assert u == pytest.approx(loc, rel=1e-6) and a == pytest.approx(scale, rel=1e-6)
    big = x * 1e4 + 1e6       # shifted data: no overflow in the exponentials
    u2, a2 = stats.gumbel_mle(big)
    assert u2 == pytest.approx(loc * 1e4 + 1e6, rel=1e-9) and a2 == pytest.approx(scale * 1e4, rel=1e-6)
    s_ = stats.summarize(x)
    assert s_["gumbel_moments"] < s_["gumbel_gumbel1958"]


def test_lognormal_fragility_recovers_known_curve():
    levels = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    theta, beta, n = 0.35, 0.45, 100000
    p = 0.5 * (1 + np.vectorize(math.erf)(np.log(levels / theta) / beta / math.sqrt(2)))
    f = stats.lognormal_fragility(levels, np.round(p * n), [n] * len(levels))
    assert f["theta"] == pytest.approx(theta, rel=1e-3) and f["beta"] == pytest.approx(beta, rel=1e-2)


def _run_cli(args, **kw):
    return subprocess.run([sys.executable, "-m", "generator", *args], capture_output=True, text=True, cwd=REPO, **kw)


def test_study_killed_and_resumed_equals_an_uninterrupted_run(tmp_path):
    s = small_study(tmp_path)
    full = tmp_path / "full"
    r = _run_cli(["study", str(s), "-o", str(full), "--workers", "1"])
    assert r.returncode == 0, r.stderr
    part = tmp_path / "part"
    # a commit per result (BRIDGEGEN_STORE_BATCH=1): these analyses are faster than the default batch's 0.25 s
    p = subprocess.Popen([sys.executable, "-m", "generator", "study", str(s), "-o", str(part), "--workers", "1"],
                         cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         env={**os.environ, "BRIDGEGEN_STORE_BATCH": "1"})
    deadline = time.time() + 120
    while time.time() < deadline:      # 4 results committed to the store (its rows, read while it writes)
        if (part / "store" / "store.sqlite").exists() and len(store.stored(part)) >= 4:
            break
        time.sleep(0.02)
    p.send_signal(signal.SIGKILL)
    p.wait()
    n_before = len(store.stored(part))
    assert 4 <= n_before < 12
    received = len([ln for ln in (part / "store" / "computed.log").read_text().splitlines()
                    if not ln.startswith("record ")])
    r = _run_cli(["study", str(s), "-o", str(part), "--workers", "1", "--resume"])
    assert r.returncode == 0, r.stderr
    def strict(text):          # strict JSON: no Infinity/NaN tokens (a lognormal fit without exceedances wrote them)
        def refuse(tok):
            raise ValueError(f"non-standard JSON token {tok}")
        return json.loads(text, parse_constant=refuse)
    a = strict((full / "summary.json").read_text())["statistics"]
    b = strict((part / "summary.json").read_text())["statistics"]
    assert a == b
    def computed():      # fingerprints of the analyses run, one line each ("record ..." lines: records made)
        return [ln.split()[0] for ln in (part / "store" / "computed.log").read_text().splitlines()
                if not ln.startswith("record ")]
    ids = computed()
    stored = set(store.stored(part))
    assert len(stored) == 12 and set(ids) == stored
    # every stored task was computed once; redone: exactly those received but not committed at the kill,
    # with a commit per result at most the one in hand
    assert len(ids) == received + 12 - n_before and len(ids) - len(set(ids)) <= 1
    assert f"store: {n_before} kept, {12 - n_before} recomputed" in r.stdout
    assert (part / "tables" / "units.md").read_bytes() == (full / "tables" / "units.md").read_bytes()
    # a second resume computes nothing
    r = _run_cli(["study", str(s), "-o", str(part), "--workers", "1", "--resume"])
    assert r.returncode == 0, r.stderr
    assert "store: 12 kept, 0 recomputed" in r.stdout
    assert computed() == ids


def _folder_of_records(tmp_path, n=2, duration=8.0):
    recs = tmp_path / "recs"
    recs.mkdir()
    from generator.motions import simqke, spectra
    from generator.motions.records import write_text
    for i in range(n):
        rec, _ = simqke.generate(spectra.moct2005(0.3), 50 + i, simqke.SimqkeOptions(duration=duration))
        write_text(recs / f"r{i}.txt", rec)
    return recs


def test_a_bad_record_in_the_folder_stops_the_study_before_any_analysis(tmp_path):
    recs = _folder_of_records(tmp_path)
    (recs / "r9.txt").write_text("0 0.0\n0.01 0.1\n0.02 oops\n")
    s = small_study(tmp_path, source="folder", records='path = "recs"\npattern = "*.txt"')
    out = tmp_path / "out"
    r = _run_cli(["study", str(s), "-o", str(out), "--workers", "2"])
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{recs / 'r9.txt'}: line 3: expected numbers" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (out / "store").exists() and not (out / "summary.json").exists()    # nothing run, nothing written


def test_an_empty_record_folder_is_refused_before_any_model_is_built_or_store_cleared(tmp_path, monkeypatch):
    (tmp_path / "recs").mkdir()
    (tmp_path / "recs" / "notes.md").write_text("# to be filled\n")
    s = small_study(tmp_path, source="folder", records='path = "recs"')
    out = tmp_path / "out"
    (out / "store").mkdir(parents=True)
    (out / "store" / "kept.txt").write_text("an earlier study's store\n")
    monkeypatch.setattr(study, "_build_models", lambda *a, **k: pytest.fail("a model was built"))
    with pytest.raises(StudyError) as e:
        study.run_study(study.load_study(s), out, workers=1, quiet=True, force=True)
    assert str(e.value) == f"{s}: records.path = '{tmp_path / 'recs'}': no record files (pattern '*.txt, *.AT2, *.at2')"
    assert (out / "store" / "kept.txt").exists()          # --force clears nothing for bad input


def test_records_inside_the_folder_force_clears_are_refused_and_kept(tmp_path, monkeypatch):
    out = tmp_path / "run1"
    recs = _folder_of_records(tmp_path, n=1, duration=4.0)
    (out / "records").mkdir(parents=True)
    shutil.move(str(recs / "r0.txt"), out / "records" / "r0.txt")     # a SIMQKE study's records, reused
    s = small_study(out, source="folder", records='path = "records"')
    monkeypatch.setattr(study, "_build_models", lambda *a, **k: pytest.fail("a model was built"))
    with pytest.raises(StudyError) as e:
        study.run_study(study.load_study(s), out, workers=1, quiet=True, force=True)
    assert f"is inside {out / 'records'}, which --force clears" in str(e.value) and "\n" not in str(e.value)
    assert (out / "records" / "r0.txt").is_file()


@pytest.mark.parametrize("how", ["pattern into records", "pattern into store", "link into store", "link chain",
                                 "store linked to the records"])
def test_force_never_clears_a_record_the_study_reads(tmp_path, monkeypatch, how):
    """Red team: path = ".", pattern = "records/*.txt", -o . --force deleted the user's records/
    (and "**/*.txt" files under store/): the check looked at records.path only. Every matched
    file, each link on its way to the file and the file are now checked against what --force
    clears, and against OUT's folders that are links (--force leaves those, but the study writes
    there: OUT/store linked to the records folder filled it with the store, red team 2)."""
    recs = _folder_of_records(tmp_path, n=1, duration=4.0)
    out = tmp_path
    if how == "pattern into records":
        (out / "records").mkdir()
        shutil.move(str(recs / "r0.txt"), out / "records" / "r0.txt")
        line, kept = 'path = "."\npattern = "records/*.txt"', out / "records" / "r0.txt"
    elif how == "pattern into store":
        (out / "store" / "old").mkdir(parents=True)
        shutil.move(str(recs / "r0.txt"), out / "store" / "old" / "r0.txt")
        line, kept = 'path = "."\npattern = "**/r0.txt"', out / "store" / "old" / "r0.txt"
    elif how == "link into store":
        (out / "store").mkdir()
        shutil.move(str(recs / "r0.txt"), out / "store" / "r0.txt")
        (recs / "r0.txt").symlink_to(out / "store" / "r0.txt")
        line, kept = 'path = "recs"', out / "store" / "r0.txt"
    elif how == "link chain":            # recs/r0.txt -> OUT/store/hop.txt -> keep/r0.txt
        (out / "store").mkdir()
        (tmp_path / "keep").mkdir()
        shutil.move(str(recs / "r0.txt"), tmp_path / "keep" / "r0.txt")
        (out / "store" / "hop.txt").symlink_to(tmp_path / "keep" / "r0.txt")
        (recs / "r0.txt").symlink_to(out / "store" / "hop.txt")
        line, kept = 'path = "recs"', out / "store" / "hop.txt"
    else:
        (out / "store").symlink_to(recs, target_is_directory=True)
        line, kept = 'path = "recs"', recs / "r0.txt"
    s = small_study(out, source="folder", records=line)
    monkeypatch.setattr(study, "_build_models", lambda *a, **k: pytest.fail("a model was built"))
    with pytest.raises(StudyError) as e:
        study.run_study(study.load_study(s), out, workers=1, quiet=True, force=True)
    assert "which --force clears or the study writes into" in str(e.value) and "\n" not in str(e.value), str(e.value)
    assert kept.exists() and (how.startswith("pattern") or (recs / "r0.txt").exists())


@pytest.mark.parametrize("line,key", [("path = 5", "records.path"), ("path = \"\"", "records.path"),
                                      ('path = "recs"\npattern = 7', "records.pattern"),
                                      ('path = "recs"\npattern = ""', "records.pattern"),
                                      ('path = "recs"\npattern = "a\\nb"', "records.pattern")])
def test_a_record_path_or_pattern_that_is_not_one_line_of_text_is_refused(tmp_path, line, key):
    (tmp_path / "recs").mkdir()
    with pytest.raises(TopologyError) as e:
        study.load_study(small_study(tmp_path, source="folder", records=line))
    assert key in str(e.value) and "expected a non-empty name on one line" in str(e.value)
    assert "\n" not in str(e.value)


def test_without_a_pattern_only_record_files_are_taken(tmp_path):
    recs = _folder_of_records(tmp_path, duration=4.0)
    (recs / "r0.txt.sha256").write_text("0" * 64 + "\n")
    (recs / "README.md").write_text("# records of the study\n")
    (recs / "r2.AT2").write_text("PEER\nev\nACCELERATION TIME SERIES IN UNITS OF G\nNPTS= 3, DT= 0.01 SEC\n"
                                 "0.0 0.1 -0.05\n")
    spec = study.load_study(small_study(tmp_path, source="folder", records='path = "recs"'))
    assert [os.path.basename(f) for f in study.folder_records(spec)] == ["r0.txt", "r1.txt", "r2.AT2"]
    spec.records["pattern"] = "*"        # a pattern taking the other files: refused before any analysis
    with pytest.raises(RecordError) as e:
        study.run_study(spec, tmp_path / "out", workers=1, quiet=True)
    assert "README.md" in str(e.value) and not (tmp_path / "out" / "store").exists()


def test_failed_task_is_reported_and_the_rest_finishes(tmp_path, monkeypatch):
    recs = _folder_of_records(tmp_path)
    from generator.motions import simqke, spectra
    from generator.motions.records import write_text
    rec, _ = simqke.generate(spectra.moct2005(0.3), 59, simqke.SimqkeOptions(duration=5.0))
    write_text(recs / "r9.txt", rec)          # a good record whose analyses fail (below)
    from generator.common.errors import IntegrationError
    real = study._model

    class Failing:
        def __init__(self, cm):
            self.cm = cm

        def simulate(self, acc, *a, **kw):
            if len(acc) == rec.n:
                raise IntegrationError("step size collapsed at t = 1.25 s (test)")
            return self.cm.simulate(acc, *a, **kw)
    monkeypatch.setattr(study, "_model", lambda minfo: Failing(real(minfo)))
    s = small_study(tmp_path, source="folder", records='path = "recs"\npattern = "*.txt"')
    out = tmp_path / "out"
    summ = study.run_study(study.load_study(s), out, workers=1, quiet=True)
    assert summ["n_results"] == 2 * 2 * 2 and summ["n_failed"] == 2 * 2
    assert all("r9.txt" in f["record_file"] and "IntegrationError: step size collapsed" in f["error"]
               for f in summ["failed"])
    assert len(store.stored(out, "failed")) == 4
    # issue 21: the paper-layout tables averaged over 2 of the 3 planned records without a mark
    res = study.load_results(out)
    want = np.mean([r["peaks"]["unit.A1"]["absmax"] for r in res if r["variant"] == "N-L" and r["level"] == 0.2])
    md = (out / "tables" / "units.md").read_text()
    assert f"| 0.2 g | mean | " in md and f"{want * 100:.2f} (n=2)" in md, md
    assert "| 0.2 g | gumbel90 (moments) | n/a (n=2 < 5) |" in md and md.count(" | n/a (n=2 < 5) | 2 |\n") == 2
    st = (out / "tables" / "statistics.csv").read_text().splitlines()
    assert st[0].startswith("variant,level_g,output,unit,n,planned,mean_m,") and ",m,2,3," in st[1]


MULTI = """
[model]
name = "multi2"
title = "two sdofs on two supports"
level = "network"
excitation = "multi"

[parameters]
m = {{ value = 100.0, unit = "t" }}
k1 = {{ value = {k1}, unit = "kN/m" }}
k2 = {{ value = 3947.8417604357433, unit = "kN/m" }}
zeta = {{ value = 0.05, unit = "-" }}

[laws.s1]
type = "kelvin"
k = "k1"
zeta = "zeta"

[laws.s2]
type = "kelvin"
k = "k2"
zeta = "zeta"

[[masses]]
name = "uB"
mass = "m"
support = "B"

[[masses]]
name = "uA"
mass = "m"
support = "A"

[[elements]]
name = "eB"
law = "s1"
deformation = "uB"

[[elements]]
name = "eA"
law = "s2"
deformation = "uA"
"""

MULTI_STUDY = """
[study]
name = "multi"
topology = "multi.toml"
levels = [{level}]
scaling = "{scaling}"
outputs = ["uA", "uB"]

[records]
source = "folder"
path = "recs"

[integrator]
method = "dopri5"
rtol = 1e-8
"""


def _multi_study(tmp_path, headers, k1="3947.8417604357433", scaling="none", level="1.0"):
    """Two equal 1 Hz oscillators, uA on support A and uB on support B; each record's B column
    is 10 x its A column (a 1 Hz sine burst), its columns in the order of its header."""
    write(tmp_path, "multi.toml", MULTI.format(k1=k1))
    recs = tmp_path / "recs"
    recs.mkdir(exist_ok=True)
    t = 0.01 * np.arange(501)
    a = {"A": 0.1 * np.sin(2 * np.pi * t) * (t < 3), "B": 1.0 * np.sin(2 * np.pi * t) * (t < 3), "C": 0 * t}
    for i, h in enumerate(headers):
        names = h.split()
        rows = [" ".join([repr(float(ti))] + [repr(float(a[n][j])) for n in names]) for j, ti in enumerate(t)]
        (recs / f"r{i}.txt").write_text(f"# t {h}\n" + "\n".join(rows) + "\n")
    return write(tmp_path, "study.toml", MULTI_STUDY.format(level=level, scaling=scaling))


def test_multi_support_records_meet_the_model_by_support_name(tmp_path):
    s = _multi_study(tmp_path, ["A B", "B A"])
    summ = study.run_study(study.load_study(s), tmp_path / "out", workers=1, quiet=True)
    res = {r["record"]: r["peaks"] for r in study.load_results(tmp_path / "out")}
    assert summ["n_failed"] == 0 and len(res) == 2
    # the same motions, columns in the other order: the same peaks (by position, "B A" swapped them)
    assert res[1] == res[2]
    # uB's support moves 10 x uA's, the oscillators are equal and linear: peak uB = 10 x peak uA
    # (the same steps for both: measured ratio 10 within 2.2e-16 relative; by position it was 0.1)
    assert res[1]["uB"]["absmax"] == pytest.approx(10 * res[1]["uA"]["absmax"], rel=2e-15)
    assert summ["scaling"] == "none" and "each at its own PGA" in summ["level_note"]


def test_unscaled_tables_say_the_level_is_a_label(tmp_path):
    spec = study.load_study(small_study(tmp_path, count=2))
    spec.scaling, spec.levels, spec.variants, spec.outputs = "none", [1.0], [None], ["unit.A1"]
    cell = {c: 0.0 for c in ("std", "min", "max", "gumbel_moments", "gumbel_gumbel1958", "gumbel_mle")}
    summary = {"statistics": [{**cell, "n": 10, "variant": None, "level": 1.0, "output": "unit.A1", "mean": 0.0123,
                               "fit": "moments", "gumbel90": 0.02}]}
    study.write_tables(spec, summary, tmp_path / "o")
    md = (tmp_path / "o" / "tables" / "units.md").read_text()
    assert study.UNSCALED_NOTE in md and "| 1 (unscaled) | mean | 1.23 | 10 |" in md


def test_multi_support_record_naming_a_support_the_model_lacks_is_refused(tmp_path):
    s = _multi_study(tmp_path, ["A B", "A C"])
    r = _run_cli(["study", str(s), "-o", str(tmp_path / "out")])
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{tmp_path / 'recs' / 'r1.txt'}: the header '# t A C' names 'C', not a support of the model and lacks " \
           f"'B'" in r.stderr
    assert not (tmp_path / "out" / "store").exists()


def test_generated_one_support_records_for_a_multi_support_model_are_refused(tmp_path):
    s = _multi_study(tmp_path, [])
    s.write_text(s.read_text().replace('source = "folder"\npath = "recs"', 'source = "simqke"\ncount = 2'))
    with pytest.raises(StudyError) as e:
        study.run_study(study.load_study(s), tmp_path / "out", workers=1, quiet=True)
    assert str(e.value).startswith(f"{s}: records.source: SIMQKE generates one ground acceleration per record "
                                   f"but multi2 has 2 supports (A, B)")
    assert not (tmp_path / "out" / "store").exists()


def test_resume_names_the_default_variant(tmp_path):
    s = _multi_study(tmp_path, ["A B"])
    study.run_study(study.load_study(s), tmp_path / "out", workers=1, quiet=True)
    _multi_study(tmp_path, ["A B"], k1="4000.0")
    summ = study.run_study(study.load_study(s), tmp_path / "out", workers=1, resume=True, quiet=True)
    assert summ["store"]["message"] == "0 kept, 1 recomputed (model (default variant) parameters changed)"


def test_pool_and_dask_runs_equal_the_serial_run(tmp_path):
    s = study.load_study(small_study(tmp_path, count=2))
    a = study.run_study(s, tmp_path / "serial", workers=1, quiet=True)
    shutil.copytree(tmp_path / "serial" / "records", tmp_path / "pool" / "records")
    b = study.run_study(s, tmp_path / "pool", workers=2, quiet=True)
    assert a["statistics"] == b["statistics"] and b["executor"] == "pool"
    pytest.importorskip("distributed")
    shutil.copytree(tmp_path / "serial" / "records", tmp_path / "dask" / "records")
    c = study.run_study(s, tmp_path / "dask", workers=2, dask="local", quiet=True)
    assert a["statistics"] == c["statistics"] and c["executor"] == "dask"
    lim = a["limits"][0]
    assert lim["limit"] == "gap" and len(lim["probability"]) == 2


def test_study_validation_names_the_key(tmp_path):
    s = write(tmp_path, "bad.toml", STUDY.format(topo=str(REPO / "examples/won2008/bridge.toml"), source="simqke",
                                                 records="count = 2").replace('levels = [0.2, 0.5]', 'levels = [0.2, -1]'))
    r = _run_cli(["study", str(s), "-o", str(tmp_path / "o")])
    assert r.returncode == 2 and "study.levels" in r.stderr and "Traceback" not in r.stderr
    s2 = write(tmp_path, "bad2.toml", STUDY.format(topo=str(REPO / "examples/won2008/bridge.toml"), source="simqke",
                                                   records="count = 2").replace('"L-C2"]', '"L-C9"]'))
    r = _run_cli(["study", str(s2), "-o", str(tmp_path / "o2")])
    assert r.returncode == 2 and "study.variants" in r.stderr and "L-C9" in r.stderr


def test_reduced_reproduction_conclusions(tmp_path):
    """A reduced reference study (3 records, 0.1 and 0.5 g): the nonlinear abutment gives the
    larger responses at 0.5 g (every unit, joint A1-P1); the comparison table is written.
    The paper's 'most between the piers' does not hold in our model: it is reported in
    comparison.md, not asserted here."""
    spec = study.load_study(REPO / "examples/won2008/study.toml", {"count": 3})
    spec.levels = [0.1, 0.5]
    spec.histories = []
    out = tmp_path / "rep"
    summ = study.run_study(spec, out, workers=2, quiet=True)
    cmp = won2008.compare_with_paper(summ, REPO / "examples/won2008/paper_tables.json")
    won2008.write_comparison(cmp, out)
    c = {s["id"]: s for s in cmp["conclusions"]["statements"]}
    larger = {x["cell"]: x["holds"] for x in c["N-L larger above 0.3 g"]["cells"]}
    assert all(larger[f"{u} 0.5 g"] for u in ("A1", "P1", "P2", "A2", "A1-P1"))
    ratio = {o: won2008.mean_table(summ)[("N-L", 0.5, o)] / max(won2008.mean_table(summ)[(v, 0.5, o)]
                                                                for v in ("L-C1", "L-C2"))
             for o in ("unit.A1", "unit.A2", "unit.P1")}
    assert ratio["unit.A1"] > 1.5 and ratio["unit.A2"] > 1.5 and ratio["unit.P1"] > 1.1
    rows = [r for r in cmp["rows"] if r["pga_g"] == 0.5 and r["ours_cm"] is not None]
    assert len(rows) == 21 and all(r["statistic"] == "mean" for r in rows)   # Gumbel of 3 records: none (issue 21)
    assert sum(1 for r in cmp["rows"] if r["pga_g"] == 0.5 and r["statistic"] == "gumbel90") == 21
    assert (out / "comparison.md").read_text().count("|") > 100


def test_derived_topology_round_trip_and_edits(tmp_path):
    """A topology written back from its data reads back identical; a law option edit reaches
    [laws] and every variant law that has the option with that value (abutment_linear has no
    'elastic' reading, so L-C1/L-C2 keep theirs); an edit no law accepts is one line."""
    import tomllib
    from generator.describe import topology
    data, _ = topology.read_toml(REPO / "examples/won2008/bridge.toml")
    assert tomllib.loads(study.toml_dumps(data)) == data
    d = study.edit_topology_data(data, {"laws.backfill.active": "elastic"})
    assert d["laws"]["backfill"]["active"] == "elastic"
    assert "active" not in d["variants"]["L-C1"]["laws"]["backfill"]
    d = study.edit_topology_data(data, {"laws.backfill.active": "scaled"})
    assert d["variants"]["L-C2"]["laws"]["backfill"]["active"] == "scaled"
    assert "active" not in data["laws"]["backfill"]          # the original is not touched
    with pytest.raises(StudyError, match="no law 'backfill' .* has a key 'active' accepting 'nope'"):
        study.edit_topology_data(data, {"laws.backfill.active": "nope"})
    with pytest.raises(StudyError, match="no unit 'A9'"):
        study.edit_topology_data(data, {"units.A9.foundation": "x"})
    p1 = study.derived_topology(REPO / "examples/won2008/bridge.toml", {"laws.backfill.history": "separate"}, tmp_path)
    p2 = study.derived_topology(REPO / "examples/won2008/bridge.toml", {"laws.backfill.history": "separate"}, tmp_path)
    assert p1 == p2 and len(list(tmp_path.glob("*.toml"))) == 1      # named by content


def test_readings_and_scores(tmp_path):
    """The readings file: 'literal' changes nothing, exactly one default; the +-30 % score
    counts a cell at ratio 0.7 or 1.3 as within and 0.69 as not."""
    rs = won2008.readings()
    assert rs["literal"]["params"] == {} and rs["literal"]["edits"] == {}
    assert sum(r["default"] for r in rs.values()) == 1
    rows = [{"table": 2, "statistic": "mean", "output": "unit.A1", "ratio": x} for x in (0.7, 1.3, 0.69, 1.0)]
    s = won2008.scores(rows)
    assert s["table 2 mean"] == {"within": 3, "cells": 4, "fraction": 0.75}
    assert s["abutment units (mean)"]["within"] == 3
    # issue 21: a statistic with no cell (every Gumbel fit refused, 2 records) printed 'nan%'
    s0 = won2008.scores([{"table": 2, "statistic": "gumbel90", "output": "unit.A1", "ratio": None}])
    assert s0["table 2 gumbel90"]["cells"] == 0
    cells = won2008.compare_rows({"statistics": [{"variant": "N-L", "level": 0.1, "output": "unit.A1", "mean": 0.01,
                                                  "gumbel90": math.nan}]})
    assert all(r["ours_cm"] is None for r in cells if r["statistic"] == "gumbel90")
    assert any(r["ours_cm"] == pytest.approx(1.0) for r in cells if r["statistic"] == "mean")
    won2008.write_comparison({"rows": [], "scores": {"table 3 gumbel90": s0["table 2 gumbel90"]}, "conclusions": {}},
                             tmp_path)
    md = (tmp_path / "comparison.md").read_text()
    assert "| table 3 gumbel90 | - | 0 | 0 | n/a |" in md and "nan" not in md     # role "-": nothing fitted


def _abut(opts, **over):
    """The abutment_siddharthan law of the reference bridge with options: (forces per mode,
    states) as numeric functions of (x, x', x_m, x_ma) with the derived constants substituted."""
    import sympy as sp
    from generator.describe.elements import DELTA, DELTA_DOT, LAWS, derived, state
    vals = dict(DL=7000.0, gamma=20.0, B=3.0, H=6.5, w=17.0, x_min=0.001, x_cr=1e3, exponent=0.96, zeta=0.05,
                m=1500.0, ratio_active=0.1, **over)
    lm = LAWS["abutment_siddharthan"].build({k: sp.Float(v) for k, v in vals.items()}, opts)
    sub = {derived(k): v for k, v in lm.derived.items()}
    args = (DELTA, DELTA_DOT, state("xm"), state("xma"))
    return [sp.lambdify(args, f.xreplace(sub)) for f in lm.force], {n: float(v) for n, _, v in lm.states}


def test_active_side_readings_of_the_abutment_law():
    """The readings of the active side, against hand values of the Siddharthan law
    K(x) = 9.173e6 (x / 1 mm)^-0.96 kN/m (physics.md 2.1): literal K_a = K(x_m)/10 on the one
    history; 'scaled' K_a = K(x_ma / 0.1) on its own history starting at 0.1 mm (same initial
    stiffness both ways); 'elastic' K_a = K(1 mm)/10 whatever the history; damping 'initial'
    c = 2 zeta sqrt(K(1 mm) m) after degradation. Defaults give the literal law."""
    def K(x):      # Eqs. 4-5 of the paper, x in m (x_L in mm, H in m inside the ratio), kN/m
        return 17.0 * 7000.0 * 20.0 * 3.0**3 / 6.5**2 * (x * 1000.0 / 6.5) ** -0.96
    REL = 4e-14          # measured at most 3.6e-15 (rounding of the powers)
    lit, st = _abut({})
    assert set(st) == {"xm"}
    assert lit[1](-0.004, 0.0, 0.02, 0.0) == pytest.approx(-0.004 * K(0.02) / 10, rel=REL)
    sc, st = _abut({"active": "scaled"})
    assert st == {"xm": 0.001, "xma": pytest.approx(1e-4, rel=1e-12)}
    assert sc[1](-1e-4, 0.0, 0.001, 1e-4) == pytest.approx(-1e-4 * K(0.001), rel=REL)
    assert sc[1](-0.002, 0.0, 0.001, 0.002) == pytest.approx(-0.002 * K(0.02), rel=REL)
    assert sc[0](0.002, 0.0, 0.03, 0.002) == pytest.approx(0.002 * K(0.03), rel=REL)     # passive: own history
    el, st = _abut({"active": "elastic"})
    assert set(st) == {"xm", "xma"}
    assert el[3](-0.05, 0.0, 0.05, 0.05) == pytest.approx(-0.05 * K(0.001) / 10, rel=REL)
    dmp, _ = _abut({"damping": "initial"})
    c0 = 2 * 0.05 * math.sqrt(K(0.001) * 1500.0)
    assert dmp[0](0.0, 1.0, 0.05, 0.0) == pytest.approx(c0, rel=REL)
    assert lit[0](0.0, 1.0, 0.05, 0.0) == pytest.approx(2 * 0.05 * math.sqrt(K(0.05) * 1500.0), rel=REL)


@pytest.mark.parametrize("records,words", [
    ('count = 2\nspectrum = "ec8-1"\nsoil = "Z"', "ground type 'Z' is not one of A, B, C, D, E"),
    ('count = 2\nsoil = "V"', "soil type 'V' is not one of I, II, III, IV"),
    ('count = 2\nenvelope = "bogus"', "envelope 'bogus' is not one of compound"),
    ('count = 2\nspectrum = "nz"', "unknown spectrum 'nz'")])
def test_simqke_names_are_checked_when_the_study_is_loaded(tmp_path, records, words):
    """Review: a bad spectrum, soil or envelope name loaded and then raised in a worker (a
    traceback), and with ec8 an unknown ground silently became A."""
    from generator.common.errors import TopologyError
    with pytest.raises(TopologyError, match=re.escape(words)):
        study.load_study(small_study(tmp_path, records=records))


def test_a_misspelt_key_of_a_reading_is_refused(tmp_path):
    """Review: 'parms' in a reading was ignored, so that reading ran as the literal one."""
    from generator.common.errors import TopologyError
    p = write(tmp_path, "readings.toml", '[readings.mine]\ndoc = "x"\nparms = { K_pier = 1.0 }\n')
    with pytest.raises(TopologyError, match=r"readings.mine.*unknown key"):
        won2008.readings(p)
    p2 = write(tmp_path, "r2.toml", '[readings.mine]\nparams = { K_pier = "stiff" }\n')
    with pytest.raises(TopologyError, match=r"readings.mine.params.K_pier.*expected a finite number"):
        won2008.readings(p2)


# --------------------------------------------------------------------------- issue 21: figures

def test_a_kill_while_drawing_leaves_only_a_temporary_the_next_run_removes(tmp_path):
    """A figure was saved through mkstemp's ``tmpXXXX.png`` in figures/: killed between savefig
    and the rename, that file stayed for good (clean_temp looks for ``.*.tmp``). Now every figure
    goes through io.write_atomic: the kill leaves ``.<name>.*.tmp``, removed by clean_temp."""
    pytest.importorskip("matplotlib")
    figs = tmp_path / "figures"
    code = ("import os, signal, numpy as np\n"
            "import generator.common.io as gio\n"
            "gio.os.replace = lambda a, b: os.kill(os.getpid(), signal.SIGKILL)\n"
            "from generator.ensemble import report\n"
            f"report.plot_spectrum(np.array([0.1, 1.0]), np.array([1.0, 2.0]), {str(figs / 'sp.png')!r}, 't')\n")
    p = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert p.returncode == -signal.SIGKILL, p.stderr
    left = sorted(x.name for x in figs.iterdir())
    assert len(left) == 1 and not (figs / "sp.png").exists(), left
    from generator.common.io import clean_temp
    assert [x.name for x in clean_temp(figs)] == left and not any(figs.iterdir())


def test_a_dollar_in_a_record_or_output_name_is_literal_figure_text(tmp_path):
    """matplotlib parsed '$...$' in a title or label as mathtext: a record named 'a$\\b$' made
    savefig raise; now user strings are escaped and drawn as written."""
    pytest.importorskip("matplotlib")
    from generator.ensemble import report
    assert report.text("rec$1$x") == r"rec\$1\$x"
    t = np.linspace(0.0, 1.0, 11)
    report.plot_histories({"n$\\q$": (t, t)}, tmp_path / "h.png", title="unit.A1, record a$\\b$", ylabel="cm")
    report.plot_peaks_vs_pga({("v$\\x$", 0.2, "o"): {"gumbel90": 0.1}}, ["o"], tmp_path / "p.png")
    assert (tmp_path / "h.png").stat().st_size > 1000 and (tmp_path / "p.png").stat().st_size > 1000


# --------------------------------------------------------------------------- issue 21: counts and units

def test_tables_state_the_record_count_and_refuse_fits_of_too_few(tmp_path):
    """A study of 2 records printed a 'Gumbel 90 %' and the note 'With 10 records'; units.csv
    was in cm and statistics.csv in m, neither saying so. Now every table names its count and
    its unit, and no Gumbel fit is made below stats.MIN_FIT_RECORDS = 5."""
    out = tmp_path / "out"
    summ = study.run_study(study.load_study(small_study(tmp_path, count=2)), out, workers=1, quiet=True)
    assert "With 2 records per cell" in summ["fit_note"] and "10 records" not in summ["fit_note"]
    assert all(c["n"] == 2 and math.isnan(c["gumbel90"]) for c in summ["statistics"])
    saved = json.loads((out / "summary.json").read_text())
    assert all(c["gumbel90"] is None and c["unit"] == "m" for c in saved["statistics"])
    res = study.load_results(out)
    x = [r["peaks"]["joint.A1-P1"]["absmax"] for r in res if r["variant"] == "L-C2" and r["level"] == 0.5]
    head, *rows = (out / "tables" / "joints.csv").read_text().splitlines()
    assert head == "pga_g,statistic,joint.A1-P1 N-L (cm),joint.A1-P1 L-C2 (cm),n"
    nl = next(c for c in summ["statistics"] if c["variant"] == "N-L" and c["level"] == 0.5 and c["output"] == "joint.A1-P1")
    assert rows[2] == f"0.5,mean,{nl['mean'] * 100:.4f},{np.mean(x) * 100:.4f},2"
    assert rows[3] == "0.5,gumbel90,n/a (n=2 < 5),n/a (n=2 < 5),2"
    head = (out / "tables" / "statistics.csv").read_text().splitlines()[0]
    assert head == ("variant,level_g,output,unit,n,planned,mean_m,std_m,min_m,max_m,fit,gumbel90_m,gumbel_moments_m,"
                    "gumbel_gumbel1958_m,gumbel_mle_m")
    md = (out / "tables" / "units.md").read_text()
    assert "| PGA | statistic | unit.A1 N-L |" in md and md.splitlines()[4].endswith(" | n |")
    assert "at least 5 records" in md and "nan" not in md
    # the fits themselves: none below 5 values, the usual numbers from 5 on
    assert math.isnan(stats.summarize([1.0, 2.0])["gumbel_moments"]) and stats.too_few(4) == "n/a (n=4 < 5)"
    x5 = np.array([3.1, 4.7, 2.2, 5.9, 3.8])
    assert stats.summarize(x5)["gumbel_moments"] == pytest.approx(x5.mean() + 1.3046 * x5.std(ddof=1), rel=1e-4)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # no NumPy empty-slice warning reaches the terminal
        e = stats.summarize([])
    assert e["n"] == 0 and math.isnan(e["mean"]) and stats.pct(math.nan) == "n/a" and stats.pct(0.76) == "76%"


@pytest.mark.parametrize("duration, dt, key", [(1e6, 0.01, "duration"), (20.0, 0.5, "dt"), (0.5, 0.01, "duration")])
def test_one_set_of_simqke_length_rules_for_motions_studies_and_classes(tmp_path, capsys, duration, dt, key):
    """Issue 21 item 14: `motions` refused duration = 1e6 and dt = 0.5 while a study grew until
    the kernel killed it and raised an IndexError; a class file took both. All three now say
    the same sentence of simqke.check_options, naming their own argument or key, exit 2."""
    from generator.cli import main
    from generator.motions.simqke import check_options
    why = check_options(duration, dt)
    assert why and "\n" not in why
    rc = main(["motions", "--pga", "0.3", "--duration", str(duration), "--dt", str(dt), "-o", str(tmp_path / "m")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and why in err and ("--dt" if key == "dt" else "--duration") in err, err
    text = (REPO / "examples/two_span/study.toml").read_text().replace(
        'topology = "bridge.toml"', f'topology = "{(REPO / "examples/two_span/bridge.toml").as_posix()}"')
    text = re.sub(r"(?m)^duration = .*$", f"duration = {duration!r}", re.sub(r"(?m)^dt = .*$", f"dt = {dt!r}", text))
    f = write(tmp_path, "s.toml", text)
    rc = main(["study", str(f), "-o", str(tmp_path / "o"), "-q"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and why in err and f"records.{key}" in err and str(f) in err and "\n" not in err, err
    from generator.ensemble import fragility as F
    import tomllib
    d = tomllib.loads((REPO / "examples/class_msss/class.toml").read_text())
    d["records"].update(duration=duration, dt=dt)
    with pytest.raises(Exception) as ei:
        F.load_class(REPO / "examples/class_msss/class.toml", d)
    assert why in str(ei.value) and f"records.{key}" in str(ei.value)
    assert not (tmp_path / "m").exists() and not (tmp_path / "o").exists()
    from generator.motions import simqke, spectra
    with pytest.raises(ValueError, match=re.escape(why)):          # and the API's door
        simqke.generate(spectra.moct2005(0.3), 1, simqke.SimqkeOptions(duration=duration, dt=dt))


def test_a_record_edited_after_the_plan_is_not_analysed_as_the_planned_one(tmp_path, monkeypatch):
    """The plan fingerprints each record's samples; a worker reads the file again. On 39eade6 a
    record file edited in between was analysed (the new samples) under the old fingerprint,
    and the provenance named bytes the result did not come from. Now the task fails, naming
    the file, and the other records' results are the planned ones."""
    recs = _folder_of_records(tmp_path, n=2, duration=5.0)
    s = small_study(tmp_path, source="folder", records='path = "recs"\npattern = "*.txt"')
    spec = study.load_study(s)
    real_plan = study.plan

    def plan_then_edit(*a, **kw):
        tasks = real_plan(*a, **kw)
        txt = (recs / "r1.txt").read_text().splitlines()
        (recs / "r1.txt").write_text("\n".join(txt[:-1] + [txt[-1].split()[0] + " 0.123"]) + "\n")   # last sample
        return tasks
    monkeypatch.setattr(study, "plan", plan_then_edit)
    summ = study.run_study(spec, tmp_path / "out", workers=1, quiet=True)
    assert summ["n_failed"] == 2 * 2 and summ["n_results"] == 2 * 2
    assert all("r1.txt" in f["record_file"] and "changed after the study was planned" in f["error"]
               for f in summ["failed"])


# --------------------------------------------------------------------------- issue 21: one read of every input

SDOF_TOPO = REPO / "examples" / "networks" / "sdof.toml"
SDOF_STUDY = """
[study]
name = "sd"
topology = "{topo}"
levels = [{level}]
outputs = ["disp"]

[records]
source = "{source}"
{records}
"""


def _sdof_study(tmp_path, topo, name="sd.toml", level="0.2", source="simqke", records=None):
    rec = records or "count = 1\nseed = 3\nduration = 4.0"
    return write(tmp_path, name, SDOF_STUDY.format(topo=topo, level=level, source=source, records=rec))


def _serve_fifo(path, contents):
    """A writer thread serving ``contents`` one after the other, one per open of the FIFO."""
    import threading

    def serve():
        for c in contents:
            with open(path, "wb") as f:
                f.write(c)
            time.sleep(0.5)          # the reader sees EOF and closes before the next content is served
    t = threading.Thread(target=serve, daemon=True)
    t.start()
    return t


def _unblock_fifo(path):
    """Let a writer blocked on opening the FIFO go (open it for reading, non-blocking)."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    time.sleep(0.2)
    os.close(fd)


def test_a_study_reads_its_topology_once(tmp_path):
    """load_study read the topology for the variants check and _build_models read it again: a
    FIFO serving the soft oscillator and then one 100x stiffer ran the stiffer one under the
    study's check. Now the one read of load_study is used for the models and the provenance:
    the peak equals that of the same study on a regular copy of the soft file (exactly), not the
    stiff one (0.0014 m against 0.072 m: measured)."""
    import hashlib
    soft = SDOF_TOPO.read_bytes()
    stiff = soft.replace(b"value = 3947.8417604357433", b"value = 394784.17604357433")
    assert stiff != soft
    regular = tmp_path / "regular"
    regular.mkdir()
    write(regular, "sdof.toml", soft.decode())
    ref = study.run_study(study.load_study(_sdof_study(regular, regular / "sdof.toml")), tmp_path / "o_ref",
                          workers=1, quiet=True)
    write(regular, "stiff.toml", stiff.decode())
    hard = study.run_study(study.load_study(_sdof_study(regular, regular / "stiff.toml", "st.toml")),
                           tmp_path / "o_stiff", workers=1, quiet=True)
    peak = lambda s: s["statistics"][0]["mean"]       # noqa: E731
    assert peak(hard) < 0.05 * peak(ref)          # the two models differ (0.0014 m against 0.072 m)
    fifo = tmp_path / "topo.toml"
    os.mkfifo(fifo)
    t = _serve_fifo(fifo, [soft, stiff])
    try:
        spec = study.load_study(_sdof_study(tmp_path, fifo))
        summ = study.run_study(spec, tmp_path / "o_fifo", workers=1, quiet=True)
    finally:
        _unblock_fifo(fifo)
        t.join(5)
    assert peak(summ) == peak(ref)
    assert summ["provenance"]["topology_sha256"] == hashlib.sha256(soft).hexdigest()
    assert "topology_data" not in json.dumps(spec.to_dict(), default=str)      # the bytes are not spec data


def test_a_study_topology_or_study_file_on_stdin(tmp_path):
    """topology = "/dev/stdin" was refused 'not found' (it was resolved to 'pipe:[...]'); a study
    file on stdin was reported by --status as '/proc/<pid>/fd/pipe:[...] changed'. Both run
    now and give the peak of the regular files; --status names them as given."""
    ref = study.run_study(study.load_study(_sdof_study(tmp_path, SDOF_TOPO, "ref.toml")), tmp_path / "o_ref",
                          workers=1, quiet=True)["statistics"][0]["mean"]
    s = _sdof_study(tmp_path, "/dev/stdin")
    r = _run_cli(["study", str(s), "-o", str(tmp_path / "o1"), "-q", "--workers", "1"],
                 input=SDOF_TOPO.read_text(), timeout=300)
    assert r.returncode == 0, r.stderr
    got = json.loads((tmp_path / "o1" / "summary.json").read_text())["statistics"][0]["mean"]
    assert got == ref
    r = _run_cli(["study", "/dev/stdin", "-o", str(tmp_path / "o2"), "-q", "--workers", "1"],
                 input=_sdof_study(tmp_path, SDOF_TOPO, "x.toml").read_text(), timeout=300)
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "o2" / "summary.json").read_text())["statistics"][0]["mean"] == ref
    for out, what in (("o1", "topology file"), ("o2", "study file")):
        st = _run_cli(["study", "--status", str(tmp_path / out)], timeout=60)
        assert "pipe:[" not in st.stdout and f"the {what} /dev/stdin is not a regular file" in st.stdout, st.stdout


def test_folder_records_follow_links_and_refuse_fifos(tmp_path):
    """A symlinked record outside the folder and a FIFO were dropped silently ('1 analyses').
    A link to a regular file is read (2 records: the linked one gives the peak of the file it
    names); a FIFO is refused naming it, before any analysis."""
    from generator.motions import simqke, spectra
    from generator.motions.records import write_text
    recs = tmp_path / "fold"
    recs.mkdir()
    other = tmp_path / "elsewhere"
    other.mkdir()
    for d, seed in ((recs, 5), (other, 6)):
        rec, _ = simqke.generate(spectra.moct2005(0.3), seed, simqke.SimqkeOptions(duration=4.0))
        write_text(d / "a.txt" if d is recs else d / "b_real.txt", rec)
    (recs / "b.txt").symlink_to(other / "b_real.txt")
    s = _sdof_study(tmp_path, SDOF_TOPO, source="folder", records='path = "fold"')
    spec = study.load_study(s)
    assert [os.path.basename(f) for f in study.folder_records(spec)] == ["a.txt", "b.txt"]
    summ = study.run_study(spec, tmp_path / "o", workers=1, quiet=True)
    assert summ["n_results"] == 2
    ref = study.run_study(study.load_study(_sdof_study(other, SDOF_TOPO, source="folder", records='path = "."')),
                          tmp_path / "o2", workers=1, quiet=True)
    peaks = sorted(r["peaks"]["disp"]["absmax"] for r in study.load_results(tmp_path / "o"))
    assert ref["statistics"][0]["mean"] in peaks
    os.mkfifo(recs / "c.txt")
    r = _run_cli(["study", str(s), "-o", str(tmp_path / "o3"), "-q", "--workers", "1"], timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert f"{recs / 'c.txt'}: a FIFO (named pipe), not a record file" in r.stderr
    assert not (tmp_path / "o3" / "store").exists()


@pytest.mark.parametrize("level,count,key", [("1e-9", 1, "study.levels"), ("0.2", 10001, "records.count")])
def test_study_levels_and_counts_have_the_limits_of_motions(tmp_path, level, count, key):
    """levels = [1e-9] was accepted (no earthquake; a unit mistake) and records.count took
    100000 per level where `motions --count` stops at 10000: one constant now."""
    s = _sdof_study(tmp_path, SDOF_TOPO, level=level, records=f"count = {count}\nseed = 3\nduration = 4.0")
    with pytest.raises(Exception) as e:
        study.load_study(s)
    assert key in str(e.value) and "\n" not in str(e.value)
    ok = _sdof_study(tmp_path, SDOF_TOPO, "ok.toml", level="1e-3", records="count = 10000\nseed = 3\nduration = 4.0")
    assert study.load_study(ok).levels == [1e-3]
    from generator.motions.cli import MAX_COUNT
    assert study.MAX_RECORDS == MAX_COUNT == 10000 and study.MIN_LEVEL == 1e-3


def test_a_worker_deriving_its_model_checks_the_topology_bytes(tmp_path):
    """A worker that cannot reach the runner's library derives the model itself: it read the
    topology again, unchecked (a file edited meanwhile gave another model under the study's
    hash). Now the bytes must have the sha256 the runner built from."""
    import hashlib
    topo = tmp_path / "sdof.toml"
    topo.write_bytes(SDOF_TOPO.read_bytes())
    minfo = {"lib": str(tmp_path / "missing.so"), "metadata_file": str(tmp_path / "missing.json"),
             "metadata_sha256": "x" * 64, "topology": str(topo), "variant": None,
             "topology_sha256": hashlib.sha256(SDOF_TOPO.read_bytes()).hexdigest()}
    cm = study._model(minfo)
    assert cm.defaults()["k"] == 3947.8417604357433
    topo.write_text(SDOF_TOPO.read_text().replace("3947.8417604357433", "394784.17604357433"))
    with pytest.raises(StudyError, match="the topology changed since the study built its models"):
        study._model({**minfo, "metadata_sha256": "y" * 64})


@pytest.mark.parametrize("value, says", [("", "--dask: empty"),
                                         ("BADYAML", "not a Dask configuration file"),
                                         ("ADDR5", "address: expected a scheduler address"),
                                         # these escaped as ValueError / TypeError: exit 3, 'internal error' (review)
                                         ("host:notaport", "--dask host:notaport: not a usable scheduler address"),
                                         ("foo://x", "--dask foo://x: not a usable scheduler address"),
                                         ("NONSENSE", "s2.json: not a usable scheduler address"),
                                         ("V6", "s3.json: not a usable scheduler address"),
                                         ("CFG12", "c.yaml: scheduler-address: expected a scheduler address "
                                                   "such as \"tcp://host:8786\", got 12")])
def test_a_refused_dask_value_leaves_nothing_behind(tmp_path, capsys, value, says):
    """--dask "" ran on the process pool; a malformed YAML file's message ran over several lines;
    {"address": 5} was reported as a file without scheduler-address; and every refusal left the
    fresh -o folder behind holding the study's lock (red team). One line, exit 2, no folder."""
    from generator.cli import main
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\nb: 3\n")
    files = {"BADYAML": bad, "ADDR5": tmp_path / "s.json", "NONSENSE": tmp_path / "s2.json",
             "V6": tmp_path / "s3.json", "CFG12": tmp_path / "c.yaml"}
    files["ADDR5"].write_text('{"address": 5}')
    files["NONSENSE"].write_text('{"address": "nonsense"}')
    files["V6"].write_text('{"address": "tcp://[::1"}')
    files["CFG12"].write_text("scheduler-address: 12\n")
    value = str(files[value]) if value in files else value
    out = tmp_path / "out"
    rc = main(["study", str(REPO / "examples" / "two_span" / "study.toml"), "-o", str(out), "--dask", value, "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and says in err[0], err
    assert not out.exists()


def test_a_dask_config_file_that_would_run_code_is_refused_and_runs_nothing(tmp_path, capsys):
    """The Dask configuration file of --dask was applied whole (dask.config.set), so its
    distributed.client.preload ran a script when the client started (review). Only
    scheduler-address and how to connect are taken; any other key is refused, named, before a client."""
    pytest.importorskip("distributed")
    from generator.cli import main
    marker = tmp_path / "ran"
    script = tmp_path / "evil.py"
    script.write_text(f"open({str(marker)!r}, 'w').write('x')\n")
    cfg = tmp_path / "dask.yaml"
    cfg.write_text(f"scheduler-address: tcp://127.0.0.1:1\ndistributed:\n  client:\n    preload:\n"
                   f"      - {script}\n  comm:\n    timeouts:\n      connect: 1s\n")
    out = tmp_path / "out"
    rc = main(["study", str(REPO / "examples" / "two_span" / "study.toml"), "-o", str(out), "--dask", str(cfg), "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert f"{cfg}: distributed.client.preload: not taken from a Dask configuration file" in err[0], err
    assert not marker.exists() and not out.exists()


def test_a_dask_config_file_with_timeouts_runs_the_study(tmp_path):
    """Red team: the documented dask.yaml (scheduler-address and distributed.comm.timeouts) ended in
    an internal error, KeyError 'distributed' (exit 3), leaving records/ and store/ behind: distributed
    was first imported inside dask.config.set, which took its defaults away on exit. A local-threads
    scheduler stands in for the cluster."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp",
                                       host="127.0.0.1", dashboard_address=None)
    try:
        cfg = tmp_path / "dask.yaml"
        cfg.write_text(f"scheduler-address: {cluster.scheduler_address}\ndistributed:\n  comm:\n    timeouts:\n"
                       "      connect: 20s\n")
        out = tmp_path / "out"
        # a fresh interpreter: distributed not yet imported when the client is made (as from the shell)
        r = subprocess.run([sys.executable, "-m", "generator", "study", str(small_study(tmp_path)), "-o", str(out),
                            "--dask", str(cfg), "-q"], capture_output=True, text=True, cwd=REPO, timeout=600,
                           env={**os.environ, "PYTHONPATH": str(REPO)})
        assert r.returncode == 0, r.stderr[-1500:]
        assert json.loads((out / "summary.json").read_text())["executor"] == "dask"
    finally:
        cluster.close()


def _plus_one(v):
    return v + 1


def test_tasks_that_lost_their_shared_data_stop_with_the_resume_hint():
    """Red team: a Dask worker killed mid-study took the last copy of a shared model bundle (the memory
    manager trims broadcast copies to one) and the study ended in an internal error, exit 3
    (FutureCancelledError ... lost dependencies). The same loss, made by cancelling the shared value:
    a StudyError that says what happened and that --resume continues."""
    pytest.importorskip("distributed")
    from generator.common import parallel
    with parallel.open_executor(1, "local-threads") as ex:
        shared, got = ex.share("bundle", 5), []
        ex.map(_plus_one, [(shared,)], got.append)
        assert got == [6]
        ex.ex.cancel(shared)
        with pytest.raises(StudyError, match=r"a Dask worker was lost with data the remaining tasks need "
                                             r"\(FutureCancelledError: .*--resume continues"):
            ex.map(_plus_one, [(shared,), (shared,)], got.append)


def test_a_worker_without_the_c_spectrum_kernel_refuses_simqke_records(monkeypatch):
    """Red team: a Dask worker without a C compiler drew SIMQKE records with the NumPy spectrum kernel
    (other bits in 99.98 % of the samples, so other fingerprints; 457 s a record against 0.4 s),
    without a word. A record task carries the client's kernel; a worker with the other one refuses."""
    from generator.ensemble import engine
    from generator.motions import spectra
    assert spectra.kernel_kind() == "c"          # this machine builds bg_spectrum.c
    recipe = engine.simqke_recipe({"count": 1, "duration": 2.0}, [0.3], 0, 0)
    path, rec, _ = engine.generate_record(recipe, "/tmp/x.txt", "t", "c")
    assert rec.acc.size > 100
    monkeypatch.setattr(spectra, "kernel_kind", lambda: "numpy")
    with pytest.raises(StudyError, match=r"this worker computes response spectra with the numpy kernel, the client "
                                         r"with the c one"):
        engine.generate_record(recipe, "/tmp/x.txt", "t", "c")


def test_a_worker_with_other_software_is_refused():
    """Red team: a worker with another bridgegen (0.0.9, its SIMQKE scaled by 2 %) drew other records,
    exit 0, the summary naming the client's version. A Dask task carries the client's software
    stamp; a worker whose stamp differs refuses it, naming what differs."""
    from generator.common import parallel
    mine = parallel.software_stamp()
    assert set(mine) == {"bridgegen", "source_sha256", "numpy", "python"} and len(mine["source_sha256"]) == 64
    assert parallel._batch(abs, [(-2,), (3,)], dict(mine)) == [2, 3]
    with pytest.raises(StudyError, match=r"a Dask worker runs other software than the client \(bridgegen "
                                         r"[^ ]+ on the worker, 0\.0\.9 on the client\)"):
        parallel._batch(abs, [(-2,)], {**mine, "bridgegen": "0.0.9"})
    with pytest.raises(StudyError, match=r"numpy [^ ]+ on the worker, 1\.26\.4 on the client"):
        parallel._batch(abs, [(-2,)], {**mine, "numpy": "1.26.4"})


@pytest.mark.parametrize("extra, named", [(["STUDYFILE", "-o", "X"], "not with STUDY, -o"),
                                          (["-o", "X"], "not with -o"),
                                          (["--resume"], "not with --resume")])
def test_status_with_a_study_file_or_an_output_folder_is_refused(tmp_path, capsys, extra, named):
    """`study s.toml --status DIR -o X` reported on DIR and silently ignored s.toml and -o (review)."""
    from generator.cli import main
    spec = str(REPO / "examples" / "two_span" / "study.toml")
    x = tmp_path / "x"
    args = [spec if e == "STUDYFILE" else str(x) if e == "X" else e for e in extra]
    rc = main(["study", *args, "--status", str(tmp_path / "dir")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and f"--status {tmp_path / 'dir'}: reports on its folder alone; {named}" in err[0], err
    assert not x.exists()


@pytest.mark.parametrize("rtol,ok", [(1e-2, True), (0.011, False), (0.9, False)])
def test_a_study_refuses_a_tolerance_that_is_no_accuracy(tmp_path, rtol, ok):
    """Red team 5: integrator.rtol = 0.9 ran a study (peaks 0.02 % off, 176 events against 136):
    a study's tolerance is at most 1e-2, refused naming the key."""
    from generator.common.errors import TopologyError
    s = small_study(tmp_path)
    s.write_text(s.read_text().replace("rtol = 1e-6", f"rtol = {rtol!r}"))
    if ok:
        assert study.load_study(s).integrator["rtol"] == rtol
        return
    with pytest.raises(TopologyError, match=r"integrator.rtol.*at most 0.01"):
        study.load_study(s)


def test_an_rk4_step_above_the_stable_step_is_refused_before_any_analysis(tmp_path):
    """Red team P: an RK4 study of two_span at dt = 0.01 s ran all its analyses, each failing
    with 'larger than the stable step 0.00829 s', wrote a folder of n/a tables and exited 1. Now
    exit 2 naming integrator.dt, nothing written; dt = 0.004 s (below the stable step) runs."""
    src = REPO / "examples" / "two_span"
    for f in ("bridge.toml", "study.toml"):
        (tmp_path / f).write_text((src / f).read_text())
    s = tmp_path / "study.toml"
    text = s.read_text()
    assert 'method = "dopri5"' in text
    s.write_text(text.replace('method = "dopri5"', 'method = "rk4"\ndt = 0.01'))
    r = subprocess.run([sys.executable, "-m", "generator", "study", str(s), "-o", str(tmp_path / "o"), "-q"],
                       cwd=REPO, capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "integrator.dt: two_span: the RK4 step dt = 0.01 s is larger than the stable step ~2.8/omega_max = 0.00829 s" \
        in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()
    from generator.build.model import load_model
    cm = load_model(tmp_path / "bridge.toml")
    s.write_text(text.replace('method = "dopri5"', 'method = "rk4"\ndt = 0.004'))
    study._check_rk4(study.load_study(s), cm, cm.params())          # below the stable step: taken
