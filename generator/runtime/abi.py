"""The C ABI in one table: the model's functions, the integrator's functions and its structs.

Everything that crosses the C boundary is written here once and read from here:

* :data:`MODEL_FUNCTIONS` -- the functions every generated model exports (``<model>.h``, and
  ``<model>_bg_model`` of ``<model>_bind.c``): the emitter renders their prototypes from this
  table (:func:`prototypes`; ``templates/model.h.j2`` and ``bind.c.j2`` loop over it) and
  :func:`bind_model` sets their ctypes ``argtypes``/``restype`` from the same rows;
* :data:`RUNTIME_FUNCTIONS` -- the functions of ``runtime/bg_integrator.h`` (``bg_integrate``,
  ``bg_default_options`` ...), bound by :func:`bind_runtime`; a test checks that each row's
  prototype is the header's;
* :data:`STRUCTS` -- the ctypes mirrors of ``bg_model``, ``bg_options``, ``bg_input`` and
  ``bg_result`` (field by field, in the header's order, with the header's C types: ``long`` is
  ``c_long``, ``int`` ``c_int``). :func:`abi_c_source` renders a small C unit (``bg_abi.c``,
  compiled into every library the pipeline builds, never into the generated folder) that
  exports ``sizeof``, every ``offsetof`` and every field's size as the compiler lays the structs out, and
  :func:`check_layout` compares them with the mirrors when a library is opened: a field added
  to the header and not here (or here and not there) is refused at load, naming the struct and
  the field, instead of corrupting memory.

ctypes only (no numpy): the emitter reads the table without the runtime's dependencies.
"""
from __future__ import annotations

import ctypes as C
import re
from dataclasses import dataclass
from functools import lru_cache

from ..common import resources
from ..common.defaults import HEADER
from ..common.errors import BuildError

INTEGRATOR_VERSION = HEADER["BG_INTEGRATOR_VERSION"]   # the struct layouts below are of this version
MAX_MODES = HEADER["BG_MAX_MODES"]

DP = C.POINTER(C.c_double)
IP = C.POINTER(C.c_int)
LP = C.POINTER(C.c_long)
UBP = C.POINTER(C.c_ubyte)

# C type text -> ctypes type (None: void)
CTYPES = {
    "void": None, "int": C.c_int, "long": C.c_long, "double": C.c_double, "const char *": C.c_char_p,
    "char *": C.c_char_p,
    "double *": DP, "const double *": DP, "int *": IP, "const int *": IP, "long *": LP,
}


# --- the structs of bg_integrator.h, in declaration order --------------------------------
class BGModel(C.Structure):
    _fields_ = [("nx", C.c_int), ("nd", C.c_int), ("np", C.c_int), ("nu", C.c_int), ("ng", C.c_int),
                ("ny", C.c_int), ("nsup", C.c_int), ("multi", C.c_int), ("guard_mode", IP),
                ("rhs", C.c_void_p), ("guards", C.c_void_p), ("jump", C.c_void_p),
                ("init_modes", C.c_void_p), ("outputs", C.c_void_p),
                ("y_linear", UBP), ("x_energy", UBP), ("g_linear", UBP), ("rhs_dynamic", C.c_void_p),
                ("rhs_ws", C.c_void_p), ("rhs_dynamic_ws", C.c_void_p), ("outputs_ws", C.c_void_p),
                ("nws", C.c_int), ("outputs_nl_ws", C.c_void_p)]


class BGOptions(C.Structure):
    _fields_ = [("method", C.c_int), ("t0", C.c_double), ("t1", C.c_double), ("h", C.c_double),
                ("rtol", C.c_double), ("atol", C.c_double), ("hmax", C.c_double), ("hmin", C.c_double),
                ("n_scan", C.c_int), ("max_cascade", C.c_int), ("max_steps", C.c_long),
                ("out_dt", C.c_double), ("event_tol", C.c_double), ("max_wall", C.c_double),
                ("h_floor", C.c_double), ("energy_err", C.c_int)]


class BGInput(C.Structure):
    _fields_ = [("nsamp", C.c_long), ("dt", C.c_double), ("t0", C.c_double), ("acc", DP)]


class BGResult(C.Structure):
    _fields_ = [("nsel", C.c_int), ("sel", IP), ("out_cap", C.c_long), ("out_t", DP), ("out_y", DP),
                ("peak_max", DP), ("peak_min", DP), ("t_max", DP), ("t_min", DP),
                ("ev_cap", C.c_long), ("ev_t", DP), ("ev_guard", IP), ("ev_mode_before", IP),
                ("ev_mode_after", IP), ("ev_count", LP), ("x_final", DP), ("d_final", DP), ("fail_x", DP),
                ("n_out", C.c_long), ("n_events", C.c_long), ("steps", C.c_long), ("rejected", C.c_long),
                ("rhs_calls", C.c_long), ("status", C.c_int), ("t_final", C.c_double), ("fail_t", C.c_double),
                ("fail_fn", C.c_char * 32), ("message", C.c_char * 256), ("y_final", DP),
                ("max_steps", C.c_long), ("h_last", C.c_double), ("npeak", C.c_int), ("peak_sel", IP)]


def pointer_to(a, ptype, ctype):
    """A ``ptype`` pointer to the data of the array ``a`` (keeping ``a`` alive): through the buffer
    protocol (``ctype.from_buffer``, about 2 us) when ``a`` exports a writable C-contiguous buffer
    of at least one ``ctype``, else NumPy's ``a.ctypes.data_as`` (about 12 us on the loaded
    machine: five of them were a tenth of the fixed cost of a call, issue 26). The same address
    either way."""
    try:
        return ptype(ctype.from_buffer(a))
    except (TypeError, ValueError, BufferError):     # read-only, not contiguous, or smaller than one element
        return a.ctypes.data_as(ptype)


def double_ptr(a):
    """``double *`` to the data of the float64 array ``a`` (:func:`pointer_to`)."""
    return pointer_to(a, DP, C.c_double)


def int_ptr(a):
    """``int *`` to the data of the C int array ``a`` (:func:`pointer_to`)."""
    return pointer_to(a, IP, C.c_int)


#: C struct name -> its ctypes mirror (the order is the index bg_abi.c's functions take)
STRUCTS: dict[str, type[C.Structure]] = {"bg_model": BGModel, "bg_options": BGOptions, "bg_input": BGInput,
                                         "bg_result": BGResult}

#: the element type of bg_result.ev_count (``long *``) for NumPy buffers: the header's ``long``,
#: whatever its width on this platform (``np.int_`` is not ``long`` everywhere)
EV_COUNT_CTYPE = C.c_long


# --- functions ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Function:
    """One C function: ``ret name(args)``; ``args`` as (C type, argument name)."""

    name: str                              # after the model prefix and '_' for a model function
    ret: str
    args: tuple[tuple[str, str], ...] = ()

    def prototype(self, full_name: str) -> str:
        """The C declaration, spaced as the header writes it (``const char *m_name(int kind, int i);``)."""
        def decl(ctype: str, name: str) -> str:
            return f"{ctype}{'' if ctype.endswith('*') else ' '}{name}"
        args = ", ".join(decl(t, n) for t, n in self.args) or "void"
        return f"{decl(self.ret, full_name)}({args});"

    def bind(self, f) -> None:
        """Set ``argtypes``/``restype`` of the ctypes function ``f`` from this row."""
        f.argtypes = [_ctype(t) for t, _ in self.args]
        f.restype = _ctype(self.ret)


def _ctype(text: str):
    if text in CTYPES:
        return CTYPES[text]
    base = text.replace("const ", "").rstrip(" *")
    if text.endswith("*") and base in STRUCTS:
        return C.POINTER(STRUCTS[base])
    raise KeyError(f"no ctypes type for the C type {text!r} (add it to runtime/abi.py CTYPES)")


_TXDPU = (("double", "t"), ("const double *", "x"), ("const double *", "d"), ("const double *", "p"),
          ("const double *", "u"))

#: the functions of every generated model (``<prefix>_<name>``), in the header's order
MODEL_FUNCTIONS: tuple[Function, ...] = (
    Function("abi_version", "int"),
    Function("model_hash", "const char *"),
    Function("dims", "void", tuple(("int *", n) for n in ("nx", "nd", "np", "nu", "ng", "ny"))),
    Function("name", "const char *", (("int", "kind"), ("int", "i"))),
    Function("unit", "const char *", (("int", "kind"), ("int", "i"))),
    Function("guard_mode", "int", (("int", "k"),)),
    Function("derived_params", "int", (("double *", "p"),)),
    Function("init_state", "int", (("const double *", "p"), ("double *", "x"))),
    Function("rhs", "int", _TXDPU + (("double *", "xdot"),)),
    Function("guards", "int", _TXDPU + (("double *", "g"),)),
    Function("jump", "int", (("int", "k"), ("double", "t"), ("double *", "x"), ("double *", "d"),
                             ("const double *", "p"), ("const double *", "u"))),
    Function("init_modes", "int", (("double", "t"), ("const double *", "x"), ("double *", "d"),
                                   ("const double *", "p"), ("const double *", "u"))),
    Function("outputs", "int", _TXDPU + (("double *", "y"),)),
    Function("rhs_dynamic", "int", _TXDPU + (("double *", "xdot"),)),   # since integrator version 4
    # the user parameters p[0 .. NP_USER) against the topology's domains: 0, or 1 with the reason in why
    Function("check_params", "int", (("const double *", "p"), ("char *", "why"), ("long", "n"))),
)

MODEL_FUNCTION = {f.name: f for f in MODEL_FUNCTIONS}

#: the function-pointer table of ``<model>_bind.c`` (declared there, not in the model header)
BIND_FUNCTIONS: tuple[Function, ...] = (Function("bg_model", "const bg_model *"),)

#: the integrator's functions (runtime/bg_integrator.h), names as they are
RUNTIME_FUNCTIONS: tuple[Function, ...] = (
    Function("bg_default_options", "void", (("bg_options *", "o"),)),
    Function("bg_integrate", "int", (("const bg_model *", "m"), ("const bg_options *", "o"),
                                     ("const bg_input *", "in"), ("const double *", "p"),
                                     ("const double *", "x0"), ("const double *", "d0"), ("bg_result *", "r"))),
    Function("bg_version", "int"),
    Function("bg_request_stop", "void"),
    Function("bg_clear_stop", "void"),
)

#: the functions of bg_abi.c (:func:`abi_c_source`)
LAYOUT_FUNCTIONS: tuple[Function, ...] = (
    Function("bg_abi_sizeof", "long", (("int", "which"),)),
    Function("bg_abi_offsetof", "long", (("int", "which"), ("int", "field"))),
    Function("bg_abi_fieldsize", "long", (("int", "which"), ("int", "field"))),
)
ABI_SOURCE = "bg_abi.c"


def prototypes(prefix: str, table: tuple[Function, ...] = MODEL_FUNCTIONS) -> list[str]:
    """The C prototypes of a model's functions (what ``model.h.j2`` writes)."""
    return [f.prototype(f"{prefix}_{f.name}") for f in table]


def bind_model(lib: C.CDLL, prefix: str) -> None:
    """argtypes and restype of every model function of ``lib`` (and ``<prefix>_bg_model``)."""
    for f in MODEL_FUNCTIONS:
        f.bind(getattr(lib, f"{prefix}_{f.name}"))
    getattr(lib, f"{prefix}_bg_model").restype = C.POINTER(BGModel)


def bind_runtime(lib: C.CDLL) -> None:
    """argtypes and restype of the integrator's functions of ``lib``."""
    for f in RUNTIME_FUNCTIONS:
        f.bind(getattr(lib, f.name))


# --- the layout check ---------------------------------------------------------------------
def abi_c_source() -> str:
    """``bg_abi.c``: sizeof and offsetof of every mirrored struct field, as compiled (see the
    module docstring). Field names come from the mirrors, so a field the header lacks does not
    compile and a field the mirrors lack changes the size."""
    lines = ["/* bg_abi.c - rendered by bridgegen from runtime/abi.py for the ctypes layout check. Do not edit. */",
             "#include <stddef.h>", '#include "bg_integrator.h"', ""]
    for f in LAYOUT_FUNCTIONS:
        lines.append(f.prototype(f.name))
    lines += ["", "long bg_abi_sizeof(int which)", "{", "    switch (which) {"]
    for i, s in enumerate(STRUCTS):
        lines.append(f"    case {i}: return (long)sizeof({s});")
    lines += ["    default: return -1;", "    }", "}"]
    for fn, what in (("bg_abi_offsetof", "offsetof({s}, {f})"), ("bg_abi_fieldsize", "sizeof((({s} *)0)->{f})")):
        lines += ["", f"long {fn}(int which, int field)", "{"]
        for i, (s, mirror) in enumerate(STRUCTS.items()):
            vals = ", ".join(what.format(s=s, f=name) for name, *_ in mirror._fields_)
            lines.append(f"    static const size_t v{i}[] = {{{vals}}};")
        lines.append("    switch (which) {")
        for i, mirror in enumerate(STRUCTS.values()):
            n = len(mirror._fields_)
            lines.append(f"    case {i}: return field >= 0 && field < {n} ? (long)v{i}[field] : -1;")
        lines += ["    default: return -1;", "    }", "}"]
    return "\n".join(lines) + "\n"


def layout_problems(sizeof, offsetof, fieldsize) -> list[str]:
    """Every difference between the mirrors and the C layout given by ``sizeof(i)``,
    ``offsetof(i, j)`` and ``fieldsize(i, j)`` (struct i of :data:`STRUCTS`, field j of its
    mirror): the first misplaced or mis-sized field of each struct, and its size."""
    out = []
    for i, (s, mirror) in enumerate(STRUCTS.items()):
        for j, (name, *_) in enumerate(mirror._fields_):
            desc = getattr(mirror, name)
            if offsetof(i, j) != desc.offset:
                out.append(f"{s}.{name} at offset {offsetof(i, j)} in C, {desc.offset} in the ctypes mirror")
                break
            if fieldsize(i, j) != desc.size:
                out.append(f"{s}.{name} is {fieldsize(i, j)} bytes in C, {desc.size} in the ctypes mirror")
                break
        if sizeof(i) != C.sizeof(mirror):
            out.append(f"sizeof({s}) is {sizeof(i)} in C, {C.sizeof(mirror)} in the ctypes mirror")
    return out


def check_layout(lib: C.CDLL, path) -> bool:
    """Refuse (BuildError) a library whose structs are not laid out as the mirrors; False when
    it carries no bg_abi.c (a library built outside the pipeline, e.g. by the generated
    CMakeLists.txt: not checked), True when checked."""
    try:
        fns = [getattr(lib, f.name) for f in LAYOUT_FUNCTIONS]
    except AttributeError:
        return False
    for f, fn in zip(LAYOUT_FUNCTIONS, fns):
        f.bind(fn)
    bad = layout_problems(*fns)
    if bad:
        raise BuildError(f"{path}: the C structs differ from the binding's mirrors (runtime/abi.py): "
                         + "; ".join(bad))
    return True


# --- the C runtime's numeric constants ----------------------------------------------------
@lru_cache(maxsize=1)
def c_constants() -> dict[str, str]:
    """Every numeric ``#define BG_<NAME> <number>`` of the runtime's C sources (``runtime/*.h``,
    ``runtime/*.c``), as written: the one home of the constants that the Python twin of the
    integrator (:mod:`generator.runtime.scipy_driver`) and the FMU wrappers' event rules use."""
    out: dict[str, str] = {}
    for f in sorted(resources.runtime_dir().glob("*.[ch]")):
        text = f.read_text(encoding="ascii", errors="replace")
        for name, val in re.findall(r"^#define (BG_[A-Z0-9_]+)[ \t]+([-+]?[0-9][0-9.eE+-]*)\b", text, re.M):
            out.setdefault(name, val)
    return out


def c_constant(name: str) -> float:
    """The value of one of :func:`c_constants` (an int when written as one)."""
    text = c_constants()[name]
    return int(text) if re.fullmatch(r"[-+]?[0-9]+", text) else float(text)
