"""Ground-motion record files.

* two-column text: time (s), acceleration (m/s^2); ``#`` comments; uniform sampling
* PEER NGA ``.AT2``: four header lines (the fourth gives ``NPTS`` and ``DT``), then
  accelerations in g, any number per line
* multi-column text for multi-support input: time, then one acceleration column (m/s^2)
  per support, with an optional header line ``# t A1 P1 P2 A2`` naming the supports

Errors name the file and the line and say what was expected (:class:`RecordError`).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import RecordError

G = 9.81


@dataclass
class Record:
    """A uniformly sampled ground-acceleration record: ``acc`` (m/s^2), shape (n,) or
    (n, supports); ``dt`` (s); ``t0`` (s)."""

    acc: np.ndarray
    dt: float
    t0: float = 0.0
    name: str = ""
    supports: list[str] = field(default_factory=list)

    @property
    def n(self) -> int:
        return self.acc.shape[0]

    @property
    def duration(self) -> float:
        return (self.n - 1) * self.dt

    @property
    def time(self) -> np.ndarray:
        return self.t0 + self.dt * np.arange(self.n)

    @property
    def pga(self) -> float:
        return float(np.max(np.abs(self.acc)))

    def scaled_to_pga(self, pga_g: float) -> "Record":
        """Scale to a peak ground acceleration given in g."""
        if not pga_g > 0:
            raise RecordError(f"{self.name}: PGA must be positive, got {pga_g}")
        s = pga_g * G / self.pga
        return Record(self.acc * s, self.dt, self.t0, self.name, list(self.supports))

    def scaled_to_spectral(self, period: float, sa_target: float, damping: float = 0.05) -> "Record":
        """Scale so that the pseudo-spectral acceleration at ``period`` (s) equals ``sa_target`` (m/s^2)."""
        from .spectra import response_spectrum
        acc = self.acc if self.acc.ndim == 1 else self.acc[:, 0]
        sa = response_spectrum(acc, self.dt, np.array([period]), damping)["psa"][0]
        return Record(self.acc * (sa_target / sa), self.dt, self.t0, self.name, list(self.supports))


def _uniform(path: str, t: np.ndarray, lines: list[int]) -> float:
    if len(t) < 2:
        raise RecordError(f"{path}: fewer than two samples")
    d = np.diff(t)
    dt = float(d[0])
    if not dt > 0:
        raise RecordError(f"{path}: line {lines[1]}: time must increase")
    bad = np.nonzero(np.abs(d - dt) > 1e-6 * dt + 1e-9)[0]
    if len(bad):
        i = int(bad[0]) + 1
        raise RecordError(f"{path}: line {lines[i]}: non-uniform time step ({float(d[i - 1])!r} s, "
                          f"expected {dt!r} s)")
    return float((t[-1] - t[0]) / (len(t) - 1))


def read_text(path: str | Path, columns: int | None = None) -> Record:
    """Two-column (or multi-column) text record."""
    path = str(path)
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise RecordError(f"{path}: cannot read: {exc.strerror}") from None
    fast = _read_text_fast(path, text, columns)
    if fast is not None:
        return fast
    return _read_text_checked(path, text, columns)


def _header_names(text: str) -> list[str]:
    """Support names of a multi-column record, from a header line '# t A1 P1 ...'."""
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("#"):
            parts = s[1:].split()
            if parts and parts[0] == "t" and len(parts) > 2:
                return parts[1:]
    return []


def _read_text_fast(path: str, text: str, columns: int | None) -> Record | None:
    """NumPy parse of a well-formed file (the common case); None sends it to the checked parser,
    which finds and reports the first bad line."""
    import io
    import warnings
    names = _header_names(text)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            arr = np.loadtxt(io.StringIO(text), comments="#", ndmin=2)
    except (ValueError, Warning):
        return None
    if arr.shape[0] < 2 or arr.shape[1] < 2 or (columns and arr.shape[1] != columns) or not np.all(np.isfinite(arr)):
        return None
    d = np.diff(arr[:, 0])
    if not d[0] > 0 or np.any(np.abs(d - d[0]) > 1e-6 * d[0] + 1e-9):
        return None
    dt = float((arr[-1, 0] - arr[0, 0]) / (arr.shape[0] - 1))
    acc = arr[:, 1] if arr.shape[1] == 2 else arr[:, 1:]
    return Record(np.ascontiguousarray(acc), dt, float(arr[0, 0]), Path(path).stem, names)


def _read_text_checked(path: str, text: str, columns: int | None) -> Record:
    rows, lines, names = [], [], _header_names(text)
    for ln, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = re.split(r"[,\s]+", s)
        try:
            vals = [float(v) for v in parts if v]
        except ValueError:
            raise RecordError(f"{path}: line {ln}: expected numbers (time s, acceleration m/s^2), got '{s[:40]}'") from None
        want = columns or (len(rows[0]) if rows else len(vals))
        if len(vals) != want or len(vals) < 2:
            raise RecordError(f"{path}: line {ln}: expected {max(want, 2)} columns (time s, acceleration m/s^2"
                              f"{' per support' if want > 2 else ''}), got {len(vals)}")
        if not all(np.isfinite(vals)):
            raise RecordError(f"{path}: line {ln}: non-finite value")
        rows.append(vals)
        lines.append(ln)
    if not rows:
        raise RecordError(f"{path}: no data lines")
    arr = np.array(rows)
    dt = _uniform(path, arr[:, 0], lines)
    acc = arr[:, 1] if arr.shape[1] == 2 else arr[:, 1:]
    return Record(np.ascontiguousarray(acc), dt, float(arr[0, 0]), Path(path).stem, names)


def read_at2(path: str | Path) -> Record:
    """PEER NGA .AT2 record (accelerations in g, converted to m/s^2)."""
    path = str(path)
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as exc:
        raise RecordError(f"{path}: cannot read: {exc.strerror}") from None
    if len(lines) < 5:
        raise RecordError(f"{path}: line {len(lines) + 1}: an AT2 file has four header lines and then data")
    hdr = lines[3]
    m_n = re.search(r"NPTS\s*=\s*(\d+)", hdr, re.I)
    m_dt = re.search(r"DT\s*=\s*([0-9.eE+-]+)", hdr, re.I)
    if not (m_n and m_dt):
        nums = re.findall(r"[0-9.eE+-]+", hdr)
        if len(nums) >= 2:
            npts, dt = int(float(nums[0])), float(nums[1])
        else:
            raise RecordError(f"{path}: line 4: expected 'NPTS= n, DT= dt' in the header")
    else:
        npts, dt = int(m_n.group(1)), float(m_dt.group(1))
    if not dt > 0:
        raise RecordError(f"{path}: line 4: DT must be positive")
    vals = []
    for ln, line in enumerate(lines[4:], 5):
        for tok in line.split():
            try:
                vals.append(float(tok))
            except ValueError:
                raise RecordError(f"{path}: line {ln}: expected accelerations in g, got '{tok[:20]}'") from None
    if len(vals) < npts:
        raise RecordError(f"{path}: line {len(lines)}: header says NPTS={npts} but the file has {len(vals)} values")
    return Record(np.array(vals[:npts]) * G, dt, 0.0, Path(path).stem)


def read_record(path: str | Path) -> Record:
    """Read a record file by its extension (.AT2 is PEER; anything else is text)."""
    p = Path(path)
    if not p.exists():
        raise RecordError(f"{path}: file not found")
    if p.suffix.lower() == ".at2":
        return read_at2(p)
    return read_text(p)


def write_text(path: str | Path, rec: Record, header: str = "") -> None:
    """Two-column (or multi-column) text, atomically."""
    from ..emit_c import write_atomic
    t = rec.time
    acc = rec.acc if rec.acc.ndim == 2 else rec.acc[:, None]
    out = []
    if header:
        out += [f"# {h}" for h in header.splitlines()]
    if acc.shape[1] > 1 and rec.supports:
        out.append("# t " + " ".join(rec.supports))
    else:
        out.append("# time (s)  acceleration (m/s^2)")
    for i in range(rec.n):
        out.append(" ".join([f"{t[i]:.6f}"] + [repr(float(v)) for v in acc[i]]))
    write_atomic(Path(path), "\n".join(out) + "\n")


def write_at2(path: str | Path, rec: Record, title: str = "bridgegen record") -> None:
    from ..emit_c import write_atomic
    acc = (rec.acc if rec.acc.ndim == 1 else rec.acc[:, 0]) / G
    lines = ["PEER NGA STRONG MOTION DATABASE RECORD (written by bridgegen)", title,
             "ACCELERATION TIME SERIES IN UNITS OF G", f"NPTS= {rec.n}, DT= {rec.dt:.6f} SEC"]
    for i in range(0, len(acc), 5):
        lines.append("  ".join(f"{v: .7E}" for v in acc[i:i + 5]))
    write_atomic(Path(path), "\n".join(lines) + "\n")
