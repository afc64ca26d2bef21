"""Progress on stderr: what a long command is doing, how far it is and how long each step took.

The one mechanism of the package (no silent minutes):

- :class:`Progress`: an amount of work (runs, gain sets, checks, the fraction of a run).  On a
  terminal a tqdm bar; elsewhere (a pipe, a CI log) a plain line every :data:`LINE_EVERY` of the
  work (or of a given amount: ``line_every``, a tuner's generation), at most one per
  :data:`LINE_INTERVAL_S`, and the last one unless all of it took less than that (work done in a
  blink prints nothing), so that logs show progress without a bar's control characters.
- :func:`step`: a named step (a compilation, code generation, a reference run, a validation):
  ``label (detail) ...`` when it starts and ``label: 1.2 s`` when it ends (on a terminal the time
  completes the first line).
- :func:`note`: one line (a step that was not needed: ``binary for x86_64-linux: cached``).
- :func:`reporting`: turns the above on for a block -- the command line does, for each command --
  and on leaving it prints the command's wall time and what it covers (from :func:`process_start`
  when the command is the process).

Library functions call these and stay quiet unless reporting is on, or a ``progress=`` argument
asks for a bar (:class:`Progress` with ``enabled=True``), so that a script or a notebook sees
nothing it did not ask for.  The theory layer (:mod:`flexdesign.derivation`) imports nothing of
this package: it takes a ``progress(done, total, current)`` callback, which :func:`counter` makes.

This module uses the standard library only (tqdm is imported when a bar is drawn), so that every
layer may report through it.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

__all__ = [
    "LINE_EVERY",
    "LINE_INTERVAL_S",
    "Progress",
    "Step",
    "counter",
    "fraction_progress",
    "format_seconds",
    "is_reporting",
    "note",
    "process_start",
    "reporting",
    "step",
]

#: Off a terminal, :class:`Progress` prints a line each time this fraction of the work is done.
LINE_EVERY = 0.25
#: ... but not sooner than this after its previous line, s; work done within it prints no line at
#: all (a 30 s simulation of the compiled loop takes 20 ms), longer work always its last.
LINE_INTERVAL_S = 1.0


def _linux_process_start() -> float | None:
    """``time.perf_counter()`` reading when this process started, from ``/proc`` (None when it
    cannot be read)."""
    try:
        with open("/proc/self/stat", encoding="ascii") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        started = int(fields[19]) / os.sysconf("SC_CLK_TCK")  # field 22: start time since boot
        age = time.clock_gettime(time.CLOCK_BOOTTIME) - started
    except (OSError, ValueError, IndexError, AttributeError):
        return None
    return time.perf_counter() - age if 0.0 <= age < 1e7 else None


_IMPORTED = time.perf_counter()
_PROCESS_START = _linux_process_start()


def process_start() -> float:
    """``time.perf_counter()`` reading at the start of this process: interpreter start-up and
    every import included (Linux: the process's start time in ``/proc``; elsewhere: when this
    module was imported)."""
    return _IMPORTED if _PROCESS_START is None else _PROCESS_START


def format_seconds(seconds: float, *, rough: bool = False) -> str:
    """``0.42 s``, ``3.1 s``, ``48 s``, ``2.5 min``; ``rough`` (an estimate): ``~1 s``, ``~15 s``,
    ``~3 min``."""
    if rough:
        return f"~{max(1, round(seconds))} s" if seconds < 90 else f"~{seconds / 60:.0f} min"
    if seconds < 1:
        return f"{seconds:.2f} s"
    if seconds < 9.95:
        return f"{seconds:.1f} s"
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.1f} min"


@dataclass
class _State:
    on: bool = False          # reporting() is active
    depth: int = 0            # steps open (indentation)
    open: object = None       # the step whose first line awaits its time (terminal)
    bars: int = 0             # tqdm bars on the screen


_STATE = _State()


def is_reporting() -> bool:
    """Whether :func:`reporting` is on (the command line turns it on)."""
    return _STATE.on


def _isatty() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


def _close_open() -> None:
    """End a step's open first line (something else is about to be printed)."""
    if _STATE.open is not None:
        _STATE.open = None
        sys.stderr.write("\n")


def _emit(text: str, end: str = "\n") -> None:
    """Write ``text`` on stderr (after a step's open line; above any bar)."""
    if _STATE.bars:
        from tqdm import tqdm

        tqdm.write(text, file=sys.stderr)
        return
    _close_open()
    sys.stderr.write(text + end)
    sys.stderr.flush()


def note(text: str) -> None:
    """One line on stderr when reporting is on (indented under the open steps)."""
    if _STATE.on:
        _emit("  " * _STATE.depth + text)


class Step:
    """A step in progress (what :func:`step` yields).

    Attributes
    ----------
    outcome : str or None
        Set it to end the step with ``label: outcome, 1.2 s`` instead of ``label: 1.2 s``.
    """

    def __init__(self) -> None:
        self.outcome: str | None = None


@contextmanager
def step(label: str, detail: str | None = None) -> Iterator[Step]:
    """A named step of a long command: when reporting is on, ``label (detail) ...`` when it
    starts and ``label: <time>`` when it ends (``label: failed after <time>`` on an error);
    steps within steps are indented.  Quiet when reporting is off.

    On a terminal the time completes the first line, unless something else was printed
    meanwhile.
    """
    handle = Step()
    if not _STATE.on:
        yield handle
        return
    indent = "  " * _STATE.depth
    first = f"{indent}{label}" + (f" ({detail})" if detail else "") + " ..."
    if _isatty() and not _STATE.bars:
        _emit(first, end="")                 # the time completes the line
        _STATE.open = handle
    else:
        _emit(first)
    _STATE.depth += 1
    start = time.perf_counter()
    try:
        yield handle
    except BaseException:
        _STATE.depth -= 1
        _end(handle, f"{indent}{label}", "failed after " + format_seconds(time.perf_counter() - start))
        raise
    _STATE.depth -= 1
    took = format_seconds(time.perf_counter() - start)
    _end(handle, f"{indent}{label}", took if handle.outcome is None else f"{handle.outcome}, {took}")


def _end(handle: Step, head: str, tail: str) -> None:
    if _STATE.open is handle:                # nothing printed since the first line
        _STATE.open = None
        sys.stderr.write(f" {tail}\n")
        sys.stderr.flush()
    else:
        _emit(f"{head}: {tail}")


@contextmanager
def reporting(name: str = "", *, whole_process: bool = False) -> Iterator[None]:
    """Report steps and progress on stderr within the block.

    Parameters
    ----------
    name : str
        The command (``flexdesign verify``): leaving the block without an error prints
        ``<name>: done in <time> (...)`` saying what the time covers.
    whole_process : bool
        Count the time from the start of the process (:func:`process_start`: interpreter start-up
        and imports included) -- for a command that is the process; else from entering the block.
    """
    saved = _State(**vars(_STATE))
    start = process_start() if whole_process else time.perf_counter()
    _STATE.on, _STATE.depth, _STATE.open = True, 0, None
    try:
        yield
        if name:
            sys.stdout.flush()  # what the command printed comes first in a shared log
            covers = ("the whole command: interpreter start-up, imports, work and files"
                      if whole_process else "from the call of the command")
            _emit(f"{name}: done in {format_seconds(time.perf_counter() - start)} ({covers})")
    finally:
        for key, value in vars(saved).items():
            setattr(_STATE, key, value)


class Progress:
    """Progress of an amount of work on stderr.

    On a terminal a tqdm bar (default: whenever stderr is one, as before reporting existed); off a
    terminal, when ``enabled`` or :func:`reporting` is on, a line such as ``runs: 50 % (10/20
    runs), 3.1 s; <note>`` each time :data:`LINE_EVERY` of the work is done (a mark passed within
    :data:`LINE_INTERVAL_S` of the previous line is reported by a later update; the end is, unless
    the whole work took less than that and ``enabled`` was not given); nothing otherwise.

    Parameters
    ----------
    total : float
        Amount of work (runs, gain sets, or 1.0 for a fraction).
    unit : str
        What is counted.
    initial : float
        Work already done (a resumed study).
    enabled : bool, optional
        Force the display on or off (default: a bar on a terminal, lines when reporting is on).
    label : str, optional
        Text before the bar or the line.
    line_every : float, optional
        Off a terminal, a line each time this amount of work is done (a tuner's generation of
        gain sets) instead of each :data:`LINE_EVERY` of the total; still at most one per
        :data:`LINE_INTERVAL_S`.
    """

    def __init__(self, total: float, *, unit: str, initial: float = 0, enabled: bool | None = None,
                 label: str | None = None, line_every: float | None = None) -> None:
        self._bar = None
        self._lines = False
        self._asked = bool(enabled)         # lines asked for: even work done in a blink ends with one
        self.total, self.unit, self.label = float(total), unit, label
        self.done, self._note = float(initial), None
        if line_every is not None and not line_every > 0:
            raise ValueError(f"line_every: must be > 0, got {line_every!r}")
        self._step = LINE_EVERY * self.total if line_every is None else float(line_every)
        tty = _isatty()
        if enabled is False:
            return
        if tty:
            from tqdm import tqdm

            _close_open()                   # a step's open line: the bar goes below it
            self._bar = tqdm(total=total, initial=initial, unit=unit, desc=label, file=sys.stderr,
                             smoothing=0.1, leave=True)
            _STATE.bars += 1
        elif enabled or _STATE.on:
            self._lines = True
            self._start = self._last = time.perf_counter()
            self._mark = self._next_mark(self.done)
            self._shown = self.done

    def _next_mark(self, done: float) -> float:
        """The first multiple of the line step (LINE_EVERY of the total, or ``line_every``) above
        ``done``."""
        step = self._step
        if step <= 0:
            return 0.0
        return (int(done / step + 1e-9) + 1) * step

    def _worth_a_line(self) -> bool:
        """A line is worth printing when asked for (``enabled=True``), once the work has taken
        LINE_INTERVAL_S, or after an earlier line."""
        return (self._asked or self._last > self._start
                or time.perf_counter() - self._start >= LINE_INTERVAL_S)

    def _line(self) -> None:
        pct = 100.0 * self.done / self.total if self.total > 0 else 100.0
        count = "" if self.total <= 1 else f" ({self.done:g}/{self.total:g} {self.unit}s)"
        text = (f"{self.label or self.unit + 's'}: {pct:.0f} %{count}, "
                f"{format_seconds(time.perf_counter() - self._start)}")
        _emit("  " * _STATE.depth + text + (f"; {self._note}" if self._note else ""))
        self._last, self._shown = time.perf_counter(), self.done

    def update(self, amount: float, note: str | None = None) -> None:
        """Add ``amount`` of work done; ``note`` replaces the text after the bar (or the line)."""
        if self._bar is not None:
            if note is not None:
                self._bar.set_postfix_str(note, refresh=not amount)
            self._bar.update(amount)
            return
        if not self._lines:
            return
        self.done += amount
        if note is not None:
            self._note = note
        # a mark passed within LINE_INTERVAL_S of the last line waits for a later update
        due = self.done >= self.total - 1e-12 or (
            self.done >= self._mark - 1e-12 and time.perf_counter() - self._last >= LINE_INTERVAL_S)
        if due and self.done != self._shown and self._worth_a_line():
            self._line()
            self._mark = self._next_mark(self.done)

    def close(self) -> None:
        """End the display (a bar's last state stays on the terminal; off a terminal, the last
        state is printed if it was not)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
            _STATE.bars = max(0, _STATE.bars - 1)
        elif self._lines:
            if self.done != self._shown and self._worth_a_line():
                self._line()
            self._lines = False

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def fraction_progress(enabled: bool | None = None) -> Callable[[str, float], None]:
    """A ``progress(label, fraction)`` callback (e.g. for
    :func:`flexdesign.experiment.run_experiment`): one :class:`Progress` per label, from 0 to 1."""
    bars: dict[str, tuple[Progress, list[float]]] = {}

    def progress(label: str, fraction: float) -> None:
        if label not in bars:
            bars[label] = (Progress(1.0, unit="run", enabled=enabled, label=label), [0.0])
        bar, done = bars[label]
        fraction = min(max(float(fraction), 0.0), 1.0)
        bar.update(fraction - done[0])
        done[0] = fraction
        if fraction >= 1.0:
            bar.close()

    return progress


def counter(label: str, *, unit: str, enabled: bool | None = None) -> Callable[[int, int, str], None]:
    """A ``progress(done, total, current)`` callback (e.g. for
    :func:`flexdesign.derivation.report.run_checks`): one :class:`Progress` of ``total`` from the
    first call, ``current`` (what runs now) as its note; it ends when ``done`` reaches ``total``."""
    state: dict[str, object] = {}

    def progress(done: int, total: int, current: str = "") -> None:
        if "bar" not in state:
            state["bar"], state["done"] = Progress(total, unit=unit, label=label,
                                                   enabled=enabled), 0
        bar = state["bar"]
        bar.update(done - state["done"], note=f"running {current}" if current else "")
        state["done"] = done
        if done >= total:
            bar.close()

    return progress
