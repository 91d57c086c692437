"""The result store every ensemble command writes: fingerprints, checksums, one writer.

- :func:`fingerprint`: sha256 of the canonical JSON of everything a result depends on;
- :func:`with_checksum` / :func:`read_checked`: a stored JSON carries the sha256 of its own
  canonical content, so a truncated or edited file is detected, never used;
- :class:`FolderLock`: one run per output folder (``fcntl.flock``; the kernel drops it when
  the holder dies, so a killed run leaves no stale lock);
- :func:`log`: ``store/computed.log``, one line per stored result (whole lines only);
- :func:`failpoint`: the test hook that kills a run at seeded points of a phase.

The client process is the only writer: workers return results and this module stores them.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import signal
import sqlite3
import threading
import time
from pathlib import Path

from ..common.errors import StudyError
from ..common.io import json_text, write_atomic

LOCK_NAME = ".bridgegen-study.lock"


def sha(data: bytes | str) -> str:
    """sha256 hex digest of bytes or of a text's UTF-8 bytes."""
    return hashlib.sha256(data.encode() if isinstance(data, str) else data).hexdigest()


def canon(obj) -> bytes:
    """The canonical JSON bytes of ``obj`` (sorted keys, no spaces)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()


def fingerprint(parts) -> str:
    """sha256 of the canonical JSON of everything a result depends on."""
    return sha(canon(parts))


def with_checksum(d: dict) -> dict:
    """``d`` with ``checksum``: the sha256 of its other keys' canonical JSON."""
    d = {k: v for k, v in d.items() if k != "checksum"}
    d["checksum"] = sha(canon(d))
    return d


def checksum_ok(d) -> bool:
    return isinstance(d, dict) and "checksum" in d and \
        sha(canon({k: v for k, v in d.items() if k != "checksum"})) == d["checksum"]


def read_checked(path: Path, fp: str | None = None) -> tuple[dict | None, str]:
    """(content, '') of a stored JSON whose checksum (and fingerprint) match, else (None, why):
    :func:`read_text_checked` without the text."""
    d, _text, why = read_text_checked(path, fp)
    return d, why


def write_json(path: Path, d: dict) -> None:
    """A store file, atomically (temp file + rename, fsynced)."""
    write_atomic(path, json_text(d, indent=1))


def log(store: Path, line: str) -> None:
    """Append one line to store/computed.log (a single O_APPEND write: whole lines only)."""
    try:
        fd = os.open(str(Path(store) / "computed.log"), os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    except OSError:
        return
    try:
        os.write(fd, (line + "\n").encode())
    finally:
        os.close(fd)


_FAIL_COUNT: dict = {}


def failpoint(phase: str) -> None:
    """Test hook: with BRIDGEGEN_FAILPOINT="PHASE:N[:stop]" the runner SIGKILLs (or SIGSTOPs)
    itself at the N-th event of PHASE: 'records' (a record finished, not yet counted),
    'analyses' (a result received, not yet stored), 'aggregate' (before each table or
    summary file is written). Lets tests interrupt a study at exact, seeded points."""
    spec = os.environ.get("BRIDGEGEN_FAILPOINT")
    if not spec:
        return
    parts = spec.split(":")
    if parts[0] != phase:
        return
    _FAIL_COUNT[phase] = _FAIL_COUNT.get(phase, 0) + 1
    if _FAIL_COUNT[phase] == int(parts[1]):
        os.kill(os.getpid(), signal.SIGSTOP if parts[2:] == ["stop"] else signal.SIGKILL)


_HELD: dict = {}      # lock path -> [fd, depth]: the lock is re-entrant within one process


class FolderLock:
    """Exclusive advisory lock (fcntl.flock) on OUT/.bridgegen-study.lock, holding the PID of
    its owner; the kernel drops it when the process dies, so a killed run leaves no stale lock.
    Re-entrant within a process (the reproduce driver holds it around run_study)."""

    def __init__(self, out: Path):
        self.path = Path(out).resolve() / LOCK_NAME
        self.held = False

    def acquire(self) -> "FolderLock":
        key = str(self.path)
        if key in _HELD:
            _HELD[key][1] += 1
            self.held = True
            return self
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(key, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
        except OSError as exc:
            raise StudyError(f"{self.path.parent}: cannot use as the study's output folder ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            pid = ""
            for _ in range(50):        # the holder writes its PID right after locking
                pid = os.pread(fd, 32, 0).decode(errors="replace").strip()
                if pid:
                    break
                time.sleep(0.01)
            os.close(fd)
            raise StudyError(f"{self.path.parent}: another bridgegen study (PID {pid or 'unknown'}) is writing to "
                             f"this folder; wait for it to finish or choose another -o") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        os.fsync(fd)
        _HELD[key] = [fd, 1]
        self.held = True
        return self

    def holder(self) -> int | None:
        """PID of the process holding the lock, None if nobody does (does not take it)."""
        if str(self.path) in _HELD:
            return os.getpid()
        try:
            fd = os.open(str(self.path), os.O_RDONLY)
        except OSError:
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            fcntl.flock(fd, fcntl.LOCK_UN)
            return None
        except OSError:
            txt = os.pread(fd, 32, 0).decode(errors="replace").strip()
            return int(txt) if txt.isdigit() else -1
        finally:
            os.close(fd)

    def release(self) -> None:
        key = str(self.path)
        if self.held and key in _HELD:
            _HELD[key][1] -= 1
            if _HELD[key][1] == 0:
                os.close(_HELD.pop(key)[0])
        self.held = False

    def __enter__(self) -> "FolderLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


# ---------------------------------------------------------------------------------------
# a study's store in OUT/store: one SQLite database, store/store.sqlite, is the record
# ---------------------------------------------------------------------------------------
#
# Store format 3 (issue 23 item 4). Tables of store/store.sqlite:
#   results (fp PRIMARY KEY, task, seal, body)          a stored result
#   failed  (fp PRIMARY KEY, task, error, seal, body)   a failed analysis (its inputs and error)
#   corrupt (fp, kind, why, body)                       rows and old files found corrupt, kept
#   plan    (ord PRIMARY KEY, fp, task)                 the current plan, in task order
#   meta    (key PRIMARY KEY, value)                    'manifest': the checksummed manifest
# ``body`` is the JSON text the JSON-per-task store wrote to results/<fp>.json (the checksummed
# dict, same key order, same checksum); ``seal`` = sha256(fp + "\n" + body). Every read of a row
# checks its seal: a row whose body was edited, truncated or swapped with another fingerprint's
# is corrupt (reported, moved to ``corrupt`` and recomputed by the next run). A row enters the
# table only from the writer: a dict made by :func:`with_checksum`, or an old file whose
# checksum and fingerprint were verified, so a sealed body is one whose checksum verified.
#
# The client is the only writer (:class:`Store`): WAL, ``synchronous=FULL``, a transaction per
# batch of BATCH_ROWS rows or BATCH_SECONDS seconds (a background thread commits a batch that
# waited that long), so a batch costs one fsync of the log, not one per result, and a killed
# run loses at most its uncommitted batch, which --resume recomputes.
#
# manifest.json stays (the header other tools read), without the plan, which is in the
# database with its count and sha256 in the manifest. An old store (JSON per task under
# results/ and failed/, a manifest holding its plan, an optional index.sqlite) is read as it is
# by --status and the summaries (every file read and checked) and migrated by the next
# writing run: each file verified and entered as a row, committed, then removed.

DB_NAME = "store.sqlite"
LEGACY_INDEX = "index.sqlite"       # the fingerprint index of the JSON-per-task store (removed by migration)
BATCH_ROWS = 512                    # rows per transaction of the writer
BATCH_SECONDS = 0.25                # ... or at most this long (s) between a row and its commit
BATCH_MAX_ROWS = 10**6              # the bounds of BRIDGEGEN_STORE_BATCH's rows
BATCH_MIN_S, BATCH_MAX_S = 1e-3, 3600.0     # ... and seconds (s)
BATCH_ENV = "BRIDGEGEN_STORE_BATCH"  # "ROWS" or "ROWS:SECONDS": the writer's batch (1: a commit per result)


def batch_policy() -> tuple[int, float]:
    """(rows, seconds) of the writer's batch: BATCH_ROWS / BATCH_SECONDS, or BRIDGEGEN_STORE_BATCH
    ("ROWS" or "ROWS:SECONDS"; StudyError naming it if malformed)."""
    spec = os.environ.get(BATCH_ENV, "").strip()
    if not spec:
        return BATCH_ROWS, BATCH_SECONDS
    parts = spec.split(":")
    try:
        rows, seconds = int(parts[0]), (float(parts[1]) if len(parts) == 2 else BATCH_SECONDS)
        # bounded: 1e308 s overflowed the flusher thread's wait (OverflowError killed it), 1e-300 s spun
        if len(parts) > 2 or not 1 <= rows <= BATCH_MAX_ROWS or not BATCH_MIN_S <= seconds <= BATCH_MAX_S:
            raise ValueError
    except ValueError:
        raise StudyError(f"{BATCH_ENV}={spec!r}: expected ROWS or ROWS:SECONDS (rows 1 to {BATCH_MAX_ROWS}, "
                         f"seconds {BATCH_MIN_S:g} to {BATCH_MAX_S:g}), e.g. 512:0.25") from None
    return rows, seconds


_SCHEMA = """
CREATE TABLE IF NOT EXISTS results (fp TEXT PRIMARY KEY, task TEXT NOT NULL, seal TEXT NOT NULL, body TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS failed (fp TEXT PRIMARY KEY, task TEXT NOT NULL, error TEXT, seal TEXT NOT NULL,
                                   body TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS corrupt (fp TEXT NOT NULL, kind TEXT NOT NULL, why TEXT NOT NULL, body TEXT);
CREATE TABLE IF NOT EXISTS plan (ord INTEGER PRIMARY KEY, fp TEXT NOT NULL, task TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
"""


def study_dirs(out: Path) -> dict:
    """The files of a study's store: store/, db (store.sqlite), manifest.json, corrupt/ and the
    folders of the JSON-per-task layout (results/, failed/: read and migrated, never written)."""
    store = Path(out) / "store"
    return {"store": store, "db": store / DB_NAME, "results": store / "results", "failed": store / "failed",
            "corrupt": store / "corrupt", "manifest": store / "manifest.json", "writing": store / "writing_tables"}


def seal(fp: str, body: str) -> str:
    """The seal of a row: sha256 of its fingerprint, a newline and its JSON text."""
    return hashlib.sha256(f"{fp}\n{body}".encode()).hexdigest()


def plan_digest(pairs) -> str:
    """sha256 of a plan's ``fingerprint task`` lines, in plan order (the manifest's plan_sha256)."""
    h = hashlib.sha256()
    for fp, task in pairs:
        h.update(f"{fp} {task}\n".encode())
    return h.hexdigest()


def _full(exc: Exception) -> bool:
    return isinstance(exc, sqlite3.OperationalError) and "full" in str(exc)


def _sql_error(path: Path, exc: Exception) -> Exception:
    """SQLite's error as the project's: a full disk as OSError(ENOSPC) naming the database (the
    study's one line about it), anything else a StudyError naming the file."""
    if _full(exc):
        return OSError(errno.ENOSPC, "No space left on device", str(path))
    return StudyError(f"{path}: cannot be read as the study's store ({exc}); --resume moves it aside "
                      f"and recomputes its results")


def _reader(out: Path):
    """A read-only connection to the store's database; None if there is none (an old store, or
    not written yet); StudyError if it cannot be read."""
    p = study_dirs(out)["db"]
    if not p.is_file():
        return None
    try:
        # a file: URI, percent-encoded: a folder named with '#', '?' or '%' is that folder
        db = sqlite3.connect(p.resolve().as_uri() + "?mode=ro", uri=True)
    except sqlite3.Error as exc:
        raise _sql_error(p, exc) from None
    try:
        db.execute("PRAGMA mmap_size=17179869184")     # pages read as memory, not one read() each
        db.execute("PRAGMA cache_size=-262144")
        db.execute("SELECT count(*) FROM meta").fetchone()
        return db
    except sqlite3.Error as exc:
        db.close()
        if "no such table" in str(exc):        # created, its schema not committed yet
            return None
        raise _sql_error(p, exc) from None


def read_manifest(out: Path) -> tuple[dict | None, str]:
    """(manifest, '') of the store, from the database (the record) or, for an old store or one
    whose database cannot be read, manifest.json; (None, why) if missing or corrupt."""
    try:
        db = _reader(out)
    except StudyError:
        db = None
    if db is not None:
        try:
            row = db.execute("SELECT value FROM meta WHERE key='manifest'").fetchone()
        except sqlite3.Error:
            row = None
        finally:
            db.close()
        if row is not None:
            d = _loads(row[0])
            return (d, "") if checksum_ok(d) else (None, f"{DB_NAME} meta 'manifest': checksum mismatch")
    return read_checked(study_dirs(out)["manifest"])


def load_manifest(out: Path) -> dict | None:
    """The study store's manifest, None if missing or corrupt."""
    return read_manifest(out)[0]


def _loads(text):
    try:
        return json.loads(text)
    except (ValueError, TypeError):
        return None


def exists(out: Path) -> bool:
    """Whether OUT holds a study's store (a manifest, a database or result files of an old one)."""
    S = study_dirs(out)
    return S["manifest"].exists() or S["db"].exists() or bool(listing(S["results"]))


def any_results(folder: Path) -> bool:
    """Whether any study store under ``folder`` (itself or nested, as sensitivity and calibrate
    write them) holds a result: resumable work that a refused or interrupted command keeps."""
    for st in Path(folder).glob("**/store"):
        out = st.parent
        if listing(study_dirs(out)["results"]):
            return True
        try:
            db = _reader(out)
        except StudyError:
            return True             # a database that cannot be read is not ours to delete
        if db is not None:
            try:
                if db.execute("SELECT 1 FROM results LIMIT 1").fetchone():
                    return True
            except sqlite3.Error:
                return True
            finally:
                db.close()
    return False


def listing(folder: Path) -> dict:
    """stem -> (size, mtime_ns) of the ``*.json`` files of a store folder ({} if none); one
    directory scan, the temporary files of a killed run (dot files) left out."""
    found = {}
    try:
        it = os.scandir(folder)
    except (FileNotFoundError, NotADirectoryError):
        return found
    with it:
        for e in it:
            n = e.name
            if n.endswith(".json") and not n.startswith("."):
                try:
                    st = e.stat()
                except FileNotFoundError:
                    continue
                found[n[:-5]] = (st.st_size, st.st_mtime_ns)
    return found


def read_text_checked(path: Path, fp: str | None = None) -> tuple[dict | None, str, str]:
    """(content, its text, '') of a stored JSON file whose checksum (and fingerprint) match,
    else (None, '', why)."""
    try:
        text = Path(path).read_bytes().decode()
    except OSError as exc:
        return None, "", f"cannot read ({exc.strerror})"
    except UnicodeDecodeError:
        return None, "", "not valid JSON (truncated?)"
    d = _loads(text)
    if d is None:
        return None, "", "not valid JSON (truncated?)"
    if not isinstance(d, dict) or "checksum" not in d:
        return None, "", "no checksum"
    if not checksum_ok(d):
        return None, "", "checksum mismatch"
    if fp is not None and d.get("fingerprint") != fp:
        return None, "", "fingerprint mismatch"
    return d, text, ""


# ---------------------------------------------------------------------------------------
# the writer (the client only)
# ---------------------------------------------------------------------------------------

def _connect(path: Path):
    db = sqlite3.connect(str(path), isolation_level=None, check_same_thread=False)
    try:
        db.execute("PRAGMA journal_mode=WAL")
        db.execute("PRAGMA synchronous=FULL")        # a commit is durable: one fsync of the log per batch
        db.execute("PRAGMA cache_size=-65536")
        db.executescript(f"BEGIN;{_SCHEMA}COMMIT;")
        db.execute("SELECT count(*) FROM results").fetchone()
        return db
    except BaseException:
        db.close()
        raise


class Store:
    """The writer of store/store.sqlite: rows in batched transactions (see the layout above).
    ``put_result`` / ``put_failed`` as results come back, ``set_plan`` with the manifest,
    ``close`` commits the last batch. A database that is not SQLite (or whose header is broken)
    is moved to store/corrupt/ and started again (``moved_aside``: (where, why)); its results
    are recomputed. Thread-safe: a background thread commits a batch older than ``seconds``."""

    def __init__(self, out: Path, rows: int | None = None, seconds: float | None = None):
        self.out = Path(out)
        S = study_dirs(self.out)
        self.path, self.S = S["db"], S
        env_rows, env_seconds = batch_policy()
        self.rows = rows or env_rows
        self.seconds = seconds or env_seconds
        self.moved_aside = None
        self.lock = threading.Lock()
        self.pending, self.t_first, self.error = 0, None, None
        self.db = self._open()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._flusher, name="bridgegen-store", daemon=True)
        self._thread.start()

    def _open(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            return _connect(self.path)
        except sqlite3.OperationalError as exc:
            raise _sql_error(self.path, exc) from None
        except sqlite3.DatabaseError as exc:              # not a database, a broken header: aside, start again
            aside = self.S["corrupt"] / f"{DB_NAME}.{time.time_ns()}"
            aside.parent.mkdir(parents=True, exist_ok=True)
            for suffix in ("", "-wal", "-shm"):
                if os.path.lexists(f"{self.path}{suffix}"):
                    os.replace(f"{self.path}{suffix}", f"{aside}{suffix}")
            self.moved_aside = (str(aside.relative_to(self.out)), str(exc))
        try:
            return _connect(self.path)
        except sqlite3.Error as exc:
            raise _sql_error(self.path, exc) from None

    def _rows(self, statements) -> None:
        """One row's statements [(sql, params)] in the open batch; commits a full batch."""
        with self.lock:
            if self.error is not None:
                raise self.error
            try:
                if not self.db.in_transaction:
                    self.db.execute("BEGIN")
                    self.t_first = time.monotonic()
                for sql, params in statements:
                    self.db.execute(sql, params)
                self.pending += 1
                if self.pending >= self.rows:
                    self._commit()
            except sqlite3.Error as exc:
                raise _sql_error(self.path, exc) from None

    def _commit(self) -> None:          # with the lock held
        if self.db.in_transaction:
            self.db.execute("COMMIT")
        self.pending, self.t_first = 0, None

    def _flusher(self) -> None:
        while not self._stop.wait(self.seconds / 4):
            with self.lock:
                if self.error is None and self.t_first is not None and \
                        time.monotonic() - self.t_first >= self.seconds:
                    try:
                        self._commit()
                    except sqlite3.Error as exc:
                        self.error = _sql_error(self.path, exc)

    def put_result(self, fp: str, d: dict, text: str) -> None:
        """Store the result ``d`` (checksummed) of ``fp`` as ``text`` (its JSON); a failure
        stored for ``fp`` before goes."""
        self._rows([("INSERT OR REPLACE INTO results VALUES (?,?,?,?)", (fp, str(d.get("task", "")), seal(fp, text), text)),
                    ("DELETE FROM failed WHERE fp=?", (fp,))])

    def put_failed(self, fp: str, d: dict, text: str) -> None:
        """Store the failed analysis ``d`` (checksummed, with its error) of ``fp`` as ``text``."""
        self._rows([("INSERT OR REPLACE INTO failed VALUES (?,?,?,?,?)",
                     (fp, str(d.get("task", "")), str(d.get("error", "")), seal(fp, text), text))])

    def set_corrupt(self, fp: str, why: str) -> None:
        """Move the result row of ``fp`` to the corrupt table (kept for inspection, not used)."""
        self._rows([("INSERT INTO corrupt SELECT fp, 'result', ?, body FROM results WHERE fp=?", (why, fp)),
                    ("DELETE FROM results WHERE fp=?", (fp,))])

    def set_plan(self, header: dict, pairs: list) -> dict:
        """Replace the plan by ``pairs`` [(fp, task)] and the manifest by ``header`` with the
        plan's count and sha256, in one transaction (committed, durable); returns the manifest
        (checksummed) for manifest.json."""
        m = with_checksum({**header, "database": DB_NAME, "plan_count": len(pairs),
                           "plan_sha256": plan_digest(pairs)})
        with self.lock:
            if self.error is not None:
                raise self.error
            try:
                self._commit()
                self.db.execute("BEGIN")
                self.db.execute("DELETE FROM plan")
                self.db.executemany("INSERT INTO plan VALUES (?,?,?)", ((i, fp, t) for i, (fp, t) in enumerate(pairs)))
                self.db.execute("INSERT OR REPLACE INTO meta VALUES ('manifest', ?)", (json_text(m, indent=1),))
                self._commit()
            except sqlite3.Error as exc:
                raise _sql_error(self.path, exc) from None
        return m

    def migrate(self, in_plan) -> tuple[dict, int]:
        """Enter the result and failure files of an old store (results/, failed/) as rows:
        each read and checked, committed, then the files removed (and the old index). A file
        that does not verify goes to corrupt/ as before. Returns ({fp: (where, why)} of the
        corrupt results of the plan ``in_plan``, the number of files migrated)."""
        corrupt, done = {}, []
        for kind, folder in (("result", self.S["results"]), ("failed", self.S["failed"])):
            for fp in listing(folder):
                p = folder / f"{fp}.json"
                d, text, why = read_text_checked(p, fp if kind == "result" else None)
                if d is None:
                    self.S["corrupt"].mkdir(parents=True, exist_ok=True)
                    os.replace(p, self.S["corrupt"] / p.name)
                    if kind == "result" and fp in in_plan:
                        corrupt[fp] = (str(p.relative_to(self.out)), why)
                    continue
                if kind == "result":          # a row already there (a killed migration) wins
                    self._rows([("INSERT OR IGNORE INTO results VALUES (?,?,?,?)",
                                 (fp, str(d.get("task", "")), seal(fp, text), text))])
                else:
                    self._rows([("INSERT OR IGNORE INTO failed SELECT ?,?,?,?,? WHERE NOT EXISTS "
                                 "(SELECT 1 FROM results WHERE fp=?)",
                                 (fp, str(d.get("task", "")), str(d.get("error", "")), seal(fp, text), text, fp))])
                done.append(p)
        self.flush()
        for p in done:
            p.unlink()
        for folder in (self.S["results"], self.S["failed"]):
            with contextlib.suppress(OSError):
                folder.rmdir()
        for suffix in ("", "-wal", "-shm"):
            with contextlib.suppress(OSError):
                os.unlink(self.S["store"] / f"{LEGACY_INDEX}{suffix}")
        return corrupt, len(done)

    def flush(self) -> None:
        """Commit the open batch (durable when this returns)."""
        with self.lock:
            if self.error is not None:
                raise self.error
            try:
                self._commit()
            except sqlite3.Error as exc:
                raise _sql_error(self.path, exc) from None

    def close(self, quiet: bool = False) -> None:
        """Commit the last batch and close; ``quiet``: on the way out of an error, commit what
        can be committed and raise nothing."""
        if self.db is None:
            return
        self._stop.set()
        self._thread.join()
        try:
            self.flush()
        except (OSError, StudyError):
            if not quiet:
                raise
        finally:
            with contextlib.suppress(sqlite3.Error):
                # back to a rollback journal: the log checkpointed and removed, so that readers
                # (read-only) leave no -wal/-shm files behind; the next writer turns WAL on again
                if not self.db.in_transaction:
                    self.db.execute("PRAGMA journal_mode=DELETE")
            with contextlib.suppress(sqlite3.Error):
                self.db.close()
            self.db = None


# ---------------------------------------------------------------------------------------
# readers: the resume scan, --status, the summaries (one query each, streamed in plan order)
# ---------------------------------------------------------------------------------------

def _stored_plan(out: Path, db):
    """(fp, task) of the stored plan in order: the database's (its sha256 checked against the
    manifest's at the end, StudyError if it differs) or an old store's manifest.json."""
    m = load_manifest(out)
    if db is None or m is None or "plan_sha256" not in m:
        yield from (m or {}).get("plan", {}).items()        # an old store: the plan is in manifest.json
        return
    h = hashlib.sha256()
    cur = db.execute("SELECT fp, task FROM plan ORDER BY ord")
    while rows := cur.fetchmany(8192):
        h.update("".join(f"{fp} {task}\n" for fp, task in rows).encode())
        yield from rows
    if h.hexdigest() != m["plan_sha256"]:
        raise StudyError(f"{study_dirs(out)['db']}: the plan does not match the manifest's plan_sha256 (the "
                         f"database is corrupt); --resume writes it again")


def plan_of(out: Path) -> dict:
    """fingerprint -> task id of the last plan written to the store (the database's plan, or an
    old store's manifest.json); {} if none can be read."""
    try:
        db = _reader(out)
    except StudyError:
        return {}
    try:
        return dict(_stored_plan(out, db))
    except (StudyError, sqlite3.Error):
        return {}
    finally:
        if db is not None:
            db.close()


def _walk(out: Path, fps):
    """(fp, task, seal, body) of every fingerprint of the plan, in plan order, from one query
    joining the plan (``fps``, a list, or None: the stored plan, its sha256 checked) with the
    result rows; seal and body None where there is no row (or no database)."""
    out = Path(out)
    db = _reader(out)
    m = load_manifest(out) if fps is None else None
    tasks = None
    if fps is None and (db is None or m is None or "plan_sha256" not in m):
        tasks = dict(_stored_plan(out, None))
        fps = list(tasks)
    if db is None:
        for fp in fps:
            yield fp, (tasks or {}).get(fp), None, None
        return
    p = study_dirs(out)["db"]
    try:
        if fps is not None:
            db.execute("CREATE TEMP TABLE want (ord INTEGER PRIMARY KEY, fp TEXT NOT NULL, task TEXT)")
            db.executemany("INSERT INTO temp.want VALUES (?,?,?)",
                           ((i, fp, (tasks or {}).get(fp)) for i, fp in enumerate(fps)))
            src = "temp.want"
        else:
            src = "main.plan"
        rows = db.execute(f"SELECT w.fp, w.task, r.seal, r.body FROM {src} w LEFT JOIN results r ON r.fp = w.fp "
                          f"ORDER BY w.ord")
        h = hashlib.sha256() if src == "main.plan" else None
        for row in rows:
            if h is not None:
                h.update(f"{row[0]} {row[1]}\n".encode())
            yield row
        if h is not None and h.hexdigest() != m["plan_sha256"]:
            raise StudyError(f"{p}: the plan does not match the manifest's plan_sha256 (the database is corrupt); "
                             f"--resume writes it again")
    except sqlite3.Error as exc:
        raise _sql_error(p, exc) from None
    finally:
        db.close()


def _why_row(fp: str, body) -> str:
    """Why a row whose seal does not match is corrupt (its body parsed and checked)."""
    d = _loads(body)
    if not isinstance(d, dict):
        return "not valid JSON (truncated?)"
    if not checksum_ok(d):
        return "checksum mismatch"
    return "fingerprint mismatch" if d.get("fingerprint") != fp else "seal mismatch"


def _rows_state(out: Path, db) -> tuple[set, dict, dict]:
    """(fps of the result rows whose seal verifies, {fp: why} of those that do not, {fp: error or
    None} of the failure rows): one sequential pass over each table (no index lookups)."""
    good, bad, failed = set(), {}, {}
    if db is None:
        return good, bad, failed
    for fp, s, body in db.execute("SELECT fp, seal, body FROM results"):
        if s == seal(fp, body):
            good.add(fp)
        else:
            bad[fp] = _why_row(fp, body)
    for fp, err, s, body in db.execute("SELECT fp, error, seal, body FROM failed"):
        failed[fp] = err if s == seal(fp, body) else None
    return good, bad, failed


def scan(out: Path, fps=None) -> dict:
    """The state of the plan's fingerprints (``fps``, default the stored plan) in the store of
    OUT: ``done`` (fps whose row's seal, or old file's checksum, verifies), ``corrupt`` ({fp:
    why}), ``where`` ({fp: the row or file found corrupt}), ``failed`` ({fp: error, None if
    unreadable}), ``missing``, ``tasks`` ({fp: task id} of all but the done, where known),
    ``planned`` and ``stale`` (the number of stored results of no plan entry). One sequential
    pass over the rows and one over the plan; an old store's files (results/, failed/) are read
    and checked."""
    out = Path(out)
    S = study_dirs(out)
    res, fail = listing(S["results"]), listing(S["failed"])
    st = {"done": [], "corrupt": {}, "where": {}, "failed": {}, "missing": [], "tasks": {}, "planned": 0}
    db = _reader(out)
    try:
        good, bad, failed = _rows_state(out, db)
        plan = _stored_plan(out, db) if fps is None else ((fp, None) for fp in fps)
        in_plan = 0
        for fp, task in plan:
            st["planned"] += 1
            if fp in good:
                st["done"].append(fp)
                in_plan += 1
                continue
            if fp in bad:
                st["corrupt"][fp], st["where"][fp] = bad[fp], f"store/{DB_NAME} results {fp}"
                in_plan += 1
            elif fp in res:
                d, why = read_checked(S["results"] / f"{fp}.json", fp)
                res.pop(fp)
                if d is not None:
                    st["done"].append(fp)
                    continue
                st["corrupt"][fp], st["where"][fp] = why, f"store/results/{fp}.json"
            elif fp in failed:
                st["failed"][fp] = failed[fp]
            elif fp in fail:
                d, _ = read_checked(S["failed"] / f"{fp}.json")
                st["failed"][fp] = None if d is None else d.get("error")
            else:
                st["missing"].append(fp)
            st["tasks"][fp] = task
    except sqlite3.Error as exc:
        raise _sql_error(S["db"], exc) from None
    finally:
        if db is not None:
            db.close()
    # stale: rows and old files of no plan entry (an old file whose row exists counts once)
    st["stale"] = len(good) + len(bad) - in_plan + sum(1 for fp in res if fp not in good and fp not in bad)
    return st


def iter_results(out: Path, tasks: list | None = None):
    """The valid stored results of the study's current plan, one at a time, in task order
    (variant, level, record); ``tasks`` defaults to the stored plan. Streamed from one query
    in plan order; each row's seal (an old file's checksum and fingerprint) checked, a row that
    does not verify left out (as a corrupt file was)."""
    S = study_dirs(Path(out))
    res = listing(S["results"])
    for fp, _, rs, rb in _walk(out, [t["fingerprint"] for t in tasks] if tasks is not None else None):
        if rs is not None:
            if rs == seal(fp, rb):
                d = json.loads(rb)
                if d.get("fingerprint") == fp:
                    yield d
        elif fp in res:
            d, _ = read_checked(S["results"] / f"{fp}.json", fp)
            if d is not None:
                yield d


def load_results(out: Path, tasks: list | None = None) -> list[dict]:
    """:func:`iter_results` as a list."""
    return list(iter_results(out, tasks))


def iter_failed(out: Path, tasks: list | None = None):
    """The stored failures (checked) of the plan's fingerprints (``tasks``, default the stored
    plan) that have no valid result, in plan order. Failures are few: the failed rows are read
    first, the plan only if there are any."""
    out = Path(out)
    S = study_dirs(out)
    res, files = listing(S["results"]), listing(S["failed"])
    db = _reader(out)
    try:
        rows = {} if db is None else {fp: body for fp, s, body in db.execute("SELECT fp, seal, body FROM failed")
                                      if s == seal(fp, body)}
        if not rows and not files:
            return
        fps = [t["fingerprint"] for t in tasks] if tasks is not None else [fp for fp, _ in _stored_plan(out, db)]
        for fp in fps:
            if fp not in rows and fp not in files:
                continue
            r = None if db is None else db.execute("SELECT seal, body FROM results WHERE fp=?", (fp,)).fetchone()
            if (r is not None and r[0] == seal(fp, r[1])) or \
                    (r is None and fp in res and read_checked(S["results"] / f"{fp}.json", fp)[0] is not None):
                continue                # a result came later: the failure is history
            if fp in rows:
                yield json.loads(rows[fp])
            else:
                d, _ = read_checked(S["failed"] / f"{fp}.json")
                if d is not None:
                    yield d
    except sqlite3.Error as exc:
        raise _sql_error(S["db"], exc) from None
    finally:
        if db is not None:
            db.close()


def stored(out: Path, kind: str = "result") -> dict:
    """fingerprint -> dict of every stored ``kind`` ('result' or 'failed') that verifies, of any
    plan (rows and an old store's files)."""
    S = study_dirs(Path(out))
    folder = S["results" if kind == "result" else "failed"]
    found = {}
    for fp in listing(folder):
        d, _ = read_checked(folder / f"{fp}.json", fp if kind == "result" else None)
        if d is not None:
            found[fp] = d
    db = _reader(out)
    if db is not None:
        try:
            for fp, s, body in db.execute(f"SELECT fp, seal, body FROM {'results' if kind == 'result' else 'failed'}"):
                if s == seal(fp, body):
                    found[fp] = json.loads(body)
        except sqlite3.Error as exc:
            raise _sql_error(S["db"], exc) from None
        finally:
            db.close()
    return found


def count_done(out: Path, fps: list) -> int:
    """How many of ``fps`` have a valid stored result."""
    return len(scan(out, fps)["done"]) if fps else 0
