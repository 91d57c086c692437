"""Record selection and scaling to a target spectrum (issue 27), on the real records of
examples/records_real (38 PEER records from OpenSees's examples)."""
import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from generator.cli import main
from generator.common.constants import G
from generator.motions import selection as sel
from generator.motions.records import read_record
from generator.motions.spectra import response_spectrum

ROOT = Path(__file__).resolve().parent.parent
REAL = ROOT / "examples" / "records_real"
T = np.geomspace(0.2, 2.0, 30)


@pytest.fixture(scope="module")
def real():
    recs = sel.load_set(REAL)
    return recs, sel.spectra_matrix(recs, T)


def test_the_set_and_its_pairs(real):
    recs, S = real
    assert len(recs) == 38
    units = sel.units_of(recs)
    pairs = [[recs[i].file.name for i in u] for u in units if len(u) == 2]
    assert sorted(pairs) == [["ILA061-N.AT2", "ILA061-W.AT2"], ["TAP094-E.AT2", "TAP094-N.AT2"]]
    assert len(units) == 36


def test_a_target_that_one_record_matches_exactly_is_found(real):
    recs, S = real
    units = [[i] for i in range(len(recs))]
    k = [r.file.name for r in recs].index("HOS180.AT2")
    res = sel.select(S, 1.7 * S[k], units, 1)
    assert res["units"] == [k]
    assert res["scale"][k] == pytest.approx(1.7, rel=1e-12)
    assert res["misfit"][k] < 1e-12 and res["objective"] < 1e-12


def test_scale_factors_are_clipped_to_the_bounds(real):
    recs, S = real
    units = [[i] for i in range(len(recs))]
    res = sel.select(S, 10.0 * S[3], units, 4, bounds=(0.25, 4.0))
    assert all(0.25 - 1e-12 <= f <= 4.0 + 1e-12 for f in res["scale"].values())
    k = [r.file.name for r in recs].index("A-LVD000.AT2")         # PGA 0.095 g, Sa 0.04 g at 1 s
    res = sel.select(S, 1000.0 * S[k], [[k]], 1, bounds=(0.25, 4.0))
    assert res["scale"][0] == pytest.approx(4.0, rel=1e-15)          # unit 0 of the one unit [[k]]
    assert res["misfit"][0] == pytest.approx(math.log(250.0), rel=1e-12)   # ln(1000 / 4), exactly


def test_a_pair_is_selected_together_with_one_factor(real):
    recs, S = real
    units = sel.units_of(recs)
    names = [r.file.name for r in recs]
    i, j = names.index("TAP094-E.AT2"), names.index("TAP094-N.AT2")
    target = 1.3 * np.exp(0.5 * (np.log(S[i]) + np.log(S[j])))      # the pair's geometric mean, x 1.3
    res = sel.select(S, target, units, 2)
    assert sorted(res["records"]) == [i, j]
    (k,) = res["units"]
    assert res["scale"][k] == pytest.approx(1.3, rel=1e-12)
    assert res["objective"] < 1e-12


def _objective_of(S, tgt, units):
    """Independent: each unit scaled to the target on log scale, clipped to 0.25-4."""
    rows = []
    for u in units:
        g = np.log(S[u]).mean(axis=0)
        lf = np.clip(np.mean(np.log(tgt) - g), math.log(0.25), math.log(4.0))
        rows += [np.log(S[i]) + lf for i in u]
    m = np.mean(rows, axis=0)
    return float(np.sqrt(np.mean((m - np.log(tgt)) ** 2)))


def test_cli_selection_matches_the_target(tmp_path, capsys):
    out = tmp_path / "sel"
    assert main(["records", "select", str(REAL), "--spectrum", "asce7", "--pga", "0.3",
                 "--periods", "0.2:2.0", "-n", "10", "-o", str(out), "--no-plot"]) == 0
    d = json.loads((out / "selection.json").read_text())
    assert d["count"] == 10 and len(d["records"]) == 10
    assert sorted(p.name for p in out.iterdir()) == sorted([r["file"] for r in d["records"]] + ["selection.json"])
    Tj = np.array(d["periods_s"])
    assert Tj[0] == pytest.approx(0.2) and Tj[-1] == pytest.approx(2.0)
    # the written records, read back and their spectra computed again: the reported mean
    S = []
    for r in d["records"]:
        rec = read_record(out / r["file"])
        src = read_record(r["source"])
        assert np.max(np.abs(rec.acc - r["scale_factor"] * src.acc)) <= 2e-7 * np.max(np.abs(rec.acc))  # measured 2.2e-8
        assert 0.25 <= r["scale_factor"] <= 4.0 and r["misfit"] >= 0
        S.append(response_spectrum(rec.acc, rec.dt, Tj, 0.05)["psa"] / G)
    gm = np.exp(np.mean(np.log(S), axis=0))
    assert np.max(np.abs(gm / np.array(d["mean_g"]) - 1)) < 2e-8     # measured 1.9e-9 (AT2 digits)
    ratio = gm / np.array(d["target_g"])
    # the match this set allows over 0.2-2 s (measured: ratio 0.80-1.12, RMS ln error 0.101);
    # the bound: the geometric mean within 25 % of the target at every period
    assert np.all((ratio > 0.75) & (ratio < 1.25)), ratio
    assert d["mean_over_target"]["rms_ln"] == pytest.approx(float(np.sqrt(np.mean(np.log(ratio) ** 2))), rel=1e-6)
    # and better than any of 300 random draws of 10 single records scaled by the same rule
    recs = sel.load_set(REAL)
    Sall = sel.spectra_matrix(recs, Tj)
    tgt = np.array(d["target_g"])
    singles = [[i] for i, r in enumerate(recs) if not r.meta.get("pair")]
    rng = np.random.default_rng(5)
    best_random = min(_objective_of(Sall, tgt, [singles[k] for k in rng.choice(len(singles), 10, replace=False)])
                      for _ in range(300))
    assert d["objective"] < best_random, (d["objective"], best_random)   # measured 0.101 against 0.144


def _err(capsys):
    return capsys.readouterr().err.strip().splitlines()


@pytest.mark.parametrize("args, words", [
    (["--periods", "2:1"], "--periods"),
    (["--periods", "0.2:2", "-n", "100"], "fewer than the 100"),
    (["--periods", "0.2:2", "--scale-min", "2"], "--scale-min"),
    (["--periods", "0.2:2", "--pga", "30"], "--pga"),
])
def test_bad_options_are_one_line_exit_2(tmp_path, capsys, args, words):
    base = ["records", "select", str(REAL), "--spectrum", "asce7", "--pga", "0.3", "-n", "3", "-o",
            str(tmp_path / "o")]
    assert main(base + args) == 2
    err = _err(capsys)
    assert len(err) == 1 and words in err[0], err
    assert not (tmp_path / "o").exists()


def test_bad_metadata_names_file_row_and_column(tmp_path, capsys):
    folder = tmp_path / "set"
    folder.mkdir()
    for f in ("RIO270.AT2", "SHL000.AT2"):
        (folder / f).write_bytes((REAL / f).read_bytes())
    (folder / "metadata.csv").write_text("file,magnitude\nRIO270.AT2,7.0\nSHL000.AT2,big\n")
    assert main(["records", "select", str(folder), "--spectrum", "asce7", "--pga", "0.3", "--periods", "0.2:2",
                 "-n", "1", "-o", str(tmp_path / "o")]) == 2
    err = _err(capsys)
    assert len(err) == 1 and "metadata.csv" in err[0] and "row 3" in err[0] and "magnitude" in err[0], err


def test_an_existing_output_folder_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    assert main(["records", "select", str(REAL), "--spectrum", "asce7", "--pga", "0.3", "--periods", "0.2:2",
                 "-n", "2", "-o", str(out), "--no-plot"]) == 2
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    assert not list(tmp_path.glob(".o.*"))


def test_selection_json_names_the_soil_the_target_was_built_for(tmp_path):
    """ec8-1 without --soil is built for ground A (the default "I" is MOCT rock), yet selection.json
    said "soil": "I" (red team); asce7 takes no site class (null)."""
    from generator.cli import main
    for spec, soil in (("ec8-1", "A"), ("asce7", None)):
        out = tmp_path / spec
        assert main(["records", "select", str(REAL), "--spectrum", spec, "--pga", "0.3", "--periods", "0.2:2.0",
                     "-n", "5", "-o", str(out), "--no-plot"]) == 0
        d = json.loads((out / "selection.json").read_text())
        assert d["soil"] == soil, d["soil"]


def _select(folder, out, n):
    return main(["records", "select", str(folder), "--spectrum", "asce7", "--pga", "0.3", "--periods", "0.2:2",
                 "-n", str(n), "-o", str(out), "--no-plot"])


def test_two_records_written_under_one_name_are_refused(tmp_path, capsys):
    # X.AT2 and X.at2 both become X.AT2 in the output: one would be lost while selection.json listed both
    folder = tmp_path / "set"
    folder.mkdir()
    (folder / "RIO270.AT2").write_bytes((REAL / "RIO270.AT2").read_bytes())
    (folder / "RIO270.at2").write_bytes((REAL / "SHL000.AT2").read_bytes())
    assert _select(folder, tmp_path / "o", 2) == 2
    err = _err(capsys)
    assert len(err) == 1 and "RIO270.AT2" in err[0] and "RIO270.at2" in err[0], err
    assert not (tmp_path / "o").exists()


def test_a_file_name_with_a_newline_stays_on_the_title_line(tmp_path):
    folder = tmp_path / "set"
    folder.mkdir()
    (folder / "RIO\n270.AT2").write_bytes((REAL / "RIO270.AT2").read_bytes())
    (folder / "SHL000.AT2").write_bytes((REAL / "SHL000.AT2").read_bytes())
    assert _select(folder, tmp_path / "o", 2) == 0
    for f in ("RIO\n270.AT2", "SHL000.AT2"):
        head = (tmp_path / "o" / f).read_text().splitlines()[:4]
        assert head[3].startswith("NPTS="), head          # the 4-line PEER header, title on line 2
    assert read_record(tmp_path / "o" / "RIO\n270.AT2").acc.size > 0


def test_a_record_of_two_acceleration_columns_is_refused(tmp_path, capsys):
    folder = tmp_path / "set"
    folder.mkdir()
    (folder / "SHL000.AT2").write_bytes((REAL / "SHL000.AT2").read_bytes())
    t = np.arange(400) * 0.01
    a = np.sin(2 * np.pi * t)
    (folder / "two.txt").write_text("".join(f"{x:.3f} {y:.6f} {0.5 * y:.6f}\n" for x, y in zip(t, a)))
    assert _select(folder, tmp_path / "o", 1) == 2
    err = _err(capsys)
    assert len(err) == 1 and "two.txt" in err[0] and "one component per file" in err[0], err


def test_one_list_of_record_suffixes():
    from generator.ensemble import study
    assert study.RECORD_SUFFIXES is sel.RECORD_SUFFIXES


def test_metadata_with_a_byte_order_mark_and_spaced_header(tmp_path):
    m = tmp_path / "metadata.csv"
    m.write_bytes("\ufefffile , magnitude\nA.AT2,6.5\n".encode("utf-8"))
    assert sel.read_metadata(m)["A.AT2"]["magnitude"] == 6.5


def test_metadata_column_given_twice_is_refused(tmp_path):
    m = tmp_path / "metadata.csv"
    m.write_text("file,magnitude,magnitude\nA.AT2,6.5,7.0\n")
    with pytest.raises(sel.RecordError, match="column 'magnitude' is given twice"):
        sel.read_metadata(m)


def test_a_selection_that_would_write_a_record_bridgegen_refuses_to_read_is_refused(tmp_path, capsys):
    """Red team P: --pga 5 --scale-max 100 wrote CPM000 x 6.44 at 9.64 g, which reading it back
    refused as 'cm/s^2 labelled g: correct line 3', a bad edit of bridgegen's own file. Refused
    now (exit 2, nothing written) naming the record and its scaled peak; the flag writes it, and
    the file reads back with it at the peak stated (max |a| of the source x the factor)."""
    out = tmp_path / "sel"
    argv = ["records", "select", str(REAL), "--spectrum", "asce7", "--pga", "5", "--scale-max", "100",
            "--periods", "0.2:2.0", "-n", "5", "-o", str(out), "--no-plot"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "CPM000.AT2: scaled by 6.443 to fit --pga 5 it peaks at 9.64 g, above any earthquake" in err, err
    assert not out.exists()
    assert main(argv + ["--allow-implausible-record"]) == 0
    d = json.loads((out / "selection.json").read_text())
    r = next(e for e in d["records"] if e["source"].endswith("CPM000.AT2"))
    back = read_record(out / r["file"], allow_implausible=True)
    src = read_record(r["source"])
    assert np.max(np.abs(back.acc)) / G == pytest.approx(np.max(np.abs(src.acc)) * r["scale_factor"] / G, rel=1e-6)
    assert np.max(np.abs(back.acc)) / G > 9.6
