"""Benchmark: the 30 s closed-loop scenario through FMPy against the in-process simulation.

Both run the same continuous-time closed loop (adaptive controller, N = 3 modes, paper preset)
from the same parameters on the same 10 ms output grid, in this one process, so the ratio is
meaningful on a shared, noisy machine:

* FMU: ``closed-loop`` FMU (exported once, export time reported separately), FMPy
  ``simulate_fmu`` with CVode, ``rtol = 1e-8`` (extraction of the archive excluded);
* in-process: :func:`flexdesign.simulate.simulate_system` (CasADi CVODES, ``rtol = 1e-9``).

The best of ``--repeat`` runs is reported for each.  Also reported: the plant + controller
co-simulation through the fixed-step master (RK4, 0.5 ms).  The last lines are the figures::

    export_s: E                 export + compile + pack + validate of the closed-loop FMU
    fmu_wall_s: F               FMPy CVode, 30 s scenario
    in_process_wall_s: P        simulate_system, 30 s scenario
    fmu_over_in_process: R      F / P
    cosim_wall_s: C             plant + controller FMUs, RK4 master
    max_theta_diff_rad: D       max |theta_FMU - theta_in_process|

Run: ``python benchmarks/fmu.py [--duration S] [--repeat R] [--config FILE]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

# This file is called fmu.py: keep its own directory off the path so that ``import fmu`` finds
# the package, not this script.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))

import numpy as np  # noqa: E402

from flexdesign.closedloop import closed_loop_system  # noqa: E402
from flexdesign.params import load_params  # noqa: E402
from flexdesign.simulate import simulate_system  # noqa: E402
from fmu.cosim import cosimulate  # noqa: E402
from fmu.export import export_kind  # noqa: E402
from fmu.validate import simulate_fmu_file  # noqa: E402

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="scenario length [s]")
    parser.add_argument("--repeat", type=int, default=3, help="runs per variant (best counts)")
    parser.add_argument("--config", type=Path, default=None, help="parameter TOML file")
    args = parser.parse_args(argv)
    params = load_params(args.config)
    dt_out = 0.01

    with tempfile.TemporaryDirectory(prefix="flexdesign_bench_") as tmp:
        start = time.perf_counter()
        closed = export_kind("closed-loop", params, Path(tmp) / "closed_loop.fmu")
        export_s = time.perf_counter() - start
        plant = export_kind("plant", params, Path(tmp) / "plant.fmu")
        controller = export_kind("controller", params, Path(tmp) / "controller.fmu")

        system = closed_loop_system(params)
        fmu_times, ref_times = [], []
        for _ in range(max(args.repeat, 1)):
            run = simulate_fmu_file(closed, duration=args.duration, output_interval=dt_out)
            fmu_times.append(run.wall_time_s)
            start = time.perf_counter()
            t, _, y = simulate_system(system, duration=args.duration, dt_out=dt_out)
            ref_times.append(time.perf_counter() - start)
        theta = [v.name for v in system.outputs].index("theta")
        diff = float(np.max(np.abs(np.interp(t, run.time, run["theta"]) - y[:, theta])))

        cosim = cosimulate(plant, controller, params, duration=args.duration, step=5e-4)

    fmu_s, ref_s = min(fmu_times), min(ref_times)
    print(f"scenario: {args.duration:g} s closed loop, output every {dt_out * 1e3:g} ms, "
          f"best of {max(args.repeat, 1)}")
    print(f"FMU runs [s]: {', '.join(f'{x:.3f}' for x in fmu_times)}")
    print(f"in-process runs [s]: {', '.join(f'{x:.3f}' for x in ref_times)}")
    print(f"export_s: {export_s:.3f}")
    print(f"fmu_wall_s: {fmu_s:.3f}")
    print(f"in_process_wall_s: {ref_s:.3f}")
    print(f"fmu_over_in_process: {fmu_s / ref_s:.2f}")
    print(f"cosim_wall_s: {cosim.wall_time_s:.3f}")
    print(f"max_theta_diff_rad: {diff:.3e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
