"""The one module that starts worker processes and Dask clients: a windowed map.

``open_executor(workers, dask)`` returns an :class:`Executor` of one of three kinds:

- ``serial``: everything in this process (``workers <= 1`` and no Dask);
- ``pool``: a spawn-context process pool whose workers die with the parent (Linux
  ``PR_SET_PDEATHSIG``), ignore Ctrl-C (the parent handles it) and carry the name
  ``bgstudy-worker`` in ``/proc/PID/comm``;
- ``dask``: a Dask client: ``local`` (a LocalCluster of ``workers`` processes),
  ``local-threads`` (one in-process worker, for tests), a scheduler address
  (``tcp://host:8786``), a scheduler file (the JSON ``dask scheduler --scheduler-file``
  writes) or a Dask configuration file (YAML or JSON with ``scheduler-address``).

:meth:`Executor.map` runs ``fn(*args)`` for every ``args`` and calls ``on_done(result)`` in
this process as each finishes, with at most ``window`` tasks handed out and not yet done: a
caller that stores each result in ``on_done`` loses at most ``window`` tasks to a kill. A
worker process that dies (killed, out of memory) stops a pool map with one line
(:class:`StudyError`); Dask reschedules the tasks of a lost worker on the others itself
(``retries`` more for a task that raised) and stops only when a task killed
``distributed.scheduler.allowed-failures`` workers. Ctrl-C (KeyboardInterrupt) propagates;
``with open_executor(...) as ex`` kills a pool's workers at once on any exception and closes a
local Dask cluster (a remote one stays up).

:meth:`Executor.share` hands a value to every task that names it: on Dask it is scattered once
(broadcast to the workers, so a lost worker loses no copy), in a pool or serially it is the
value itself. Models and records travel this way to workers on other machines.

:func:`in_background` starts ``fn(*args)`` on a thread of this process and returns at once: for
work that waits on a subprocess (the C compiler) while this thread goes on, never for
CPU-bound Python.
"""
from __future__ import annotations

import asyncio
import ctypes
import hashlib
import json
import logging
import multiprocessing as mp
import os
import platform
import signal
import sys
import threading
import warnings
from concurrent.futures import FIRST_COMPLETED, CancelledError, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from .errors import StudyError
from .lazy import lazy
from .version import __version__

distributed = lazy("distributed")
dask_versions = lazy("distributed.versions")
dask_config = lazy("dask.config")
_numpy = lazy("numpy")

WORKER_MARK = b"bgstudy-worker"      # /proc/<pid>/comm of a pool worker (Linux)
DASK_RETRIES = 2                     # re-runs of a Dask task that raised (a lost worker is rescheduled anyway)
DASK_CONNECT_S = 30                  # s: how long to wait for a remote scheduler
# the keys of a --dask configuration file applied besides scheduler-address (prefixes, dotted, with
# '-'): how to connect, nothing that runs code (distributed.client.preload, plugins, ... are refused)
DASK_CONFIG_ALLOWED = ("distributed.comm.timeouts.", "distributed.comm.retry.", "distributed.comm.tls.",
                       "distributed.comm.require-encryption")
KILLED_MSG = ("a worker process died (killed or out of memory); the finished tasks are stored, --resume "
              "continues")
DASK_SCATTER_S = 120                 # s: the longest a scatter of a model bundle or a record may take
LOST_MSG = ("the Dask cluster lost a worker or the scheduler while data went to the workers ({why}); the "
            "finished tasks are stored, --resume continues")

_PARENT: int | None = None


def check_parent() -> None:
    """A pool worker whose parent is gone exits at once (backs up PR_SET_PDEATHSIG)."""
    if _PARENT is not None and os.getppid() != _PARENT:
        os._exit(3)


def worker_init(parent_pid: int) -> None:
    """Pool worker set-up: die with the parent whatever killed it (Linux PR_SET_PDEATHSIG),
    leave Ctrl-C to the parent, carry a marker name (``bgstudy-worker`` in /proc/PID/comm)."""
    global _PARENT
    _PARENT = parent_pid
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)        # PR_SET_PDEATHSIG
            libc.prctl(15, ctypes.c_char_p(WORKER_MARK), 0, 0, 0)  # PR_SET_NAME
        except (OSError, AttributeError):
            pass
    check_parent()     # the parent may have died before the prctl


def _indexed(fn, k: int, args: tuple) -> tuple:
    return k, fn(*args)


_STAMP: dict = {}


def software_stamp() -> dict:
    """What decides the bits of a result besides its inputs: bridgegen's version and the sha256 of
    its package files (a patched copy that kept the version), NumPy's version (SIMQKE's FFT and
    random draws), Python's major.minor. Computed once per process."""
    if not _STAMP:
        root = Path(__file__).resolve().parents[1]
        h = hashlib.sha256()
        # the package's code as a wheel and a checkout both hold it (the templates, another folder in a
        # checkout, only shape generated code, which reaches a worker compiled and checked by its sha256)
        for f in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".c", ".h") and p.is_file()):
            # line ends as LF: a checkout with CRLF (git's autocrlf on Windows) is the same code (review)
            h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes().replace(b"\r\n", b"\n") + b"\0")
        _STAMP.update(bridgegen=__version__, source_sha256=h.hexdigest(), numpy=_numpy.__version__,
                      python=".".join(platform.python_version_tuple()[:2]))
    return _STAMP


def _batch(fn, argsets: list, stamp: dict | None = None) -> list:
    """Several tasks in one Dask task (the scheduler's per-task cost is paid once), run only by a
    worker whose software is the client's (``stamp``: the client's :func:`software_stamp`; red
    team: a worker with another bridgegen drew other records, exit 0, the summary naming the
    client's version)."""
    if stamp is not None:
        mine = software_stamp()
        diff = [f"{k} {mine.get(k)!s:.16} on the worker, {v!s:.16} on the client" for k, v in stamp.items()
                if mine.get(k) != v]
        if diff:
            raise StudyError("a Dask worker runs other software than the client (" + "; ".join(diff) + "): install "
                             "the client's bridgegen and NumPy on every worker (docs/cluster.md)")
    return [fn(*a) for a in argsets]


def _batches(fn, it, size: int, stamp: dict | None = None):
    while True:
        part = [a for a in (next(it, None) for _ in range(size)) if a is not None]
        if not part:
            return
        yield (fn, part, stamp)


class Executor:
    """A serial loop, a process pool or a Dask client behind one windowed map."""

    def __init__(self, kind: str, ex=None, workers: int = 1, cluster=None):
        self.kind, self.ex, self.workers, self.cluster = kind, ex, workers, cluster
        self._shared: dict = {}

    @property
    def remote(self) -> bool:
        """Tasks may run on other machines: models and records must travel as content."""
        return self.kind == "dask"

    def n_workers(self) -> int:
        """Workers alive now (a Dask cluster's count changes as workers come and go)."""
        if self.kind != "dask":
            return self.workers
        try:
            return len(self.ex.scheduler_info().get("workers", {}))
        except Exception:  # noqa: BLE001 - a count for a progress line, never a failure
            return 0

    def threads(self) -> int:
        """Tasks the executor runs at once."""
        if self.kind != "dask":
            return max(1, self.workers)
        try:
            return max(1, sum(w.get("nthreads", 1) for w in self.ex.scheduler_info()["workers"].values()))
        except Exception:  # noqa: BLE001
            return max(1, self.workers)

    def share(self, key, value):
        """``value`` for every task that names it; scattered once per key on Dask."""
        if self.kind != "dask":
            return value
        if key not in self._shared:
            # in a list: Dask scatters a dict's values under the dict's keys (two models' 'lib_bytes' would collide).
            # To one worker, not broadcast: a broadcast's replication to a worker that had died waited for it
            # for ever, whatever its timeout (red team S: the client hung on 'analyses: 108/540' for 10
            # minutes; Dask's memory manager trimmed the broadcast copies to one within seconds anyway, so
            # every other worker fetched its copy from that one as it does now). A scatter that fails (a
            # closed stream, a KeyError naming a dead worker's address: exit 3) is said as a lost worker
            try:
                self._shared[key] = self.ex.scatter([value], hash=False, timeout=DASK_SCATTER_S)[0]
            except (OSError, TimeoutError, KeyError, CancelledError, asyncio.CancelledError) as exc:
                why = " ".join(f"{type(exc).__name__}: {exc}".split())[:160]
                raise StudyError(LOST_MSG.format(why=why)) from None
        return self._shared[key]

    def map(self, fn, argsets, on_done, window: int | None = None, batch: int = 1) -> None:
        """Run fn(*args) for every args; on_done(result) here as each finishes; at most
        ``window`` tasks handed out and not yet done (default: :meth:`threads`; on Dask twice
        that, so that no worker waits for the round trip). ``batch``: on Dask, this many tasks
        travel as one Dask task (the scheduler's cost per task, a few ms, is paid once)."""
        if self.kind == "serial":
            for a in argsets:
                on_done(fn(*a))
        elif self.kind == "pool":
            self._map_pool(fn, iter(argsets), on_done, max(1, window or self.threads()))
        else:
            batch = max(1, batch)
            n = max(1, -(-(window or 2 * self.threads() * batch) // batch))      # batches in flight

            def each(results):
                for r in results:
                    on_done(r)
            self._map_dask(_batch, _batches(fn, iter(argsets), batch, software_stamp()), each, n)

    def map_ordered(self, fn, items, window: int | None = None) -> list:
        """[fn(*args) for args in items] in their order, computed on this executor."""
        items = list(items)
        out: list = [None] * len(items)

        def put(res):
            out[res[0]] = res[1]
        self.map(_indexed, ((fn, k, a) for k, a in enumerate(items)), put, window)
        return out

    def _map_pool(self, fn, it, on_done, window: int) -> None:
        pending: set = set()
        while True:
            while len(pending) < window:
                a = next(it, None)
                if a is None:
                    break
                try:
                    pending.add(self.ex.submit(fn, *a))
                except BrokenProcessPool:
                    raise StudyError(KILLED_MSG) from None
            if not pending:
                return
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                try:
                    res = f.result()
                except BrokenProcessPool:
                    raise StudyError(KILLED_MSG) from None
                on_done(res)

    def _map_dask(self, fn, it, on_done, window: int) -> None:
        def submit(a):
            return self.ex.submit(fn, *a, pure=False, retries=DASK_RETRIES)
        first = [submit(a) for a in (next(it, None) for _ in range(window)) if a is not None]
        ac = distributed.as_completed(first)
        for f in ac:
            try:
                res = f.result()
            except distributed.KilledWorker as exc:
                raise StudyError(f"a task killed {exc.args[1] if len(exc.args) > 1 else 'several'} Dask workers "
                                 "in turn; the finished tasks are stored, --resume continues") from None
            except CancelledError as exc:
                # red team: a worker killed mid-run took the last copy of a shared model bundle (Dask's
                # memory manager trims broadcast copies to one), and the tasks that named it were cancelled
                # (it read as an internal error). Said as what it is, exit 2; the store holds every finished task
                raise StudyError(f"a Dask worker was lost with data the remaining tasks need ({type(exc).__name__}: "
                                 f"{' '.join(str(exc).split())[:160]}); the finished tasks are stored, --resume "
                                 "continues") from None
            f.release()
            on_done(res)
            a = next(it, None)
            if a is not None:
                ac.add(submit(a))

    def kill(self) -> None:
        """Stop at once: a pool's workers are killed, a local Dask cluster is closed."""
        if self.kind == "pool":
            procs = list(getattr(self.ex, "_processes", {}).values())
            self.ex.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                try:
                    p.kill()
                except (OSError, ValueError, AttributeError):
                    pass
            for p in procs:
                try:
                    p.join(5)
                except (OSError, ValueError, AssertionError, AttributeError):
                    pass
        elif self.kind == "dask":
            self._close_dask()
        self.kind = "closed"

    def close(self) -> None:
        """Stop after the work handed out (a pool waits for its workers)."""
        if self.kind == "pool":
            self.ex.shutdown()
        elif self.kind == "dask":
            self._close_dask()
        self.kind = "closed"

    def _close_dask(self) -> None:
        cluster = self.cluster
        try:
            self.ex.close()
        finally:
            if cluster is not None:
                cluster.close()

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, et, ev, tb) -> None:
        if self.kind == "closed":
            return
        if et is None:
            self.close()
        else:
            self.kill()


def _quiet_dask() -> None:
    """distributed's own reports off the user's terminal: the client's logged tracebacks when the
    scheduler goes (red team S: two of them above bridgegen's one line) and the version table of
    packages bridgegen does not use on the workers (pandas on the client only, printed under -q);
    the workers' software that matters is checked by bridgegen's own stamp (software_stamp)."""
    logging.getLogger("distributed.client").setLevel(logging.CRITICAL)
    warnings.filterwarnings("ignore", category=dask_versions.VersionMismatchWarning)


def _dask_client(dask: str, workers: int):
    """(client, cluster it started or None) for a ``--dask`` value (see the module doc)."""
    if dask in ("local", "local-threads"):   # local-threads: one in-process worker (tests)
        cluster = distributed.LocalCluster(n_workers=max(1, workers) if dask == "local" else 1,
                                           threads_per_worker=1, processes=dask == "local",
                                           dashboard_address=None)
        return distributed.Client(cluster), cluster
    p = Path(dask)
    try:
        if p.is_file():
            return _client_from_file(p), None
        if "://" not in dask and ":" not in dask:
            raise StudyError(f"--dask {dask}: neither a scheduler address (tcp://host:8786), 'local', nor a file")
        return distributed.Client(dask, timeout=DASK_CONNECT_S), None
    except (OSError, TimeoutError) as exc:
        raise StudyError(f"--dask {dask}: cannot reach the Dask scheduler ({type(exc).__name__}: {exc})") from None
    except (ValueError, TypeError) as exc:          # host:notaport, foo://x, tcp://[::1 (Dask's parse)
        why = " ".join(str(exc).split())[:300]
        raise StudyError(f"--dask {dask}: not a usable scheduler address ({type(exc).__name__}: {why})") from None


def _client_from_file(p: Path):
    """A client from a scheduler file (JSON with 'address') or a Dask configuration file."""
    text = p.read_text(encoding="utf-8", errors="replace")
    try:
        data = json.loads(text)
    except ValueError:
        data = None
    if isinstance(data, dict) and isinstance(data.get("address"), str):
        return distributed.Client(scheduler_file=str(p), timeout=DASK_CONNECT_S)
    if isinstance(data, dict) and "address" in data:
        raise StudyError(f"{p}: address: expected a scheduler address such as \"tcp://host:8786\", got "
                         f"{data['address']!r}")
    try:
        cfg = dask_config.collect(paths=[str(p)], env={})
    except Exception as exc:  # noqa: BLE001 - a YAML error of the user's file
        why = " ".join(str(exc).split())[:300]         # a YAML error spans lines: one line of it
        raise StudyError(f"{p}: not a Dask configuration file ({type(exc).__name__}: {why})") from None
    if not isinstance(cfg, dict) or not cfg.get("scheduler-address") and not cfg.get("scheduler_address"):
        raise StudyError(f"{p}: scheduler-address: missing (a Dask configuration file names its scheduler with "
                         f"'scheduler-address: tcp://host:8786')")
    flat = _flat_config(cfg)
    if not isinstance(flat.get("scheduler-address"), str):
        raise StudyError(f"{p}: scheduler-address: expected a scheduler address such as \"tcp://host:8786\", "
                         f"got {flat.get('scheduler-address')!r}")
    unknown = [k for k in flat if not _allowed_config_key(k)]
    if unknown:
        allowed = ", ".join(k + "*" if k.endswith(".") else k for k in DASK_CONFIG_ALLOWED)
        raise StudyError(f"{p}: {', '.join(unknown[:5])}: not taken from a Dask configuration file (it may give "
                         f"scheduler-address and {allowed} only; a preload or plugin would run code when the "
                         f"client starts)")
    # distributed's own defaults first: imported inside the block, they were set by it and removed with
    # it (red team: a file with distributed.comm.timeouts ended in KeyError 'distributed', exit 3)
    distributed.Client  # noqa: B018 - the import of distributed, before the block
    with dask_config.set({k: v for k, v in flat.items() if k != "scheduler-address"}):
        return distributed.Client(flat["scheduler-address"], timeout=DASK_CONNECT_S)


def _flat_config(cfg: dict, prefix: str = "") -> dict:
    """A nested Dask configuration as {dotted key: value}, '_' in keys read as '-' (as Dask does)."""
    flat = {}
    for k, v in cfg.items():
        key = prefix + str(k).replace("_", "-")
        if isinstance(v, dict) and v:
            flat.update(_flat_config(v, key + "."))
        else:
            flat[key] = v
    return flat


def _allowed_config_key(key: str) -> bool:
    """Whether a dotted key of a --dask configuration file is one bridgegen applies."""
    return key == "scheduler-address" or any(key == a.rstrip(".") or key.startswith(a) and a.endswith(".")
                                             for a in DASK_CONFIG_ALLOWED)


def open_executor(workers: int, dask: str | None = None) -> Executor:
    """The executor for ``workers`` processes or a ``--dask`` value (see the module doc)."""
    workers = max(1, int(workers or 1))
    if dask is not None and not str(dask).strip():
        raise StudyError("--dask: empty; give a scheduler address (tcp://host:8786), a scheduler or Dask "
                         "configuration file, or 'local'")
    if dask:
        _quiet_dask()
        client, cluster = _dask_client(dask, workers)
        return Executor("dask", client, workers, cluster)
    if workers <= 1:
        return Executor("serial", None, 1)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                               initializer=worker_init, initargs=(os.getpid(),))
    return Executor("pool", pool, workers)


def in_background(fn, *args) -> Future:
    """fn(*args) started now on a daemon thread of this process; ``.result()`` waits for it.
    For work that waits on a subprocess (a compile) while this thread derives; a process that
    exits meanwhile (an error) does not wait for it."""
    fut: Future = Future()

    def run():
        if not fut.set_running_or_notify_cancel():
            return
        try:
            fut.set_result(fn(*args))
        except BaseException as exc:  # noqa: BLE001 - handed to whoever waits on the future
            fut.set_exception(exc)
    threading.Thread(target=run, name="bg-background", daemon=True).start()
    return fut
