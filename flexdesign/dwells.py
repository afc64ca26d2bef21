"""The dwells of a run as the arm lives them: does the hub stick, and how does the tip then ring.

In a dwell of the paper's trajectory the reference stands still and the hub, once slow, is held by
friction: inside the stick band |theta_dot| < ``friction.v_stick`` the static model's friction is
the holding torque (:mod:`flexdesign.friction`), and while it holds, theta_ddot = 0 and the link's
modes are those of a clamped hub (:mod:`flexdesign.plant`: q_ddot = -(D q_dot + K q) / (rho l^3)),
mode i at the clamped-hub frequency omega_i with the damping ratio ``plant.zeta_i``.  No law acts
on them then: its voltage reaches the link only through the hub, which does not move.  The
tip's ringing in the dwell is therefore the clamped-hub mode that carries the tip, not a pole of
the linearised sliding loop.

:func:`dwell_report` reads this from a run (:func:`nominal_dwells`: from the nominal run, as
``flexdesign check`` reports it), per dwell of the trajectory
(:func:`flexdesign.trajectory.segments`):

- whether the hub sticks: it is in the stick band at the dwell's end, and since when
  (``stuck_from_s``, from the dwell's start; the hub may slide into the dwell first);
- the ringing: one damped mode fitted to the tip deflection w(l) over the dwell's *ringing
  window* -- from :data:`flexdesign.metrics.TIP_RESIDUAL_DELAY_S` after the move (where the tip
  residual is measured), or from when the hub sticks if that is later, to the dwell's end
  (:func:`flexdesign.ringdown.fit_ringdown`), per dwell and over all dwells at once;
- the model's clamped-hub mode carrying the tip (:func:`clamped_hub_mode`), which governs the
  ringing whenever the hub sticks.

A LuGre hub is held by its bristles' stiffness ``friction.sigma_0`` rather than clamped, so its
ringing lies near the clamped-hub mode without equalling it; the stick band is the same
``v_stick``.  The report's fit is what the tip does; the clamped-hub mode is what a held hub
would do.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .defaults import DURATION_S
from .errors import ParameterError, SimulationDiverged
from .metrics import TIP_RESIDUAL_DELAY_S
from .params import ParameterSet
from .plant import build_plant
from .ringdown import Ringdown, fit_ringdown
from .simulate import SimulationResult, simulate
from .trajectory import segments

__all__ = ["MIN_WINDOW_S", "MAX_UNEXPLAINED", "ClampedMode", "Dwell", "DwellReport", "tip_shares",
           "clamped_hub_mode", "dwell_report", "nominal_dwells",
           "dwells_summary"]

#: Shortest ringing window a dwell's own fit is made from, s (shorter: the dwell has no fit of
#: its own; it still enters the fit over all dwells).
MIN_WINDOW_S = 0.3
#: Largest share of a window's RMS a fitted mode may leave unexplained
#: (:attr:`flexdesign.ringdown.Ringdown.residual_ratio`); beyond it the tip does not ring as one
#: mode (a hub that slips back and forth, say) and no fit is reported.
MAX_UNEXPLAINED = 0.2


@dataclass(frozen=True)
class ClampedMode:
    """The clamped-hub mode that carries the tip.

    Attributes
    ----------
    mode : int
        Its number.
    frequency_hz, damping : float
        Its natural frequency and damping ratio.
    tip_share : float
        Its share of the tip's quasi-static response to a hub acceleration (:func:`tip_shares`).
    """

    mode: int
    frequency_hz: float
    damping: float
    tip_share: float

    def as_dict(self) -> dict:
        return {"mode": self.mode, "frequency_hz": self.frequency_hz, "damping": self.damping,
                "tip_share": self.tip_share}


@dataclass(frozen=True)
class Dwell:
    """One dwell of a run.

    Attributes
    ----------
    start_s, end_s : float
        The dwell, s.
    sticks : bool
        The hub is in the stick band at the dwell's end.
    stuck_from_s : float or None
        Time from the dwell's start from which the hub stays in the stick band to its end, s
        (None: it does not stick).
    ringing : Ringdown or None
        The mode fitted to the tip over the dwell's ringing window (None: shorter than
        :data:`MIN_WINDOW_S`, the tip does not move, or it does not ring as one mode:
        :data:`MAX_UNEXPLAINED`).
    """

    start_s: float
    end_s: float
    sticks: bool
    stuck_from_s: float | None
    ringing: Ringdown | None

    def as_dict(self) -> dict:
        return {"start_s": self.start_s, "end_s": self.end_s, "sticks": self.sticks,
                "stuck_from_s": self.stuck_from_s,
                "ringing": None if self.ringing is None else self.ringing.as_dict()}


@dataclass(frozen=True)
class DwellReport:
    """The dwells of a run (module docstring).

    Attributes
    ----------
    dwells : tuple of Dwell
    ringing : Ringdown or None
        One mode fitted over every dwell's ringing window at once (None: no window).
    clamped : ClampedMode
        The model's clamped-hub mode carrying the tip.
    v_stick : float
        The stick band's half-width, rad/s.
    """

    dwells: tuple[Dwell, ...]
    ringing: Ringdown | None
    clamped: ClampedMode
    v_stick: float

    @property
    def stuck(self) -> int:
        """How many dwells the hub sticks in."""
        return sum(d.sticks for d in self.dwells)

    def as_dict(self) -> dict:
        """JSON-ready form (``analysis.json`` ``dwells``)."""
        return {"v_stick_rad_s": self.v_stick, "dwells_stuck": self.stuck,
                "clamped_hub_mode": self.clamped.as_dict(),
                "ringing": None if self.ringing is None else self.ringing.as_dict(),
                "dwells": [d.as_dict() for d in self.dwells]}

    def summary(self) -> str:
        """The dwells as text: a line per dwell and the mode that rings."""
        c = self.clamped
        lines = [f"dwells of the nominal run: the hub sticks (|theta_dot| < {self.v_stick:g} rad/s) "
                 f"in {self.stuck} of {len(self.dwells)}; clamped-hub mode {c.mode}: "
                 f"{c.frequency_hz:.3f} Hz, damping {c.damping:.4f} (no law damps it while the hub "
                 "is stuck)",
                 f"  {'dwell [s]':>13}  {'sticks':6}  {'from [s]':>8}  {'rings at [Hz]':>13}  "
                 f"{'damping':>8}"]
        for d in self.dwells:
            r = d.ringing
            lines.append(f"  {d.start_s:6.3f}-{d.end_s:6.3f}  {'yes' if d.sticks else 'NO':6}  "
                         f"{'-' if d.stuck_from_s is None else f'{d.stuck_from_s:.3f}':>8}  "
                         f"{'-' if r is None else f'{r.frequency_hz:.3f}':>13}  "
                         f"{'-' if r is None else f'{r.damping:.4f}':>8}")
        if self.ringing is not None:
            r = self.ringing
            lines.append(f"  the tip rings at {r.frequency_hz:.3f} Hz, damping {r.damping:.4f} "
                         f"(fitted over the {r.records} dwells; unexplained "
                         f"{100 * r.residual_ratio:.2g} %)")
        return "\n".join(lines)


def tip_shares(values: Mapping[str, float], modes: int) -> np.ndarray:
    """Each mode's share of the tip's quasi-static response to a hub acceleration:
    |c_i psi_i(1)| / omega_i^2 (omega_i proportional to lam_i^2), normalised to sum 1; ``values``
    holds the plant's ``modal_c_i``, ``modal_tip_i``, ``modal_lam_i``."""
    weight = np.array([abs(values[f"modal_c_{i}"] * values[f"modal_tip_{i}"])
                       / values[f"modal_lam_{i}"] ** 4 for i in range(1, modes + 1)])
    return weight / weight.sum()


def clamped_hub_mode(params: ParameterSet) -> ClampedMode:
    """The clamped-hub mode of ``params``' N-mode model that carries most of the tip."""
    plant = build_plant(params)
    values = dict(plant.nominal)
    shares = tip_shares(values, plant.n_modes)
    i = int(np.argmax(shares))
    return ClampedMode(mode=i + 1, frequency_hz=float(plant.modal_frequencies_hz()[i]),
                       damping=float(values[f"zeta_{i + 1}"]), tip_share=float(shares[i]))


def _fit(records: list[tuple[np.ndarray, np.ndarray]]) -> Ringdown | None:
    records = [r for r in records if np.any(r[1] != 0.0)]
    if not records:
        return None
    try:
        fit = fit_ringdown(records)
    except ParameterError:  # too short for the frequency it rings at
        return None
    return fit if fit.residual_ratio <= MAX_UNEXPLAINED else None


def dwell_report(run: SimulationResult, params: ParameterSet) -> DwellReport:
    """The dwells of ``run`` (module docstring).

    Raises
    ------
    ParameterError
        A run that holds no dwell of the trajectory (shorter than one move).
    """
    t, v, w = run.t, run["theta_dot"], run["w_tip"]
    band = params.friction.v_stick
    spans = segments(params.trajectory, float(t[-1]) + params.sensors.period).dwells
    dwells, records = [], []
    for a, b in spans:
        sl = slice(*np.searchsorted(t, [a, b]))
        tt, vv, ww = t[sl], v[sl], w[sl]
        if tt.size < 2:
            continue
        moving = np.flatnonzero(np.abs(vv) >= band)
        sticks = moving.size == 0 or moving[-1] < tt.size - 1
        stuck_from = (0.0 if moving.size == 0 else float(tt[moving[-1] + 1] - a)) if sticks \
            else None
        start = a + max(TIP_RESIDUAL_DELAY_S, stuck_from or 0.0)
        window = tt >= start
        record = (tt[window], ww[window])
        own = None
        if record[0].size >= 8 and record[0][-1] - record[0][0] >= MIN_WINDOW_S:
            records.append(record)
            own = _fit([record])
        dwells.append(Dwell(start_s=float(a), end_s=float(b), sticks=bool(sticks),
                            stuck_from_s=stuck_from, ringing=own))
    if not dwells:
        raise ParameterError(f"duration: the run of {t[-1]:g} s holds no dwell of the trajectory "
                             f"(t_m = {params.trajectory.t_m:g} s)")
    return DwellReport(dwells=tuple(dwells), ringing=_fit(records) if records else None,
                       clamped=clamped_hub_mode(params), v_stick=float(band))



def nominal_dwells(params: ParameterSet, *, duration: float = DURATION_S) -> DwellReport:
    """The dwells of ``params``' nominal run (:func:`flexdesign.simulate.simulate`: the configured
    law, sensors and reference, ``duration`` s).

    Raises
    ------
    flexdesign.errors.SimulationDiverged
        The run diverged.
    """
    return dwell_report(simulate(params, duration=duration), params)


def dwells_summary(params: ParameterSet, *, duration: float = DURATION_S) -> str:
    """:meth:`DwellReport.summary` of the nominal run, or a line saying that it diverged."""
    try:
        return nominal_dwells(params, duration=duration).summary()
    except SimulationDiverged as exc:
        return f"dwells of the nominal run: none, the run diverged ({exc})"
