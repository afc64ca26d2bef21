"""What every benchmark script keeps of a run: ``benchmarks/results/<name>.json``.

A script prints its figures as before and records them here (:class:`Record`): each figure, the
free-form lines and tables it printed, when it ran, on what machine (platform, CPU, cores, load
average before and after) and with which versions, and the command line.  ``docs/measurements.md``
is generated from these files by ``python benchmarks/measurements.py``, so a number is measured
and written down once, by the script that measured it.
"""

from __future__ import annotations

import datetime
import os
import platform
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

from flexdesign.files import write_json

__all__ = ["RESULTS", "PACKAGES", "Record", "machine", "versions", "parallel_capacity"]

#: Where the records go (one file per benchmark, overwritten by its next run).
#: Where records go: ``benchmarks/results``, or ``$FLEXDESIGN_BENCHMARK_RESULTS`` (the tests' short
#: runs write there, so that they never replace a committed record).
RESULTS = Path(os.environ.get("FLEXDESIGN_BENCHMARK_RESULTS")
               or Path(__file__).resolve().parent / "results")
#: Distributions whose versions a record keeps.
PACKAGES = ("flexdesign", "numpy", "scipy", "casadi", "control", "fmpy", "dask", "cma", "pyarrow")


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _load() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def machine() -> dict[str, Any]:
    """Platform, CPU model, logical cores and the 1/5/15-minute load average now."""
    return {"platform": platform.platform(), "cpu": _cpu_model(), "cores": os.cpu_count(),
            "load_average": _load()}


def versions() -> dict[str, str]:
    """Python and the versions of :data:`PACKAGES` (``-`` when not installed)."""
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "-"
    return out


def _spin(n: int) -> float:
    start = time.perf_counter()
    x = 0
    for i in range(n):
        x += i
    return time.perf_counter() - start


def parallel_capacity(workers: int, n: int = 10_000_000) -> float:
    """How many cores the machine gives ``workers`` CPU-bound processes right now (workers x the
    time of one spinning process / the mean time of ``workers`` spinning at once): on a shared
    machine a parallel run's speed-up cannot exceed it."""
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        pool.map(_spin, [1000] * workers)                  # processes started
        single = pool.apply(_spin, (n,))
        together = pool.map(_spin, [n] * workers)
    return workers * single / (sum(together) / len(together))


class Record:
    """The figures of one benchmark run, printed as they come and written by :meth:`write`.

    Parameters
    ----------
    name : str
        The benchmark (its script's stem): the file ``results/<name>.json``.
    description : str
        What it measures (the script's docstring: first line, then the rest).
    """

    def __init__(self, name: str, description: str) -> None:
        title, _, body = description.strip().partition("\n")
        self.doc: dict[str, Any] = {
            "benchmark": name, "title": title.strip(), "description": body.strip(),
            "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "command": " ".join(["python", f"benchmarks/{name}.py", *sys.argv[1:]]),
            "machine": machine(), "versions": versions(), "figures": {}, "lines": [],
            "tables": []}

    def figure(self, key: str, value: Any, text: str | None = None) -> None:
        """Print ``key: text`` (default: the value) and keep the value and its text."""
        shown = str(value) if text is None else text
        print(f"{key}: {shown}")
        self.doc["figures"][key] = {"value": value, "text": shown}

    def line(self, text: str) -> None:
        """Print a line of context and keep it."""
        print(text)
        self.doc["lines"].append(text)

    def table(self, header: list[str], *, title: str = "") -> None:
        """Start a Markdown table (printed now; its rows by :meth:`row`)."""
        for cells in (header, ["---"] * len(header)):
            print("| " + " | ".join(cells) + " |")
        self.doc["tables"].append({"title": title, "header": list(header), "rows": []})

    def row(self, cells: list[str]) -> None:
        """Print a row of the last table and keep it."""
        print("| " + " | ".join(cells) + " |", flush=True)
        self.doc["tables"][-1]["rows"].append(list(cells))

    def write(self, folder: Path = RESULTS) -> Path:
        """Write ``<folder>/<name>.json`` (whole), with the load average after the run."""
        self.doc["machine"]["load_average_after"] = _load()
        path = write_json(Path(folder) / f"{self.doc['benchmark']}.json", self.doc)
        print(f"recorded in {path}")
        return path
