"""The study store is an honest record: fingerprinted tasks, nothing lost, nothing mixed, one writer.

A tiny study (won2008 bridge, variants N-L and L-C2, 2 PGA levels x 3 four-second records
= 12 analyses) is run once uninterrupted; every other run is compared with it byte for byte.
Kills are SIGKILLs at seeded points of each phase (the BRIDGEGEN_FAILPOINT hook of
generator.ensemble.study: records, analyses, aggregation), in a forked child so the models need not
be derived again; the resumed run happens here.
"""
import json
import multiprocessing as mp
import os
import random
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO
from generator.ensemble import store, study
from generator.common.errors import Interrupted, StudyError, TopologyError

STUDY = """
[study]
name = "tiny"
topology = "bridge.toml"
variants = ["N-L", "L-C2"]
levels = [0.2, 0.5]
outputs = ["unit.A1", "unit.P1", "joint.A1-P1"]

[records]
source = "simqke"
count = {count}
seed = 7
duration = 4.0

[integrator]
method = "dopri5"
rtol = {rtol}

[[limits]]
name = "gap"
output = "joint.A1-P1"
value = 0.05

[[histories]]
variant = "N-L"
level = 0.5
record = 1
"""
N_TASKS = 12
TABLES = ("statistics.csv", "units.csv", "units.md", "joints.csv", "joints.md")


def write_study(folder: Path, count=3, rtol="1e-6", edit=None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    topo = (REPO / "examples/won2008/bridge.toml").read_text()
    if edit:
        assert edit[0] in topo
        topo = topo.replace(*edit)
    (folder / "bridge.toml").write_text(topo)
    p = folder / "study.toml"
    p.write_text(STUDY.format(count=count, rtol=rtol))
    return p


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """The uninterrupted run: (study file, output folder, {table: bytes}, summary)."""
    d = tmp_path_factory.mktemp("base")
    s = write_study(d / "spec")
    out = d / "out"
    summ = study.run_study(study.load_study(s), out, workers=2, quiet=True)
    assert summ["n_results"] == N_TASKS and summ["n_failed"] == 0
    return s, out, tables(out), summ


def tables(out: Path) -> dict:
    return {t: (out / "tables" / t).read_bytes() for t in TABLES}


def computed(out: Path) -> tuple[list[str], list[str]]:
    """(analysis fingerprints, record file names) in store/computed.log, one entry per computation."""
    fps, recs = [], []
    for line in (out / "store" / "computed.log").read_text().splitlines():
        w = line.split()
        if w[0] == "record":
            recs.append(w[1])
        else:
            fps.append(w[0])
    return fps, recs


def dups(xs) -> int:
    return len(xs) - len(set(xs))


def n_stored(out: Path) -> int:
    """The results stored (committed rows of store/store.sqlite) in OUT."""
    return len(store.stored(out)) if (out / "store").exists() else 0


def plan_fps(out: Path) -> list:
    return list(store.plan_of(out))


def _child(spec_file, out, failpoint, workers):
    os.environ["BRIDGEGEN_FAILPOINT"] = failpoint
    os.environ[store.BATCH_ENV] = "1"      # a commit per result: what a kill loses is exactly the result in hand
    try:
        study.run_study(study.load_study(spec_file), out, workers=workers, quiet=True)
    finally:
        os._exit(0)     # never return into pytest; reaching here means the failpoint was not hit


def killed_run(spec_file, out, failpoint, workers):
    p = mp.get_context("fork").Process(target=_child, args=(str(spec_file), str(out), failpoint, workers))
    p.start()
    p.join(300)
    assert p.exitcode == -signal.SIGKILL, f"failpoint {failpoint} not reached (exit {p.exitcode})"


def assert_same_as_base(base, out, summ):
    assert tables(out) == base[2]
    assert summ["statistics"] == base[3]["statistics"] and summ["limits"] == base[3]["limits"]


# seeded kill points: (phase, workers, seed); the events per phase are 6 records, 12 analyses
# and 6 files of the aggregation (5 tables and summary.json)
# seeds 1, 3, 5, 19 kill at record 2, analysis 4 and 10, at summary.json; 9, 2, 20, 2 at record 4,
# the first and the last analysis, the first table
KILLS = [("records", 2, 1), ("analyses", 2, 3), ("analyses", 1, 5), ("aggregate", 2, 19),
         ("records", 1, 9), ("analyses", 2, 2), ("analyses", 2, 20), ("aggregate", 1, 2)]
EVENTS = {"records": 6, "analyses": N_TASKS, "aggregate": 6}


@pytest.mark.parametrize("phase,workers,seed", KILLS)
def test_sigkill_then_resume_equals_the_uninterrupted_run(base, tmp_path, phase, workers, seed):
    n = random.Random(seed).randint(1, EVENTS[phase])
    out = tmp_path / "out"
    if phase != "records":
        shutil.copytree(base[1] / "records", out / "records")
    killed_run(base[0], out, f"{phase}:{n}", workers)
    stored = n_stored(out)
    if phase == "analyses":
        assert stored == n - 1          # the result in hand at the kill is lost, nothing else
    if phase == "aggregate":
        # every result stored, the tables half-written: not done (red team: --status said done, exit 0)
        text, complete = study.status(out)
        assert not complete and f"done {N_TASKS}, missing 0" in text and "stopped while writing" in text, text
    summ = study.run_study(study.load_study(base[0]), out, workers=1, resume=True, quiet=True)
    assert_same_as_base(base, out, summ)
    text, complete = study.status(out)
    assert complete and "stopped while writing" not in text, text
    st = summ["store"]
    assert st["kept"] == stored and st["kept"] + st["recomputed"] == N_TASKS
    fps, recs = computed(out)
    assert sorted(set(fps)) == sorted(plan_fps(out))
    # computed twice: at most the tasks in flight at the kill (one per worker)
    assert dups(fps) <= workers and dups(recs) <= workers
    if phase == "aggregate":
        assert st["recomputed"] == 0 and dups(fps) == 0
    if phase == "analyses" and workers == 1:
        assert dups(fps) == 1           # serial: exactly the task whose result was in hand
    # and a further run computes nothing
    again = study.run_study(study.load_study(base[0]), out, workers=1, resume=True, quiet=True)
    assert again["store"]["recomputed"] == 0 and computed(out)[0] == fps


EDITS = [
    # (what, study kwargs, topology edit, tasks expected recomputed, words in the message)
    ("rtol", {"rtol": "1e-7"}, None, lambda t: True, "rtol changed"),
    ("topology parameter", {}, ("Ki_caltrans  = { value = 11500.0", "Ki_caltrans  = { value = 12000.0"),
     lambda t: True, "model L-C2 parameters changed"),
    ("one variant's law", {}, ('k = "Ki_caltrans*w_abut*H_abut/1.7"', 'k = "Ki_caltrans*w_abut*H_abut/1.8"'),
     lambda t: t.startswith("L-C2"), "model L-C2"),
    ("record count", {"count": 4}, None, lambda t: t.endswith("R04"), "records.count changed"),
]


@pytest.mark.parametrize("what,kw,edit,changed,words", EDITS, ids=[e[0] for e in EDITS])
def test_resume_after_an_edit_recomputes_exactly_the_changed_tasks(base, tmp_path, what, kw, edit, changed, words):
    out = tmp_path / "out"
    shutil.copytree(base[1], out)
    before = set(computed(out)[0])
    s = write_study(tmp_path / "spec", edit=edit, **kw)
    with pytest.raises(StudyError, match="different study.*" + words.split()[0]):
        study.run_study(study.load_study(s), out, workers=1, quiet=True)          # without --resume
    summ = study.run_study(study.load_study(s), out, workers=1, resume=True, quiet=True)
    plan = store.plan_of(out)
    want = {fp for fp, tid in plan.items() if changed(tid)}
    new = [f for f in computed(out)[0] if f not in before]
    assert set(new) == want and len(new) == len(want) > 0
    assert summ["store"]["recomputed"] == len(want) and summ["store"]["kept"] == len(plan) - len(want)
    assert words in summ["store"]["message"], summ["store"]["message"]
    assert summ["n_results"] == len(plan)
    if what == "record count":
        assert len(plan) == 16 and summ["store"]["message"].startswith("12 kept, 4 recomputed")


def test_outputs_edit_recomputes_every_task_and_the_stale_are_not_used(base, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(base[1], out)
    s = write_study(tmp_path / "spec")
    s.write_text(s.read_text().replace('outputs = ["unit.A1", "unit.P1", "joint.A1-P1"]',
                                       'outputs = ["unit.A1", "joint.A1-P1"]'))
    summ = study.run_study(study.load_study(s), out, workers=1, resume=True, quiet=True)
    assert summ["store"]["message"] == "0 kept, 12 recomputed (outputs changed)"
    # the same peaks as the base run for the outputs kept (the outputs do not change the dynamics)
    cell = {(r["variant"], r["level"], r["output"]): r["mean"] for r in base[3]["statistics"]}
    assert all(r["mean"] == cell[(r["variant"], r["level"], r["output"])] for r in summ["statistics"])
    assert {r["output"] for r in summ["statistics"]} == {"unit.A1", "joint.A1-P1"}
    s.write_text(s.read_text().replace('outputs = ["unit.A1", "joint.A1-P1"]', 'outputs = ["joint.A1-P1"]'))
    summ = study.run_study(study.load_study(s), out, workers=1, resume=True, quiet=True)
    assert not (out / "tables" / "units.md").exists()      # no table of the earlier study stays behind
    assert (out / "tables" / "joints.md").read_bytes() == base[2]["joints.md"]
    assert summ["limits"] == base[3]["limits"]
    text, complete = study.status(out)
    assert complete and "done 12, missing 0, failed 0, corrupt 0, stale 24" in text     # two earlier versions


def test_corrupt_and_truncated_results_are_detected_and_recomputed(base, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(base[1], out)
    db = sqlite3.connect(str(out / "store" / store.DB_NAME))
    res = [r[0] for r in db.execute("SELECT fp FROM results ORDER BY fp")]
    a, b = res[0], res[5]
    body = db.execute("SELECT body FROM results WHERE fp=?", (a,)).fetchone()[0]
    db.execute("UPDATE results SET body=? WHERE fp=?", (body[: len(body) // 2], a))             # truncated
    d = json.loads(db.execute("SELECT body FROM results WHERE fp=?", (b,)).fetchone()[0])
    o = next(iter(d["peaks"]))
    d["peaks"][o]["absmax"] *= 1.5                                       # valid JSON, wrong number
    db.execute("UPDATE results SET body=? WHERE fp=?", (json.dumps(d), b))
    db.commit()
    db.close()
    # temporary files of a killed run
    stale = [out / "store" / ".x.json.abc123.tmp", out / "records" / ".L0_R01_x.txt.q.tmp",
             out / "tables" / ".units.md.zz.tmp", out / "figures" / ".peaks_units.png.k9.tmp"]
    (out / "figures").mkdir(exist_ok=True)
    for p in stale:           # the figure's: what report._save leaves when killed (issue 21; was tmpXXXX.png)
        p.write_text("partial")
    r = subprocess.run([sys.executable, "-m", "generator", "study", "--status", str(out)], cwd=REPO,
                       capture_output=True, text=True)
    assert r.returncode == 1 and "done 10, missing 0, failed 0, corrupt 2, stale 0" in r.stdout, r.stdout + r.stderr
    summ = study.run_study(study.load_study(base[0]), out, workers=1, resume=True, quiet=True)
    assert_same_as_base(base, out, summ)
    st = summ["store"]
    assert st["recomputed"] == 2 and st["kept"] == 10 and st["reasons"] == {"corrupt": 2}
    assert sorted(c.split(":")[1].strip() for c in st["corrupt"]) == ["checksum mismatch", "not valid JSON (truncated?)"]
    assert st["cleaned_temp_files"] == 4 and not any(p.exists() for p in stale)
    assert sorted(c.split(":")[0] for c in st["corrupt"]) == sorted(f"store/{store.DB_NAME} results {fp}"
                                                                   for fp in (a, b))
    db = sqlite3.connect(str(out / "store" / store.DB_NAME))      # the corrupt rows are kept aside, not used
    assert sorted(db.execute("SELECT fp, why FROM corrupt")) == sorted(
        [(a, "not valid JSON (truncated?)"), (b, "checksum mismatch")])
    db.close()
    r = subprocess.run([sys.executable, "-m", "generator", "study", "--status", str(out)], cwd=REPO,
                       capture_output=True, text=True)
    assert r.returncode == 0 and "done 12, missing 0" in r.stdout
    r = subprocess.run([sys.executable, "-m", "generator", "study", "--status", str(out / "nothing")], cwd=REPO,
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.strip().endswith("no study store here (no store/manifest.json)")


class FullDisk(sqlite3.Connection):
    """A connection whose 5th result row finds the disk full (SQLite's SQLITE_FULL)."""
    calls = 0

    def execute(self, sql, *a):
        if sql.startswith("INSERT OR REPLACE INTO results"):
            FullDisk.calls += 1
            if FullDisk.calls == 5:
                raise sqlite3.OperationalError("database or disk is full")
        return super().execute(sql, *a)


def test_disk_full_is_one_line_and_the_store_stays_consistent(base, tmp_path, monkeypatch):
    out = tmp_path / "out"
    shutil.copytree(base[1] / "records", out / "records")
    real = sqlite3.connect
    FullDisk.calls = 0
    monkeypatch.setattr(store.sqlite3, "connect", lambda *a, **kw: real(*a, **kw) if kw.get("uri")
                        else real(*a, factory=FullDisk, **kw))
    with pytest.raises(StudyError) as e:
        study.run_study(study.load_study(base[0]), out, workers=1, quiet=True)
    msg = str(e.value)
    assert "no space left on device" in msg and "\n" not in msg and "--resume" in msg
    assert msg.startswith(str(out / "store" / store.DB_NAME))
    monkeypatch.setattr(store.sqlite3, "connect", real)
    assert n_stored(out) == 4            # the 4 rows of the open batch were committed on the way out
    assert not list(out.rglob("*.tmp"))
    summ = study.run_study(study.load_study(base[0]), out, workers=1, resume=True, quiet=True)
    assert summ["store"]["kept"] == 4 and summ["store"]["recomputed"] == 8
    assert_same_as_base(base, out, summ)


def test_a_store_of_another_study_is_refused_and_force_starts_fresh(base, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(base[1], out)
    s = write_study(tmp_path / "spec", rtol="1e-5")

    def listing():
        return sorted((str(p.relative_to(out)), p.stat().st_mtime_ns) for p in out.rglob("*") if p.is_file()
                      and p.name != study.LOCK_NAME)
    files = listing()
    with pytest.raises(StudyError, match=r"holds the store of a different study \(atol changed, rtol changed\).*--force"):
        study.run_study(study.load_study(s), out, workers=1, quiet=True)
    assert listing() == files           # a refused run writes nothing
    (out / "mine.txt").write_text("not the study's")
    summ = study.run_study(study.load_study(s), out, workers=1, force=True, quiet=True)
    assert summ["store"]["kept"] == 0 and summ["store"]["recomputed"] == N_TASKS
    assert n_stored(out) == N_TASKS        # the old ones are gone
    assert (out / "mine.txt").read_text() == "not the study's"
    # the same study again, without --resume: nothing to recompute, nothing refused
    again = study.run_study(study.load_study(s), out, workers=1, quiet=True)
    assert again["store"]["message"] == "12 kept, 0 recomputed"


def test_models_and_records_are_named_by_hash_and_provenance_is_recorded(base):
    out = base[1]
    import hashlib
    models = list((out / "store" / "models").glob("*.json"))
    assert len(models) == 2
    assert all(hashlib.sha256(p.read_bytes()).hexdigest() == p.stem for p in models)
    summ = json.loads((out / "summary.json").read_text())
    prov = summ["provenance"]
    plan = store.plan_of(out)
    assert sorted(prov["tables"]["tables/units.md"]) == sorted(plan)
    m = json.loads((out / "store" / "manifest.json").read_text())      # the header; the plan is in the database
    assert "plan" not in m and m["plan_count"] == N_TASKS == len(plan)
    assert m["plan_sha256"] == store.plan_digest(plan.items())
    assert set(prov["software"]) >= {"python", "numpy", "sympy", "casadi", "bridgegen"}
    assert prov["machine"]["cpu_count"] == os.cpu_count()
    assert set(prov["timings"]) >= {"models_s", "records_s", "analyses_s", "aggregate_s"}
    # each stored row: its seal, and the result's own checksum and fingerprint, verify (read independently)
    db = sqlite3.connect(str(out / "store" / store.DB_NAME))
    rows = dict((fp, (s, body)) for fp, s, body in db.execute("SELECT fp, seal, body FROM results"))
    db.close()
    assert sorted(rows) == sorted(plan)
    for fp, (s, body) in rows.items():
        d = json.loads(body)
        assert s == hashlib.sha256(f"{fp}\n{body}".encode()).hexdigest() and d["fingerprint"] == fp
        assert d["checksum"] == hashlib.sha256(json.dumps({k: v for k, v in d.items() if k != "checksum"},
                                                          sort_keys=True, separators=(",", ":")).encode()).hexdigest()
    assert all(study.record_ok(p) for p in (out / "records").glob("*.txt"))


@pytest.mark.parametrize("field,value,key", [
    ("name", '"../../evil"', "study.name"), ("name", '"a/b"', "study.name"), ("name", '"\\u0000x"', "study.name"),
    ("name", '"..."', "study.name"), ("name", '"x\\ny"', "study.name"),
    ("outputs", '["unit.A1", "joint.A1-P1", "../x"]', "study.outputs"),
    ("outputs", '["unit.A1"]', "limits[0].output")])
def test_names_that_could_leave_the_output_folder_are_refused(tmp_path, field, value, key):
    s = write_study(tmp_path)
    txt = s.read_text()
    txt = txt.replace('name = "tiny"', f"name = {value}") if field == "name" else \
        txt.replace('outputs = ["unit.A1", "unit.P1", "joint.A1-P1"]', f"outputs = {value}")
    s.write_text(txt)
    with pytest.raises(TopologyError) as e:
        study.load_study(s)
    assert key in str(e.value) and "\n" not in str(e.value) and str(s) in str(e.value)


def test_record_pattern_cannot_leave_the_record_folder(tmp_path):
    (tmp_path / "recs").mkdir()
    s = write_study(tmp_path)
    s.write_text(s.read_text().replace('source = "simqke"\ncount = 3\nseed = 7\nduration = 4.0',
                                       'source = "folder"\npath = "recs"\npattern = "../*.toml"'))
    with pytest.raises(TopologyError, match="records.pattern"):
        study.load_study(s)
    with pytest.raises(StudyError, match="cannot be used in a file name"):
        study.safe_component("..")


def _proc(pid):
    """(state, ppid, comm) of a process, None if it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        comm = Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return None
    rest = stat[stat.rindex(")") + 2:].split()
    return rest[0], int(rest[1]), comm


def _wait(cond, what, limit=120.0):
    t_end = time.monotonic() + limit
    while not cond():
        assert time.monotonic() < t_end, f"gave up waiting for {what}"
        time.sleep(0.05)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and PR_SET_PDEATHSIG are Linux")
def test_second_run_refused_naming_the_pid_and_no_orphans_after_sigkill(base, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(base[1] / "records", out / "records")
    # a commit per result: the 2 results received before the stop are in the store
    env = {**os.environ, "BRIDGEGEN_FAILPOINT": "analyses:3:stop", store.BATCH_ENV: "1"}
    p = subprocess.Popen([sys.executable, "-m", "generator", "study", str(base[0]), "-o", str(out), "--workers", "2"],
                         cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait(lambda: (_proc(p.pid) or ("?",))[0] == "T", "the study to stop at its failpoint")
        # a second run into the same folder: one line naming the running process
        r = subprocess.run([sys.executable, "-m", "generator", "study", str(base[0]), "-o", str(out), "--resume"],
                           cwd=REPO, capture_output=True, text=True)
        assert r.returncode == 2 and f"(PID {p.pid})" in r.stderr and len(r.stderr.strip().splitlines()) == 1
        with pytest.raises(StudyError, match=f"PID {p.pid}"):
            study.run_study(study.load_study(base[0]), out, workers=1, resume=True, quiet=True)
        text, _ = study.status(out)
        assert f"running now: PID {p.pid}" in text
        children = [int(d.name) for d in Path("/proc").iterdir() if d.name.isdigit()
                    and (_proc(d.name) or (0, 0))[1] == p.pid]
        workers = [c for c in children if (_proc(c) or ("", 0, ""))[2] == study.WORKER_MARK.decode()]
        assert len(workers) == 2
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    # every child of the killed run ends (a zombie waiting for init to reap it counts as ended)
    _wait(lambda: all((_proc(c) or ("Z",))[0] in ("Z", "X") for c in children), "the workers to die")
    text, complete = study.status(out)
    assert n_stored(out) == 2
    assert not complete and "no run in progress" in text and "done 2, missing 10" in text
    summ = study.run_study(study.load_study(base[0]), out, workers=2, resume=True, quiet=True)
    assert_same_as_base(base, out, summ)
    assert summ["store"]["message"].startswith("2 kept, 10 recomputed (10 not finished)")


def test_ctrl_c_stops_cleanly_keeping_what_finished(base, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(base[1] / "records", out / "records")
    env = {**os.environ, "BRIDGEGEN_FAILPOINT": "analyses:4:stop"}
    p = subprocess.Popen([sys.executable, "-m", "generator", "study", str(base[0]), "-o", str(out), "--workers", "2"],
                         cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait(lambda: (_proc(p.pid) or ("?",))[0] == "T", "the study to stop at its failpoint")
    os.kill(p.pid, signal.SIGINT)
    os.kill(p.pid, signal.SIGCONT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    last = err.strip().splitlines()[-1]
    assert last == f"bridgegen study: interrupted: 3 finished analyses are in the store {out}; --resume continues"
    assert "Traceback" not in err
    assert n_stored(out) == 3


def test_keyboard_interrupt_in_process_raises_interrupted(base, tmp_path, monkeypatch):
    out = tmp_path / "out"
    shutil.copytree(base[1] / "records", out / "records")
    real, n = study.run_task, {"k": 0}

    def task(t, run_id=""):
        n["k"] += 1
        if n["k"] == 3:
            raise KeyboardInterrupt
        return real(t, run_id)
    monkeypatch.setattr(study, "run_task", task)
    with pytest.raises(Interrupted, match="2 finished analyses"):
        study.run_study(study.load_study(base[0]), out, workers=1, quiet=True)


@pytest.mark.parametrize("old,new,key", [
    ("count = 3", 'count = "3"', "records.count"), ("count = 3", "count = 0", "records.count"),
    ("duration = 4.0", "duration = -4.0", "records.duration"), ("rtol = 1e-6", "rtol = nan", "integrator.rtol"),
    ("seed = 7", "seed = 7.5", "records.seed")])
def test_bad_study_numbers_are_refused_naming_the_key(tmp_path, old, new, key):
    s = write_study(tmp_path)
    s.write_text(s.read_text().replace(old, new))
    with pytest.raises(TopologyError, match=key.replace(".", r"\.")):
        study.load_study(s)


def test_an_output_folder_that_is_a_file_is_one_line(base, tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(StudyError, match="cannot use as the study's output folder"):
        study.run_study(study.load_study(base[0]), tmp_path / "f", workers=1, quiet=True)


@pytest.mark.parametrize("old,new,key,words", [
    ('outputs = ["unit.A1", "unit.P1", "joint.A1-P1"]', 'outputs = ["unit.A1", "unit.P1", "unit.A1"]',
     "study.outputs", "'unit.A1' is listed twice"),
    ('outputs = ["unit.A1", "unit.P1", "joint.A1-P1"]', 'outputs = "unit.A1"', "study.outputs",
     "expected a non-empty list of output names"),
    ("levels = [0.2, 0.5]", 'levels = [0.2, 0.5]\nscaling = "none"', "study.scaling",
     "the 2 study.levels would all be the same analyses"),
])
def test_study_that_would_report_the_same_analyses_twice_is_refused(tmp_path, old, new, key, words):
    s = write_study(tmp_path)
    s.write_text(s.read_text().replace(old, new))
    with pytest.raises(TopologyError) as e:
        study.load_study(s)
    msg = str(e.value)
    assert str(s) in msg and f"key '{key} (line " in msg and words in msg and "\n" not in msg
    s.write_text(s.read_text().replace("levels = [0.2, 0.5]", "levels = [0.5]"))
    if "none" in new:
        assert study.load_study(s).scaling == "none"      # one level (a label) is fine


def test_status_of_a_study_whose_topology_changed_is_not_complete(tmp_path):
    """--status after an edit of the bridge said 'done 4 ... stale 0' and exit 0, while --resume
    then recomputed every analysis (red team): the results are of the old inputs."""
    s = write_study(tmp_path / "spec", count=1)
    out = tmp_path / "out"
    summ = study.run_study(study.load_study(s), out, workers=1, quiet=True)
    assert summ["n_results"] == N_TASKS // 3
    text, complete = study.status(out)
    assert complete and "changed since" not in text
    topo = tmp_path / "spec" / "bridge.toml"
    topo.write_text(topo.read_text().replace('mu           = { value = 0.05,', 'mu           = { value = 0.07,'))
    text, complete = study.status(out)
    assert not complete and "changed since the last run" in text and "not complete" in text
    r = subprocess.run([sys.executable, "-m", "generator", "study", "--status", str(out)], cwd=REPO,
                       capture_output=True, text=True)
    assert r.returncode == 1, r.stdout + r.stderr


def test_an_output_folder_named_with_uri_characters_is_that_folder(tmp_path):
    """-o "run#1%41?x": the store was opened as the URI file:.../run#1%41?x/..., whose '#' starts a
    fragment, so the study computed and stored its results, then read an empty new file 'run'
    beside the folder: '0 analyses' in its tables and --status said complete (review)."""
    s = write_study(tmp_path / "spec", count=1)
    plain = tmp_path / "plain"
    want = study.run_study(study.load_study(s), plain, workers=1, quiet=True)
    assert want["n_results"] == N_TASKS // 3
    odd = tmp_path / "run#1%41?x"
    r = subprocess.run([sys.executable, "-m", "generator", "study", str(s), "-o", str(odd), "--workers", "1"],
                       cwd=REPO, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    got, want = (json.loads((o / "summary.json").read_text()) for o in (odd, plain))
    assert got["n_results"] == want["n_results"] and got["statistics"] == want["statistics"]
    assert tables(odd) == tables(plain)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain", "run#1%41?x", "spec"]   # no file 'run'
    r = subprocess.run([sys.executable, "-m", "generator", "study", "--status", str(odd)], cwd=REPO,
                       capture_output=True, text=True)
    assert r.returncode == 0 and f"done {N_TASKS // 3}, missing 0, failed 0, corrupt 0" in r.stdout, r.stdout + r.stderr


def test_a_cli_run_stopped_while_writing_its_figures_is_not_done(base, tmp_path, monkeypatch):
    """Review: the writing mark went after summary.json, before the CLI wrote figures/: a run killed
    there read as done. The mark stays until the figures are written; the same command with
    --resume then completes it (the analyses kept: every one of the store's)."""
    from conftest import cli
    out = tmp_path / "out"
    shutil.copytree(base[1], out)

    def killed(*a, **k):
        raise KeyboardInterrupt          # what the figures phase sees of a kill, as far as the store is concerned
    monkeypatch.setattr(study, "figures", killed)
    with pytest.raises(KeyboardInterrupt):
        study.run_study_cli(type("A", (), {"study": str(base[0]), "output": str(out), "workers": 1, "dask": None,
                                           "resume": True, "force": False, "quiet": True, "status": None})())
    text, complete = study.status(out)
    assert not complete and "stopped while writing" in text, text
    monkeypatch.undo()
    r = cli("study", base[0], "-o", out, "--resume", "-q", "--workers", "1")
    assert r.returncode == 0, r.stderr
    text, complete = study.status(out)
    assert complete and "stopped while writing" not in text, text
    assert tables(out) == base[2]


def test_an_rk4_study_keeps_its_tasks_when_only_the_tolerances_change(tmp_path):
    """RK4 reads no tolerance: a changed rtol (and so atol) keeps every task of an RK4 study, with
    the same tables byte for byte (red team J: every task was recomputed, tables identical); a
    changed step dt recomputes every one."""
    def spec(rtol, dt):
        f = write_study(tmp_path / f"spec_{rtol}_{dt}", count=1, rtol=rtol)
        f.write_text(f.read_text().replace('method = "dopri5"', f'method = "rk4"\ndt = {dt}')
                     .replace('variants = ["N-L", "L-C2"]', 'variants = ["N-L"]'))
        return study.load_study(f)
    out = tmp_path / "out"
    first = study.run_study(spec("1e-6", "1e-4"), out, workers=1, quiet=True)
    assert first["n_results"] == 2 and first["n_failed"] == 0
    before = tables(out)
    same = study.run_study(spec("1e-7", "1e-4"), out, workers=1, resume=True, quiet=True)
    assert same["store"]["recomputed"] == 0 and same["store"]["kept"] == 2, same["store"]["message"]
    assert tables(out) == before
    other = study.run_study(spec("1e-7", "5e-5"), out, workers=1, resume=True, quiet=True)
    assert other["store"]["recomputed"] == 2 and "dt changed" in other["store"]["message"], other["store"]["message"]


def test_status_sees_a_changed_record_folder_and_missing_tables(tmp_path):
    """Red team P: after a record of a folder-source study changed (or one was added), and after
    tables/ and summary.json went missing (a disk filled while they were written), --status said
    'done ... no run in progress', exit 0. Both are 'not complete' now; --resume recomputes the
    changed record's analyses only and writes the tables, after which it is complete again."""
    SDOF = REPO / "examples" / "networks" / "sdof.toml"
    recs = tmp_path / "recs"
    recs.mkdir()
    t = np.arange(0.0, 2.0, 0.01)
    for k in (1, 2):
        (recs / f"r{k}.txt").write_text("".join(f"{a:.6f} {0.5 * k * np.sin(7 * a):.9f}\n" for a in t))
    s = tmp_path / "s.toml"
    s.write_text(f'[study]\nname = "fold"\ntopology = "{SDOF.as_posix()}"\nlevels = [0.2]\nscaling = "pga"\n'
                 f'outputs = ["disp"]\n\n[records]\nsource = "folder"\npath = "recs"\n')
    out = tmp_path / "out"
    summ = study.run_study(study.load_study(s), out, workers=1, quiet=True)
    assert summ["n_results"] == 2
    text, complete = study.status(out)
    assert complete, text
    (recs / "r2.txt").write_text((recs / "r2.txt").read_text().replace(" 0.", " 0.0", 3))
    (recs / "r3.txt").write_text((recs / "r1.txt").read_text().replace(" 0.", " 0.00", 5))
    text, complete = study.status(out)
    assert not complete and "the record folder changed since the last run (1 changed, 1 added)" in text, text
    r = subprocess.run([sys.executable, "-m", "generator", "study", "--status", str(out)], cwd=REPO,
                       capture_output=True, text=True)
    assert r.returncode == 1, r.stdout + r.stderr
    summ = study.run_study(study.load_study(s), out, workers=1, quiet=True, resume=True)
    assert summ["n_results"] == 3 and summ["store"]["kept"] == 1 and summ["store"]["recomputed"] == 2
    assert study.status(out)[1]
    shutil.rmtree(out / "tables")
    (out / "summary.json").unlink()
    text, complete = study.status(out)
    assert not complete and "summary.json or tables/ is missing" in text, text
    study.run_study(study.load_study(s), out, workers=1, quiet=True, resume=True)
    assert study.status(out)[1] and (out / "tables").is_dir()
    # red team P: two copies of one record were both used (counted twice in every statistic); review R:
    # a copy with a comment line added passed a comparison of bytes
    from generator.common.errors import RecordError
    (recs / "r4.txt").write_text("# a copy\n" + (recs / "r1.txt").read_text())
    with pytest.raises(RecordError, match=r"r4.txt and .*r1.txt hold the same record"):
        study.run_study(study.load_study(s), tmp_path / "out2", workers=1, quiet=True)
    assert not (tmp_path / "out2" / "tables").exists()
