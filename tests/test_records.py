"""Record files as validated data (issue 11 item 4): every bad record is one RecordError line
naming the file and the line (or the key), and good AT2 files in every unit system PEER uses
give the same accelerations in m/s^2."""
import numpy as np
import pytest

from generator.errors import RecordError
from generator.motions import records

G0 = 9.80665      # m/s^2, standard gravity (exact by definition)
INCH = 0.0254     # m, exact by definition

HDR = "PEER NGA STRONG MOTION DATABASE RECORD\nTEST EVENT, STATION, 000\n"


def at2(units="G", npts_dt="NPTS=    4, DT=   .0100 SEC", data="0.1 0.2\n0.3 0.4\n"):
    return f"{HDR}ACCELERATION TIME SERIES IN UNITS OF {units}\n{npts_dt}\n{data}"


# (file name, content (str or bytes), line the message must name, words it must contain)
BAD = [
    # --- two-column text ---
    ("bytes.txt", b"0 0.1\n0.01 \xff0.2\n0.02 0\n", 2, "not UTF-8"),
    ("latin1.txt", b"# acc\xe9l\xe9ration\n0 0.1\n0.01 0.2\n", 1, "not UTF-8"),
    ("dup.txt", "0 0.1\n0.01 0.2\n0.01 0.3\n0.02 0\n", 3, "duplicate time"),
    ("back.txt", "0 0.1\n0.02 0.2\n0.01 0.3\n", 3, "time goes back"),
    ("back_first.txt", "# t a\n0.05 0.1\n0.04 0.2\n0.03 0.3\n", 3, "time goes back"),
    ("gap.txt", "0 0.1\n0.01 0.2\n0.03 0.1\n", 3, "non-uniform time step"),
    ("nan.txt", "0 0.1\n0.01 nan\n0.02 0\n", 2, "non-finite value 'nan'"),
    ("inf.txt", "0 0.1\n0.01 0.2\n0.02 -inf\n", 3, "non-finite value '-inf'"),
    ("overflow.txt", "0 0.1\n0.01 1e999\n0.02 0\n", 2, "non-finite value '1e999'"),
    ("nantime.txt", "0 0.1\nnan 0.2\n0.02 0\n", 2, "non-finite"),
    ("word.txt", "0 0.1\n0.01 abc\n", 2, "expected numbers"),
    ("ragged.txt", "# c\n0 0.1\n0.01 0.2 0.3\n", 3, "expected 2 columns"),
    ("onecol.txt", "0.1\n0.2\n", 1, "expected 2 columns"),
    ("onesample.txt", "# c\n0 0.1\n", 2, "at least two samples"),
    ("comments.txt", "# only a comment\n", 1, "no data lines"),
    ("formfeed.txt", "0 0.1\n0.01\x0c 0.2\n0.02 x\n", 3, "expected numbers"),
    # --- PEER AT2 ---
    ("empty.AT2", "", 1, "four header lines"),
    ("twolines.AT2", HDR, 3, "four header lines"),
    ("noheader4.AT2", HDR + "ACCELERATION TIME SERIES IN UNITS OF G\n", 4, "four header lines"),
    ("bytes.AT2", b"PEER \xff\n" + at2()[len("PEER NGA STRONG MOTION DATABASE RECORD\n"):].encode(), 1, "not UTF-8"),
    ("nounits.AT2", HDR + "ACCELERATION TIME SERIES\nNPTS= 4, DT= 0.01 SEC\n0.1 0.2 0.3 0.4\n", 3, "units line"),
    ("velocity.AT2", at2(units="CM/S"), 3, "not an acceleration unit"),
    ("feet.AT2", at2(units="FT/S2"), 3, "not an acceleration unit"),
    ("npts0.AT2", at2(npts_dt="NPTS= 0, DT= 0.01 SEC", data=""), 4, "NPTS=0"),
    ("npts1.AT2", at2(npts_dt="NPTS= 1, DT= 0.01 SEC", data="0.1\n"), 4, "at least two samples"),
    ("nonpts.AT2", at2(npts_dt="4000 samples at 0.01 s"), 4, "expected 'NPTS= n, DT= dt SEC'"),
    ("nptsfrac.AT2", at2(npts_dt="NPTS= 2.5, DT= 0.01 SEC"), 4, "whole number"),
    ("dt0.AT2", at2(npts_dt="NPTS= 4, DT= 0.0 SEC"), 4, "DT must be a positive"),
    ("dtneg.AT2", at2(npts_dt="NPTS= 4, DT= -0.01 SEC"), 4, "DT must be a positive"),
    ("dtnan.AT2", at2(npts_dt="NPTS= 4, DT= nan SEC"), 4, "DT must be a positive"),
    ("dtword.AT2", at2(npts_dt="NPTS= 4, DT= fast SEC"), 4, "DT must be a number"),
    ("fewer.AT2", at2(npts_dt="NPTS= 5, DT= 0.01 SEC"), 6, "data end after 4 values but line 4 says NPTS=5"),
    ("more.AT2", at2(npts_dt="NPTS= 3, DT= 0.01 SEC"), 6, "more values than NPTS=3"),
    ("nanat2.AT2", at2(data="0.1 NaN\n0.3 0.4\n"), 5, "non-finite value 'NaN'"),
    ("wordat2.AT2", at2(data="0.1 0.2\n0.3 x4\n"), 6, "expected a number"),
]


def _write(tmp_path, name, content):
    p = tmp_path / name
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content, encoding="utf-8")
    return p


@pytest.mark.parametrize("name,content,line,words", BAD, ids=[b[0] for b in BAD])
def test_bad_record_is_one_line_naming_file_and_line(tmp_path, name, content, line, words):
    p = _write(tmp_path, name, content)
    with pytest.raises(RecordError) as ei:
        records.read_record(p)
    msg = str(ei.value)
    assert msg.startswith(f"{p}: line {line}: "), msg
    assert words in msg, msg
    assert "\n" not in msg and "\r" not in msg


def _good_record(tmp_path):
    p = _write(tmp_path, "good.txt", "0 0\n0.01 1.5\n0.02 -3.0\n0.03 0\n")
    return records.read_record(p)


ZERO = "0 0\n0.01 0\n0.02 0\n"


@pytest.mark.parametrize("content,target,words", [
    (ZERO, 0.3, "every sample is zero"),
    (None, 0.0, "target PGA must be a positive number of g, got 0.0"),
    (None, -0.3, "target PGA must be a positive number of g, got -0.3"),
    (None, float("nan"), "target PGA must be a positive number of g, got nan"),
    (None, float("inf"), "target PGA must be a positive number of g, got inf"),
])
def test_bad_scaling_names_the_file(tmp_path, content, target, words):
    rec = records.read_record(_write(tmp_path, "z.txt", content)) if content else _good_record(tmp_path)
    with pytest.raises(RecordError) as ei:
        rec.scaled_to_pga(target)
    msg = str(ei.value)
    assert msg.startswith(str(tmp_path)) and words in msg and "\n" not in msg, msg


def test_scaling_a_zero_record_to_a_spectral_value_is_refused(tmp_path):
    rec = records.read_record(_write(tmp_path, "z.txt", ZERO))
    with pytest.raises(RecordError, match=r"z\.txt: the spectral acceleration at 1\.0 s is zero"):
        rec.scaled_to_spectral(1.0, 3.0)
    with pytest.raises(RecordError, match=r"period must be a positive number, got -1\.0"):
        _good_record(tmp_path).scaled_to_spectral(-1.0, 3.0)


# accelerations in m/s^2 that every good file below encodes in its own unit
A = np.array([0.0, 0.981, -1.5, 2.25, 1e-3, -7.0])
UNITS = [  # (units line as PEER writes it, m/s^2 per unit)
    ("G", G0), ("g", G0), ("G.", G0),
    ("CM/SEC2", 0.01), ("CM/S/S", 0.01), ("CM/SEC/SEC", 0.01), ("cm/s^2", 0.01), ("CM/S**2", 0.01),
    ("cm/s²", 0.01), ("GAL", 0.01),
    ("M/S2", 1.0), ("m/s^2", 1.0), ("M/SEC/SEC", 1.0),
    ("IN/S2", INCH), ("IN/SEC/SEC", INCH), ("in/s^2", INCH),
]


@pytest.mark.parametrize("units,factor", UNITS, ids=[u for u, _ in UNITS])
def test_good_at2_in_every_unit_gives_the_same_m_per_s2(tmp_path, units, factor):
    vals = [repr(float(v)) for v in A / factor]
    data = "  ".join(vals[:4]) + "\n" + "  ".join(vals[4:]) + "\n"
    p = _write(tmp_path, "good.AT2", at2(units=units, npts_dt=f"NPTS= {len(A)}, DT= 0.0050 SEC", data=data))
    rec = records.read_record(p)
    assert rec.n == len(A) and rec.dt == 0.005 and rec.path == str(p)
    # issue 11 asks for 1e-12; measured 2.2e-16 (one rounding of value x unit), so 10x that
    np.testing.assert_allclose(rec.acc, A, rtol=2e-15, atol=0)


def test_old_peer_header_and_text_give_the_same_record(tmp_path):
    vals = " ".join(repr(float(v)) for v in A / G0)
    old = _write(tmp_path, "old.AT2", f"{HDR}ACCELERATION TIME HISTORY IN UNITS OF G\n"
                                      f"   {len(A)}   0.00500   NPTS, DT\n{vals}\n")
    txt = _write(tmp_path, "same.txt", "".join(f"{0.005 * i!r} {float(v)!r}\n" for i, v in enumerate(A)))
    r_old, r_txt = records.read_record(old), records.read_record(txt)
    assert r_old.dt == 0.005 and r_txt.dt == pytest.approx(0.005, rel=1e-12)
    np.testing.assert_allclose(r_old.acc, A, rtol=2e-15, atol=0)   # measured 2.2e-16
    np.testing.assert_array_equal(r_txt.acc, A)


def test_at2_g_is_standard_gravity(tmp_path):
    p = _write(tmp_path, "one.AT2", at2(npts_dt="NPTS= 2, DT= 0.01 SEC", data="1.0 -0.5\n"))
    assert records.read_record(p).acc.tolist() == [9.80665, -0.5 * 9.80665]
    # and a written AT2 reads back to the same m/s^2 (8 significant digits written; measured 1.3e-8)
    rec = records.Record(A.copy(), 0.01)
    records.write_at2(tmp_path / "w.AT2", rec)
    np.testing.assert_allclose(records.read_record(tmp_path / "w.AT2").acc, A, rtol=1e-7, atol=0)


# --- multi-support records are matched to the model's supports by the names in their header ---
def _multi(tmp_path, name, header, cols):
    t = 0.01 * np.arange(len(cols[0]))
    body = "".join(" ".join(repr(float(x)) for x in (ti, *row)) + "\n" for ti, row in zip(t, zip(*cols)))
    return _write(tmp_path, name, (f"# t {header}\n" if header else "") + body)


def test_named_supports_are_matched_by_name_not_position(tmp_path):
    a, b = [0.0, 1.0, 2.0, 3.0], [0.0, -10.0, -20.0, -30.0]
    r = records.read_record(_multi(tmp_path, "ba.txt", "B A", [b, a])).for_supports(["A", "B"])
    assert r.supports == ["A", "B"]
    np.testing.assert_array_equal(r.acc[:, 0], a)      # column A of the model is the file's column A
    np.testing.assert_array_equal(r.acc[:, 1], b)
    same = records.read_record(_multi(tmp_path, "ab.txt", "A B", [a, b])).for_supports(["A", "B"])
    np.testing.assert_array_equal(same.acc, r.acc)
    plain = records.read_record(_multi(tmp_path, "nohdr.txt", "", [b, a]))     # no names: by position
    assert plain.for_supports(["A", "B"]) is plain


@pytest.mark.parametrize("header,ncol,names,words", [
    ("B C", 2, ["A", "B"], "names 'C', not a support of the model and lacks 'A'"),
    ("A B", 2, ["A", "B", "C"], "lacks 'C'"),
    ("A A", 2, ["A", "B"], "names support 'A' twice"),
    ("A B C", 2, ["A", "B", "C"], "names 3 supports but the file has 2 acceleration columns"),
    ("", 2, ["A", "B", "C"], "has 2 acceleration columns but the model has 3 supports (A, B, C)"),
])
def test_support_names_that_do_not_fit_the_model_are_refused_naming_the_file(tmp_path, header, ncol, names, words):
    cols = [[0.0, 1.0, 2.0]] * ncol
    p = _multi(tmp_path, "m.txt", header, cols)
    rec = records.read_record(p)
    with pytest.raises(RecordError) as e:
        rec.for_supports(names)
    assert str(p) in str(e.value) and words in str(e.value) and "\n" not in str(e.value)


# --- AT2 DT units ---
@pytest.mark.parametrize("line,dt", [("NPTS= 4, DT= 0.0100 SEC", 0.01), ("NPTS= 4, DT= 0.0100 s", 0.01),
                                     ("NPTS= 4, DT= 0.0100", 0.01), ("DT= .0200 SEC, NPTS= 4", 0.02),
                                     ("NPTS= 4, DT= 0.0100sec", None)])
def test_at2_dt_in_seconds_is_read(tmp_path, line, dt):
    p = _write(tmp_path, "ok.AT2", at2(npts_dt=line))
    if dt is None:      # the unit glued to the number is not a number of seconds
        with pytest.raises(RecordError, match="DT must be a number of seconds"):
            records.read_record(p)
    else:
        assert records.read_record(p).dt == dt


@pytest.mark.parametrize("unit", ["MSEC", "ms", "MIN"])
def test_at2_dt_in_another_unit_is_refused_naming_the_file(tmp_path, unit):
    p = _write(tmp_path, "ms.AT2", at2(npts_dt=f"NPTS= 4, DT= 10 {unit}"))
    with pytest.raises(RecordError) as e:
        records.read_record(p)
    assert f"{p}: line 4: DT is in '{unit}', not seconds" in str(e.value)


# --- written records read back with the same dt, for any dt ---
@pytest.mark.parametrize("dt", [0.0001234, 1 / 3, 0.1 + 0.2, 0.005, 2.5e-5, 0.0123456789])
def test_written_records_round_trip_their_dt(tmp_path, dt):
    acc = np.sin(np.arange(20001) * 0.37)
    rec = records.Record(acc, dt, t0=0.7)
    records.write_text(tmp_path / "r.txt", rec)
    records.write_at2(tmp_path / "r.AT2", rec)
    rt, ra = records.read_record(tmp_path / "r.txt"), records.read_record(tmp_path / "r.AT2")
    assert ra.dt == dt                        # DT written with repr: exact
    # text: dt = (t_last - t0)/(n - 1) of times written exactly: measured error 0 for all six dt
    # (one rounding of the division may give 1 ulp, 2.2e-16)
    assert rt.dt == pytest.approx(dt, rel=2e-15, abs=0) and rt.t0 == 0.7 and rt.n == rec.n
    np.testing.assert_array_equal(rt.acc, acc)
