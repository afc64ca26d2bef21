"""Control laws: one interface (:mod:`~flexdesign.controllers.base`), one module per law.

- :mod:`~flexdesign.controllers.base` -- what a law declares (:class:`Law`, :class:`Parameter`,
  :class:`State`, :class:`Signal`, :class:`Inputs`, :class:`Outputs`) and :func:`check_law`;
- :mod:`~flexdesign.controllers.adaptive` -- the paper's adaptive law and its two baselines;
- :mod:`~flexdesign.controllers.pd_strain` -- collocated PD with strain-rate feedback;
- :mod:`~flexdesign.controllers.lqg` -- LQG on the N-mode model (discrete time);
- :mod:`~flexdesign.controllers.loader` -- the built-in laws by name and laws users write
  (``[controller] law = "my_law.py:MyLaw"``).

A configuration names its law in ``[controller] law``; its other ``[controller]`` keys are the
law's parameters.  The closed loop (:mod:`flexdesign.closedloop`), the linearisation
(:mod:`flexdesign.analysis.linearize`), the FMUs and the studies read the law's tables, so every
command works with every law.
"""

from .base import (
    INPUTS,
    DesignContext,
    Inputs,
    Law,
    LawError,
    Outputs,
    Parameter,
    PointContext,
    Signal,
    State,
    check_law,
)
from .loader import BUILT_IN_ESTIMATES, LAWS, get_law, law_config, law_for, law_table_values, resolve_spec

__all__ = [
    "BUILT_IN_ESTIMATES",
    "INPUTS",
    "LAWS",
    "DesignContext",
    "Inputs",
    "Law",
    "LawError",
    "Outputs",
    "Parameter",
    "PointContext",
    "Signal",
    "State",
    "check_law",
    "get_law",
    "law_config",
    "law_for",
    "law_table_values",
    "resolve_spec",
]
