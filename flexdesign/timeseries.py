"""Time-series tables a user gives: reading them and checking them, once for every reader.

A table is a CSV file with a header row, or a Parquet file (read with pyarrow), whose columns are
signals sampled at the times of a time column.  :func:`read_table` reads the named columns as
float arrays and checks them; :func:`check_time` checks a time column.  Every input file of this
kind -- a reference for a closed-loop run (``[trajectory] kind = "file"``), a voltage for an
open-loop run (``flexdesign run --voltage``), a rig log -- is read here, so a bad file reads the
same wherever it is given.

The file formats (``docs/inputs.md``):

- **CSV**: UTF-8 text, fields separated by commas (or semicolons, or tabs: the separator the
  header row uses), the first row that is neither blank nor a comment (``#`` first) the header.
  A header field names its column, optionally followed by its unit in brackets (``t [s]``,
  ``theta_d [rad]``: what ``flexdesign run`` writes in ``timeseries.csv``).  Blank lines and
  comment lines are skipped; every other line is a row of numbers (``nan``, ``inf`` are read and
  refused as not finite).
- **Parquet** (recognised by its ``PAR1`` magic bytes, whatever the file's name): numeric
  columns (integer or floating), named as in CSV (a unit in brackets is allowed); a null is
  refused like a NaN.

The checks, each a :class:`~flexdesign.errors.ParameterError` whose message starts with ``what``
and the file and names the row (data rows numbered from 1; in CSV also the file's line) and the
column: the file cannot be read (missing, a folder, not UTF-8, not Parquet); a required column is
missing (the message lists the file's columns); a column's unit in the header is not the one
expected; a field is empty, not a number, NaN or infinite; a row has another number of fields
than the header; fewer than 2 rows; the time column (the first of ``columns``) does not
increase strictly, or spans less than ``period``.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from .errors import ParameterError

__all__ = ["read_table", "check_time", "column_name", "MIN_ROWS"]

#: Fewest rows of a time series (two samples make the shortest interval).
MIN_ROWS = 2

_PARQUET_MAGIC = b"PAR1"
_HEADER = re.compile(r"^\s*(?P<name>[^\[\]]*?)\s*(?:\[(?P<unit>[^\[\]]*)\])?\s*$")


def column_name(field: str) -> tuple[str, str | None]:
    """The name and the unit of a header field: ``"t [s]" -> ("t", "s")``,
    ``"theta_d" -> ("theta_d", None)``."""
    m = _HEADER.match(field)
    if m is None:
        return field.strip(), None
    unit = m.group("unit")
    return m.group("name"), None if unit is None else unit.strip()


def check_time(t: np.ndarray, *, what: str, period: float | None = None,
               row: Callable[[int], str] | None = None) -> np.ndarray:
    """Check a time column: at least :data:`MIN_ROWS` finite samples, strictly increasing, and
    spanning at least ``period``.

    Parameters
    ----------
    t : array_like
        The times, s.
    what : str
        What the message starts with (the key or option and the file).
    period : float, optional
        Shortest admissible span ``t[-1] - t[0]``, s (e.g. one sampling period).
    row : callable, optional
        ``row(i) -> text`` naming the row of index ``i`` (default ``"row i + 1"``).

    Returns
    -------
    ndarray
        ``t`` as a 1-D float array.

    Raises
    ------
    ParameterError
        Naming the row and the rule broken.
    """
    row = row or (lambda i: f"row {i + 1}")
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise ParameterError(f"{what}: time must be one column, got an array of shape {t.shape}")
    if t.size < MIN_ROWS:
        raise ParameterError(f"{what}: too short: {t.size} row{'s' if t.size != 1 else ''}, "
                             f"a time series needs at least {MIN_ROWS}")
    bad = ~np.isfinite(t)
    if bad.any():
        i = int(np.argmax(bad))
        raise ParameterError(f"{what}: {row(i)}: time is {float(t[i])!r}, must be a finite number")
    back = np.diff(t) <= 0
    if back.any():
        i = int(np.argmax(back)) + 1
        raise ParameterError(f"{what}: {row(i)}: time {t[i]:.10g} s is not after the previous "
                             f"row's {t[i - 1]:.10g} s (time must increase strictly)")
    span = float(t[-1] - t[0])
    if period is not None and span < period * (1 - 1e-9):
        raise ParameterError(f"{what}: too short: it spans {span:.6g} s, less than one sampling "
                             f"period ({period:g} s)")
    return t


def read_table(path: str | Path, *, columns: Sequence[str], optional: Sequence[str] = (),
               what: str, units: Mapping[str, str] | None = None,
               period: float | None = None) -> dict[str, np.ndarray]:
    """Read and check the named columns of a time-series table (CSV or Parquet).

    Parameters
    ----------
    path : path
        The file (CSV with a header row, or Parquet: the module docstring).
    columns : sequence of str
        The columns that must be there, by name (a header's unit in brackets is not part of it);
        the first is the time column, s, checked by :func:`check_time`.
    optional : sequence of str
        Columns read when the file has them.
    what : str
        What the file is, to start every message with (a key, ``trajectory.file``, or an option,
        ``--voltage``); the file's path follows it.
    units : mapping, optional
        The expected unit of a column by name: a header that states another unit is refused (one
        that states none is read as in the expected unit).
    period : float, optional
        Shortest admissible span of the time column, s (:func:`check_time`).

    Returns
    -------
    dict of str to ndarray
        Each column read (the required ones and the optional ones present) as a float array.

    Raises
    ------
    ParameterError
        ``<what>: <path>: ...`` naming the problem, the row and the column (module docstring).
    """
    path = Path(path)
    where = f"{what}: {path}"
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ParameterError(f"{where}: cannot read the file ({exc.strerror or exc})") from None
    wanted = list(dict.fromkeys([*columns, *optional]))
    if data[:4] == _PARQUET_MAGIC:
        names, values, row = _parquet(data, wanted, where)
    else:
        names, values, row = _csv(data, wanted, where)
    missing = [c for c in columns if c not in names]
    if missing:
        plural = "s" if len(missing) > 1 else ""
        listed = ", ".join(repr(n) for n in names) or "none"
        raise ParameterError(f"{where}: missing column{plural} {', '.join(map(repr, missing))} "
                             f"(the file has: {listed}; a header field is a name, optionally "
                             "with its unit in brackets, e.g. 't [s]')")
    for name, unit in (units or {}).items():
        stated = names.get(name)
        if stated is not None and stated != unit:
            raise ParameterError(f"{where}: column {name!r} is in [{stated}] by its header, "
                                 f"expected [{unit}]: convert it to {unit}")
    out: dict[str, np.ndarray] = {}
    for name in wanted:
        if name not in values:
            continue
        v = values[name]
        bad = ~np.isfinite(v)
        if bad.any():
            i = int(np.argmax(bad))
            kind = "NaN" if math.isnan(v[i]) else repr(float(v[i]))
            raise ParameterError(f"{where}: {row(i)}, column {name!r}: {kind}, every value must "
                                 "be a finite number")
        out[name] = v
    n = len(next(iter(out.values()))) if out else 0
    if n < MIN_ROWS:
        raise ParameterError(f"{where}: too short: {n} row{'s' if n != 1 else ''}, a time "
                             f"series needs at least {MIN_ROWS}")
    check_time(out[columns[0]], what=where, period=period,
               row=lambda i: f"{row(i)}, column {columns[0]!r}")
    return out


def _csv(data: bytes, wanted: list[str], where: str):
    """(names -> unit, values by name, row namer) of a CSV table's ``wanted`` columns."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{where}: not UTF-8 text (byte {data[exc.start]:#04x} at offset "
                             f"{exc.start}): a CSV table is UTF-8 text, a Parquet file starts with "
                             "PAR1") from None
    lines = [(i + 1, line) for i, line in enumerate(text.splitlines())
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise ParameterError(f"{where}: empty: no header row (a CSV table starts with a header "
                             "row naming its columns, e.g. 't [s],theta_d [rad]')")
    header_line, header = lines[0]
    delimiter = next((d for d in (",", ";", "\t") if d in header), ",")
    fields = next(csv.reader([header], delimiter=delimiter))
    parsed = [column_name(f) for f in fields]
    names: dict[str, str | None] = {}
    for name, unit in parsed:
        if name in names:
            raise ParameterError(f"{where}: line {header_line}: column {name!r} is named twice "
                                 "in the header")
        names[name] = unit
    index = {name: j for j, (name, _) in enumerate(parsed)}
    body = lines[1:]
    line_of = [n for n, _ in body]

    def row(i: int) -> str:
        return f"row {i + 1} (line {line_of[i]})"

    rows = list(csv.reader(io.StringIO("\n".join(line for _, line in body)),
                           delimiter=delimiter))
    for i, r in enumerate(rows):
        if len(r) != len(fields):
            raise ParameterError(f"{where}: {row(i)}: {len(r)} field{'s' if len(r) != 1 else ''}, "
                                 f"the header has {len(fields)}")
    values: dict[str, np.ndarray] = {}
    for name in wanted:
        if name not in index:
            continue
        j = index[name]
        v = np.empty(len(rows))
        for i, r in enumerate(rows):
            cell = r[j].strip()
            try:
                v[i] = float(cell)
            except ValueError:
                text_ = "empty" if not cell else f"{cell!r} is not a number"
                raise ParameterError(f"{where}: {row(i)}, column {name!r}: {text_}") from None
        values[name] = v
    return names, values, row


def _parquet(data: bytes, wanted: list[str], where: str):
    """(names -> unit, values by name, row namer) of a Parquet table's ``wanted`` columns."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(pa.BufferReader(data))
    except (pa.ArrowException, OSError) as exc:
        raise ParameterError(f"{where}: not a readable Parquet file ({exc})") from None
    parsed = [(column_name(f), f) for f in table.column_names]
    names: dict[str, str | None] = {}
    source: dict[str, str] = {}
    for (name, unit), field in parsed:
        if name in names:
            raise ParameterError(f"{where}: column {name!r} is named twice")
        names[name], source[name] = unit, field

    def row(i: int) -> str:
        return f"row {i + 1}"

    values: dict[str, np.ndarray] = {}
    for name in wanted:
        if name not in source:
            continue
        col = table.column(source[name])
        if not (pa.types.is_integer(col.type) or pa.types.is_floating(col.type)):
            raise ParameterError(f"{where}: column {name!r}: holds {col.type}, must hold numbers")
        if col.null_count:
            i = int(np.argmax(col.is_null().to_numpy(zero_copy_only=False)))
            raise ParameterError(f"{where}: {row(i)}, column {name!r}: null (missing value), "
                                 "every value must be a finite number")
        values[name] = np.asarray(col.to_numpy(), dtype=float)
    return names, values, row
