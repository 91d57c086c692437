"""The paper's qualitative statements, scored (issue 27.4): every statement of
generator/reproductions/won2008.py's table holds on the paper's own Tables 2 and 3, and a
table changed where a statement's test looks makes exactly that statement fail, at that cell.

The paper's table is the independent reference here: the statements are its sentences, so a
test that reads them wrongly (a threshold too tight for the paper's own spread, a wrong
level range, a swapped model) fails on it.
"""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from generator.common.errors import TopologyError
from generator.reproductions import won2008 as W

REPO = Path(__file__).resolve().parent.parent


def _paper() -> dict:
    return W.paper_mean_table(REPO / "examples/won2008/paper_tables.json")


def _scored(table: dict) -> dict:
    return {s["id"]: s for s in W.score_statements(table)}


def test_every_statement_holds_on_the_papers_own_tables():
    sc = _scored(_paper())
    assert len(sc) == 11
    bad = {k: [c for c in s["cells"] if not c["holds"]] for k, s in sc.items() if not s["holds"]}
    assert not bad, bad
    # the cell counts of the tests (levels x outputs x models as each statement reads them)
    n = {k: s["n_cells"] for k, s in sc.items()}
    assert n["N-L larger above 0.3 g"] == 21 and n["A1-P1 largest"] == 18
    assert n["pier units alike below 0.3 g"] == 4 and n["largest effect between the piers"] == 3
    # the headline numbers the docs quote: N-L / max(linear) at joint P1-P2, 0.4-0.6 g
    head = sc["largest effect between the piers"]["cells"]
    assert [c["numbers"].split(",")[0] for c in head] == ["P1-P2 1.37", "P1-P2 1.45", "P1-P2 1.78"]


def test_the_same_through_a_study_summary_in_metres():
    """conclusions() reads a study summary (means in m) and converts to cm as the paper's table."""
    summ = {"statistics": [{"variant": v, "level": lev, "output": o, "mean": x / 100}
                           for (v, lev, o), x in _paper().items()]}
    c = W.conclusions(summ)
    assert (c["held"], c["of"], c["all hold"]) == (11, 11, True)
    assert W.conclusion_flags(c) == {s.id: True for s in W.STATEMENTS}


def test_a_changed_cell_fails_exactly_the_statements_that_read_it():
    # joint P1-P2, N-L at 0.5 g: 9.46 -> 6.86 cm (ratio to L-C1's 6.53: 1.05 < A1-P1's 1.08).
    # Still above both linear models and below the abutment joints, so only the headline and
    # its growth with PGA (1.37 -> 1.05) may fail, and only at 0.5 g.
    t = _paper()
    t[("N-L", 0.5, "joint.P1-P2")] = 6.86
    sc = _scored(t)
    failed = {k for k, s in sc.items() if not s["holds"]}
    assert failed == {"largest effect between the piers", "effect between the piers grows with PGA"}
    bad = [c["cell"] for c in sc["largest effect between the piers"]["cells"] if not c["holds"]]
    assert bad == ["0.5 g"]
    assert [c["holds"] for c in sc["effect between the piers grows with PGA"]["cells"]] == [False, True]


def test_an_order_swapped_at_one_cell_fails_that_cell():
    t = _paper()
    k1, k2 = ("L-C2", 0.3, "joint.A1-P1"), ("L-C2", 0.3, "joint.P2-A2")
    t[k1], t[k2] = t[k2], t[k1]          # 11.04 <-> 8.49: P2-A2 now the larger at L-C2, 0.3 g
    s = _scored(t)["A1-P1 largest"]
    assert not s["holds"] and s["held_cells"] == 17
    assert [c["cell"] for c in s["cells"] if not c["holds"]] == ["L-C2 0.3 g"]


@pytest.mark.parametrize("factor, holds", [(1.0999, True), (1.1001, False)])
def test_the_similarity_threshold_is_ten_percent(factor, holds):
    """'similar regardless of the model' = largest / smallest <= 1.10 (the paper's own spread
    is at most 6.7 %): P1's L-C2 at 0.1 g set to just inside and just outside."""
    t = _paper()
    t[("L-C2", 0.1, "unit.P1")] = 2.62 * factor      # L-C1 = N-L = 2.62 cm
    assert _scored(t)["pier units alike below 0.3 g"]["holds"] is holds


def test_a_little_larger_and_a_missing_cell():
    t = _paper()
    t[("N-L", 0.6, "joint.P2-A2")] = 12.31 * 1.35         # 'a little larger': at most 1.30
    s = _scored(t)["P2-A2 alike, N-L a little larger"]
    assert [c["cell"] for c in s["cells"] if not c["holds"]] == ["P2-A2 0.6 g"]
    del t[("L-C1", 0.2, "unit.A2")]
    s = _scored(t)["A2 small below 0.3 g"]
    assert not s["holds"] and any("missing" in c["numbers"] for c in s["cells"])


def test_the_band_rule_has_one_home():
    assert W.within_band(0.91 / 1.3) and W.within_band(1.69 / 1.3)     # 0.7 and 1.3 from rounded cells
    assert not W.within_band(0.6999) and not W.within_band(1.3001)
    assert list(W.within_band([1.0, 0.5, 1.3])) == [True, False, True]


def test_comparison_md_scores_sentences_and_labels_the_fitted_set(tmp_path):
    summ = {"statistics": [{"variant": v, "level": lev, "output": o, "mean": x / 100, "gumbel90": math.nan}
                           for (v, lev, o), x in _paper().items()]}
    cmp = W.compare_with_paper(summ, REPO / "examples/won2008/paper_tables.json")
    rs = W.readings()
    W.write_comparison(cmp, tmp_path, "best", rs["best"])
    md = (tmp_path / "comparison.md").read_text()
    assert "```" not in md                                  # no JSON block any more
    assert "## Table 2 (the fitted set: its means)" in md and "## Table 3 (held out)" in md
    assert "| table 2 mean | fitted | 72 | 72 | 100% |" in md and "| table 3 mean | held out | 54 | 54 | 100% |" in md
    assert "ratio_active = 1 contradicts the paper's text" in md
    assert "11 of 11 hold" in md and "holds (21/21)" in md
    W.write_comparison(cmp, tmp_path / "lit", "literal", rs["literal"])
    lit = (tmp_path / "lit" / "comparison.md").read_text()
    assert "## Table 2\n" in lit and "fitted set" not in lit and "Against the paper's text" not in lit


def test_readings_notes_and_seeds_are_checked(tmp_path):
    p = tmp_path / "r.toml"
    p.write_text('[readings.mine]\ndoc = "x"\ncontradicts = 1\n')
    with pytest.raises(TopologyError, match=r"readings.mine.contradicts.*expected a string"):
        W.readings(p)
    assert W.parse_seeds("1, 7", 2008) == [1, 7] and W.parse_seeds(None, 2008) == []
    for bad in ("1,x", "1,1", "-3", "2008"):
        with pytest.raises(W.StudyError, match="--seeds"):
            W.parse_seeds(bad, 2008)


def test_seeds_whose_records_are_shared_are_refused():
    """Red team P: record i of level k is drawn with seed + 1000 k + i, so seeds 1 and 7 (10
    records, 6 levels) share 4 records per level, and seed 1 shares 2008..2010 (level 2, PGA 0.3)
    with the reference seed 2008 (level 0, PGA 0.1): the same random phases, so a
    "cross-validation on new records" and a seed's sensitivity counted records twice. The suites
    are counted by hand here and the refusal names the pair and the number shared."""
    from generator.ensemble import engine
    suite = lambda s: {s + 1000 * k + i for k in range(6) for i in range(10)}   # noqa: E731
    assert len(suite(1) & suite(7)) == 24 and len(suite(2008) & suite(1)) == 3 * 4
    assert not (suite(2008) & suite(100)) and not (suite(100) & suite(200)) and not (suite(200) & suite(300))
    with pytest.raises(W.StudyError, match=r"seeds 2008 and 1 draw 12 of their 60 records"):
        W.parse_seeds("1,42", 2008, 10, 6)
    with pytest.raises(W.StudyError, match=r"seeds 1 and 7 draw 24 of their 60 records"):
        W.parse_seeds("1,7", 900, 10, 6)      # 1 and 7 overlap each other (900 shares with neither)
    assert W.parse_seeds("100,200,300", 2008, 10, 6) == [100, 200, 300]
    assert engine.shared_records([11, 12], 7, 5).startswith("seeds 11 and 12 draw 30 of their 35 records")
    # the suggestion is a set of independent suites
    why = engine.shared_records([2008, 2009], 10, 6)
    sugg = [int(x) for x in why.rsplit("e.g. ", 1)[1].rstrip(")").split(", ")]
    assert engine.shared_records(sugg, 10, 6) is None and sugg[0] == 2008


def test_cross_validation_runs_each_seed_in_its_own_folder_and_reports_beside(tmp_path, monkeypatch):
    """reproduce --seeds: each seed's study runs with that records seed in OUT/cross/seed_N and
    its scores and statements land beside the run's in comparison.md (the analyses are replaced
    by the paper's own table, scaled per seed: 1.0 keeps all 11 statements, 1.5 every cell
    outside +-30 % but the statements, which are ratios and orders, unchanged)."""
    calls = []
    scale = {1: 1.0, 7: 1.5}

    def fake_run(spec, out, *a, **k):
        calls.append((spec.records["seed"], Path(out).relative_to(tmp_path).as_posix(), spec.params.get("ratio_active")))
        f = scale[spec.records["seed"]]
        return {"n_failed": 0, "statistics": [{"variant": v, "level": lev, "output": o, "mean": x * f / 100,
                                               "gumbel90": math.nan} for (v, lev, o), x in _paper().items()]}
    monkeypatch.setattr(W.S, "run_study", fake_run)
    rs = W.readings()
    cross = W.cross_validate(tmp_path, [1, 7], "best", False, "dopri5", rs)
    assert calls == [(1, "cross/seed_1", 1.0), (7, "cross/seed_7", 1.0)]      # the reading's params applied
    assert [c["scores"]["table 2 mean"]["within"] for c in cross] == [72, 0]
    assert [c["conclusions"]["held"] for c in cross] == [11, 11]
    cmp = W.compare_with_paper({"statistics": [{"variant": v, "level": lev, "output": o, "mean": x / 100 * 0.5,
                                                "gumbel90": math.nan} for (v, lev, o), x in _paper().items()]},
                               REPO / "examples/won2008/paper_tables.json")
    W.write_comparison(cmp, tmp_path, "best", rs["best"], cross, 2008)
    md = (tmp_path / "comparison.md").read_text()
    assert "| cells | seed 2008 (this run) | seed 1 | seed 7 |" in md
    assert "| table 2 mean | 0/72 (0%) | 72/72 (100%) | 0/72 (0%) |" in md
    assert "| statements that hold | 11/11 | 11/11 | 11/11 |" in md


def test_an_effect_that_grows_must_be_an_effect():
    """'becomes more noticeable as PGA increases': N-L / max(linear) rising from 0.94 to 0.98
    (N-L below the linear models at both levels) is no growing effect of the degradation; the
    same rise above 1 (1.04 -> 1.08) is (the red team found the first scored as holding)."""
    t = _paper()
    for hi_ratio, holds in ((0.98, False), (1.08, True)):
        u = dict(t)
        for lev, r in ((0.5, hi_ratio - 0.04), (0.6, hi_ratio)):
            lin = max(u[("L-C1", lev, "joint.P1-P2")], u[("L-C2", lev, "joint.P1-P2")])
            u[("N-L", lev, "joint.P1-P2")] = r * lin
        cells = _scored(u)["effect between the piers grows with PGA"]["cells"]
        assert cells[1]["holds"] is holds, cells[1]
