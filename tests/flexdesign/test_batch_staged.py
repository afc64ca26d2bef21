"""Staged batches (run_staged: the second stage of a run starts when its first-stage row is known)
and the workers' one base set (a task's unpickled copy hits the caches the first copy filled)."""

import pickle

import pytest

from flexdesign import batch
from flexdesign.batch import (
    BatchOptions,
    DaskBackend,
    ProcessBackend,
    run_batch,
    run_staged,
    tables_identical,
)
from flexdesign.cache import caches
from flexdesign.errors import ParameterError
from flexdesign.params import load_preset

BASE = load_preset()
OPTIONS = BatchOptions(duration=1.0)
FIRST = [{"plant.F_C": f} for f in (4.0, 5.0, 6.0, 7.0, 5.5)]


def _then(i, row):
    """Follow-ups decided by the row itself: two friction levels for a run with F_C above 5.2
    (and its own F_C echoed, which only the row carries)."""
    if row["plant.F_C"] <= 5.2:
        return []
    return [{"plant.F_C": row["plant.F_C"], "plant.F_V": v} for v in (0.5, 1.5)]


@pytest.fixture(scope="module")
def serial():
    return run_staged(BASE, FIRST, _then, options=OPTIONS)


def _expected_then():
    return {i: [{"plant.F_C": o["plant.F_C"], "plant.F_V": v} for v in (0.5, 1.5)]
            for i, o in enumerate(FIRST) if o["plant.F_C"] > 5.2}


def test_the_stages_rows_are_the_batch_rows_of_the_same_runs(serial):
    assert tables_identical(serial.first, run_batch(BASE, FIRST, options=OPTIONS,
                                                    progress=False).table)
    expected = _expected_then()
    assert [i for i, t in enumerate(serial.then) if t is not None] == sorted(expected) == [2, 3, 4]
    for i, runs in expected.items():
        assert tables_identical(serial.then[i], run_batch(BASE, runs, options=OPTIONS,
                                                          progress=False).table)
    # serially: 5 first runs in chunks of chunk_size(5, 1) = 2 -> 3 tasks; each follow-up list
    # of 2 runs in one chunk (chunk_size(2, 1) = 1 -> 2 tasks): 3 + 3 x 2 tasks
    assert serial.tasks == 3 + 3 * 2 and serial.critical_path_runs == 2 + 1


def test_bad_input_is_refused_as_the_batch_refuses_it():
    with pytest.raises(ParameterError, match="runs: need at least one run"):
        run_staged(BASE, [], _then, options=OPTIONS)
    with pytest.raises(ParameterError, match="plant.F_V: the runs give values of different types"):
        run_staged(BASE, FIRST[:1], lambda i, row: [{"plant.F_V": 1.0}, {"plant.F_V": "x"}],
                   options=OPTIONS)


def test_an_unpickled_task_hits_the_caches_its_first_copy_filled():
    """Every task reaches a worker as its own unpickled copy of the base set, whose NaN fields
    (link.length, link.tip_mass) equal no other copy's: without the worker's one base set each
    chunk calibrated the link and designed the law again."""
    runs = ({"plant.F_C": 5.0},)
    options = BatchOptions(duration=0.2, design="nominal")
    task = batch._Task(BASE, 0, runs, options, (), batch._schema_spec(BASE, runs, options, ()))
    copies = [pickle.loads(pickle.dumps(task)) for _ in range(2)]
    assert copies[0].base != copies[1].base  # NaN != NaN: what made every task a cache miss
    batch.run_chunk(copies[0])
    before = {c.name: c.misses for c in caches()}
    batch.run_chunk(copies[1])
    after = {c.name: c.misses for c in caches()}
    assert after["plant.calibrations"] == before["plant.calibrations"]
    assert after["design.run_designs"] == before["design.run_designs"]


@pytest.mark.slow
def test_processes_and_dask_run_the_same_stages(serial):
    for make in (lambda: ProcessBackend(2), lambda: DaskBackend(workers=2)):
        with make() as backend:
            staged = run_staged(BASE, FIRST, _then, options=BatchOptions(duration=1.0),
                                backend=backend)
        assert tables_identical(staged.first, serial.first)
        assert [t is None for t in staged.then] == [t is None for t in serial.then]
        for mine, theirs in zip(staged.then, serial.then, strict=True):
            assert mine is None or tables_identical(mine, theirs)
        # two workers: chunk_size(5, 2) = 1 and chunk_size(2, 2) = 1: a task per run
        assert staged.tasks == 5 + 3 * 2 and staged.critical_path_runs == 1 + 1
