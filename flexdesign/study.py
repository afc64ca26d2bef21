"""Plumbing shared by the studies that run the batch engine (robustness, tune, compare).

What a study needs around :func:`flexdesign.batch.run_batch`, once:

- :class:`Progress`: the one progress display (a tqdm bar on a terminal, plain lines in a log;
  defined in :mod:`flexdesign.progress`, with :func:`fraction_progress`, and re-exported here);
- :func:`fingerprint`: the one digest of a study's inputs (what resume compares);
- :func:`chunk_size`: the one rule for splitting runs into tasks (2-4 chunks per worker);
- :class:`StudyFolder`: the one study folder -- ``study.json`` (which study, the inputs it was
  started with), the state files and the outputs, every file written whole
  (:mod:`flexdesign.files`), and the checks that a resumed study is the interrupted one.

JSON is written by :func:`flexdesign.files.write_json` (non-finite numbers as null).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .errors import ParameterError
from .files import write_atomic, write_json
from .progress import Progress, fraction_progress

__all__ = [
    "INPUTS_FILE",
    "CHUNKS_PER_WORKER",
    "MAX_CHUNK_SIZE",
    "Progress",
    "fraction_progress",
    "fingerprint",
    "chunk_size",
    "read_state",
    "StudyFolder",
]

#: The file of a study folder that names the study and holds the inputs it was started with.
INPUTS_FILE = "study.json"
#: Chunks per worker the runs are split into when there are enough runs: a worker that finishes
#: early takes another chunk instead of idling while the last one runs.
CHUNKS_PER_WORKER = 4
#: Most runs per chunk (a chunk is also the unit of resume: a killed study loses at most one
#: unfinished chunk per worker).
MAX_CHUNK_SIZE = 20


def fingerprint(doc: Any) -> str:
    """SHA-256 of ``doc`` as canonical JSON (sorted keys; other objects by ``str``): equal for
    equal inputs in any process and on any machine."""
    text = json.dumps(doc, sort_keys=True, default=str, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def chunk_size(runs: int, workers: int) -> int:
    """Runs per chunk: :data:`CHUNKS_PER_WORKER` chunks per worker when the runs allow (fewer
    runs: one run per chunk), at most :data:`MAX_CHUNK_SIZE` runs per chunk.

    >>> chunk_size(20, 2), chunk_size(200, 2), chunk_size(5, 2), chunk_size(40, 1)
    (3, 20, 1, 10)
    """
    if runs < 1 or workers < 1:
        raise ParameterError(f"chunk size: needs runs >= 1 and workers >= 1, got {runs}, {workers}")
    return max(1, min(MAX_CHUNK_SIZE, math.ceil(runs / (CHUNKS_PER_WORKER * workers))))


def read_state(path: Path, fingerprint_: str, *, what: str) -> dict[str, Any]:
    """The state file of an interrupted ``what`` (e.g. "batch", "tuning run") at ``path``,
    checked to be the same work: its ``fingerprint`` must be ``fingerprint_``.

    Raises
    ------
    ParameterError
        ``resume: ...`` when the file is missing, unreadable or from other inputs.
    """
    try:
        state = json.loads(path.read_text("utf-8"))
    except (OSError, ValueError):
        raise ParameterError(f"resume: {path.parent} holds no interrupted {what} ({path.name} "
                             "missing or unreadable)") from None
    if not isinstance(state, dict) or state.get("fingerprint") != fingerprint_:
        raise ParameterError(f"resume: {path} was written by another {what} (other inputs); use "
                             "a new folder or the same inputs")
    return state


class StudyFolder:
    """The folder of one study: ``study.json`` (the study's name and the inputs it was started
    with), its state files and its outputs, every file written whole.

    Parameters
    ----------
    path : path
        The folder.
    study : str
        The study's name (the ``flexdesign`` subcommand: ``robustness``, ``tune``, ...).
    """

    def __init__(self, path: str | Path, study: str) -> None:
        self.path = Path(path)
        self.study = study

    def __repr__(self) -> str:
        return f"StudyFolder({str(self.path)!r}, {self.study!r})"

    @property
    def resume_command(self) -> str:
        """The command line that continues this study."""
        return f"flexdesign {self.study} --resume {self.path}"

    @classmethod
    def open(cls, study: str, given: Mapping[str, Any], *, out: str | Path | None = None,
             resume: str | Path | None = None, may_change: Sequence[str] = (),
             paths: Sequence[str] = ("config", "uncertainty", "spec")) -> tuple[dict, StudyFolder]:
        """The inputs and the folder of a study started in ``out`` or resumed from ``resume``
        (a command line's options ``given``; ``None`` or ``False``: not given).

        Started: the options given, those in ``paths`` as absolute paths (so that the study
        resumes from any folder).  Resumed: the saved inputs updated by those given again
        (:meth:`resume_inputs`).
        """
        given = {k: str(Path(v).resolve()) if k in paths and v else (v if v is not False else None)
                 for k, v in given.items()}
        if resume is None:
            return {k: v for k, v in given.items() if v is not None}, cls(out, study)
        folder = cls(resume, study)
        return folder.resume_inputs(given, may_change=may_change), folder

    def start(self, inputs: Mapping[str, Any] | None = None) -> None:
        """Create the folder and write ``study.json`` (a new study; earlier outputs of the
        folder are overwritten as the study writes its own)."""
        self.path.mkdir(parents=True, exist_ok=True)
        write_json(self.path / INPUTS_FILE, {"study": self.study, "inputs": dict(inputs or {})})

    def inputs(self, *, name: str = "resume") -> dict[str, Any]:
        """The inputs ``study.json`` holds.

        Raises
        ------
        ParameterError
            ``<name>: ...`` when the folder holds no study of this kind.
        """
        try:
            doc = json.loads((self.path / INPUTS_FILE).read_text("utf-8"))
        except (OSError, ValueError):
            raise ParameterError(f"{name}: {self.path} holds no {self.study} study "
                                 f"({INPUTS_FILE} missing or unreadable)") from None
        if not isinstance(doc, dict) or doc.get("study") != self.study \
                or not isinstance(doc.get("inputs"), dict):
            other = doc.get("study") if isinstance(doc, dict) else None
            raise ParameterError(f"{name}: {self.path} holds no {self.study} study"
                                 + (f" (it holds a {other} study)" if other else ""))
        return doc["inputs"]

    def resume_inputs(self, given: Mapping[str, Any], *, may_change: Sequence[str] = ()) -> dict:
        """The saved inputs updated by those ``given`` again (``None``: not given).

        An option given again must have its saved value, unless it is in ``may_change`` (e.g. a
        budget that may be raised); one the study was started without (it ran with the default)
        may not be given.

        Raises
        ------
        ParameterError
            Naming the options (as ``--name``) that differ.
        """
        saved = self.inputs(name="--resume")
        given = {k: v for k, v in given.items() if v is not None}
        clash = sorted(k for k, v in given.items()
                       if k not in may_change and (k not in saved or saved[k] != v))
        if clash:
            flags = ", ".join(f"--{k.replace('_', '-')}" for k in clash)
            values = "; ".join(f"{k}: saved {saved[k]!r}" if k in saved else f"{k}: not given"
                               for k in clash)
            values += "; given " + ", ".join(f"{given[k]!r}" for k in clash)
            raise ParameterError(f"--resume: {flags} differ from the interrupted study in "
                                 f"{self.path} ({values}); leave them out or start a new study")
        return saved | given

    def write(self, name: str, data: bytes) -> Path:
        """Write ``data`` to the file ``name`` of the folder, whole."""
        self.path.mkdir(parents=True, exist_ok=True)
        return write_atomic(self.path / name, data)

    def write_json(self, name: str, value: Any, *, indent: int | None = 2) -> Path:
        """Write ``value`` as JSON (non-finite numbers as null) to the file ``name``, whole."""
        self.path.mkdir(parents=True, exist_ok=True)
        return write_json(self.path / name, value, indent=indent)

    def read_state(self, name: str, fingerprint_: str) -> dict[str, Any]:
        """The state file ``name`` of the interrupted study (:func:`read_state`)."""
        return read_state(self.path / name, fingerprint_, what=f"{self.study} study")
