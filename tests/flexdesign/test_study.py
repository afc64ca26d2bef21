"""The study plumbing (flexdesign.study, flexdesign.files): chunking, fingerprint, study folder,
progress, JSON, file modes, output paths checked before any work."""

from __future__ import annotations

import json
import math
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from flexdesign import study
from flexdesign.batch import BatchOptions, SerialBackend, run_batch
from flexdesign.errors import ParameterError
from flexdesign.files import atomic_path, check_writable, json_safe, write_atomic, write_json
from flexdesign.params import load_preset
from flexdesign.study import StudyFolder, chunk_size, fingerprint


@pytest.mark.parametrize("runs, workers", [(20, 2), (200, 2), (5, 2), (40, 1), (1, 4), (7, 3)])
def test_chunks_give_every_worker_several_tasks_when_the_runs_allow(runs, workers):
    size = chunk_size(runs, workers)
    chunks = math.ceil(runs / size)
    assert 1 <= size <= study.MAX_CHUNK_SIZE
    # 2-4 chunks per worker, or as many as runs allow (one run per chunk), or capped by the size
    assert chunks >= min(runs, 2 * workers) or size == study.MAX_CHUNK_SIZE
    assert chunks <= max(runs, study.CHUNKS_PER_WORKER * workers) + workers
    with pytest.raises(ParameterError):
        chunk_size(0, workers)


class _Recording(SerialBackend):
    """A serial backend that says it has two workers and records the tasks it is given."""

    workers = 2

    def __init__(self) -> None:
        self.tasks: list[int] = []

    def map(self, fn, tasks, keys, more=None):
        self.tasks += [len(t.overrides) for t in tasks]
        yield from super().map(fn, tasks, keys, more)


def test_a_20_run_batch_on_two_workers_is_not_one_chunk():
    # the friction: chunks of 20 made a 20-run study one task on one of two workers
    backend = _Recording()
    runs = [{"sensors.noise_seed": i} for i in range(20)]
    run_batch(load_preset(), runs, options=BatchOptions(duration=0.05), backend=backend,
              progress=False)
    assert sum(backend.tasks) == 20 and len(backend.tasks) >= 2 * backend.workers
    assert max(backend.tasks) - min(backend.tasks) <= max(backend.tasks) // 2 + 1


def test_fingerprint_is_canonical_and_sees_every_value():
    a = {"base": {"k": 5.0, "k_m": 0.87}, "runs": [[("plant.F_C", 5.2)]]}
    b = {"runs": [[("plant.F_C", 5.2)]], "base": {"k_m": 0.87, "k": 5.0}}
    assert fingerprint(a) == fingerprint(b)
    assert fingerprint(a) != fingerprint(a | {"base": {"k": 5.0, "k_m": 0.8700000001}})
    assert len(fingerprint(a)) == 64 and int(fingerprint(a), 16) >= 0


def test_json_writer_writes_no_nan_and_round_trips(tmp_path):
    value = {"a": math.nan, "b": [math.inf, 1.5], "c": np.float64(2.0), "d": np.arange(2),
             "e": 1 + 2j, 3: Path("x/y")}
    assert json_safe(value) == {"a": None, "b": [None, 1.5], "c": 2.0, "d": [0, 1],
                                "e": [1.0, 2.0], "3": "x/y"}
    path = write_json(tmp_path / "v.json", value)
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text)["b"] == [None, 1.5]


def test_files_get_the_usual_mode_under_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        write_atomic(tmp_path / "a.bin", b"x")
        with atomic_path(tmp_path / "sub" / "b.zip") as tmp:   # a writer that needs a file name
            tmp.write_bytes(b"y")
        os.umask(0o077)
        write_atomic(tmp_path / "private.bin", b"z")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.bin").stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "sub" / "b.zip").stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "private.bin").stat().st_mode) == 0o600
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.bin", "b.zip", "private.bin", "sub"]


def test_a_failed_writer_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "out.fmu"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("validation failed")
    assert target.read_bytes() == b"old" and list(tmp_path.iterdir()) == [target]


def test_output_paths_are_checked_without_creating_anything(tmp_path):
    afile = tmp_path / "file.txt"
    afile.write_text("x")
    assert check_writable(tmp_path / "new" / "deeper", name="--out") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()                       # nothing created
    with pytest.raises(ParameterError, match=r"--out: cannot create .*file.txt is a file"):
        check_writable(afile / "sub", name="--out")
    with pytest.raises(ParameterError, match="--out: .*file.txt exists and is not a folder"):
        check_writable(afile, name="--out")
    with pytest.raises(ParameterError, match="--out: .* is a folder, not a file"):
        check_writable(tmp_path, name="--out", folder=False)
    assert check_writable(tmp_path / "x.fmu", name="--out", folder=False)


def test_study_folder_keeps_the_inputs_and_checks_a_resume(tmp_path):
    folder = StudyFolder(tmp_path / "s", "robustness")
    with pytest.raises(ParameterError, match="resume: .* holds no robustness study"):
        folder.inputs()
    folder.start({"runs": 20, "seed": 3})
    assert folder.inputs() == {"runs": 20, "seed": 3}
    assert folder.resume_command == f"flexdesign robustness --resume {tmp_path / 's'}"
    # options given again must equal the saved ones, except those allowed to change
    assert folder.resume_inputs({"runs": 20, "duration": None}) == {"runs": 20, "seed": 3}
    assert folder.resume_inputs({"seed": 4, "budget": 9}, may_change=("seed", "budget")) == {
        "runs": 20, "seed": 4, "budget": 9}
    with pytest.raises(ParameterError, match=r"--resume: --runs, --seed differ .*runs: saved 20; "
                                             r"seed: saved 3; given 21, 9"):
        folder.resume_inputs({"runs": 21, "seed": 9})
    with pytest.raises(ParameterError, match=r"--resume: --duration differ .*duration: not given"):
        folder.resume_inputs({"duration": 30.0})        # it ran with the default: not again
    with pytest.raises(ParameterError, match="holds no tune study .*it holds a robustness study"):
        StudyFolder(tmp_path / "s", "tune").inputs()
    # a command line's options: flags not given are not inputs, files become absolute
    inputs, opened = StudyFolder.open("tune", {"config": "a.toml", "budget": None, "flag": False},
                                      out=tmp_path / "t")
    assert inputs == {"config": str(Path("a.toml").resolve())} and opened.path == tmp_path / "t"
    assert not (tmp_path / "t").exists()                          # nothing written yet


def test_state_of_another_run_is_refused(tmp_path):
    write_json(tmp_path / "state.json", {"fingerprint": "abc", "x": 1})
    assert study.read_state(tmp_path / "state.json", "abc", what="batch")["x"] == 1
    with pytest.raises(ParameterError, match="state.json was written by another batch"):
        study.read_state(tmp_path / "state.json", "abd", what="batch")
    with pytest.raises(ParameterError, match="holds no interrupted batch"):
        study.read_state(tmp_path / "none.json", "abc", what="batch")


def test_progress_is_quiet_unless_asked(capsys):
    with study.Progress(10, unit="run", enabled=False) as bar:
        bar.update(5, note="half")
    assert capsys.readouterr().err == ""
    with study.Progress(10, unit="run", enabled=True, label="runs") as bar:
        bar.update(10, note="done")
    err = capsys.readouterr().err
    assert "runs" in err and "10/10" in err and "done" in err
    progress = study.fraction_progress(enabled=True)
    for f in (0.25, 0.5, 1.0):
        progress("adaptive", f)
    assert "adaptive" in capsys.readouterr().err
