"""The metric registry: one entry declares a figure for every output that reports figures."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest

from flexdesign.analysis.errors import TuneSpecError
from flexdesign.analysis.robustness import summarise
from flexdesign.analysis.tune import parse_tune_spec
from flexdesign.batch import BatchOptions, run_batch, simulation_columns
from flexdesign.controllers import LAWS
from flexdesign.experiment import run_law
from flexdesign.metrics import METRICS, Metric, run_context, table_metrics, tip_metrics, tunable_names
from flexdesign.params import load_preset
from flexdesign.simulate import SimulationResult
from flexdesign.trajectory import reference, segments

BASE = load_preset()
DURATION = 1.0


def _u_mean(run, context) -> float:
    return float(np.mean(run["u"]))


#: A figure the registry does not have: the mean voltage.
U_MEAN = Metric("u_mean_V", "V", "mean of u", _u_mean, "voltage", label="u mean")


def test_every_metric_has_a_unit_a_description_and_a_place():
    metrics = [*METRICS.values(), *table_metrics()]
    for m in metrics:
        assert m.unit.strip() and m.description.strip(), m.name
        assert m.reported or m.tabled or m.compare_label is not None, m.name
    assert all(name == m.name for name, m in METRICS.items())
    names = [m.name for m in table_metrics()]
    assert len(names) == len(set(names))
    assert set(tunable_names()) <= set(names)  # a tune spec reads the batch table


def test_the_estimate_columns_are_the_laws_reported_estimates():
    reported: dict[str, str] = {}
    for make in LAWS.values():
        for name, unit in make().reported_estimates:
            reported.setdefault(name, unit)
    hats = [(c[0], c[2]) for c in simulation_columns() if c[0].endswith("_hat_final")]
    assert hats == [(f"{n}_hat_final", u) for n, u in reported.items()]
    assert hats  # the paper's law reports its estimates


def test_a_metric_added_to_the_registry_appears_in_every_output(monkeypatch):
    monkeypatch.setitem(METRICS, U_MEAN.name, U_MEAN)
    # the batch table: a float column with its unit, what the run gives
    batch = run_batch(BASE, [{}], options=BatchOptions(duration=DURATION), progress=False)
    field = batch.table.schema.field("u_mean_V")
    assert field.metadata[b"unit"] == b"V"
    names = batch.table.column_names
    assert names.index("u_mean_V") < names.index("J_h_hat_final")  # before the estimates
    # metrics.json and the run summary
    result = run_law(BASE, duration=DURATION, truncation=False)
    (run,), (figures,) = result.runs.values(), result.metrics["controllers"].values()
    assert figures["u_mean_V"] == float(np.mean(run["u"]))
    assert batch.table.column("u_mean_V")[0].as_py() == figures["u_mean_V"]
    head = result.summary().splitlines()[1]
    assert head.rstrip().endswith("u mean")
    assert re.search(rf"{figures['u_mean_V']:.3f} V$", result.summary().splitlines()[3])
    # the robustness quantiles
    assert summarise(batch.table, [])["metric_quantiles"]["u_mean_V"]["n"] == 1
    # a tune spec may name it, and a misspelling is told the name
    spec = {"variables": {"controller": {"k_m": {"low": 0.01}}}, "duration": 5.0,
            "objective": {"weights": {"u_mean_V": 1.0}}}
    assert dict(parse_tune_spec(spec, BASE).weights) == {"u_mean_V": 1.0}
    assert "u_mean_V" in tunable_names()
    spec["objective"]["weights"] = {"u_mean_v": 1.0}
    with pytest.raises(TuneSpecError, match=r"objective\.weights\.u_mean_v: unknown metric "
                                            r"\(did you mean 'u_mean_V'\?\)"):
        parse_tune_spec(spec, BASE)


def test_a_metric_left_out_of_the_table_is_not_a_column_nor_tunable(monkeypatch):
    monkeypatch.setitem(METRICS, U_MEAN.name, replace(U_MEAN, tabled=False))
    assert "u_mean_V" not in [c[0] for c in simulation_columns()]
    assert "u_mean_V" not in tunable_names()


def test_an_undefined_figure_is_nan_in_the_table_and_unknown_in_the_tables():
    curvature, settling = METRICS["curvature_dwell_max"], METRICS["tip_settling_time_s"]
    assert curvature.worst(None) is None and math.isnan(curvature.column_value(None, None))
    assert settling.worst([0.5, None]) is None and settling.unknown == "not settled"
    assert settling.worst([0.5, 0.7]) == 0.7


def test_the_residual_window_opens_0_2_s_after_a_move_and_closes_with_the_dwell():
    """A step-shaped tip (no decaying sine: tests/flexdesign/test_tip_metrics.py has that one):
    40 mm through every move, a 30 mm swing that ends 5 ms before the window opens, a 5 mm
    burst from 5 ms after it, then plateaus 50 um either side of the 1 mm band."""
    h, duration = BASE.sensors.period, 6.0
    t = np.arange(int(round(duration / h))) * h
    dwells = segments(BASE.trajectory, duration).dwells
    assert len(dwells) == 2
    w = np.full_like(t, 0.040)                         # the moves: larger than anything below
    settle_at = (0.6, 0.8)                             # s after the move, per dwell (1 s)
    for (a, b), ts in zip(dwells, settle_at, strict=True):
        tau = t - a
        inside = (t >= a) & (t < b)
        w[inside] = 0.0
        w[inside & (tau >= 0.05) & (tau < 0.195)] = -0.030  # before the window: not residual
        w[inside & (tau >= 0.205) & (tau < 0.25)] = 0.005   # the largest |w| in the window
        w[inside & (tau >= 0.25) & (tau < ts)] = -1.05e-3   # just outside the band
        w[inside & (tau >= ts)] = 0.95e-3                   # just inside it, to the dwell's end
    theta_d = reference(BASE.trajectory, t)[0]
    run = SimulationResult(t=t, signals={"theta": theta_d.copy(), "theta_d": theta_d, "w_tip": w},
                           controller="synthetic", mode="sampled", wall_time_s=0.0,
                           compile_time_s=0.0)
    m = tip_metrics(run, BASE)
    assert m["tip_residual_vibration_m"] == [0.005, 0.005]
    assert m["tip_settling_time_s"] == pytest.approx(list(settle_at), abs=1.5 * h)
    # a tip that leaves the band again in the last sample of a dwell has not settled in it
    last = np.flatnonzero(t < dwells[1][1])[-1]
    w[last] = -1.05e-3
    m = tip_metrics(run, BASE)
    assert m["tip_settling_time_s"][0] == pytest.approx(settle_at[0], abs=1.5 * h)
    assert m["tip_settling_time_s"][1] is None
    # the batch column counts a dwell that did not settle as the dwell's length
    settling = METRICS["tip_settling_time_s"]
    assert settling.worst(m["tip_settling_time_s"]) is None
    assert settling.column_value(m["tip_settling_time_s"], run_context(run, BASE)) == (
        BASE.trajectory.t_f - BASE.trajectory.t_m)
