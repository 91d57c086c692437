"""The object cache of generator/build/compile.py: each source is compiled once per content,
flags and included files; the integrator's object is shared by every model; a flag change or a
changed header never reuses an old object or library; a tampered object is rebuilt."""
import json

from conftest import NETS


def _c_files(topology):
    from generator.cli import generate_files
    from generator.runtime import abi
    name, files, _ = generate_files(str(topology), None, "c")
    files = {k: v for k, v in files.items() if "/" not in k}
    files[abi.ABI_SOURCE] = abi.abi_c_source()
    return name, files, [f"{name}.c", f"{name}_bind.c", "bg_integrator.c", abi.ABI_SOURCE]


def _objects(cache, stem):
    return sorted(p.name for p in (cache / "objects").iterdir() if p.name.rsplit("-", 1)[0] == stem)


def test_two_models_share_one_integrator_object(tmp_path, monkeypatch):
    from generator.build import compile as build
    cache = tmp_path / "cache"
    monkeypatch.setenv("BRIDGEGEN_CACHE", str(cache))
    libs = []
    for net in ("sdof.toml", "two_masses_gap.toml"):
        name, files, srcs = _c_files(NETS / net)
        libs.append(build.build_library(name, files, srcs))
    assert libs[0].path != libs[1].path and not libs[0].hit and not libs[1].hit
    assert len(_objects(cache, "bg_integrator")) == 1          # compiled once, linked twice
    assert len(_objects(cache, "sdof")) == 1 and len(_objects(cache, "two_masses_gap")) == 1
    man = json.loads((libs[1].path.parent / build.MANIFEST).read_text())
    assert man["flags"]["bg_integrator.c"][0] == "-O2"


def test_a_flag_change_never_loads_a_stale_library_or_object(tmp_path, monkeypatch):
    from generator.build import compile as build
    cache = tmp_path / "cache"
    monkeypatch.setenv("BRIDGEGEN_CACHE", str(cache))
    name, files, srcs = _c_files(NETS / "sdof.toml")
    default = build.build_library(name, files, srcs)
    plan = {s: ("-O1" if s == f"{name}.c" else "-O2", *build.OBJECT_FLAGS) for s in srcs}
    o1 = build.build_library(name, files, srcs, plan)
    assert not o1.hit and o1.path != default.path
    assert len(_objects(cache, name)) == 2 and len(_objects(cache, "bg_integrator")) == 1
    assert build.build_library(name, files, srcs, plan).path == o1.path
    # the size rule is per file: a large generated body goes to -O1, the integrator stays at -O2
    big = {**files, f"{name}.c": files[f"{name}.c"] + "/*" + "x" * build.LARGE_SOURCE_BYTES + "*/\n"}
    flags = build.source_flags(big, srcs)
    assert flags[f"{name}.c"][0] == "-O1" and flags["bg_integrator.c"][0] == "-O2"
    assert build.cache_key(big, srcs, build.find_compiler()) != build.cache_key(
        big, srcs, build.find_compiler(), {s: ("-O2", *build.OBJECT_FLAGS) for s in srcs})


def test_a_second_cache_copies_the_objects_this_process_compiled(tmp_path, monkeypatch):
    """compile.KNOWN_OBJECTS: a private cache (a test's, a second study cache) gets a verified copy
    of an object this process compiled into another cache (the integrator: about 2 s) instead of
    a compile; with the memory emptied, or the known object tampered with, it compiles again."""
    from generator.build import compile as build
    compiled = []
    orig = build._start_cc
    monkeypatch.setattr(build, "_start_cc", lambda cmd, cwd: (compiled.extend(a for a in cmd if a.endswith(".c")),
                                                              orig(cmd, cwd))[1])
    files = {"shared.c": "int shared(void) { return 40; }\n", "m.c": "int shared(void);\nint f(void) { return shared() + 2; }\n"}

    def build_in(cache):
        monkeypatch.setenv("BRIDGEGEN_CACHE", str(tmp_path / cache))
        compiled.clear()
        res = build.build_library("m", files, ["m.c", "shared.c"])
        assert build.load_library(res.path).f() == 42
        [obj] = (tmp_path / cache / "objects").glob("shared-*/shared.o")
        return res, sorted(compiled), obj

    build.KNOWN_OBJECTS.clear()
    _, first, obj1 = build_in("one")
    assert first == ["m.c", "shared.c"]
    res, second, obj2 = build_in("two")
    assert not res.hit and second == []                               # both objects copied, only the link ran
    man = json.loads((obj2.parent / build.MANIFEST).read_text())
    assert man["copied_from"] == str(obj1) and man["sha256"] == build._sha256_file(obj2)
    assert obj2.read_bytes() == obj1.read_bytes()
    build.KNOWN_OBJECTS.clear()
    assert build_in("three")[1] == ["m.c", "shared.c"]               # a fresh cache and memory: compiled
    bad = bytearray(obj1.read_bytes())
    bad[len(bad) // 2] ^= 0xFF
    obj1.write_bytes(bytes(bad))
    build.KNOWN_OBJECTS.clear()
    build.KNOWN_OBJECTS[json.loads((obj1.parent / build.MANIFEST).read_text())["key"]] = obj1    # tampered
    assert "shared.c" in build_in("four")[1]                          # not copied: compiled
    build.KNOWN_OBJECTS.clear()


def test_an_object_key_follows_the_headers_its_source_includes():
    from generator.build import compile as build
    files = {"a.c": '#include "a.h"\n#include <math.h>\nint a(void) { return A; }\n', "a.h": '#include "sub/b.h"\n',
             "sub/b.h": "#define A 1\n", "c.c": "int c(void) { return 2; }\n", "c.h": "#define C 3\n"}
    assert build.includes(files, "a.c") == ["a.c", "a.h", "sub/b.h"]
    cc = build.find_compiler()
    fl = ("-O2",)
    changed = {**files, "sub/b.h": "#define A 2\n"}
    assert build.object_key(files, "a.c", cc, fl) != build.object_key(changed, "a.c", cc, fl)
    assert build.object_key(files, "c.c", cc, fl) == build.object_key(changed, "c.c", cc, fl)
    # an include the scan cannot read (a macro) makes every file part of the key
    macro = {**files, "c.c": "#define H \"c.h\"\n#include H\nint c(void) { return C; }\n"}
    assert build.includes(macro, "c.c") is None
    assert build.object_key(macro, "c.c", cc, fl) != build.object_key({**macro, "c.h": "#define C 4\n"}, "c.c", cc, fl)


def test_a_tampered_object_is_rebuilt_not_linked(tmp_path, monkeypatch):
    from generator.build import compile as build
    cache = tmp_path / "cache"
    monkeypatch.setenv("BRIDGEGEN_CACHE", str(cache))
    files = {"m.c": "int f(void) { return 41; }\n"}
    build.build_library("m", files, ["m.c"])
    [folder] = [p for p in (cache / "objects").iterdir()]
    good = (folder / "m.o").read_bytes()
    bad = bytearray(good)
    bad[len(bad) // 2] ^= 0xFF
    bad = bytes(bad)
    (folder / "m.o").write_bytes(bad)
    res = build.build_library("m2", files, ["m.c"])      # the same object key, another library
    assert not res.hit
    now = (folder / "m.o").read_bytes()
    assert now != bad and json.loads((folder / build.MANIFEST).read_text())["sha256"] == build._sha256_file(folder / "m.o")
    assert build.load_library(res.path).f() == 41


def test_one_flag_sequence_applies_to_every_source_without_shared():
    from generator.build import compile as build
    flags = ("-O2", "-std=c99", "-fPIC", "-shared", "-fno-fast-math")
    plan = build._plan({"a.c": "", "b.c": ""}, ["a.c", "b.c"], flags)
    assert plan == {"a.c": flags[:3] + flags[4:], "b.c": flags[:3] + flags[4:]}


def test_a_study_builds_its_missing_models_on_the_pool_workers(tmp_path):
    """build_models on a two-process pool and a fresh cache: the variants are derived in the
    workers (the parent never imports sympy) and then open in the parent as cache hits."""
    import os
    import subprocess
    import sys
    from conftest import REPO, WON
    code = f"""
import sys
sys.path.insert(0, {str(REPO)!r})
from generator.build import model
from generator.common import parallel
data = open({str(WON)!r}, "rb").read()
if __name__ == "__main__":
    with parallel.open_executor(2) as ex:
        model.build_models([({str(WON)!r}, v, data) for v in ("L-C1", "L-C2")], ex)
    cms = [model.load_model({str(WON)!r}, v, data=data) for v in ("L-C1", "L-C2")]
    print("sympy" in sys.modules, all(cm.build_hit and "derive_s" not in cm.timings for cm in cms))
"""
    script = tmp_path / "build_on_pool.py"
    script.write_text(code)
    env = {**os.environ, "BRIDGEGEN_CACHE": str(tmp_path / "cache")}
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["False", "True"], r.stdout
    assert len(_objects(tmp_path / "cache", "bg_integrator")) == 1


def _build_slowly(cache: str, name: str, delay: float, q) -> None:
    """A child: build a library of its own source and the shared x.c, y.c, its compiler slow to
    start (a busy machine), after ``delay`` s."""
    import os
    import time as _t
    os.environ["BRIDGEGEN_CACHE"] = cache
    from generator.build import compile as b
    orig = b._start_cc
    b._start_cc = lambda cmd, cwd: (_t.sleep(1.0), orig(cmd, cwd))[1]
    _t.sleep(delay)
    files = {"x.c": "int x(void){return 1;}\n", "y.c": "int y(void){return 2;}\n",
             f"{name}.c": f"int {name}(void){{return 3;}}\n"}
    b.build_library(name, files, [f"{name}.c", "x.c", "y.c"])
    q.put(name)


def test_two_processes_sharing_two_objects_do_not_wait_for_each_other(tmp_path):
    """Review: a process held the lock of an object it had compiled while it waited for another
    one's, so two builds that each took one of two shared objects waited for ever (both still
    hung after 25 s); now each lock is held only while its object is made."""
    import multiprocessing as mp
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    ps = [ctx.Process(target=_build_slowly, args=(str(tmp_path / "cache"), n, d, q)) for n, d in (("ma", 0.0),
                                                                                                   ("mb", 0.5))]
    for p in ps:
        p.start()
    for p in ps:
        p.join(30)            # measured: both done in about 5 s with the fix; the old code hung
    hung = [p for p in ps if p.exitcode is None]
    for p in hung:
        p.kill()
    assert not hung and [p.exitcode for p in ps] == [0, 0]
    assert sorted(q.get(timeout=5) for _ in ps) == ["ma", "mb"]


def test_the_reference_bodies_stay_at_o2():
    """-O1 costs the reference N-L 1.05x run time (compile.py's measurement): its body (194 KiB)
    and the integrator (96 KiB) must stay below the -O1 size, which they approach as they grow."""
    from conftest import REPO
    from generator.build import compile as build
    files = {p.name: p.read_text() for p in [REPO / "generated/won2008_N_L/won2008_N_L.c",
                                             REPO / "generator/runtime/bg_integrator.c"]}
    flags = build.source_flags(files, list(files))
    assert {s: f[0] for s, f in flags.items()} == {"won2008_N_L.c": "-O2", "bg_integrator.c": "-O2"}
