"""Issue 30, item 3: the check's and the studies' results show themselves in a notebook
(``_repr_html_``): the verdict first, then the result's own numbers, one embedded figure where it
helps."""

from __future__ import annotations

from html import unescape

import pytest
from htmlparts import Html

from flexdesign.analysis.check import check_stability
from flexdesign.analysis.compare import compare_items, run_compare
from flexdesign.analysis.robustness import run_robustness
from flexdesign.analysis.tune import run_tune
from flexdesign.analysis.tune_spec import parse_tune_spec
from flexdesign.params import load_preset
from flexdesign.uncertainty import parse_uncertainty

BASE = load_preset()


def _g(x: float) -> str:
    """A number as the tables print it (4 significant digits)."""
    return f"{x:.4g}"


def _one_figure(page: Html) -> None:
    assert len(page.images) == 1
    src, alt = page.images[0]
    assert src.startswith("data:image/png;base64,") and len(src) > 1000 and alt.strip()


def test_a_check_result_shows_its_verdict_first_then_each_loop_s_margins():
    chk = check_stability(BASE, modes=3)        # the paper's gains: the delayed sampled loop fails
    page = Html(chk._repr_html_())
    assert page.order[0] == "verdicts"
    head, *failures = page.verdicts
    assert head[0] == ("pass" if chk.passed else "fail") == "fail"
    assert head[1].startswith("stability check at N = 3 assumed modes (fixed N; phase margin >= 30 deg")
    assert [text for _, text in failures] == list(chk.failures) and failures
    assert all(cls == "fail" for cls, _ in failures)
    rows = page.records("each loop at the N used")
    assert len(rows) == len(chk.verdicts) == 4
    for row, v in zip(rows, chk.verdicts, strict=True):
        assert (row["point"], row["loop"]) == (v.point, v.loop)
        assert row["stable"] == ("yes" if v.stable else "no")
        assert row["phase_margin_deg"] == _g(v.phase_margin_deg)
    assert "<script" not in chk._repr_html_()


# -- the studies (small: a few short runs each) ---------------------------------------------------

@pytest.mark.slow  # two laws' 2 s runs and converged checks (~4 s CPU)
def test_a_compare_result_shows_each_law_s_verdict_then_the_laws_side_by_side():
    result = run_compare(BASE, compare_items(BASE, ["pd_strain", "pd_strain+zv"]), duration=2.0)
    page = Html(result._repr_html_())
    assert page.order == ["verdicts", "table", "img"]
    assert [text for _, text in page.verdicts] == [
        f"{r['label']}: check {'passes' if r['check_passed'] else 'fails'} at N = {r['check_modes']}"
        + ("" if r["check_converged"] else " (not converged)") for r in result.rows]
    assert [cls for cls, _ in page.verdicts] == ["pass" if r["check_passed"] else "fail"
                                                 for r in result.rows]
    side = page.table("one column per law")
    assert side["header"] == ["", "pd_strain", "pd_strain+zv"]
    by = {row[0]: row[1:] for row in side["rows"]}
    assert by["move_error_max_rad"] == [_g(r["move_error_max_rad"]) for r in result.rows]
    assert by["u_peak_V"] == [_g(r["u_peak_V"]) for r in result.rows]
    _one_figure(page)


@pytest.mark.slow  # three 2 s runs with their checks (~2 s CPU)
def test_a_robustness_result_shows_its_probabilities_first_then_a_histogram():
    spec = parse_uncertainty({"runs": 3, "seed": 5, "plant": {"F_C": {
        "distribution": "uniform", "relative": True, "low": 0.8, "high": 1.2}}}, BASE)
    result = run_robustness(BASE, spec, duration=2.0, progress=False, outputs=False)
    page = Html(result._repr_html_())
    assert page.order[0] == "verdicts"
    assert page.verdicts[0] == ("pass", "3 of 3 runs evaluated, 0 errors")
    probs = result.report["probabilities"]
    shown = {unescape(t).split(" = ")[0]: t for _, t in page.verdicts[1:]}
    failed = probs["failed"]
    lo, hi = failed["ci95"][:2]
    assert shown["P(failed)"] == (f"P(failed) = {_g(failed['probability'])} ({failed['count']} of 3 "
                                  f"runs; 95 % interval {_g(lo)} .. {_g(hi)})")
    rows = result.batch.table.to_pylist()                     # by hand from the runs' rows
    assert failed["count"] == sum(r["diverged"] or not r["check_passed"] for r in rows)
    assert len(shown) == sum(1 for p in probs.values() if "probability" in p)
    _one_figure(page)


#: A tiny search: two gains, one 3 s scenario besides the nominal plant, 6 gain sets.
TINY = {"budget": 6, "population": 3, "seed": 3, "duration": 3.0,
        "variables": {"controller": {"k_m": {"low": 0.01}, "K_r": {"low": 0.05, "high": 20.0}}},
        "objective": {"weights": {"dwell_error_max_rad": 1.0}},
        "scenarios": {"runs": 1, "seed": 4, "validation": 1, "finalists": 1,
                      "plant": {"F_C": {"distribution": "uniform", "relative": True, "low": 0.7,
                                        "high": 0.8}}}}


@pytest.mark.slow  # 6 gain sets x 2 scenarios of 3 s (~3 s CPU)
def test_a_tune_result_shows_its_verdict_and_the_variables_then_the_convergence():
    result = run_tune(BASE, parse_tune_spec(TINY, BASE, source="tiny"), progress=False)
    page = Html(result._repr_html_())
    assert page.order[0] == "verdicts"
    (verdict,) = page.verdicts
    # the paper's gains with the delayed sampled loop: nothing this small search finds passes
    assert (verdict[0] == "pass") == (result.best is not None)
    assert verdict[1].startswith("tuned:" if result.best is not None else "no gain set met")
    rows = {r["variable"]: r for r in page.records("the tuned variables")}
    assert set(rows) == {"controller.k_m", "controller.K_r"}
    assert rows["controller.k_m"]["start"] == _g(BASE.controller.k_m)
    assert rows["controller.K_r"]["start"] == _g(BASE.controller.K_r)
    _one_figure(page)
