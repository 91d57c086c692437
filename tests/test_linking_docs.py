"""The worked examples of docs/linking.md that are mine to keep (issue 24 item 8): "A C program"
builds against a freshly generated model and gives the native peaks bit for bit; "SciPy" runs
and its checks hold."""
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import NETS, REPO

DOC = REPO / "docs" / "linking.md"


def _block(section: str, lang: str) -> str:
    text = DOC.read_text(encoding="utf-8")
    m = re.search(rf"^## {re.escape(section)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert m, f"docs/linking.md has no '## {section}' section"
    code = re.search(rf"```{lang}\n(.*?)```", m.group(1), re.S)
    assert code, f"no {lang} block in '## {section}'"
    return code.group(1)


def test_the_sections_of_the_c_abi_and_the_event_rules_exist():
    text = DOC.read_text(encoding="utf-8")
    for h in ("## The C ABI", "## Event rules", "## A C program", "## SciPy"):
        assert h in text
    # every function of the generated header is in the ABI table
    hdr = (REPO / "templates" / "model.h.j2").read_text()
    for fn in re.findall(r"\{\{ name \}\}_([a-z_]+)\(", hdr):
        assert f"<m>_{fn}" in text, fn


@pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler (cc)")
def test_the_c_program_of_the_docs_gives_the_native_peaks_bit_for_bit(tmp_path):
    from generator.build.model import load_model
    out = tmp_path / "two_masses_gap"
    subprocess.run([sys.executable, "-m", "generator", "generate", str(NETS / "two_masses_gap.toml"), "-o", str(out),
                    "--no-compile", "-q"], cwd=tmp_path, check=True, capture_output=True,
                   env={**__import__("os").environ, "PYTHONPATH": str(REPO)})
    (tmp_path / "example.c").write_text(_block("A C program", "c"))
    cm = load_model(NETS / "two_masses_gap.toml")
    (tmp_path / "params.txt").write_text("".join(f"{v!r}\n" for v in cm.defaults().values()))
    subprocess.run(["cc", "-O2", "-std=c99", "-I", str(out), "-o", "example", "example.c", f"{out}/two_masses_gap.c",
                    f"{out}/two_masses_gap_bind.c", f"{out}/bg_integrator.c", "-lm"], cwd=tmp_path, check=True)
    lines = subprocess.run(["./example", "params.txt"], cwd=tmp_path, check=True, capture_output=True,
                           text=True).stdout.splitlines()
    n_ev, steps = (int(v) for v in re.match(r"events (\d+) steps (\d+)", lines[0]).groups())
    acc = 3.0 * np.sin(2.0 * 3.14159265358979323846 * np.arange(301) * 0.01)
    res = cm.simulate(acc, 0.01, rtol=1e-8, atol=1e-10)
    assert n_ev == sum(res.events.values()) == 10 and steps == res.stats["steps"]
    # the figures the docs quote for it are this run's (red team: the docs said 568 steps for 572)
    doc = re.search(r"\./example params\.txt\s+# events (\d+) steps (\d+)", (REPO / "docs" / "linking.md").read_text())
    assert doc and (int(doc.group(1)), int(doc.group(2))) == (n_ev, steps), doc and doc.groups()
    got = {ln.split()[0]: (float(ln.split()[1]), float(ln.split()[2])) for ln in lines[1:]}
    assert list(got) == res.output_names
    for i, n in enumerate(res.output_names):
        assert got[n] == (res.peak_max[i], res.peak_min[i]), n      # the same bg_integrate: bit-identical


def test_the_scipy_example_of_the_docs_runs(monkeypatch):
    pytest.importorskip("scipy", reason="the scipy: methods need scipy")
    monkeypatch.chdir(REPO)
    ns = {}
    exec(compile(_block("SciPy", "python"), "linking.md:SciPy", "exec"), ns)
    assert ns["lsoda"].stats["max_step"] == 0.01 and ns["lsoda"].events == ns["native"].events
