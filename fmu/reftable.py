"""The reference of a file inside an FMU (``[trajectory] kind = "file"``, ``docs/inputs.md``): a
table baked into the generated C, so that the closed-loop FMU (and the sampled controller FMU)
replay the move ``flexdesign run`` makes with no reference to wire, and their validation needs no
time-varying inputs.

* **Sampled timing** (the digital controller): the rows r_k = (theta_d, theta_d_dot,
  theta_d_ddot) at t_k = k h, k = 0..K -- the samples the sampled simulation feeds its step
  (:meth:`flexdesign.closedloop.SampledLoop.input_rows`: the file's piecewise polynomial and its
  derivatives, held before the file's first and after its last time), K the first sample after
  the file's last time.  Row K is the hold (last angle, rates 0) that every later sample reads.
  The FMU's sample k finds its row by k = round(t_k / h)
  (:func:`flexdesign.inputsignals.row_at_sample`): K + 1 rows of 3 doubles in the C.
* **Continuous timing**: the continuous loop's own expressions of time
  (:meth:`flexdesign.inputsignals.FileReference.expressions`): the polynomial pieces'
  coefficients and breaks (n - 1 pieces of deg + 1 coefficients for n samples), the same
  interpolation, held outside the file's times.

Either table holds at most :data:`MAX_TABLE_ROWS` rows; a longer file is refused
(:class:`~flexdesign.fmu.errors.FmuInputError`) before anything is generated.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from flexdesign.fmu.errors import FmuInputError
from flexdesign.inputsignals import FileReference, row_at_sample

__all__ = ["MAX_TABLE_ROWS", "EmbeddedReference", "embedded_reference", "reference_phrase",
           "sample_expression", "sample_rows"]

#: Most rows of a reference table in an FMU's C: 200 s at 1 kHz (sampled: 3 doubles a row, 16.7 MB
#: of C source and a 6.5 MB binary at the limit; continuous: 4 to 7 a row).  Beyond it the
#: generated source and its compilation grow past what an FMU should ship (measured in
#: ``docs/inputs.md``).
MAX_TABLE_ROWS = 200_000


def _rows_after(ref: FileReference, period: float) -> int:
    """K: the first sample index k >= 0 with k ``period`` after the file's last time."""
    k = max(int(np.floor(ref.t_end / period)) + 1, 0)
    while k * period <= ref.t_end:
        k += 1
    return k


def _too_long(rows: int, what: str, source: str, fix: str) -> FmuInputError:
    return FmuInputError(
        f"trajectory.file: {source}: the FMU carries the reference as a table of at most "
        f"{MAX_TABLE_ROWS} rows, this one needs {rows} ({what}); {fix}, or drive the plant FMU "
        f"(--kind plant) from a co-simulation master")


def sample_rows(loop) -> np.ndarray:
    """The rows r_k of a sampled loop's file reference at k = 0..K (module docstring): the
    loop's own per-sample inputs at those times.

    Raises
    ------
    FmuInputError
        The loop has no file reference, or it needs more than :data:`MAX_TABLE_ROWS` rows.
    """
    ref = loop.reference
    if ref is None:
        raise FmuInputError("trajectory.kind: a table of the reference is made for a reference "
                            "from a file only (kind = \"file\")")
    n = _rows_after(ref, loop.period) + 1
    if n > MAX_TABLE_ROWS:
        raise _too_long(n, f"its samples at {1 / loop.period:g} Hz up to {ref.t_end:g} s",
                        _name(ref), "end the file sooner (a run past its end holds the last "
                        "angle anyway)")
    return loop.input_rows(np.arange(n) * loop.period)


def sample_expression(loop, t_k: ca.SX) -> ca.SX:
    """theta_d, theta_d_dot, theta_d_ddot at the sample t_k from the table :func:`sample_rows`,
    as a CasADi column (what the FMU's digital part passes its controller as r_k)."""
    return row_at_sample(t_k, sample_rows(loop), loop.period)


def _name(ref: FileReference) -> str:
    """The file's name (not its folder: an FMU's description says nothing of the machine)."""
    path = ref.source.split(": ", 1)[-1]
    return Path(path).name or path


@dataclass(frozen=True)
class EmbeddedReference:
    """What an FMU carries of a file's reference (module docstring).

    Attributes
    ----------
    file : str
        The file's name.
    rule : str
        The derivative rule (:class:`~flexdesign.inputsignals.FileReference`).
    samples : int
        Rows of the file.
    t_start, t_end : float
        The file's first and last time [s].
    timing : str
        ``"sampled"`` or ``"continuous"``.
    rows, columns : int
        Size of the table in the C.
    digest : str
        SHA-256 of the table's values (what a validation compares with its configuration's).
    period : float
        Sampling period of the sampled table [s] (0 for the continuous one).
    """

    file: str
    rule: str
    samples: int
    t_start: float
    t_end: float
    timing: str
    rows: int
    columns: int
    digest: str
    period: float = 0.0

    def phrase(self) -> str:
        """What the FMU's description says of its reference."""
        span = (f"the {self.rule} through its {self.samples} samples from {self.t_start:g} to "
                f"{self.t_end:g} s, held before and after them")
        table = (f"{self.rows} samples x {self.columns} at {1 / self.period:g} Hz"
                 if self.timing == "sampled" else
                 f"{self.rows} polynomial pieces x {self.columns} coefficients")
        return f"reference: the file {self.file} ({span}), carried inside as {table}"

    def metadata(self) -> dict[str, Any]:
        """JSON-able record for the FMU's metadata."""
        return {"kind": "file", "file": self.file, "rule": self.rule, "samples": self.samples,
                "t_start": self.t_start, "t_end": self.t_end, "timing": self.timing,
                "rows": self.rows, "columns": self.columns, "period": self.period,
                "sha256": self.digest}


def _digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
    return h.hexdigest()


def embedded_reference(ref: FileReference, *, timing: str, loop=None) -> EmbeddedReference:
    """The record of the table an FMU of ``timing`` carries of ``ref`` (the sampled one from
    ``loop``, :func:`sample_rows`).

    Raises
    ------
    FmuInputError
        The table needs more than :data:`MAX_TABLE_ROWS` rows.
    """
    samples = int(ref.poly.x.size)
    common = {"file": _name(ref), "rule": ref.rule, "samples": samples,
              "t_start": ref.t_start, "t_end": ref.t_end, "timing": timing}
    if timing == "sampled":
        rows = sample_rows(loop)
        return EmbeddedReference(**common, rows=rows.shape[0], columns=rows.shape[1],
                                 digest=_digest(rows, np.array([loop.period])),
                                 period=float(loop.period))
    pieces = samples - 1
    if pieces > MAX_TABLE_ROWS:
        raise _too_long(pieces, "its polynomial pieces", _name(ref),
                        "sample the file more coarsely")
    return EmbeddedReference(**common, rows=pieces, columns=int(ref.poly.c.shape[0]),
                             digest=_digest(ref.poly.c, ref.poly.x))


def reference_phrase(kind: str, timing: str, embedded: EmbeddedReference | None, *,
                     from_file: bool = False) -> str:
    """What an FMU's description says of its reference: the file's table, the paper's (50)-(51)
    from time, or (the continuous controller) its inputs (``from_file``: the configuration's
    reference is a file, which that FMU does not carry)."""
    if embedded is not None:
        return embedded.phrase()
    if kind == "controller" and timing == "continuous":
        return ("reference: its inputs theta_d, theta_d_dot, theta_d_ddot"
                + (" (the configuration's trajectory.file is not inside it)" if from_file else ""))
    return "reference: the paper's (50)-(51), computed from time"
