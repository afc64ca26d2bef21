"""Batch engine: rows equal simulate(), identical tables on every backend, resume, worker death."""

import math
import os
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from flexdesign.batch import (
    BatchOptions,
    DaskBackend,
    ProcessBackend,
    run_batch,
    run_metrics,
    tables_identical,
)
from flexdesign.errors import ParameterError
from flexdesign.params import load_preset
from flexdesign.simulate import simulate
from flexdesign.uncertainty import parse_uncertainty

sys.path.insert(0, str(Path(__file__).parent))  # batch_probes, importable in worker processes
import batch_probes  # noqa: E402

BASE = load_preset()
DURATION = 2.0
SPEC = parse_uncertainty({
    "runs": 8, "seed": 5,
    "plant": {"F_C": {"distribution": "uniform", "relative": True, "low": 0.8, "high": 1.2}},
    "controller": {"initial_estimates": {"F_C": {"distribution": "uniform", "low": 0.0,
                                                 "high": 3.0}}},
    "sensors": {"velocity_estimator": {"distribution": "choice", "values": ["exact", "difference"]}},
}, BASE)
RUNS = SPEC.runs_overrides()


@pytest.fixture(scope="module")
def serial():
    return run_batch(BASE, RUNS, options=BatchOptions(duration=DURATION, chunk_size=3),
                     progress=False)


def test_a_row_is_what_simulate_gives_for_that_parameter_set(serial):
    rows = serial.table.to_pylist()
    assert [r["run"] for r in rows] == list(range(8))
    assert {r["sensors.velocity_estimator"] for r in rows} == {"exact", "difference"}
    for i in (0, 5):
        params = BASE.with_overrides({
            "plant": {"F_C": RUNS[i]["plant.F_C"]},
            "controller": {"initial_estimates": {"F_C": RUNS[i]["controller.initial_estimates.F_C"]}},
            "sensors": {"velocity_estimator": RUNS[i]["sensors.velocity_estimator"],
                        "noise_seed": RUNS[i]["sensors.noise_seed"]}})
        run = simulate(params, duration=DURATION)
        ref = run_metrics(run.t, np.column_stack(list(run.signals.values())), params, "adaptive")
        for name, value in ref.items():
            assert rows[i][name] == value or (math.isnan(value) and math.isnan(rows[i][name])), name
        assert rows[i]["diverged"] is False and rows[i]["error"] == ""
    # the initial estimate really entered the run: the F_C estimate differs between runs
    assert len({round(r["F_C_hat_final"], 9) for r in rows}) == 8


def test_a_chunk_runs_blas_single_threaded_and_restores_the_callers_threads():
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=2, user_api="blas"):
        assert batch_probes.blas_threads() == 2
        rows = run_batch(BASE, RUNS[:2], options=BatchOptions(duration=0.05, chunk_size=1),
                         evaluators=(batch_probes.BlasThreads(),), progress=False).table
        assert rows.column("blas_threads").to_pylist() == [1, 1]
        assert batch_probes.blas_threads() == 2      # the caller's limit is back after each chunk


def test_units_are_in_the_schema(serial):
    units = {f.name: f.metadata[b"unit"].decode() for f in serial.table.schema}
    assert units["plant.F_C"] == "V" and units["u_peak_V"] == "V"
    assert units["move_error_max_rad"] == "rad" and units["diverged_time_s"] == "s"
    assert "time_simulation_s" not in serial.table.column_names
    assert serial.timings.num_rows == 8 and np.all(serial.timings.column("time_simulation_s")
                                                   .to_numpy() > 0)


@pytest.mark.slow
def test_process_pool_and_dask_give_the_serial_table(serial):
    with ProcessBackend(2) as backend:
        local = run_batch(BASE, RUNS, options=BatchOptions(duration=DURATION, chunk_size=2),
                          backend=backend, progress=False)
    assert tables_identical(local.table, serial.table)
    with DaskBackend(workers=2) as backend:
        # the workers run without Dask's malloc trimming (flexdesign.backends._worker_environ),
        # with single-threaded BLAS/OpenMP and the slow event-loop tick
        def environment():
            import dask
            return (os.environ.get("MALLOC_TRIM_THRESHOLD_"), os.environ.get("OMP_NUM_THREADS"),
                    dask.config.get("distributed.admin.tick.interval"))

        assert set(backend.client.run(environment).values()) == {(None, "1", "1s")}
        dask = run_batch(BASE, RUNS, options=BatchOptions(duration=DURATION, chunk_size=5),
                         backend=backend, progress=False)
    assert tables_identical(dask.table, serial.table)
    # a changed value changes the table (the comparison can fail)
    other = [dict(r) for r in RUNS]
    other[3]["plant.F_C"] *= 1.01
    changed = run_batch(BASE, other, options=BatchOptions(duration=DURATION, chunk_size=3),
                        progress=False)
    assert not tables_identical(changed.table, serial.table)


def test_resume_after_an_interrupted_run_equals_the_uninterrupted_run(tmp_path, serial):
    log, marker = tmp_path / "log", tmp_path / "marker"
    probe = batch_probes.SeedLog(str(log), str(marker), RUNS[4]["sensors.noise_seed"],
                                 interrupt=True)
    options = BatchOptions(duration=DURATION, chunk_size=3)
    with pytest.raises(KeyboardInterrupt):
        run_batch(BASE, RUNS, options=options, evaluators=(probe,), out_dir=tmp_path,
                  progress=False)
    parts = sorted(p.name for p in (tmp_path / "chunks").glob("part-*.parquet"))
    assert parts == ["part-0000000.parquet"]           # chunk 0 done, chunk 1 interrupted
    resumed = run_batch(BASE, RUNS, options=options, evaluators=(probe,), out_dir=tmp_path,
                        resume=True, progress=False)
    assert (resumed.chunks_reused, resumed.chunks_computed) == (1, 2)
    assert tables_identical(resumed.table.drop_columns(["seed_logged"]), serial.table)
    counts = Counter(int(s) for s in log.read_text().split())
    assert all(counts[r["sensors.noise_seed"]] == 1 for r in RUNS[:3])   # chunk 0 not recomputed
    # a resume with other inputs is refused
    with pytest.raises(ParameterError, match="written by another batch"):
        run_batch(BASE, RUNS[:5], options=options, evaluators=(probe,), out_dir=tmp_path,
                  resume=True, progress=False)



def test_a_resume_is_refused_by_the_fingerprint_when_only_a_value_differs(tmp_path):
    """The refusal by the manifest's fingerprint alone: the same number of runs and chunks (the
    manifest's other fields agree), a value, an option or the manifest's digest changed (the
    resume above also changes the run count, which the manifest tells by itself)."""
    import json

    runs = [{"plant.F_C": BASE.plant.F_C * f} for f in (0.9, 1.1)]
    options = BatchOptions(duration=0.05, chunk_size=1)
    done = run_batch(BASE, runs, options=options, out_dir=tmp_path, progress=False)
    manifest = tmp_path / "chunks" / "manifest.json"
    parts = sorted(p.name for p in (tmp_path / "chunks").glob("part-*.parquet"))
    assert parts == ["part-0000000.parquet", "part-0000001.parquet"]
    again = run_batch(BASE, runs, options=options, out_dir=tmp_path, resume=True, progress=False)
    assert (again.chunks_reused, again.chunks_computed) == (2, 0)   # the same batch: reused
    assert tables_identical(again.table, done.table)
    other_value = [runs[0], {"plant.F_C": BASE.plant.F_C * 1.1000001}]
    for other, opts in ((other_value, options),
                        (runs, BatchOptions(duration=0.06, chunk_size=1))):
        with pytest.raises(ParameterError, match="resume: .*manifest.json was written by another "
                                                 "batch \\(other inputs\\)"):
            run_batch(BASE, other, options=opts, out_dir=tmp_path, resume=True, progress=False)
    saved = json.loads(manifest.read_text())
    assert saved["runs"] == 2 and saved["chunk_size"] == 1
    manifest.write_text(json.dumps(saved | {"fingerprint": "0" * 64}))  # a foreign manifest
    with pytest.raises(ParameterError, match="written by another batch"):
        run_batch(BASE, runs, options=options, out_dir=tmp_path, resume=True, progress=False)
    # nothing was computed or removed by the refusals
    assert sorted(p.name for p in (tmp_path / "chunks").glob("part-*.parquet")) == parts

@pytest.mark.slow
def test_a_dask_worker_that_dies_costs_only_its_chunk(tmp_path, serial):
    log, marker = tmp_path / "log", tmp_path / "marker"
    killed = RUNS[3]["sensors.noise_seed"]        # first run of chunk 1 (chunks of 3)
    probe = batch_probes.SeedLog(str(log), str(marker), killed)
    with DaskBackend(workers=2) as backend:
        result = run_batch(BASE, RUNS, options=BatchOptions(duration=DURATION, chunk_size=3),
                           evaluators=(probe,), backend=backend, progress=False)
    assert marker.exists()                       # the worker really died
    assert tables_identical(result.table.drop_columns(["seed_logged"]), serial.table)
    counts = Counter(int(s) for s in log.read_text().split())
    assert counts[killed] == 2
    assert all(counts[r["sensors.noise_seed"]] == 1 for i, r in enumerate(RUNS) if i != 3)


def test_a_diverging_run_is_a_row_with_nan_metrics():
    runs = [{"sensors.computation_delay": 1, "sensors.ideal": True},
            {"sensors.computation_delay": 0, "sensors.ideal": True}]
    rows = run_batch(BASE, runs, options=BatchOptions(duration=1.5), progress=False).table.to_pylist()
    assert rows[0]["diverged"] is True and rows[0]["diverged_signal"] == "u"
    assert 0.5 < rows[0]["diverged_time_s"] < 1.2
    assert math.isnan(rows[0]["move_error_max_rad"]) and math.isnan(rows[0]["u_peak_V"])
    assert rows[1]["diverged"] is False and rows[1]["move_error_max_rad"] > 0


def test_an_invalid_run_is_recorded_not_raised():
    runs = [{"trajectory.t_m": 3.5}, {"trajectory.t_m": 2.0}]
    rows = run_batch(BASE, runs, options=BatchOptions(duration=0.5), progress=False).table.to_pylist()
    assert "trajectory.t_f: must be > trajectory.t_m" in rows[0]["error"]
    assert rows[1]["error"] == ""


def test_options_are_validated():
    with pytest.raises(ParameterError, match="chunk_size: must be an integer >= 1"):
        BatchOptions(chunk_size=0)
    with pytest.raises(ParameterError, match="duration: must be > 0, got -1"):
        BatchOptions(duration=-1.0)
    with pytest.raises(ParameterError, match="plant.F_C: the runs give values of different types"):
        run_batch(BASE, [{"plant.F_C": 5.0}, {"plant.F_C": "high"}], progress=False)
