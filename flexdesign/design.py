"""A law's design held fixed: designed once on the nominal parameter set, run on drawn plants.

A law with a design step (:meth:`flexdesign.controllers.Law.design`) computes some of its
parameters from a model of the arm.  In a study whose runs draw the plant -- ``robustness``,
``compare`` under an uncertainty spec, the scenarios of ``tune`` -- each drawn plant is a *true*
plant the controller does not know, so a number designed from the model must be designed on the
study's *nominal* parameter set and that design run, unchanged, on every drawn plant; a design on
each drawn plant would know the true plant and make the study too optimistic.  Numbers that are
calibrations the controller takes on the arm it runs (``Parameter(..., basis="plant")``, the
strain gauge's moment calibration) are still computed on each run's plant
(:mod:`flexdesign.controllers.base`, Design basis).

- :func:`nominal_parameters` -- the nominal parameter set of one run of a study: the study's base
  configuration with the run's own ``[controller]`` overrides (a tune candidate's weights, a drawn
  controller key), and nothing else of the run (plant, link, friction, sensors, trajectory are the
  world the controller faces, not what it was designed on);
- :func:`nominal_design` -- the law's ``basis="nominal"`` designed values of a parameter set, by
  key: what ``design=`` of :func:`flexdesign.simulate.simulate`,
  :func:`flexdesign.closedloop.parameter_values` and
  :func:`flexdesign.analysis.check.check_stability` take;
- :func:`run_design` -- the two together for one run (cached per process: every run of a study
  with the same controller keys shares one design), what the batch engine uses with
  ``BatchOptions(design="nominal")``;
- :func:`design_summary` -- what a study's report says about it.

The values enter the loop as parameters, so the compiled loop is the same one; a law without
``basis="nominal"`` numbers has an empty nominal design and runs exactly as before.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from .cache import LruCache
from .closedloop import design_context
from .controllers import law_config, law_for
from .errors import ParameterError
from .params import ParameterSet
from .schema import FieldInfo, check
from .uncertainty import nest_overrides

__all__ = ["DESIGNS", "DESIGN", "nominal_parameters", "nominal_design", "run_design", "design_summary"]

#: What a study's runs design their ``basis="nominal"`` numbers on: ``"nominal"`` (the study's
#: nominal parameter set, :func:`nominal_parameters`) or ``"own"`` (each run's own parameter set:
#: the controller knows the drawn plant; what the studies did before the design basis existed).
DESIGNS = ("nominal", "own")
#: The rule of a design basis (``design=`` of :func:`run_design`, ``BatchOptions.design``).
DESIGN = FieldInfo("", "what a run's law is designed on", "choice", choices=DESIGNS)

#: Keys of a run's overrides that belong to its nominal parameter set.
_CONTROLLER = "controller."


def nominal_parameters(base: ParameterSet, overrides: Mapping[str, Any]) -> ParameterSet:
    """``base`` with the ``controller.*`` entries of a run's flat overrides applied (module
    docstring); ``base`` itself when there are none."""
    own = {k: v for k, v in overrides.items() if k.startswith(_CONTROLLER)}
    return base.with_overrides(nest_overrides(own)) if own else base


def nominal_design(params: ParameterSet, *, controller: str | None = None) -> dict[str, float]:
    """The law's ``basis="nominal"`` designed values, designed on ``params`` (with the plant at
    ``params.link.modes``, as ``flexdesign run`` designs), by key; empty for a law without such
    values.

    Raises
    ------
    ParameterError
        The design step gives no value (or no finite one) for one of them; the design step's own
        errors (e.g. :class:`~flexdesign.controllers.LawError` for weights without a Riccati
        solution).
    """
    law = law_for(params, controller)
    config = law_config(params)
    keys = [q.key for q in law.parameter_table(config) if q.designed and q.basis == "nominal"]
    if not keys:
        return {}
    values = dict(law.design(design_context(params), config))
    out = {}
    for key in keys:
        value = values.get(key)
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value):
            raise ParameterError(f"controller: law {law.name!r}: its design step gave no finite "
                                 f"value for {key} (got {value!r})")
        out[key] = float(value)
    return out


_DESIGNS: LruCache[dict[str, float]] = LruCache(
    "design.run_designs", maxsize=64,
    holds="a run's nominal design (designed values by key) by (base set, law, controller overrides)")


def run_design(base: ParameterSet, overrides: Mapping[str, Any], *,
               controller: str | None = None) -> dict[str, float]:
    """:func:`nominal_design` of :func:`nominal_parameters` of one run, computed once per process
    for each base set, law and set of controller overrides (a design is a function of them)."""
    own = tuple(sorted((k, v) for k, v in overrides.items() if k.startswith(_CONTROLLER)))
    key = (base, controller, own)
    return dict(_DESIGNS.get(key, lambda: nominal_design(nominal_parameters(base, dict(own)),
                                                         controller=controller)))


def design_summary(base: ParameterSet, *, design: str = "nominal",
                   controller: str | None = None) -> dict[str, Any]:
    """What a study's report says about the design of its runs (JSON-able): the basis, the rule,
    the keys held fixed and the ones designed on each run's plant, and the nominal design of
    ``base`` itself (the design of every run that overrides no controller key).

    Raises
    ------
    ParameterError
        ``design`` is not one of :data:`DESIGNS`; errors of :func:`nominal_design`.
    """
    check("design", DESIGN, design)
    law = law_for(base, controller)
    table = [q for q in law.parameter_table(law_config(base)) if q.designed]
    fixed = [q.key for q in table if q.basis == "nominal"] if design == "nominal" else []
    out: dict[str, Any] = {
        "basis": design, "law": law.name,
        "rule": ("designed once on the nominal parameter set (the base configuration "
                 f"{base.name!r} with the run's own [controller] keys) and held fixed on every "
                 "drawn plant" if design == "nominal" else
                 "designed on each run's own parameter set (the controller knows the drawn "
                 "plant)"),
        "fixed": fixed,
        "per_run_plant": [q.key for q in table if q.key not in fixed],
    }
    if fixed:
        out["nominal_values"] = nominal_design(base, controller=controller)
    return out
