"""Studies and fragility on a Dask cluster of "other machines" (issue 23).

A real ``dask scheduler`` and two ``dask worker`` processes (the venv's ``dask`` command) run
in their own folders with their own HOME, BRIDGEGEN_CACHE and their own copy of the package.
Where the platform allows (root with mount namespaces: ``unshare -m``), each worker also has
the client's folder (study files, output folder, build cache) and the checkout hidden under
an empty tmpfs, so a worker that used a client path would fail every analysis. A separate
Unix user is not used: the venv's interpreter lives in a folder other users cannot read.

Checks: a study and a fragility class finish with 0 failed analyses and tables byte-equal to
the process pool's; each worker installed the models into its own cache; a worker killed
mid-run loses nothing (the study finishes on the other worker with the same tables).
"""
from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import REPO

distributed = pytest.importorskip("distributed")

from generator.ensemble import fragility as F  # noqa: E402
from generator.ensemble import study  # noqa: E402

DASK = Path(sys.executable).parent / "dask"
STUDY = """
[study]
name = "cluster"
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
rtol = 1e-6

[[histories]]
variant = "N-L"
level = 0.5
record = 1
"""
TABLES = ("statistics.csv", "units.csv", "units.md", "joints.csv", "joints.md")


def _can_hide() -> bool:
    if os.geteuid() != 0 or not shutil.which("unshare"):
        return False
    r = subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c",
                        "mount -t tmpfs tmpfs /mnt 2>/dev/null || mount -t tmpfs tmpfs /tmp"],
                       capture_output=True)
    return r.returncode == 0


def _spawn(cmd: list, cwd: Path, env: dict, log: Path, hide=()) -> subprocess.Popen:
    if hide:
        mounts = " && ".join(f"mount -t tmpfs tmpfs {shlex.quote(str(p))}" for p in hide)
        cmd = ["unshare", "-m", "--propagation", "private", "sh", "-c", f"{mounts} && exec {shlex.join(map(str, cmd))}"]
    return subprocess.Popen(cmd, cwd=cwd, env=env, stdout=open(log, "wb"), stderr=subprocess.STDOUT,
                            start_new_session=True)


def _kill(p: subprocess.Popen) -> None:
    try:
        os.killpg(p.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    p.wait(10)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """(scheduler address, client folder, {name: (process, worker folder)})."""
    root = tmp_path_factory.mktemp("cluster")
    client = root / "client"
    client.mkdir()
    mp = pytest.MonkeyPatch()
    cache = Path(os.environ.get("BRIDGEGEN_CACHE") or client / "cache")     # the client's: hidden from the workers
    mp.setenv("BRIDGEGEN_CACHE", str(cache))
    sched = root / "scheduler"
    sched.mkdir()
    base_env = {k: v for k, v in os.environ.items() if not k.startswith(("BRIDGEGEN", "DASK_", "PYTHON"))}
    sfile = sched / "scheduler.json"
    # the scheduler unpickles the task graph: it has the package too (its own copy)
    shutil.copytree(REPO / "generator", sched / "site" / "generator", ignore=shutil.ignore_patterns("__pycache__"))
    procs = {"scheduler": _spawn([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                  "--scheduler-file", sfile], sched,
                                 {**base_env, "HOME": str(sched), "PYTHONPATH": str(sched / "site")},
                                 sched / "log.txt")}
    try:
        for _ in range(600):
            if sfile.exists() and sfile.stat().st_size:
                break
            time.sleep(0.1)
        addr = json.loads(sfile.read_text())["address"]
        # the checkout's own folders are hidden, not the checkout: the venv the workers run may live in
        # it (CI's .venv), and hiding it made every worker fail to start
        project = [REPO / d for d in ("generator", "examples", "tests", "generated", "templates", "docs")
                   if (REPO / d).is_dir() and REPO / d not in Path(sys.prefix).parents]
        cache.mkdir(parents=True, exist_ok=True)
        hide = [client, cache, *project] if _can_hide() else []
        workers = {}
        for name in ("w1", "w2"):
            w = root / name
            (w / "home").mkdir(parents=True)
            shutil.copytree(REPO / "generator", w / "site" / "generator",
                            ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
            env = {**base_env, "HOME": str(w / "home"), "BRIDGEGEN_CACHE": str(w / "cache"),
                   "PYTHONPATH": str(w / "site")}
            workers[name] = (_spawn([DASK, "worker", addr, "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                                     "--name", name, "--local-directory", w / "scratch"], w, env, w / "log.txt",
                                    hide), w)
            procs[name] = workers[name][0]
        with distributed.Client(addr, timeout=60) as c:
            c.wait_for_workers(2, timeout=120)
        yield addr, client, workers, bool(hide)
    finally:
        for p in procs.values():
            _kill(p)
        mp.undo()


def _write_study(folder: Path, count: int) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "bridge.toml").write_text((REPO / "examples/won2008/bridge.toml").read_text())
    (folder / "study.toml").write_text(STUDY.format(count=count))
    return folder / "study.toml"


def _tables(out: Path) -> dict:
    return {t: (out / "tables" / t).read_bytes() for t in TABLES}


@pytest.fixture(scope="module")
def pool_run(cluster):
    """The reference: the same study in a local process pool (the client's cache)."""
    addr, client, _, _ = cluster
    s = _write_study(client / "spec", count=4)
    summ = study.run_study(study.load_study(s), client / "pool", workers=2, quiet=True)
    assert summ["n_failed"] == 0 and summ["n_results"] == 16
    return s, _tables(client / "pool")


def test_study_on_the_cluster_equals_the_pool(cluster, pool_run):
    addr, client, workers, hidden = cluster
    s, ref = pool_run
    out = client / "dask"
    summ = study.run_study(study.load_study(s), out, dask=addr, quiet=True)
    assert summ["executor"] == "dask" and summ["workers"] == 2
    assert summ["n_failed"] == 0 and summ["n_results"] == 16
    assert _tables(out) == ref
    # records generated on the workers, written by the client: the same bytes as the pool's
    for p in sorted((client / "pool" / "records").glob("*.txt")):
        assert (out / "records" / p.name).read_bytes() == p.read_bytes()
    assert (out / "store" / "histories").is_dir() and len(list((out / "store" / "histories").glob("*.npz"))) == 1
    # each worker that ran an analysis installed the models into its own cache, from their content
    libs = [p for _, w in workers.values() for p in (w / "cache").glob("*/lib*.so")]
    cache = Path(os.environ["BRIDGEGEN_CACHE"])
    assert libs and all(p.read_bytes() in {q.read_bytes() for q in cache.glob("*/lib*.so")} for p in libs)


@pytest.mark.slow          # 45 s on this loaded 2-core machine (layout builds, statistics, figures twice)
def test_fragility_on_the_cluster_equals_the_pool(cluster):
    from test_fragility import small_class
    from generator.motions import simqke, spectra
    from generator.motions.records import write_text
    addr, client, _, _ = cluster
    recs = client / "recs"
    recs.mkdir()
    for i, pga in enumerate((0.3, 0.5)):
        rec, _ = simqke.generate(spectra.target("asce7", pga), 40 + i, simqke.SimqkeOptions(duration=6.0, dt=0.01))
        write_text(recs / f"r{i}.txt", rec, f"test record {pga} g")
    fc = small_class(client, recs, spans=(2, 2), count=20, chunk=5)
    a = F.run_class(fc, client / "f_pool", 20, workers=2, quiet=True)
    b = F.run_class(fc, client / "f_dask", 20, dask=addr, quiet=True)
    assert a["failed"] == b["failed"] == 0 and a["stored"] == b["stored"] == 20
    names = sorted(p.name for p in (client / "f_pool" / "tables").iterdir())
    assert names and names == sorted(p.name for p in (client / "f_dask" / "tables").iterdir())
    for n in names:
        assert (client / "f_dask" / "tables" / n).read_bytes() == (client / "f_pool" / "tables" / n).read_bytes(), n


def test_a_worker_killed_mid_run_loses_nothing(cluster, pool_run):
    addr, client, workers, _ = cluster
    s, ref = pool_run
    out = client / "killed"
    env = dict(os.environ)
    p = subprocess.Popen([sys.executable, "-m", "generator", "study", str(s), "-o", str(out), "--dask", addr, "-q"],
                         cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        with distributed.Client(addr, timeout=60) as c:      # kill w2 while it runs a batch of analyses
            w2 = next(a for a, w in c.scheduler_info()["workers"].items() if w.get("name") == "w2")
            for _ in range(6000):
                if any(str(k).startswith("_batch") for k in c.processing().get(w2, ())) or p.poll() is not None:
                    break
                time.sleep(0.02)
        assert p.poll() is None, "the study finished before the kill"
        _kill(workers["w2"][0])
        stdout, stderr = p.communicate(timeout=600)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, stderr.decode()[-2000:]
    assert _tables(out) == ref
    assert "16 analyses, 0 failed" in stdout.decode()


@pytest.mark.parametrize("exc", [OSError("in <TCP (closed) ConnectionPool.scatter>: Stream is closed"),
                                 KeyError("tcp://127.0.0.1:45851"), TimeoutError("120 s")])
def test_a_scatter_to_a_lost_worker_stops_in_one_line(exc):
    """Red team S: the broadcast scatter of a record to a worker that had just died waited for ever
    (the client hung on 'analyses: 108/540' for 10 minutes), or ended as 'Stream is closed'
    (exit 2, no word of a worker) or an internal KeyError (exit 3). The scatter goes to one worker
    (no broadcast, whose replication waited for the dead worker) and each of its failures is the
    lost-worker line that --resume continues."""
    from generator.common import parallel
    from generator.common.errors import StudyError
    seen = {}

    class Client:
        def scatter(self, data, broadcast=False, hash=True, timeout=None):
            seen.update(broadcast=broadcast, timeout=timeout)
            raise exc
    ex = parallel.Executor("dask", Client(), 2)
    with pytest.raises(StudyError, match=r"^the Dask cluster lost a worker or the scheduler while data went to the "
                                         r"workers \(.*\); the finished tasks are stored, --resume continues$"):
        ex.share("record-1", b"data")
    assert seen == {"broadcast": False, "timeout": parallel.DASK_SCATTER_S}
