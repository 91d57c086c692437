"""Ground motions: response spectra, design spectra, SIMQKE suites, record files."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO, write
from generator.common.errors import RecordError
from generator.motions import records, simqke, spectra


def test_nigam_jennings_against_tight_ode_integration():
    from scipy.integrate import solve_ivp
    rng = np.random.default_rng(5)
    dt = 0.01
    t = np.arange(0, 4 + dt / 2, dt)
    acc = np.convolve(rng.normal(0, 1, len(t)), np.ones(5) / 5, mode="same") * 3.0
    periods = np.geomspace(0.02, 5.0, 7)
    rs = spectra.response_spectrum(acc, dt, periods, 0.05)

    def turn(tt, y):
        return y[1]
    for k, T in enumerate(periods):
        w = 2 * math.pi / T
        # one solve per sample interval, where the input is linear and the solution smooth: one
        # solve over the whole record met a kink of the input at every sample and cost 3x the
        # steps (8.2 s against 2.7 s CPU, the same error)
        y, sd = np.zeros(2), 0.0
        for i in range(len(t) - 1):
            a0, slope, ti = acc[i], (acc[i + 1] - acc[i]) / dt, t[i]

            def f(tt, y):
                return [y[1], -(a0 + slope * (tt - ti)) - 2 * 0.05 * w * y[1] - w * w * y[0]]
            sol = solve_ivp(f, (ti, t[i + 1]), y, method="DOP853", rtol=1e-12, atol=1e-14, events=turn,
                            max_step=T / 20)
            if sol.y_events[0].size:
                sd = max(sd, np.max(np.abs(sol.y_events[0][:, 0])))
            y = sol.y[:, -1]
        sd = max(sd, abs(y[0]))
        assert rs["sd"][k] == pytest.approx(sd, rel=5e-8), T        # measured <= 5.2e-9 (T = 0.05 s)


def test_nigam_jennings_is_exact_for_piecewise_linear_input_at_any_step():
    rng = np.random.default_rng(2)
    dt = 0.02
    acc = rng.normal(0, 2, 400)
    T = np.array([0.5, 1.0, 2.0])
    coarse = spectra.response_spectrum(acc, dt, T)
    # the same piecewise-linear signal sampled 4x finer: the recursion must give the same response
    fine = np.interp(np.arange((len(acc) - 1) * 4 + 1) / 4, np.arange(len(acc)), acc)
    f4 = spectra.response_spectrum(fine, dt / 4, T)
    np.testing.assert_allclose(f4["sd"], coarse["sd"], rtol=1e-6)
    # C kernel and NumPy fallback agree to round-off
    npy = spectra.response_spectrum(acc, dt, T, backend="numpy")
    np.testing.assert_allclose(npy["sd"], coarse["sd"], rtol=1e-10)


def test_spectrum_kernel_paths_give_the_same_bits():
    # the portable C loop and the AVX2 loop (where the CPU has it) do the same IEEE operations in
    # the same order, and skipping a refinement that cannot beat the running maximum changes
    # nothing: the results must agree to the last bit, with and without sv / sa_abs
    rng = np.random.default_rng(11)
    dt = 0.01
    n = 1500
    acc = np.convolve(rng.normal(0, 2, n), np.ones(3) / 3, mode="same") * np.linspace(0, 1, n) ** 2
    T = np.geomspace(0.01, 5.0, 137)   # 1 to 16 sub-steps, groups that do not fill the lanes
    if not spectra.simd_available():
        pytest.skip("no AVX2 on this CPU: 'c' is the portable loop, the bit-identity would compare it with itself")
    for zeta in (0.0, 0.05, 0.2):
        port = spectra.response_spectrum(acc, dt, T, zeta, backend="c-portable")
        fast = spectra.response_spectrum(acc, dt, T, zeta, backend="c")
        sd = spectra.response_spectrum(acc, dt, T, zeta, backend="c", sd_only=True)
        for k in ("sd", "sv", "psa", "sa_abs"):
            assert port[k].tobytes() == fast[k].tobytes(), (zeta, k)
        assert sd["sd"].tobytes() == port["sd"].tobytes() and set(sd) == {"sd", "psa"}
    # against the independent NumPy loop, which refines every crossing (measured 2.2e-14 relative)
    short, Ts = acc[:400], T[T >= 0.02]
    port = spectra.response_spectrum(short, dt, Ts, 0.05, backend="c")
    npy = spectra.response_spectrum(short, dt, Ts, 0.05, backend="numpy")
    for k in ("sd", "sv", "sa_abs"):
        np.testing.assert_allclose(port[k], npy[k], rtol=2e-13)


def test_moct2005_ordinates():
    g = 9.81
    s = spectra.moct2005(0.3, "I")
    # plateau 2.5 A, corner T_c = (0.48 S)^1.5 = 0.3326 s, ramp from A at T = 0 to 2.5 A at 0.2 T_c
    Tc = 0.48**1.5
    assert s.sa(0.0) == pytest.approx(0.3 * g)
    assert s.sa(0.2 * Tc) == pytest.approx(0.75 * g, rel=1e-9)
    assert s.sa(0.25) == pytest.approx(0.75 * g)
    assert s.sa(1.0) == pytest.approx(1.2 * 0.3 * g)
    assert s.sa(2.0) == pytest.approx(1.2 * 0.3 / 2 ** (2 / 3) * g)
    assert s.sa(5.0) == pytest.approx(3 * 0.3 / 5 ** (4 / 3) * g)
    s3 = spectra.moct2005(0.4, "III")   # soil III, A >= 0.3: cap 2.0 A
    assert s3.sa(0.4) == pytest.approx(2.0 * 0.4 * g)
    assert s3.sa(2.0) == pytest.approx(1.2 * 0.4 * 1.5 / 2 ** (2 / 3) * g)


def test_eurocode8_and_asce7_ordinates():
    g = 9.81
    e = spectra.eurocode8(0.25, "C", 1)
    S, TB, TC, TD = 1.15, 0.2, 0.6, 2.0
    assert e.sa(0.0) == pytest.approx(0.25 * g * S)
    assert e.sa(TB) == pytest.approx(2.5 * 0.25 * g * S)
    assert e.sa(TC) == pytest.approx(2.5 * 0.25 * g * S)
    assert e.sa(TD) == pytest.approx(2.5 * 0.25 * g * S * TC / TD)
    assert e.sa(3.0) == pytest.approx(2.5 * 0.25 * g * S * TC * TD / 9.0)
    e2 = spectra.eurocode8(0.25, "D", 2, damping=0.10)
    eta = math.sqrt(10 / 15)
    assert e2.sa(0.2) == pytest.approx(2.5 * 0.25 * g * 1.8 * eta)
    a = spectra.asce7(1.0, 0.6, 8.0)
    assert a.sa(0.0) == pytest.approx(0.4 * g)
    assert a.sa(0.12) == pytest.approx(1.0 * g)      # T0 = 0.2 SD1/SDS
    assert a.sa(0.6) == pytest.approx(1.0 * g)       # TS
    assert a.sa(1.2) == pytest.approx(0.5 * g)
    assert a.sa(10.0) == pytest.approx(0.6 * 8 / 100 * g)


PGAS = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]


@pytest.mark.parametrize("pga", PGAS)
def test_simqke_suite_is_compatible(pga):
    spec = spectra.moct2005(pga, "I")
    seeds = [int(1000 * pga) + i for i in range(10)]
    suite = simqke.suite(spec, seeds)
    recs = [r for r, _ in suite]
    comp = simqke.compatibility(recs, spec, band=(0.05, 4.0))
    for r, pr in zip(recs, comp["records"]):
        assert pr["pga_ratio"] == pytest.approx(1.0, abs=1e-3)
        assert pr["min_ratio"] >= 0.90, (r.name, pr["min_ratio"])
        assert abs(pr["final_velocity"]) < 1e-6 * pr["peak_velocity"]
        assert abs(pr["final_displacement"]) < 1e-6 * pr["peak_displacement"]
    assert comp["suite_mean_min_ratio"] >= 1.0
    assert comp["project_ok"] and comp["en1998"]["mean_pga_ok"]


def test_simqke_is_reproducible_bit_for_bit():
    spec = spectra.moct2005(0.3, "I")
    a, _ = simqke.generate(spec, 42)
    b, _ = simqke.generate(spec, 42)
    c, _ = simqke.generate(spec, 43)
    assert a.acc.tobytes() == b.acc.tobytes()
    assert a.acc.tobytes() != c.acc.tobytes()


def test_simqke_level_update_needs_fewer_spectra_than_the_ratio_update():
    # issue 15: the shape + level update reaches the same acceptance rules with about half the
    # response spectra (measured over seeds 20-29: 128 vs 263); the ratio update is kept to
    # reproduce older records, and an unknown update is refused
    spec = spectra.moct2005(0.3, "I")
    n = {u: [simqke.generate(spec, s, simqke.SimqkeOptions(update=u))[1]["spectra"] for s in range(20, 30)]
         for u in ("level", "ratio")}
    assert sum(n["level"]) < 0.7 * sum(n["ratio"]), n
    assert max(n["level"]) <= 30, n    # no record needed a second attempt
    with pytest.raises(ValueError, match="unknown SIMQKE update 'fast'"):
        simqke.generate(spec, 1, simqke.SimqkeOptions(update="fast"))


@pytest.mark.parametrize("env", ["compound", "trapezoidal", "exponential"])
def test_envelopes(env):
    o = simqke.SimqkeOptions(envelope=env)
    t = np.linspace(0, 20, 2001)
    I = simqke.envelope(t, o)
    assert I[0] == pytest.approx(0.0, abs=1e-12) and 0.99 < I.max() <= 1.0 + 1e-12
    if env == "compound":
        assert I[-1] == pytest.approx(0.05)


def test_baseline_correction_is_exact():
    rng = np.random.default_rng(0)
    a = rng.normal(0, 1, 1001) + 0.3
    b = simqke.baseline_correct(a, 0.01)
    v, d, vm, dm = simqke.final_velocity_displacement(b, 0.01)
    assert abs(v) < 1e-12 * vm and abs(d) < 1e-12 * dm


def test_record_round_trips(tmp_path):
    spec = spectra.moct2005(0.2, "I")
    rec, _ = simqke.generate(spec, 3)
    records.write_text(tmp_path / "r.txt", rec)
    records.write_at2(tmp_path / "r.AT2", rec)
    r1 = records.read_record(tmp_path / "r.txt")
    r2 = records.read_record(tmp_path / "r.AT2")
    assert r1.dt == pytest.approx(0.01) and r1.n == rec.n
    np.testing.assert_allclose(r1.acc, rec.acc, rtol=1e-15)
    np.testing.assert_allclose(r2.acc, rec.acc, rtol=1e-6, atol=1e-8)
    assert r1.scaled_to_pga(0.4).pga == pytest.approx(0.4 * 9.81)
    rs = r1.scaled_to_spectral(1.0, 3.0)
    assert spectra.response_spectrum(rs.acc, rs.dt, np.array([1.0]))["psa"][0] == pytest.approx(3.0)
    # a multi-column record: its strongest column meets the target, whatever the columns' order
    two = records.Record(np.column_stack([0.3 * rec.acc, rec.acc]), rec.dt, supports=["A", "B"])
    rev = records.Record(np.column_stack([rec.acc, 0.3 * rec.acc]), rec.dt, supports=["B", "A"])
    s2, s3 = two.scaled_to_spectral(1.0, 3.0), rev.scaled_to_spectral(1.0, 3.0)
    np.testing.assert_array_equal(s2.acc[:, 0], s3.acc[:, 1])
    assert spectra.response_spectrum(np.ascontiguousarray(s2.acc[:, 1]), s2.dt, np.array([1.0]))["psa"][0] == \
        pytest.approx(3.0)


@pytest.mark.parametrize("text,line,what", [
    ("0 0.1\n0.01 0.2\n0.02 abc\n", 3, "expected numbers"),
    ("# header\n0 0.1\n0.01 0.2 0.3\n", 3, "expected 2 columns"),
    ("0 0.1\n0.01 0.2\n0.03 0.1\n", 3, "non-uniform time step"),
])
def test_malformed_text_records(tmp_path, text, line, what):
    p = write(tmp_path, "bad.txt", text)
    with pytest.raises(RecordError) as ei:
        records.read_record(p)
    msg = str(ei.value)
    assert "bad.txt" in msg and f"line {line}" in msg and what in msg and "\n" not in msg


def test_malformed_at2(tmp_path):
    p = write(tmp_path, "bad.AT2", "a\nb\nIN UNITS OF G\nNPTS= 10, DT= 0.01\n0.1 0.2 x\n")
    with pytest.raises(RecordError) as ei:
        records.read_record(p)
    assert "line 5" in str(ei.value)
    p = write(tmp_path, "short.AT2", "a\nb\nIN UNITS OF G\nNPTS= 10, DT= 0.01\n0.1 0.2\n")
    with pytest.raises(RecordError) as ei:
        records.read_record(p)
    assert "NPTS=10" in str(ei.value)


def test_motions_cli_writes_records_summary_and_plot(tmp_path):
    out = tmp_path / "m"
    r = subprocess.run([sys.executable, "-m", "generator", "motions", "--spectrum", "moct2005", "--soil", "I",
                        "--pga", "0.3", "--count", "3", "--seed", "1", "-o", str(out)], capture_output=True, text=True,
                       cwd=REPO)
    assert r.returncode == 0, r.stderr
    files = sorted(p.name for p in out.glob("*.txt"))
    assert len(files) == 3
    s = json.loads((out / "summary.json").read_text())
    assert [rec["seed"] for rec in s["records"]] == [1, 2, 3]
    for rec in s["records"]:
        assert rec["compatibility"]["pga"] == pytest.approx(0.3 * 9.81, rel=1e-3)
        assert rec["compatibility"]["min_ratio"] >= 0.9
    assert (out / "spectra.png").stat().st_size > 1000
    rr = records.read_record(out / files[0])
    assert rr.pga == pytest.approx(0.3 * 9.81, rel=1e-6)
    r = subprocess.run([sys.executable, "-m", "generator", "spectrum", str(out / files[0]), "--json"],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0 and len(json.loads(r.stdout)["psa"]) == 50
    r = subprocess.run([sys.executable, "-m", "generator", "spectrum", str(tmp_path / "missing.txt")],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 2 and "missing.txt" in r.stderr and "Traceback" not in r.stderr


def test_motions_cli_record_with_an_awkward_dt_reads_back(tmp_path):
    """'--dt 0.0001234' used to write times with ':.6f' (0.000123, 0.000247, ...), a record
    bridgegen then refused as non-uniform; times are now written in repr form."""
    out = tmp_path / "m"
    r = subprocess.run([sys.executable, "-m", "generator", "motions", "--spectrum", "moct2005", "--pga", "0.3",
                        "--count", "1", "--seed", "1", "--dt", "0.0001234", "--duration", "2", "--no-plot",
                        "--quiet", "-o", str(out)], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    rec = records.read_record(next(out.glob("*.txt")))
    assert rec.dt == pytest.approx(0.0001234, rel=2e-15, abs=0)     # measured: exactly 0.0001234
    assert rec.pga == pytest.approx(0.3 * 9.81, rel=1e-6)


def test_simqke_refuses_an_interval_its_record_could_not_be_read_back_with():
    """Issue 21 item 4: records are refused below records.DT_MIN (1e-4 s) when read; a SIMQKE
    record finer than that (a study's or `motions`') would be written and then refused in a
    worker, so the SIMQKE rules (simqke.check_options) stop it first; 1e-4 s itself is read."""
    from generator.motions import simqke
    why = simqke.check_options(2.0, 5e-5)
    assert why is not None and why.startswith("dt 5e-05 s is finer than any record bridgegen reads back"), why
    assert simqke.check_options(2.0, 1e-4) is None
    assert simqke.check_options(2.0, records.DT_MIN) is None
    # and no record whose text could pass the 256 MiB a record file may have: 256 MiB / 50 bytes a line
    assert simqke.check_options(53000.0, 0.01) is None                       # 5.30e6 samples
    assert simqke.check_options(54000.0, 0.01).startswith("duration 54000 s / dt 0.01 s = 5.4e+06 samples: its text")


def test_asce7_takes_no_site_class():
    """asce7's S_DS = 2.5 PGA and S_D1 = PGA are the site's values: --soil D was accepted and
    ignored (every site class gave the same target, and selection.json said "soil": "D"). A soil
    other than the default is refused now; the default gives the two-period shape (plateau
    2.5 PGA from T0 = 0.08 s to TS = 0.4 s, then S_D1 / T)."""
    from generator.common.constants import G
    from generator.motions import spectra
    with pytest.raises(ValueError, match="asce7 takes no site class"):
        spectra.target("asce7", 0.3, "D")
    s = spectra.target("asce7", 0.3)
    assert float(s.sa(0.2)) / G == pytest.approx(0.75, rel=1e-12)         # plateau S_DS
    assert float(s.sa(1.0)) / G == pytest.approx(0.3, rel=1e-12)          # S_D1 / T at 1 s
    r = subprocess.run([sys.executable, "-m", "generator", "motions", "--spectrum", "asce7", "--soil", "D",
                        "--pga", "0.3", "--count", "1", "-o", "/nonexistent/never"], capture_output=True, text=True,
                       cwd=REPO)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "site class" in r.stderr, r.stderr


def test_a_record_that_ends_on_its_plateau_says_so():
    """A compound-envelope record no longer than t_level (12 s) ends on the plateau (red team 8): its
    last second is as strong as the strong phase (RMS ratio measured 1.19 at 10 s, 0.077 at 20 s),
    and `motions` says so; a 20 s record decays and gets no note."""
    from generator.motions import simqke, spectra
    ratios = {}
    for T in (10.0, 20.0):
        o = simqke.SimqkeOptions(duration=T)
        rec, _ = simqke.generate(spectra.moct2005(0.3, "I"), 2, o)
        n1 = int(round(1.0 / rec.dt))
        strong = rec.acc[int(o.t_rise / rec.dt):int(min(o.t_level, T - 1.0) / rec.dt)]
        ratios[T] = float(np.sqrt(np.mean(rec.acc[-n1:] ** 2) / np.mean(strong ** 2)))
    assert ratios[10.0] > 0.5 and ratios[20.0] < 0.2, ratios
    assert "ends on the compound envelope's plateau" in simqke.plateau_note(simqke.SimqkeOptions(duration=10.0))
    assert simqke.plateau_note(simqke.SimqkeOptions(duration=20.0)) is None


def test_motions_prints_the_plateau_note(tmp_path):
    r = subprocess.run([sys.executable, "-m", "generator", "motions", "--pga", "0.3", "--count", "1", "--duration",
                        "10", "--no-plot", "-o", str(tmp_path / "m")], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert "note: a 10 s record ends on the compound envelope's plateau (t_level 12 s)" in r.stderr, r.stderr
