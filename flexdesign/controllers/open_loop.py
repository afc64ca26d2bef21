"""Open loop: the voltage of a signal given with the run drives the plant, no feedback.

    u(t_k) = u_in(t_k)

``u_in`` is the run's voltage signal (:class:`flexdesign.inputsignals.VoltageSignal`, read from
a file by ``flexdesign run --voltage u.csv``) at the sample, held over the period by the digital
loop's zero-order hold; in the continuous loop it is the same signal's hold at every time.  The
law reads no measurement and has no state and no parameter; the loop's sensors still run, so a
run records what the encoder and the strain gauge would have read (``theta_m``, ``w0pp_m``): the
data of an identification experiment.  The reference is still computed (``theta_d`` and ``e`` of
the run), and nothing acts on it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca

from .base import Inputs, Law, Outputs

__all__ = ["OpenLoopLaw"]


class OpenLoopLaw(Law):
    """The run's voltage signal applied as it is (module docstring)."""

    name = "open_loop"
    description = "no controller: the run's voltage signal (flexdesign run --voltage) drives the plant"
    time = "continuous"
    voltage_input = True

    def equations(self, x: ca.SX, y: Inputs, p: Mapping[str, Any]) -> Outputs:
        return Outputs(u=ca.SX(y.u_in), next=ca.SX(0, 1))
