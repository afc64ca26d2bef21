"""compare's probabilities are robustness's on the same draws, each in its own column: a quick
case (tests/analysis/test_compare.py holds the slow ones) whose draws fail the check without
being unstable, so that P(check fails) and P(unstable) differ."""

from __future__ import annotations

import pytest

from flexdesign.analysis.compare import compare_items, compare_markdown, run_compare
from flexdesign.analysis.robustness import LinearVerdicts, run_robustness
from flexdesign.params import load_params
from flexdesign.uncertainty import parse_uncertainty

BASE = load_params(None)
DURATION = 2.2  # into the first dwell, so that every figure of a row is defined
#: The hub inertia +-20 %: pd_strain's sampled PM moves around its nominal 51.3 deg (50.3 to
#: 52.1 deg over these draws, every loop stable), and the check's criterion, 51 deg, is put among
#: them: some draws fail the check, none is unstable.
SPEC = parse_uncertainty({
    "runs": 6, "seed": 11,
    "plant": {"J_h": {"distribution": "uniform", "relative": True, "low": 0.8, "high": 1.2}},
}, BASE)
CRITERIA = LinearVerdicts(min_phase_margin_deg=51.0, lag_margin=False)


def test_p_check_fails_and_p_unstable_are_robustness_figures_on_the_same_draws():
    (item,) = compare_items(BASE, ["pd_strain"])
    result = run_compare(BASE, [item], duration=DURATION, uncertainty=SPEC, linear=CRITERIA)
    (row,) = result.rows
    study = run_robustness(item.params, SPEC, duration=DURATION, linear=CRITERIA, outputs=False,
                           progress=False)
    probs = study.report["probabilities"]
    table = study.batch.table.to_pylist()
    failing = sum(not r["check_passed"] for r in table)
    unstable = sum(not r["check_stable"] for r in table)
    assert 0 < failing < SPEC.runs and unstable < failing  # the case tells the columns apart
    assert row["p_check_fails"] == probs["check_failed"]
    assert row["p_unstable"] == probs["unstable"]
    assert (row["p_check_fails"]["count"], row["p_unstable"]["count"]) == (failing, unstable)
    assert row["p_check_fails"]["probability"] == pytest.approx(failing / SPEC.runs, rel=1e-15)
    assert row["runs"] == SPEC.runs
    # and compare.md shows each in its column
    head, _, line = compare_markdown(result).splitlines()[:3]
    cells = dict(zip((c.strip() for c in head.split("|")), (c.strip() for c in line.split("|")),
                     strict=True))
    assert cells["P(check fails) [95 %]"].startswith(f"{failing / SPEC.runs:.2f} [")
    assert cells["P(unstable) [95 %]"].startswith(f"{unstable / SPEC.runs:.2f} [")
