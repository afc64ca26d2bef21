"""The benchmark scripts are programs: each one, run as a script, parses its command line (a
script whose main guard went missing runs nothing, prints nothing and exits 0); what they record
becomes docs/measurements.md."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"
SCRIPTS = sorted(p for p in BENCHMARKS.glob("*.py")
                 if p.name != "scipy_reference.py" and not p.name.startswith("_"))
sys.path.insert(0, str(BENCHMARKS))
import _record  # noqa: E402
import measurements  # noqa: E402


def test_every_benchmark_is_listed():
    assert {p.stem for p in SCRIPTS} >= {"simulation", "check", "batch", "fmu",
                                         "fmu_compatibility", "measurements"}


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_benchmark_runs_as_a_script(script):
    done = subprocess.run([sys.executable, str(script), "--help"], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"usage: {script.name}")


@pytest.mark.parametrize("script", [p for p in SCRIPTS if p.stem != "measurements"],
                         ids=lambda p: p.stem)
def test_every_benchmark_records_its_figures(script):
    text = script.read_text()
    assert "Record(" in text and ".write()" in text


def test_measurements_page_is_generated_from_the_records(tmp_path, capsys):
    rec = _record.Record("demo", "A demo benchmark.\n\nWhat it measures, at length.")
    rec.figure("speedup", 582, "582 (two runs)")
    rec.line("load ~1.3")
    rec.table(["kind", "result"], title="rows")
    rec.row(["plant", "pass"])
    path = rec.write(tmp_path)
    doc = json.loads(path.read_text())
    assert doc["versions"]["numpy"] != "-" and doc["machine"]["cores"] >= 1
    assert doc["date"][:2] == "20" and doc["figures"]["speedup"]["value"] == 582
    page = tmp_path / "measurements.md"
    assert measurements.main(["--results", str(tmp_path), "--out", str(page)]) == 0
    text = page.read_text()
    assert "## demo\n\n**A demo benchmark.**" in text and "| `speedup` | 582 (two runs) |" in text
    assert f"Measured {doc['date']}" in text and f"numpy {doc['versions']['numpy']}" in text
    assert "| plant | pass |" in text and "load ~1.3" in text
    first = page.read_bytes()
    measurements.main(["--results", str(tmp_path), "--out", str(page)])
    assert page.read_bytes() == first  # regenerates to the same page
    empty = tmp_path / "none"
    empty.mkdir()
    measurements.main(["--results", str(empty), "--out", str(page)])
    assert "No benchmark has been recorded yet." in page.read_text()


@pytest.mark.slow
def test_simulation_benchmark_prints_its_figures_from_both_loops(tmp_path):
    """A short run of benchmarks/simulation.py: the figures are numbers, and the compiled loop and
    the SciPy baseline simulate the same arm; its record goes to the folder it is given."""
    env = os.environ | {"FLEXDESIGN_BENCHMARK_RESULTS": str(tmp_path)}
    done = subprocess.run([sys.executable, str(BENCHMARKS / "simulation.py"), "--duration", "1",
                           "--repeat", "1"], capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr
    figures = dict(line.split(": ", 1) for line in done.stdout.splitlines() if ": " in line)
    assert float(figures["realtime_factor"]) > 1.0
    assert float(figures["speedup_vs_scipy"]) > 1.0
    assert 0.0 <= float(figures["max_theta_diff_rad"]) < 1e-3
    assert json.loads((tmp_path / "simulation.json").read_text())["figures"]["realtime_factor"]


@pytest.mark.slow
def test_identify_benchmark_prints_speed_growth_and_coverage(tmp_path):
    """A short run of benchmarks/identify.py (``--quick``: 4 s logs, 2 seeds): the speed figures
    are numbers with their baseline, the coverage counts every seed, failed or not; its record
    goes to the folder it is given."""
    env = os.environ | {"FLEXDESIGN_BENCHMARK_RESULTS": str(tmp_path), "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, str(BENCHMARKS / "identify.py"), "--quick"],
                          capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, done.stderr
    figures = dict(line.split(": ", 1) for line in done.stdout.splitlines()
                   if ": " in line and not line.startswith("|"))
    assert float(figures["identify_warm_s"].split()[0]) > 0
    assert float(figures["simulate_record_s"].split()[0]) > 0
    assert float(figures["identify_over_simulation"].split()[0]) > 1
    assert figures["coverage_seeds"].endswith("no failure") or "IdentificationFailed" in \
        figures["coverage_seeds"]
    assert figures["coverage_seeds"].split()[2] == "2"  # "<fitted> of 2 seeds"
    record = json.loads((tmp_path / "identify.json").read_text())
    assert 0.0 <= record["figures"]["coverage_plant.F_C"]["value"] <= 1.0
    titles = " / ".join(t["title"] for t in record["tables"])
    for part in ("profile of one warm identify", "the IPOPT solve", "growth with the log length",
                 "growth with the number of keys", "coverage of the 95 % intervals"):
        assert part in titles
