"""Atomic, durable file writes.

``write_atomic(path, data)`` writes ``data`` (bytes, or text written as UTF-8 with ``\\n``
line ends) to a temporary file in the same folder (``.<name>.<random>.tmp``), flushes and
fsyncs it, renames it over ``path`` and, with ``durable=True``, fsyncs the folder so that the
rename itself survives a crash. A reader sees the old file or the new one, never a part.
Temporary files left by a killed process match :data:`TEMP_GLOB` and are removed by
:func:`clean_temp` (call it only while holding the folder's lock).
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

TEMP_GLOB = ".*.tmp"


def _umask() -> int:
    old = os.umask(0o022)
    os.umask(old)
    return old


# result files get the user's normal permissions (0644 under the usual umask), not mkstemp's 0600
FILE_MODE = 0o666 & ~_umask()


def fsync_dir(folder: str | Path) -> None:
    """fsync a folder (makes renames and creations in it durable); a no-op where unsupported."""
    try:
        fd = os.open(str(folder), os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_atomic(path: str | Path, data: bytes | str, durable: bool = True, mode: int | None = None) -> None:
    """Write ``data`` to ``path`` atomically (see the module docstring); the file gets ``mode``
    (default: the user's normal permissions, 0666 less the umask)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(data, str):
        data = data.encode("utf-8")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, FILE_MODE if mode is None else mode)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            if durable:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    if durable:
        fsync_dir(path.parent)


def clean_temp(folder: str | Path, recursive: bool = True) -> list[Path]:
    """Remove temporary files of :func:`write_atomic` (and ``tempfile.mkstemp(suffix='.tmp')``
    style leftovers named ``.*.tmp``) under ``folder``; returns what was removed."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = []
    for p in (folder.rglob(TEMP_GLOB) if recursive else folder.glob(TEMP_GLOB)):
        if p.is_file() and not p.is_symlink():
            try:
                p.unlink()
                removed.append(p)
            except OSError:
                pass
    return removed


def json_safe(obj):
    """``obj`` with every non-finite float (NaN, +-inf) replaced by None: strict JSON (Python's
    ``Infinity``/``NaN`` tokens are refused by other readers, e.g. JavaScript's JSON.parse).
    A statistic without a value (a lognormal fit with no exceedance, an output not tracked) is
    null in the file."""
    import math
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if hasattr(obj, "item") and hasattr(obj, "dtype"):      # NumPy scalars
        return json_safe(obj.item())
    return obj


def json_text(obj, **kw) -> str:
    """Strict JSON text of ``obj`` (see :func:`json_safe`), with a final newline."""
    import json
    return json.dumps(json_safe(obj), allow_nan=False, **kw) + "\n"
