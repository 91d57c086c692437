"""Exception types of bridgegen.

Every error a user can cause by bad input is one of these; the CLI catches them once and
prints a single line (exit code 2) with no traceback.
"""
from __future__ import annotations


class BridgegenError(Exception):
    """Base class: an error with a one-line user-facing message."""


class TopologyError(BridgegenError):
    """A topology (or study) description is invalid.

    The message names the file, the key (dotted path, with the line where tomllib gives it)
    and what is wrong.
    """

    def __init__(self, message: str, file: str | None = None, key: str | None = None):
        self.file = file
        self.key = key
        self.problem = message
        where = []
        if file:
            where.append(str(file))
        if key:
            where.append(f"key '{key}'")
        prefix = ": ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class RecordError(BridgegenError):
    """A ground-motion record file is malformed (message names file and line)."""


class BuildError(BridgegenError):
    """Compilation of generated code failed; carries the compiler's message and build dir."""

    def __init__(self, message: str, build_dir: str | None = None, compiler_output: str = ""):
        self.build_dir = build_dir
        self.compiler_output = compiler_output
        super().__init__(message)


class IntegrationError(BridgegenError):
    """Numerical failure: non-finite state, step-size collapse, event cascade.

    Carries the time, the state and the function that failed.
    """

    def __init__(self, message: str, t: float | None = None, state=None, function: str = ""):
        self.t = t
        self.state = state
        self.function = function
        super().__init__(message)


class StudyError(BridgegenError):
    """A study could not be set up or run."""


class Interrupted(BridgegenError):
    """The user interrupted a run (SIGINT / Ctrl-C); the CLI prints one line and exits 130.

    Carries the simulated time reached (s) when raised by an integration.
    """

    exit_code = 130

    def __init__(self, message: str = "interrupted", t: float | None = None):
        self.t = t
        super().__init__(message)


class SupportDriftWarning(UserWarning):
    """A multi-support record whose supports' ground motions end with velocities or displacements
    apart (an uncorrected baseline: the elements between the supports are stretched by it)."""


def printable(text: str) -> str:
    """``text`` with every character that is not printable (a control character, the ESC of an
    ANSI sequence that would drive the terminal, a NUL) written as its escape: a message or a
    report quotes strings of files that may come from someone else (red team Q: a BEL and an
    ANSI colour of a TOML title and law type reached the terminal)."""
    return "".join(ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii") for ch in str(text))
