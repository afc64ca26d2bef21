"""Linear analysis of the flexible-link loop with python-control.

The plant and controller expressions of :mod:`flexdesign.closedloop` are linearised with CasADi
Jacobians at stated operating points (:mod:`analysis.linearize`) and studied as
``control.StateSpace`` objects: poles, modal damping and margins of the continuous and the sampled
loop (:mod:`analysis.margins`), the filter (24) (:mod:`analysis.filter`), noise transfer
(:mod:`analysis.noise`), spillover (:mod:`analysis.spillover`), gain maps (:mod:`analysis.gainmap`),
the stability check (:mod:`analysis.check`) and the report of ``flexdesign analyze``
(:mod:`analysis.report`).
"""

__all__: list[str] = []
