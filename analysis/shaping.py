"""Input-shaper design from the loop or from the run: which mode a shaper of the reference is for.

:func:`resolve_shaper` fills a configuration's unset ``trajectory.shaper_frequency_hz`` /
``shaper_damping`` with the mode ``trajectory.shaper_mode`` names (``flexdesign run`` and
``compare`` do): :func:`shaper_mode` (``"loop"``) or :func:`residual_mode` (``"residual"``).  The
impulses and their sensitivity to a frequency error are :mod:`flexdesign.shaping`'s.

``"loop"``: the least-damped flexible pole of the sampled closed loop (the check's: dwell,
sliding friction, ``delay_samples`` of delay) at the check's converged N, among the modes that
carry the tip's motion.  A reference move excites mode i at the tip in proportion to
|c_i psi_i(1)| / omega_i^2 (its quasi-static response to the hub's acceleration, with c_i the
rigid-body coupling and psi_i(1) the tip value of the clamped mode;
:func:`flexdesign.dwells.tip_shares`); modes under :data:`TIP_SHARE` of the total are left out.
Without that filter the least-damped pole is, for every built-in law, a mode at 115-240 Hz whose
tip deflection is a thousandth of the first mode's, and a shaper for it leaves the tip's
vibration as it is.

``"residual"``: the mode the tip actually rings at after the moves of the nominal run (the
configured law and sensors, unshaped, :data:`flexdesign.defaults.DURATION_S`): one damped mode
fitted to the tip deflection over every dwell's ringing window
(:func:`flexdesign.dwells.dwell_report`, :func:`flexdesign.ringdown.fit_ringdown`).  Where the hub sticks
in the dwells -- every dwell of the paper's trajectory, for every built-in law with the static
friction model -- that is the clamped-hub mode (2.500 Hz, damping 0.0100 with the preset), which no law acting
through a stuck hub can damp, whereas the loop's pole is that of the sliding loop (2.3-2.4 Hz,
damping 0.12-0.19 for the lqg law).

Which serves better: ``"loop"``, the default.  The tip's residual (``tip_residual_vibration_m``,
mm) of the nominal 30 s runs, each law's shaper designed both ways (``flexdesign compare --config
C --shaper K --laws adaptive,pd_strain,lqg,examples/checked_gains.toml,examples/tuned_gains.toml,
examples/tuned_lqg.toml,examples/tuned_pd_strain.toml,examples/controllers/pid_notch.toml``, C a
config with ``shaper_mode = "residual"``; measured 2026-12-22), loop / residual design, "-" where
the loop's pole gives no shaper (EI for a damping above ~0.3, a ZVD too long for the dwell):

=================  ========  ===========  ===========  ===========
law                unshaped  ZV           ZVD          EI
=================  ========  ===========  ===========  ===========
adaptive           3.91      2.36 / 3.52  - / 3.26     - / 3.23
pd_strain          2.73      2.54 / 2.40  2.42 / 2.11  - / 2.09
lqg                1.08      0.19 / 0.19  0.47 / 0.47  0.51 / 0.51
checked_gains      2.48      2.00 / 2.07  1.65 / 1.73  1.59 / 1.71
tuned_gains        1.28      0.37 / 0.29  0.39 / 0.42  0.44 / 0.45
tuned_lqg          1.21      0.19 / 0.41  0.16 / 0.20  0.19 / 0.22
tuned_pd_strain    2.18      0.79 / 1.09  0.55 / 0.67  0.53 / 0.65
pid_notch (user)   2.11      2.05 / 2.49  1.93 / 2.64  - / 2.69
=================  ========  ===========  ===========  ===========

Of the 20 cases where both designs exist the residual one is better in 3, within 2 % in 3 (the
lqg law's, whose pole is at 2.496 Hz) and worse in 14: the ringing
in a dwell is free, but its amplitude is what the move leaves when the hub sticks, and the move
is made by the sliding loop, whose pole the loop design cancels.  Its use: it exists for every
law (the clamped-hub mode is lightly damped), where the loop's pole is too damped or too slow
for an EI or a ZVD shaper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flexdesign.defaults import DELAY_SAMPLES, DURATION_S
from flexdesign.dwells import nominal_dwells, tip_shares
from flexdesign.errors import ParameterError
from flexdesign.params import ParameterSet
from flexdesign.shaping import shaper
from flexdesign.trajectory import segments

from .check import check_stability
from .errors import AnalysisInputError
from .margins import analyse_point

__all__ = ["TIP_SHARE", "SHAPER_MODES", "ShaperMode", "ResidualMode", "shaper_mode", "residual_mode",
           "design_mode", "resolve_shaper", "shaper_designs"]

#: The design modes of ``trajectory.shaper_mode`` (module docstring).
SHAPER_MODES = ("loop", "residual")

#: Smallest share of the tip's quasi-static response a mode must carry to be shaped for.
TIP_SHARE = 0.05


@dataclass(frozen=True)
class ShaperMode:
    """The mode a shaper is designed for.

    Attributes
    ----------
    frequency_hz, damping : float
        Natural frequency and damping ratio of the pole.
    mode : int
        Its mode number.
    modes_used : int
        The N it was found at (the check's converged N).
    tip_shares : tuple of float
        Each mode's share of the tip's quasi-static response (module docstring).
    """

    frequency_hz: float
    damping: float
    mode: int
    modes_used: int
    tip_shares: tuple[float, ...]

    def describe(self) -> str:
        return (f"least-damped flexible pole carrying the tip (mode {self.mode}, "
                f"{self.frequency_hz:.3f} Hz, damping {self.damping:.4f}) of the sampled loop at "
                f"N = {self.modes_used}")


def shaper_mode(params: ParameterSet, *, delay_samples: int = DELAY_SAMPLES) -> ShaperMode:
    """The pole a shaper of ``params``' reference is designed for (module docstring)."""
    params = params.with_overrides({"trajectory": {"shaper": "none"}})  # outside the loop
    n = check_stability(params, delay_samples=delay_samples).modes_used
    pa = analyse_point(params, point="dwell", modes=n, delay_samples=delay_samples,
                       loops=("sampled",))
    shares = tip_shares(dict(pa.model.values), n)
    candidates = [mp for mp in pa.loop("sampled").modes
                  if shares[mp.mode - 1] >= TIP_SHARE and mp.damping < 1.0]
    if not candidates:
        raise AnalysisInputError("trajectory.shaper: no oscillatory closed-loop pole carries the "
                                 "tip's motion; set shaper_frequency_hz and shaper_damping")
    best = min(candidates, key=lambda mp: mp.damping)
    return ShaperMode(frequency_hz=float(best.frequency_hz), damping=float(max(best.damping, 0.0)),
                      mode=best.mode, modes_used=n, tip_shares=tuple(float(s) for s in shares))


@dataclass(frozen=True)
class ResidualMode:
    """The mode the tip rings at in the nominal run's dwells (module docstring).

    Attributes
    ----------
    frequency_hz, damping : float
        The fitted mode (a growing ringing's damping taken as 0).
    dwells, stuck : int
        The dwells fitted, and how many of them the hub sticks in.
    unexplained : float
        The share of the tip's RMS over the windows the mode leaves unexplained.
    """

    frequency_hz: float
    damping: float
    dwells: int
    stuck: int
    unexplained: float

    def describe(self) -> str:
        return (f"tip's ringing in the dwells of the nominal run ({self.frequency_hz:.3f} Hz, "
                f"damping {self.damping:.4f}, fitted over {self.dwells} dwells; the hub sticks in "
                f"{self.stuck})")


def residual_mode(params: ParameterSet, *, duration: float = DURATION_S) -> ResidualMode:
    """The mode the tip of ``params``' unshaped nominal run rings at in its dwells (module
    docstring).

    Raises
    ------
    AnalysisInputError
        The tip does not ring as one mode in the dwells (or the run has none).
    """
    params = params.with_overrides({"trajectory": {"shaper": "none"}})
    report = nominal_dwells(params, duration=duration)
    fit = report.ringing
    if fit is None:
        raise AnalysisInputError("trajectory.shaper_mode: 'residual' found no single mode the tip "
                                 "rings at in the nominal run's dwells; set shaper_frequency_hz "
                                 "and shaper_damping, or shaper_mode = 'loop'")
    return ResidualMode(frequency_hz=fit.frequency_hz, damping=max(fit.damping, 0.0),
                        dwells=fit.records,
                        stuck=report.stuck, unexplained=fit.residual_ratio)


def design_mode(params: ParameterSet, *,
                delay_samples: int = DELAY_SAMPLES) -> ShaperMode | ResidualMode:
    """The design mode ``params.trajectory.shaper_mode`` names."""
    if params.trajectory.shaper_mode == "residual":
        return residual_mode(params)
    return shaper_mode(params, delay_samples=delay_samples)


def resolve_shaper(params: ParameterSet, *,
                   delay_samples: int = DELAY_SAMPLES) -> tuple[ParameterSet, dict]:
    """``params`` with the shaper's unset design mode filled in (``trajectory.shaper_mode``: from
    the loop or the run), and what was used (``metrics.json`` ``shaper``: kind, frequency,
    damping, amplitudes, times, source)."""
    traj = params.trajectory
    if traj.shaper == "none":
        return params, {"kind": "none"}
    source = "configured"
    if math.isnan(traj.shaper_frequency_hz) or math.isnan(traj.shaper_damping):
        mode = design_mode(params, delay_samples=delay_samples)
        values = {}
        if math.isnan(traj.shaper_frequency_hz):
            values["shaper_frequency_hz"] = mode.frequency_hz
        if math.isnan(traj.shaper_damping):
            values["shaper_damping"] = mode.damping
        params = params.with_overrides({"trajectory": values})
        source = mode.describe()
    t = params.trajectory
    return params, shaper(t.shaper, t.shaper_frequency_hz, t.shaper_damping).as_dict() | {
        "source": source}


def shaper_designs(params: ParameterSet, *,
                   delay_samples: int = DELAY_SAMPLES) -> dict[str, tuple[ParameterSet | None, dict]]:
    """``params``' shaper designed in each of :data:`SHAPER_MODES` (its configured design mode
    ignored): per mode the resolved parameter set and what was used (:func:`resolve_shaper`), or
    ``None`` and ``{"error": why}`` when that mode gives no shaper (no EI shaper for the mode's
    damping, a shaped move that leaves no dwell, no mode found).  ``flexdesign compare`` runs
    both."""
    if params.trajectory.shaper == "none":
        return {}
    unset = {"shaper_frequency_hz": math.nan, "shaper_damping": math.nan}
    out: dict[str, tuple[ParameterSet | None, dict]] = {}
    for mode in SHAPER_MODES:
        try:
            resolved = resolve_shaper(params.with_overrides(
                {"trajectory": unset | {"shaper_mode": mode}}), delay_samples=delay_samples)
            segments(resolved[0].trajectory, resolved[0].trajectory.t_f)  # a dwell is left
        except (AnalysisInputError, ParameterError) as exc:
            out[mode] = (None, {"error": str(exc)})
            continue
        out[mode] = resolved
    return out
