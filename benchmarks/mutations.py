"""Mutation check: does the test suite fail when what it protects moves?

Each entry of :data:`MUTATIONS` is one single-line change to one rule that matters (physics,
controller, sensors, linearisation, check, tuner, robustness, FMU tables and C), given as the file,
the exact original line (compared without its indentation; it must occur exactly once, or the
script stops: a moved or edited line is noticed, never skipped), the replacement line and the
tests that should catch it.  The script copies the tracked files (``git ls-files``) to a temporary
clone, lays the four package folders out as the ``flexdesign`` package next to it (symbolic links,
nothing installed) and runs pytest there with ``PYTHONPATH`` pointing at that layout, so that the
clone's code -- mutated or not -- is what the tests import (checked before anything runs).  First
the named tests run on the unmutated clone (a test that fails there catches nothing); then, for
each mutation, the line is changed, the mutation's tests run, and the line is restored.

Target: every mutation caught by at least 2 tests in at least 2 different files.  Printed: one
row per mutation (the tests that failed, their files, whether the target is met) and a summary;
the exit status is 1 when a mutation misses the target or its line is not found.

Compiled loops and FMU binaries are cached by the hash of their generated sources
(``$FLEXDESIGN_CACHE`` or ``~/.cache/flexdesign``), so an unmutated model compiles once and a
mutated one compiles its own library.  The whole table took 16 min (baseline 220 s, then 13 to
102 s per mutation) on the shared 2-core machine at a load of about 9; use ``--only`` to run some
mutations.

Usage::

    python benchmarks/mutations.py                 # the whole table
    python benchmarks/mutations.py --list          # names, files, tests
    python benchmarks/mutations.py --only tune     # the mutations whose name contains "tune"
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The package folders and where they install (pyproject.toml, [tool.setuptools.package-dir]).
PACKAGE_DIRS = {"derivation": "derivation", "analysis": "analysis", "fmu": "fmu"}


@dataclass(frozen=True)
class Mutation:
    """One single-line change.

    Attributes
    ----------
    name : str
        Short identifier (``--only`` matches it).
    area : str
        What it breaks (physics, controller, sensors, ...).
    paths : tuple of str
        Candidate files, relative to the repository root; the line must be in exactly one of the
        existing ones (a file that moves keeps its entry valid by listing both places).
    original, replacement : str
        The line before and after (indentation is taken from the file).
    tests : tuple of str
        pytest node ids (files, tests, parametrised cases) that should catch it.
    """

    name: str
    area: str
    paths: tuple[str, ...]
    original: str
    replacement: str
    tests: tuple[str, ...]


T = "tests/"
CONTROLLER = ("flexdesign/controllers/adaptive.py",)

MUTATIONS: tuple[Mutation, ...] = (
    # -- the failures listed in issue 20 ------------------------------------------------------
    Mutation("tune-pm-loosened-10deg", "tuner", ("analysis/tune_fitness.py",),
             "if pm is not None and pm < spec.min_phase_margin_deg:",
             "if pm is not None and pm < spec.min_phase_margin_deg - 10.0:",
             (T + "analysis/test_tune_rules.py", T + "analysis/test_verdicts_near_thresholds.py")),
    Mutation("tune-default-pm-20deg", "tuner", ("analysis/tune_default.toml",),
             "min_phase_margin_deg = 30.0", "min_phase_margin_deg = 20.0",
             (T + "analysis/test_tune_rules.py", T + "analysis/test_verdicts_near_thresholds.py",
              T + "analysis/test_tune.py::test_default_spec_is_the_documented_one")),
    Mutation("check-default-pm-20deg", "check", ("flexdesign/defaults.py",),
             "MIN_PHASE_MARGIN_DEG = 30.0", "MIN_PHASE_MARGIN_DEG = 20.0",
             (T + "analysis/test_check.py", T + "analysis/test_tune_rules.py",
              T + "analysis/test_verdicts_near_thresholds.py")),
    Mutation("tune-every-candidate-feasible", "tuner", ("analysis/tune_fitness.py",),
             '"feasible": tier == 0, "fitness": fitness, "objective": objective, "violation": v,',
             '"feasible": True, "fitness": fitness, "objective": objective, "violation": v,',
             (T + "analysis/test_tune_rules.py",
              T + "analysis/test_tune.py::test_search_reaches_feasibility_and_improves_on_the_start",
              T + "analysis/test_tune.py::"
              "test_a_candidate_that_fails_only_a_scenario_is_infeasible_and_ranks_after_feasible_ones")),
    Mutation("tune-scenario-failures-ignored", "tuner", ("analysis/tune_fitness.py",),
             "tier = 1 if v > 0 else 0", "tier = 0",
             (T + "analysis/test_tune_rules.py", T + "analysis/test_tune.py::"
              "test_a_candidate_that_fails_only_a_scenario_is_infeasible_and_ranks_after_feasible_ones")),
    Mutation("wilson-z-1.645", "robustness", ("analysis/robustness.py",),
             "Z_95 = 1.959963984540054", "Z_95 = 1.6448536269514722",
             (T + "analysis/test_robustness.py", T + "analysis/test_robustness_rules.py",
              T + "analysis/test_verdicts_near_thresholds.py")),
    Mutation("check-gm-tolerance-5db", "check", ("analysis/check.py",),
             "gain_margin_db: float = 0.5", "gain_margin_db: float = 5.0",
             (T + "analysis/test_check.py", T + "analysis/test_check_rules.py")),
    Mutation("controller-filter-T-doubled", "controller", CONTROLLER,
             'xdot = ca.vertcat(e, (s - s_hat) / p["T"], -gamma * reg * s)',
             'xdot = ca.vertcat(e, (s - s_hat) / (2 * p["T"]), -gamma * reg * s)',
             (T + "flexdesign/test_golden.py", T + "flexdesign/test_controller.py",
              T + "flexdesign/test_controller_theory.py", T + "flexdesign/test_cli.py",
              T + "analysis/test_filter.py")),
    Mutation("fmu-c-table-noise-seed", "FMU tables", ("fmu/generate.py",),
             "start = 0.0 if v.start is None else v.start",
             'start = 0.0 if v.start is None else v.start + (v.name == "noise_seed")',
             (T + "fmu/test_fmu_tables.py::test_c_table_agrees_with_the_model_description"
                  "[closed-loop-2-cs-sampled-preset]",
              T + "fmu/test_fmu_tables.py::test_c_table_agrees_with_the_model_description"
                  "[controller-3-me-sampled-preset]",
              T + "fmu/test_fmu_binary_starts.py::test_binary_reports_the_declared_start_values"
                  "[closed-loop-3-me-sampled-preset]",
              T + "fmu/test_fmu_binary_starts.py::test_binary_reports_the_declared_start_values"
                  "[controller-2-cs-sampled-preset]")),
    Mutation("fmu-c-table-u-max-inf", "FMU tables", ("fmu/generate.py",),
             "start = 0.0 if v.start is None else v.start",
             'start = 0.0 if v.start is None else (math.inf if v.name == "u_max" else v.start)',
             (T + "fmu/test_fmu_tables.py::test_c_table_agrees_with_the_model_description"
                  "[closed-loop-2-cs-sampled-drive]",
              T + "fmu/test_fmu_binary_starts.py::test_binary_reports_the_declared_start_values"
                  "[closed-loop-2-cs-sampled-drive]",
              T + "fmu/test_fmu_robustness.py::test_a_drive_configs_limit_and_lag_are_kept_to_their_ranges")),
    # -- one per further rule ------------------------------------------------------------------
    Mutation("physics-viscous-friction-doubled", "physics", ("flexdesign/friction.py",),
             "return ca.vertcat(sgn, ca.exp(-((v / theta_dot_s) ** 2)) * sgn, v)",
             "return ca.vertcat(sgn, ca.exp(-((v / theta_dot_s) ** 2)) * sgn, 2 * v)",
             (T + "flexdesign/test_physics.py", T + "flexdesign/test_plant.py",
              T + "flexdesign/test_golden.py")),
    Mutation("physics-tip-mass-shear-sign", "physics", ("flexdesign/beam.py",),
             "r2 = (row(1.0, 3) + lc**4 * mu * row(1.0, 0)) / lc**3",
             "r2 = (row(1.0, 3) - lc**4 * mu * row(1.0, 0)) / lc**3",
             (T + "flexdesign/test_beam.py", T + "flexdesign/test_physics.py",
              T + "flexdesign/test_cli.py::test_check_tells_the_paper_gains_from_a_checked_gain_set")),
    Mutation("controller-adaptation-sign", "controller", CONTROLLER,
             'xdot = ca.vertcat(e, (s - s_hat) / p["T"], -gamma * reg * s)',
             'xdot = ca.vertcat(e, (s - s_hat) / p["T"], gamma * reg * s)',
             (T + "flexdesign/test_controller.py", T + "flexdesign/test_controller_theory.py",
              T + "flexdesign/test_golden.py", T + "flexdesign/test_simulate.py")),
    Mutation("sensors-encoder-without-decoding", "sensors", ("flexdesign/params.py",),
             "return 2.0 * math.pi / (self.encoder_ppr * self.encoder_decoding * self.gear_ratio)",
             "return 2.0 * math.pi / (self.encoder_ppr * self.gear_ratio)",
             (T + "analysis/test_noise.py", T + "flexdesign/test_golden.py",
              T + "flexdesign/test_physics.py", T + "flexdesign/test_sampled_parts.py")),
    Mutation("sensors-quantiser-truncates", "sensors", ("flexdesign/sensors.py",),
             "return resolution * ca.floor(theta / resolution + 0.5)",
             "return resolution * ca.floor(theta / resolution)",
             (T + "flexdesign/test_golden.py", T + "flexdesign/test_sampled_parts.py",
              T + "analysis/test_noise.py", T + "flexdesign/test_physics.py")),
    Mutation("linearise-controller-period-halved", "linearisation", ("analysis/linearize.py",),
             "period=h, discrete=discrete, delay=nd, cat=np.vstack)",
             "period=0.5 * h, discrete=discrete, delay=nd, cat=np.vstack)",
             (T + "analysis/test_linearize.py", T + "analysis/test_sampled_delay_loop.py",
              T + "analysis/test_check.py", T + "analysis/test_noise.py")),
    Mutation("sample-law-update-period-halved", "simulation", ("flexdesign/sampling.py",),
             "return rate if discrete else state + period * rate",
             "return rate if discrete else state + 0.5 * period * rate",
             (T + "flexdesign/test_sampling.py", T + "flexdesign/test_golden.py")),
    Mutation("check-pm-rule-loosened", "check", ("analysis/check.py",),
             "if m.phase_margin_deg is not None and m.phase_margin_deg < min_pm:",
             "if m.phase_margin_deg is not None and m.phase_margin_deg < min_pm - 10.0:",
             (T + "analysis/test_check.py", T + "analysis/test_verdicts_near_thresholds.py")),
    # -- issue 26, item 11: rules that one test only caught ---------------------------------------
    Mutation("tip-residual-window-opens-at-0.1s", "metrics", ("flexdesign/metrics.py",),
             "TIP_RESIDUAL_DELAY_S = 0.2", "TIP_RESIDUAL_DELAY_S = 0.1",
             (T + "flexdesign/test_tip_metrics.py::"
              "test_residual_vibration_settling_and_tip_error_equal_the_closed_forms",
              T + "flexdesign/test_metrics.py::"
              "test_the_residual_window_opens_0_2_s_after_a_move_and_closes_with_the_dwell")),
    Mutation("tip-settling-band-2mm", "metrics", ("flexdesign/metrics.py",),
             "TIP_SETTLING_BAND_M = 1e-3", "TIP_SETTLING_BAND_M = 2e-3",
             (T + "flexdesign/test_tip_metrics.py::"
              "test_residual_vibration_settling_and_tip_error_equal_the_closed_forms",
              T + "flexdesign/test_metrics.py::"
              "test_the_residual_window_opens_0_2_s_after_a_move_and_closes_with_the_dwell")),
    Mutation("resume-takes-a-changed-option", "studies", ("flexdesign/study.py",),
             "if k not in may_change and (k not in saved or saved[k] != v))",
             "if k not in may_change and k not in saved)",
             (T + "flexdesign/test_study.py::test_study_folder_keeps_the_inputs_and_checks_a_resume",
              T + "flexdesign/test_cli_bad_input.py::"
              "test_a_resume_with_another_value_of_an_option_exits_2_before_any_work")),
    Mutation("resume-ignores-the-fingerprint", "studies", ("flexdesign/study.py",),
             'if not isinstance(state, dict) or state.get("fingerprint") != fingerprint_:',
             "if not isinstance(state, dict):",
             (T + "flexdesign/test_study.py::test_state_of_another_run_is_refused",
              T + "flexdesign/test_batch.py::"
              "test_a_resume_is_refused_by_the_fingerprint_when_only_a_value_differs")),
    Mutation("check-shares-points-that-differ", "check", ("analysis/check.py",),
             "and families[j][1].same_loops(family)), k))", "), k))",
             (T + "analysis/test_check_lazy.py::"
              "test_identical_points_share_their_analysis_and_nothing_else",
              T + "analysis/test_check_eigen.py::"
              "test_a_point_takes_an_earlier_points_analysis_only_when_its_loops_are_the_same")),
    Mutation("lqg-design-delay-leaks-u", "controller", ("flexdesign/controllers/lqg.py",),
             "b_z[nx] = 1.0", "b_z[nx], b_z[:nx] = 1.0, b",
             (T + "flexdesign/test_lqg.py::"
              "test_closed_loop_poles_of_the_design_model_are_the_dlqr_and_dlqe_poles",
              T + "analysis/test_lqg.py::"
              "test_the_delayed_design_is_the_undelayed_one_acting_on_the_predicted_state")),
    Mutation("lqg-anti-windup-condition-inverted", "controller", ("flexdesign/controllers/lqg.py",),
             'x_e = ca.if_else(p["K_e"] * e * excess < 0, t["x_e"], t["x_e"] + t["step"])',
             'x_e = ca.if_else(p["K_e"] * e * excess > 0, t["x_e"], t["x_e"] + t["step"])',
             (T + "flexdesign/test_lqg.py::"
              "test_the_anti_windup_keeps_the_filter_on_the_plant_at_the_voltage_limit",
              T + "flexdesign/test_drive.py::"
              "test_the_lqg_anti_windup_feeds_the_filter_the_applied_voltage_and_holds_the_integral")),
    Mutation("robustness-check-failures-not-counted", "robustness", ("analysis/robustness.py",),
             'failed |= out["check_failed"]', "failed |= False",
             (T + "analysis/test_robustness_rules.py",
              T + "analysis/test_verdicts_near_thresholds.py", T + "analysis/test_robustness.py")),
    Mutation("drive-lag-ignored", "physics", ("flexdesign/plant.py",),
             "voltage = x[self.drive_index] if self.drive_lag else command",
             "voltage = command",
             (T + "flexdesign/test_drive.py::test_the_drive_lag_is_integrated_exactly_over_a_sub_step",
              T + "flexdesign/test_drive.py::test_the_drive_lag_and_the_gauge_filter_are_in_the_linear_plant",
              T + "analysis/test_lag.py::"
              "test_lag_margin_is_the_drive_lag_at_which_the_check_starts_to_fail")),
    Mutation("simulation-bounds-ignored", "simulation", ("flexdesign/simulate.py",),
             "bad = ~np.isfinite(v) | (np.abs(v) > bound)", "bad = ~np.isfinite(v)",
             (T + "flexdesign/test_divergence.py", T + "flexdesign/test_simulate.py",
              T + "fmu/test_fmu_sampled.py::test_delay_one_diverges_when_the_in_process_loop_does")),
    Mutation("fmu-xml-start-values", "FMU tables", ("fmu/generate.py",),
             "a[\"start\"] = _fmt(v.start)", "a[\"start\"] = _fmt(v.start * (1 + 1e-9))",
             (T + "fmu/test_fmu_export.py::test_variables_generated_from_tables",
              T + "fmu/test_fmu_tables.py::test_c_table_agrees_with_the_model_description"
                  "[closed-loop-2-cs-sampled-preset]",
              T + "fmu/test_fmu_binary_starts.py::test_binary_reports_the_declared_start_values"
                  "[closed-loop-3-me-sampled-preset]")),
    Mutation("fmu-c-divergence-bound-x10", "FMU C", ("fmu/c/fd_core.c",),
             "if (!isfinite(v) || fabs(v) > b->bound) {",
             "if (!isfinite(v) || fabs(v) > 10.0 * b->bound) {",
             (T + "fmu/test_fmu_sampled.py::test_delay_one_diverges_when_the_in_process_loop_does",
              T + "fmu/test_fmu_libcosim.py::test_libcosim_reports_the_fmus_divergence_error")),
    Mutation("fmu-c-sample-at-communication-point-deferred", "FMU C", ("fmu/c/fd_core.c",),
             "while ((double)m->s.k * FD_PERIOD <= t_end + FD_EPS_GRID) {",
             "while ((double)m->s.k * FD_PERIOD <= t_end - FD_EPS_GRID) {",
             (T + "fmu/test_fmu_clock.py",
              T + "fmu/test_fmu_sampled.py::test_cs_closed_loop_equals_in_process_loop",
              T + "fmu/test_fmu_libcosim.py::test_libcosim_parses_and_runs_the_closed_loop_like_simulate")),
    Mutation("frf-hub-velocity-gain-off-10pct", "identification", ("analysis/frf.py",),
             'return replace(est, H=est.H * (2j * pi * est.f), output="theta_dot", '
             'unit=OUTPUTS["theta_dot"])',
             'return replace(est, H=est.H * (2j * pi * est.f) * 0.9, output="theta_dot", '
             'unit=OUTPUTS["theta_dot"])',
             (T + "analysis/test_frf.py", T + "benchmarks/test_frf.py")),
    Mutation("frf-modal-damping-doubled", "identification", ("analysis/frf.py",),
             "zeta = a1 / (2 * wn)", "zeta = a1 / wn",
             (T + "analysis/test_frf.py", T + "benchmarks/test_frf.py")),
)


class MutationError(RuntimeError):
    """A mutation's line is missing or ambiguous, or the clone does not import its own code."""


def tracked_files(root: Path) -> list[str]:
    out = subprocess.run(["git", "ls-files", "-z"], cwd=root, capture_output=True, check=True)
    return [name for name in out.stdout.decode().split("\0") if name and (root / name).is_file()]


def make_clone(root: Path, dest: Path) -> Path:
    """Copy the tracked files to ``dest`` and lay out ``dest/_site/flexdesign`` (links into the
    clone).  Returns the folder to put on PYTHONPATH."""
    for name in tracked_files(root):
        (dest / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / name, dest / name)
    site = dest / "_site"
    package = site / "flexdesign"
    package.mkdir(parents=True)
    for entry in (dest / "flexdesign").iterdir():
        (package / entry.name).symlink_to(entry)
    for sub, folder in PACKAGE_DIRS.items():
        (package / sub).symlink_to(dest / folder)
    return site


def environment(site: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(site) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["PYTHONSAFEPATH"] = "1"  # not the working directory first: the clone's bare flexdesign/
    env.pop("FLEXDESIGN_STRICT", None)  # a clone has no .git: the packaging test may skip
    env.setdefault("MPLBACKEND", "Agg")
    return env


def check_imports(clone: Path, env: dict[str, str]) -> None:
    """The clone's modules are the ones imported (not an installed or editable copy)."""
    code = ("import os, flexdesign, flexdesign.analysis, flexdesign.fmu, flexdesign.derivation\n"
            "for m in (flexdesign, flexdesign.analysis, flexdesign.fmu, flexdesign.derivation):\n"
            "    print(os.path.realpath(m.__file__))\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=clone, env=env, capture_output=True,
                          text=True, check=True)
    clone = clone.resolve()
    for line in done.stdout.split():
        if not Path(line).is_relative_to(clone):
            raise MutationError(f"the clone imports {line}, not its own code: an installed "
                                "flexdesign shadows PYTHONPATH")


def locate(clone: Path, mutation: Mutation) -> tuple[Path, int]:
    """The file and line index of the mutation's original line (exactly one occurrence)."""
    hits = []
    existing = [p for p in mutation.paths if (clone / p).is_file()]
    if not existing:
        raise MutationError(f"{mutation.name}: none of {', '.join(mutation.paths)} exists")
    for rel in existing:
        for i, line in enumerate((clone / rel).read_text(encoding="utf-8").splitlines()):
            if line.strip() == mutation.original.strip():
                hits.append((clone / rel, i))
    if len(hits) != 1:
        where = ", ".join(existing)
        raise MutationError(f"{mutation.name}: the line {mutation.original!r} occurs {len(hits)} "
                            f"times in {where} (expected once): update the table")
    return hits[0]


def apply(path: Path, index: int, mutation: Mutation) -> str:
    """Replace the line; return the original text (to restore)."""
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines(keepends=True)
    old = lines[index]
    indent = old[:len(old) - len(old.lstrip())]
    ending = "\n" if old.endswith("\n") else ""
    lines[index] = indent + mutation.replacement.strip() + ending
    path.write_text("".join(lines), encoding="utf-8")
    return text


def run_tests(clone: Path, env: dict[str, str], tests: list[str], report: Path,
              timeout: float) -> tuple[set[str], set[str], list[str]]:
    """Run pytest on ``tests``; return (failed ids, passed ids, collection errors)."""
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o",
           "junit_family=xunit1", f"--junit-xml={report}", *tests]
    try:
        subprocess.run(cmd, cwd=clone, env=env, capture_output=True, text=True, timeout=timeout,
                       check=False)
    except subprocess.TimeoutExpired:
        return set(), set(), [f"timeout after {timeout:g} s"]
    if not report.is_file():
        return set(), set(), ["pytest wrote no report"]
    failed, passed, errors = set(), set(), []
    for case in ET.parse(report).getroot().iter("testcase"):
        bad = case.find("failure") is not None or case.find("error") is not None
        if case.get("file") is None:  # a collection error
            if bad:
                errors.append(case.get("name", "?"))
            continue
        node = f"{case.get('file')}::{case.get('name')}"
        if case.find("skipped") is not None:
            continue
        (failed if bad else passed).add(node)
    report.unlink()
    return failed, passed, errors


def function_of(node: str) -> str:
    """``file::test[param]`` -> ``file::test``."""
    return node.split("[", 1)[0]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="mutations.py",
        description="Apply single-line mutations to a temporary clone and report which tests "
                    "catch them (target: >= 2 tests in >= 2 files each).")
    parser.add_argument("--only", action="append", default=[], metavar="TEXT",
                        help="run only the mutations whose name contains TEXT (repeatable)")
    parser.add_argument("--list", action="store_true", help="print the table and exit")
    parser.add_argument("--keep", metavar="DIR", help="make the clone in DIR and keep it")
    parser.add_argument("--timeout", type=float, default=3600.0,
                        help="seconds per pytest run (default 3600)")
    args = parser.parse_args(argv)
    chosen = [m for m in MUTATIONS if not args.only or any(t in m.name for t in args.only)]
    if not chosen:
        parser.error(f"--only: no mutation matches {args.only}")
    if args.list:
        for m in chosen:
            print(f"{m.name} [{m.area}] {' | '.join(m.paths)}\n  - {m.original}\n  + "
                  f"{m.replacement}\n  tests: {', '.join(m.tests)}")
        return 0
    keep = Path(args.keep) if args.keep else None
    if keep:
        keep.mkdir(parents=True, exist_ok=False)
    workdir = keep or Path(tempfile.mkdtemp(prefix="flexdesign_mutations_"))
    try:
        return _run(chosen, workdir, args.timeout)
    finally:
        if keep is None:
            shutil.rmtree(workdir, ignore_errors=True)


def _run(chosen: list[Mutation], workdir: Path, timeout: float) -> int:
    from _record import Record  # beside this script (imported lazily: tests load the table alone)

    clone = workdir / "clone"
    clone.mkdir()
    site = make_clone(ROOT, clone)
    env = environment(site)
    check_imports(clone, env)
    for m in chosen:  # every line is where the table says, before anything runs
        locate(clone, m)
    report = workdir / "report.xml"
    union = sorted({t for m in chosen for t in m.tests})
    t0 = time.perf_counter()
    failed, passed, errors = run_tests(clone, env, union, report, timeout)
    rec = Record("mutations", __doc__)
    rec.line(f"baseline: {len(passed)} passed, {len(failed)} failed, {len(errors)} collection "
             f"error(s) in {time.perf_counter() - t0:.0f} s (unmutated clone of {ROOT})")
    broken = failed | set(errors)
    for node in sorted(broken):
        print(f"  baseline FAILURE (not counted as a catch): {node}")
    rows, missed = [], 0
    for m in chosen:
        path, index = locate(clone, m)
        original = apply(path, index, m)
        t0 = time.perf_counter()
        try:
            failed, passed, errors = run_tests(clone, env, list(m.tests), report, timeout)
        finally:
            path.write_text(original, encoding="utf-8")
        caught = sorted(failed - broken)
        tests = sorted({function_of(n) for n in caught})
        files = sorted({n.split("::")[0] for n in caught})
        ok = len(tests) >= 2 and len(files) >= 2
        missed += not ok
        rows.append((m, tests, files, errors, ok, len(caught), len(caught) + len(passed)))
        print(f"{'ok  ' if ok else 'MISS'} {m.name}: {len(tests)} test(s) ({len(caught)} case(s) of "
              f"{len(caught) + len(passed)}) in {len(files)} file(s), "
              f"{time.perf_counter() - t0:.0f} s" + (f"; collection errors: {errors}" if errors else ""))
        for node in tests:
            print(f"       {node}")
    rec.table(["mutation", "area", "tests that caught it", "files", "target"])
    for m, tests, files, errors, ok, n_caught, n_run in rows:
        names = "<br>".join(t.split("::")[1] for t in tests) or "none"
        extra = f" (+ collection errors: {', '.join(errors)})" if errors else ""
        rec.row([f"`{m.name}`", m.area, f"{len(tests)} tests, {n_caught}/{n_run} cases: {names}{extra}",
                 ", ".join(Path(f).name for f in files) or "-", "met" if ok else "MISSED"])
    rec.figure("caught", len(rows) - missed, f"{len(rows) - missed} of {len(rows)} mutations caught by "
               ">= 2 tests in >= 2 files")
    rec.write()
    return 1 if missed else 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except MutationError as exc:
        print(f"mutations.py: {exc}", file=sys.stderr)
        sys.exit(2)
