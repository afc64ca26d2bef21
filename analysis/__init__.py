"""Linear analysis of the flexible-link loop with python-control.

The plant and controller expressions of :mod:`flexdesign.closedloop` are linearised with CasADi
Jacobians at stated operating points (:mod:`flexdesign.analysis.linearize`) and studied as
``control.StateSpace`` objects: poles, modal damping and margins of the continuous and the sampled
loop (:mod:`flexdesign.analysis.margins`; crossovers by eigenvalue problems in
:mod:`flexdesign.analysis.crossovers`, the loops of every N from one linearisation in
:mod:`flexdesign.analysis.truncation`), the filter (24) (:mod:`flexdesign.analysis.filter`), noise transfer
(:mod:`flexdesign.analysis.noise`), spillover (:mod:`flexdesign.analysis.spillover`),
gain maps (:mod:`flexdesign.analysis.gainmap`),
the stability check (:mod:`flexdesign.analysis.check`) and the report of ``flexdesign analyze``
(:mod:`flexdesign.analysis.report`).  The cross-checks of an identification on a log: frequency
responses, the modes read from them and the sliding model's (:mod:`flexdesign.analysis.frf`), the
NRMSE fit and the whiteness of the residuals (:mod:`flexdesign.analysis.residuals`).
"""

__all__: list[str] = []
