"""Fitness of a gain set: the constraint violation of each run, the objective, its risk over
the scenarios and the feasibility tiers that rank candidates for the search
(:mod:`flexdesign.analysis.tune`).

Ranking (feasibility first, then the objective; Deb's rules): a candidate is *feasible* when on the
nominal plant and on every scenario the check passes (stable, margins, converged), the simulation
does not diverge and every metric limit holds.  Its fitness is the objective ``risk`` over the
nominal plant and the scenarios (worst case by default) of ``sum_m w_m metric_m / scale_m``.  An
infeasible candidate ranks after every feasible one, by its constraint violation (:func:`violation`):
first those that fail on the nominal plant (fitness ``2e9 + V_nominal``), then those that pass there
but fail on some scenario (``1e9 + sum of V``), so the search moves towards feasibility before it
optimises.  The nominal plant is evaluated first for every candidate of a generation (simulation and
converged check): a candidate that fails there is not evaluated on the scenarios (a pre-filter that
loses nothing, since it is infeasible whatever the scenarios give).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from flexdesign.metrics import tunable_names

from .linearize import POINTS
from .robustness import LOOPS
from .tune_spec import TuneSpec, _fail, _unit

__all__ = ["violation"]

_CHECK_FIELDS = ("stable", "gm_db", "pm_deg", "dm_s", "least_damping", "max_abs_z")
#: Fitness offsets of candidates infeasible on a scenario / on the nominal plant (module docstring).
_TIER_OFFSET = {0: 0.0, 1: 1e9, 2: 2e9}


# -- evaluation ----------------------------------------------------------------------------------

def _finite(value: Any) -> float | None:
    return None if value is None or not math.isfinite(float(value)) else float(value)


def violation(row: Mapping[str, Any], spec: TuneSpec, reference: Mapping[str, Any] | None, *,
              nominal: bool) -> tuple[float, list[str]]:
    """Constraint violation V >= 0 of one run (a batch row with the check's columns) and why.

    V = 0 exactly when the run meets every constraint.  Terms: per operating point and loop (a
    discrete-time law has only the sampled one: the row's continuous columns are empty), an
    unstable loop 1 + 100 (|z|max - 1) (sampled) or 1 + 10 max(0, -least damping) (continuous);
    a phase margin below the minimum (min - PM) / min; a |gain margin| below the minimum
    (min - |GM|) / min; a check that did not converge in the number of modes 0.5; a diverged
    simulation 2 + the fraction of the run it did not complete; a metric above its limit
    (value / limit - 1).  A run that could not be evaluated counts 10.

    Parameters
    ----------
    row : mapping
        A row of the batch table (simulation and :class:`~flexdesign.analysis.robustness.LinearVerdicts`).
    spec : TuneSpec
        Criteria and limits.
    reference : mapping, optional
        The start's metrics on the same scenario (for relative limits).
    nominal : bool
        The row is the nominal plant's (limits restricted to it apply).
    """
    if row.get("error"):
        return 10.0, [f"not evaluated: {row['error']}"]
    v, why = 0.0, []
    for point in POINTS:
        for loop in LOOPS:
            p = f"{point}_{loop}"
            if row[f"{p}_stable"] is None:  # no such loop: a discrete-time law has no continuous one
                continue
            if not row[f"{p}_stable"]:
                z, damping = _finite(row[f"{p}_max_abs_z"]), _finite(row[f"{p}_least_damping"])
                extra = (100 * max(0.0, z - 1) if z is not None
                         else 10 * max(0.0, -damping) if damping is not None else 0.0)
                v += 1 + extra
                why.append(f"{point}, {loop} loop unstable"
                           + (f" (|z|max {z:.4f})" if z is not None else ""))
            pm, gm = _finite(row[f"{p}_pm_deg"]), _finite(row[f"{p}_gm_db"])
            if pm is not None and pm < spec.min_phase_margin_deg:
                v += (spec.min_phase_margin_deg - pm) / max(spec.min_phase_margin_deg, 1e-9)
                why.append(f"{point}, {loop} loop: phase margin {pm:.1f} deg < "
                           f"{spec.min_phase_margin_deg:g} deg")
            if gm is not None and abs(gm) < spec.min_gain_margin_db:
                v += (spec.min_gain_margin_db - abs(gm)) / max(spec.min_gain_margin_db, 1e-9)
                why.append(f"{point}, {loop} loop: gain margin {gm:.1f} dB, |GM| < "
                           f"{spec.min_gain_margin_db:g} dB")
    if row["check_converged"] is False:
        v += 0.5
        why.append("check not converged in the number of modes")
    if not row["check_passed"] and v == 0:
        v, why = 0.1, why + ["check failed"]
    if row["diverged"]:
        done = _finite(row["diverged_time_s"]) or 0.0
        v += 2 + max(0.0, 1 - done / spec.duration)
        why.append(f"simulation diverged at {done:.3g} s ({row['diverged_signal']})")
        return v, why
    for lim in spec.limits:
        if lim.scenarios == "nominal" and not nominal:
            continue
        ref = None if reference is None else reference.get(lim.metric)
        bound, value = lim.bound(ref), _finite(row[lim.metric])
        if value is not None and value > bound:
            v += value / bound - 1
            why.append(f"{lim.metric} {value:.4g} > {bound:.4g} {_unit(lim.metric)}")
    return v, why


def _objective_value(metrics: Mapping[str, float | None], spec: TuneSpec,
                     scales: Mapping[str, float]) -> float | None:
    total = 0.0
    for name, weight in spec.weights:
        value = metrics[name]
        if value is None:
            return None
        total += weight * value / scales[name]
    return total


def _record(row: Mapping[str, Any], scenario: int, spec: TuneSpec, scales: Mapping[str, float],
            reference: Mapping[str, Any] | None) -> dict[str, Any]:
    """What the tuner keeps of one run: metrics, check figures, objective term, violation."""
    metrics = {m: _finite(row.get(m)) for m in tunable_names()}
    loops = {f"{p}_{lp}": {f: (row[f"{p}_{lp}_{f}"] if f == "stable"
                               else _finite(row[f"{p}_{lp}_{f}"])) for f in _CHECK_FIELDS}
             for p in POINTS for lp in LOOPS}
    v, why = violation(row, spec, reference, nominal=scenario == 0)
    return {"scenario": scenario, "error": row.get("error", ""), "diverged": bool(row["diverged"]),
            "design": row.get("design"), "metrics": metrics,
            "check": {"passed": row["check_passed"], "converged": row["check_converged"],
                      "modes_used": row["check_modes_used"], "loops": loops},
            "objective": None if row["diverged"] or row.get("error")
            else _objective_value(metrics, spec, scales),
            "violation": v, "reasons": why}


def _risk(values: Sequence[float | None], risk: str) -> float | None:
    if not values or any(v is None for v in values):
        return None
    return max(values) if risk == "worst" else float(np.mean(values))


def _candidate(index: int, generation: int, values: Mapping[str, Any],
               records: list[dict[str, Any]], n_scenarios: int, spec: TuneSpec) -> dict[str, Any]:
    """Aggregate one gain set's runs: tier (0 feasible, 1 fails a scenario, 2 fails the nominal
    plant), violation, objective and fitness (module docstring)."""
    if records[0]["violation"] > 0:
        tier, v = 2, records[0]["violation"]
    else:
        v = float(sum(r["violation"] for r in records))
        tier = 1 if v > 0 else 0
    objective = _risk([r["objective"] for r in records], spec.risk) \
        if len(records) == n_scenarios else None
    fitness = objective if tier == 0 else _TIER_OFFSET[tier] + v
    worst = {m: max((r["metrics"][m] for r in records if r["metrics"][m] is not None),
                    default=None) for m in tunable_names()}
    return {"index": index, "generation": generation, "values": dict(values), "tier": tier,
            "feasible": tier == 0, "fitness": fitness, "objective": objective, "violation": v,
            "scenarios_evaluated": len(records), "worst": worst, "records": records}


def _compact(candidate: Mapping[str, Any]) -> dict[str, Any]:
    """A candidate without its per-run records (what the history keeps), plus the nominal check's
    smallest margins."""
    out = {k: v for k, v in candidate.items() if k != "records"}
    loops = candidate["records"][0]["check"]["loops"].values()
    for name in ("gm_db", "pm_deg"):
        vals = [abs(lp[name]) if name == "gm_db" else lp[name] for lp in loops
                if lp[name] is not None]
        out[f"nominal_min_{name}"] = min(vals, default=None)
    return out


def _scales(spec: TuneSpec, nominal: Mapping[str, float | None]) -> dict[str, float]:
    scales = dict(spec.scales)
    for name, _ in spec.weights:
        if name not in scales:
            value = nominal[name]
            if value is None or not value > 0:
                raise _fail(spec.source, f"objective.weights.{name}",
                            f"the start's nominal value ({value}) cannot normalise it (the start "
                            f"diverged or gives 0): give objective.scales.{name}")
            scales[name] = value
    return scales
