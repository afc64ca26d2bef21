"""Issue 30, item 3: a simulation and an experiment show themselves in a notebook
(``_repr_html_``): what ran first, then their own numbers; an experiment with its figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from htmlparts import Html

from flexdesign.experiment import run_law
from flexdesign.metrics import METRICS
from flexdesign.params import load_params
from flexdesign.simulate import simulate

PD = load_params(Path(__file__).resolve().parents[2] / "examples" / "controllers" / "pd_strain.toml")


@pytest.fixture(scope="module")
def run():
    return simulate(PD, duration=1.0)


def test_a_simulation_shows_what_ran_then_each_signal_s_range_and_final_value(run):
    page = Html(run._repr_html_())
    assert page.order == ["verdicts", "table"]
    ((cls, head),) = page.verdicts
    assert cls == "info"                                   # a run alone decides nothing
    assert head.startswith(f"pd_strain, sampled: {len(run.t)} samples, t = 0 .. {run.t[-1]:g} s")
    rows = {r["signal"]: r for r in page.records(column="signal")}
    assert set(rows) == set(run.signals)
    for name, v in run.signals.items():
        assert rows[name]["unit"] == run.units.get(name, "")
        assert rows[name]["min"] == f"{np.min(v):.4g}" and rows[name]["max"] == f"{np.max(v):.4g}"
        assert rows[name]["final"] == f"{v[-1]:.4g}"
    # the hub starts at rest at 0 and moves forward: its range, typed here
    assert rows["theta"]["min"] == "0" and float(rows["theta"]["max"]) > 0.5


def test_a_law_s_experiment_shows_its_verdict_its_metrics_and_its_figure():
    result = run_law(PD, duration=1.0, truncation=False)
    page = Html(result._repr_html_())
    assert page.order == ["verdicts", "table", "img"]
    assert page.verdicts[0][1].startswith("pd_strain: 1 s simulated at 1000 Hz with N = 3 modes")
    rows = {r["metric"]: r for r in page.records("metrics")}
    (m,) = result.metrics["controllers"].values()
    worst = max(m["move_error_max_rad"])
    assert rows["move_error_max_rad"]["pd_strain"] == f"{worst:.4g}"
    assert rows["move_error_max_rad"]["unit"] == METRICS["move_error_max_rad"].unit
    assert rows["dwell_error_max_rad"]["pd_strain"] == "none"        # 1 s: the first move only
    ((src, alt),) = page.images
    assert src.startswith("data:image/png;base64,") and "Figure 3" in alt


@pytest.mark.slow  # the paper's three laws, 3 s each (one move, one dwell), with N + 2 modes
def test_the_paper_s_experiment_shows_its_claims_about_figure3_first_then_figure3():
    from flexdesign.experiment import run_experiment
    from flexdesign.figure3 import claim_verdicts

    result = run_experiment(load_params(), duration=3.0)
    page = Html(result._repr_html_())
    assert page.order[0] == "verdicts"
    claims = claim_verdicts(result.metrics)
    assert [cls for cls, _ in page.verdicts] == [
        {True: "pass", False: "fail", None: "info"}[c.holds] for c in claims]
    assert all(c.claim.statement in text and c.figures in text
               for c, (_, text) in zip(claims, page.verdicts, strict=True))
    ((src, alt),) = page.images
    assert src.startswith("data:image/png;base64,") and alt.startswith("adaptive's run in the layout")
