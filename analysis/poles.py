"""What the closed-loop poles of a loop are: the pole each flexible mode continues into, and the
name of any pole in words.

- :func:`pole_shares` - eigenvalues of a loop and the energy shares of the plant coordinates in
  each eigenvector (which mode deforms, how much the hub moves).
- :func:`mode_poles` - the closed-loop pole of each flexible mode, found by those shares
  (one-to-one assignment), with natural frequency and damping (:class:`ModePole`).
- :func:`describe_pole` - a pole in words: "mode 3 (clamped 115.4 Hz)", "hub motion", ...
- :class:`PoleNames` - the same from a loop's matrices, computed when first read (the stability
  check, :mod:`flexdesign.analysis.check`, names poles only in the failures it reports).

The margins and the stability verdict are :mod:`flexdesign.analysis.margins`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import control as ct
import numpy as np
from scipy.optimize import linear_sum_assignment

from .errors import AnalysisInputError
from .linearize import ModalEnergy

__all__ = ["ModePole", "pole_shares", "mode_poles", "describe_pole", "PoleNames"]


@dataclass(frozen=True)
class ModePole:
    """Closed-loop pole of one flexible mode.

    Attributes
    ----------
    mode : int
        Mode number i (1-based).
    pole : complex
        Continuous-time pole (for a sampled loop: ln(z) / h).
    frequency_hz : float
        Natural frequency |pole| / (2 pi), Hz.
    damping : float
        Damping ratio -Re(pole) / |pole|.
    open_loop_frequency_hz : float
        Clamped-hub natural frequency of the mode, Hz.
    participation : float
        Strain-energy share of the mode in the link deformation of the pole's eigenvector (0..1,
        :func:`pole_shares`).
    hub_share : float
        Share of the hub's kinetic energy in the energy of the same eigenvector (0..1); above 0.5
        the pole is mostly hub motion.
    eigenvalue : complex
        The pole as an eigenvalue of the loop (z-plane for a sampled loop).
    """

    mode: int
    pole: complex
    frequency_hz: float
    damping: float
    open_loop_frequency_hz: float
    participation: float
    hub_share: float = math.nan
    eigenvalue: complex = complex(math.nan, math.nan)


def _continuous_equivalent(poles: np.ndarray, dt: float) -> np.ndarray:
    if not dt:
        return np.asarray(poles, dtype=complex)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log(np.asarray(poles, dtype=complex)) / dt


def pole_shares(sys: ct.StateSpace, *, modal_frequencies_hz: Sequence[float],
                energy: ModalEnergy | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues of a loop's state matrix and what moves in each eigenvector.

    The plant's modal coordinates q_i are the clamped-hub modes of the link (mass-normalised,
    :mod:`flexdesign.beam`), so the deformation of the link in the eigenvector v splits into the
    strain energies omega_i^2 |v[q_i]|^2 / 2 (times rho l^3) of the modes: ``mode_share`` is each one
    divided by their sum.  A rotation of the hub under a link that stays still projects onto every
    q_i with weight c_i but deforms nothing much, so the strain shares pick out the mode that
    resonates, even when the hub swings.  ``hub_share`` is the hub's own kinetic energy
    J_h |v[theta_dot]|^2 / 2 over the energy of the whole motion, (v_dot^H M v_dot + sum omega_i^2
    |v[q_i]|^2) / 2 with M the plant's mass matrix
    (:class:`~flexdesign.analysis.linearize.ModalEnergy`; without ``energy`` M is the identity and
    the hub weighs 1).  For a sampled loop the eigenvector holds the state at the sampling
    instants, so a mode above the Nyquist frequency is still recognised by its own coordinate
    although its pole is aliased.

    Returns
    -------
    poles : ndarray (n,)
        Eigenvalues (s- or z-plane).
    mode_share : ndarray (N, n)
        Strain-energy share of mode i in eigenvector j (columns sum to 1, or 0 without deformation).
    hub_share : ndarray (n,)
        Share of the hub's kinetic energy in the energy of eigenvector j.
    plant_part : ndarray (n,)
        Norm of the plant coordinates in the unit eigenvector (0: a controller or sensor state).
    """
    idx = _plant_indices(list(sys.state_labels), len(modal_frequencies_hz))
    lam, vec = np.linalg.eig(np.asarray(sys.A))
    return (lam, *_shares(vec, idx, modal_frequencies_hz=modal_frequencies_hz, energy=energy))


def _plant_indices(labels: list[str], n: int) -> tuple[int, int, list[int], list[int]]:
    """Positions of x_theta, x_theta_dot, x_q_i, x_q_i_dot among a loop's state labels."""
    try:
        iq = [labels.index(f"x_q_{i + 1}") for i in range(n)]
        iqd = [labels.index(f"x_q_{i + 1}_dot") for i in range(n)]
        return labels.index("x_theta"), labels.index("x_theta_dot"), iq, iqd
    except ValueError as exc:
        raise AnalysisInputError(f"mode_poles: the system has no modal state ({exc})") from None


def _shares(vec: np.ndarray, idx: tuple[int, int, list[int], list[int]], *,
            modal_frequencies_hz: Sequence[float], energy: ModalEnergy | None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mode shares, hub share and plant part of the eigenvectors ``vec`` (:func:`pole_shares`)."""
    ith, ithd, iq, iqd = idx
    n = len(iq)
    om2 = (2 * math.pi * np.asarray(modal_frequencies_hz, dtype=float)) ** 2
    mass = np.eye(n + 1) if energy is None else np.asarray(energy.mass, dtype=float)
    hub_w = 1.0 if energy is None else float(energy.hub)
    v2 = np.abs(vec) ** 2
    strain = om2[:, None] * v2[iq, :]
    vel = vec[[ithd] + iqd, :]
    total = np.einsum("ij,ik,kj->j", vel.conj(), mass, vel).real + strain.sum(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        share = np.where(strain.sum(axis=0) > 0, strain / strain.sum(axis=0), 0.0)
        hub = np.where(total > 0, hub_w * v2[ithd, :] / total, 0.0)
    plant = np.sqrt(v2[[ith, ithd] + iq + iqd, :].sum(axis=0))
    return share, np.clip(hub, 0.0, 1.0), plant


def _unaliased(z: np.ndarray, dt: float, target: np.ndarray) -> np.ndarray:
    """Continuous poles ln(z) / dt on the branches whose frequencies are nearest ``target``
    (rad/s), one per element."""
    s0 = np.log(np.asarray(z, dtype=complex)) / dt
    period = 2 * math.pi / dt
    k = np.arange(-1, int(np.max(target, initial=0.0) // period) + 3) * period
    cand = np.abs(np.concatenate([s0.imag[:, None] + k, -s0.imag[:, None] + k], axis=1))
    out = s0.copy()
    out.imag = cand[np.arange(cand.shape[0]), np.argmin(np.abs(cand - target[:, None]), axis=1)]
    return out


def mode_poles(sys: ct.StateSpace, *, modal_frequencies_hz: Sequence[float],
               energy: ModalEnergy | None = None) -> tuple[ModePole, ...]:
    """Closed-loop pole of each flexible mode: the pole that continues from the clamped mode i.

    Each eigenvector's link deformation is split into the strain energies of the clamped modes
    (:func:`pole_shares`); mode i is assigned the pole (Im >= 0, with plant motion) in which its
    share is largest, one-to-one (Hungarian assignment), so the label follows the mode whatever N
    is: the third mode stays "mode 3" when modes 4..8 are added, and a mode above the Nyquist
    frequency of a sampled loop keeps its label although its pole is aliased.  The pole reported
    for a sampled loop is the continuous equivalent ln(z) / h on the branch nearest the mode's
    clamped frequency (the unaliased frequency).  An overdamped mode is reported with its real
    pole.  ``hub_share`` says how much of the pole's energy is rotation of the hub.
    """
    dt = float(sys.dt) if sys.isdtime() else 0.0
    lam, share, hub, plant = pole_shares(sys, modal_frequencies_hz=modal_frequencies_hz,
                                         energy=energy)
    return _mode_poles(lam, share, hub, plant, modal_frequencies_hz=modal_frequencies_hz, dt=dt)


def _mode_poles(lam: np.ndarray, share: np.ndarray, hub: np.ndarray, plant: np.ndarray, *,
                modal_frequencies_hz: Sequence[float], dt: float) -> tuple[ModePole, ...]:
    """:func:`mode_poles` from the eigenvalues and the shares of :func:`pole_shares`."""
    n = len(modal_frequencies_hz)
    keep = np.where(np.isfinite(lam) & (lam.imag >= 0) & (share.sum(axis=0) > 0)
                    & (plant > 1e-9))[0]
    if keep.size < n:
        raise AnalysisInputError(f"mode_poles: {keep.size} candidate poles for {n} modes")
    om = 2 * math.pi * np.asarray(modal_frequencies_hz, dtype=float)
    # ties (an overdamped first mode splits into several real poles that all deform mode 1) go to
    # the pole nearest the mode's clamped frequency
    with np.errstate(divide="ignore"):
        dist = np.abs(np.log(np.abs(_continuous_equivalent(lam[keep], dt))[None, :] / om[:, None]))
    rows, cols = linear_sum_assignment(-share[:, keep] + 1e-3 * np.minimum(dist, 10.0))
    order = np.argsort(rows)
    rows, picked = rows[order], keep[cols[order]]
    z = lam[picked]
    poles = (_unaliased(z, dt, om[rows]) if dt else z).tolist()
    out = []
    for i, j, pole, zj in zip(rows.tolist(), picked.tolist(), poles, z.tolist(), strict=True):
        mag = abs(pole)
        out.append(ModePole(mode=i + 1, pole=pole, frequency_hz=mag / (2 * math.pi),
                            damping=float(-pole.real / mag) if mag > 0 else 1.0,
                            open_loop_frequency_hz=float(modal_frequencies_hz[i]),
                            participation=float(share[i, j]), hub_share=float(hub[j]),
                            eigenvalue=zj))
    return tuple(out)


def describe_pole(sys: ct.StateSpace, pole: complex, *, modal_frequencies_hz: Sequence[float],
                  energy: ModalEnergy | None = None,
                  modes: Sequence[ModePole] | None = None) -> str:
    """What a pole of a loop is, in words.

    "mode i (clamped f Hz)" when the pole is the one :func:`mode_poles` assigns to mode i (pass
    ``modes`` to reuse them), followed by "mostly hub motion" when the hub carries more than half of
    its energy; otherwise "hub motion", "link motion (mostly mode i)" or "a controller or sensor
    state" (no plant motion), from :func:`pole_shares`.
    """
    if modes is None:
        modes = mode_poles(sys, modal_frequencies_hz=modal_frequencies_hz, energy=energy)
    text = _mode_name(pole, modes)
    if text is not None:
        return text
    return _describe_shares(pole, *pole_shares(sys, modal_frequencies_hz=modal_frequencies_hz,
                                               energy=energy))


def _mode_name(pole: complex, modes: Sequence[ModePole]) -> str | None:
    """"mode i (clamped f Hz)[, mostly hub motion]" when ``pole`` is a mode pole, else None."""
    pole = complex(pole)
    for mp in modes:
        if pole == mp.eigenvalue or pole == mp.eigenvalue.conjugate():
            text = f"mode {mp.mode} (clamped {mp.open_loop_frequency_hz:.1f} Hz)"
            if mp.hub_share > 0.5:
                text += f", mostly hub motion (hub {100 * mp.hub_share:.0f} % of its energy)"
            return text
    return None


def _describe_shares(pole: complex, lam: np.ndarray, share: np.ndarray, hub: np.ndarray,
                     plant: np.ndarray) -> str:
    """What a pole that is no mode pole is, from the shares of :func:`pole_shares`."""
    j = int(np.argmin(np.abs(lam - complex(pole))))
    if plant[j] <= 1e-9:
        return "a controller or sensor state (no plant motion)"
    if hub[j] > 0.5 or share[:, j].sum() == 0:
        return f"hub motion (hub {100 * hub[j]:.0f} % of its energy)"
    return f"link motion (mostly mode {int(np.argmax(share[:, j])) + 1})"


class PoleNames:
    """What the closed-loop poles of a loop given by its matrices are, computed when first asked for.

    Naming the poles needs the eigenvectors of the closed loop, the energy shares of the plant
    coordinates in them (:func:`pole_shares`) and the assignment of the modes
    (:func:`mode_poles`): more than the verdict, margins and convergence of the check need
    (the eigenvalues alone), so the check holds this object and its failure texts and
    :attr:`flexdesign.analysis.check.LoopVerdict.worst_pole` read it only when they are read.
    It offers the attributes of :class:`~flexdesign.analysis.margins.LoopAnalysis` that name
    poles (``modes``, ``worst_pole``, ``worst_pole_description``), with the same values as
    :func:`~flexdesign.analysis.margins.analyse_loop` on the same
    matrices.

    Parameters
    ----------
    closed_a : ndarray (n, n)
        State matrix of the closed loop.
    states : sequence of str
        State names (the plant's ``x_theta``, ``x_q_i``, ... among them).
    modal_frequencies_hz : sequence of float
        Clamped-hub frequencies of the N modes.
    dt : float
        Sampling period of a sampled loop (0: continuous).
    energy : ModalEnergy, optional
        As in :func:`~flexdesign.analysis.margins.analyse_loop`.
    """

    def __init__(self, closed_a: np.ndarray, states: Sequence[str], *,
                 modal_frequencies_hz: Sequence[float], dt: float = 0.0,
                 energy: ModalEnergy | None = None) -> None:
        self._a = closed_a
        self._states = tuple(states)
        self._freqs = tuple(modal_frequencies_hz)
        self._dt = dt
        self._energy = energy
        self._named: tuple | None = None

    def _decomposition(self) -> tuple:
        if self._named is None:
            lam, vec = np.linalg.eig(np.asarray(self._a, dtype=float))
            share, hub, plant = _shares(vec, _plant_indices(list(self._states), len(self._freqs)),
                                        modal_frequencies_hz=self._freqs, energy=self._energy)
            modes = _mode_poles(lam, share, hub, plant, modal_frequencies_hz=self._freqs,
                                dt=self._dt)
            worst = (complex(lam[int(np.argmax(np.abs(lam) if self._dt else lam.real))])
                     if lam.size else None)
            text = "" if worst is None else \
                (_mode_name(worst, modes) or _describe_shares(worst, lam, share, hub, plant))
            self._named = (modes, worst, text)
        return self._named

    @property
    def modes(self) -> tuple[ModePole, ...]:
        """Closed-loop pole of each flexible mode (:func:`mode_poles`)."""
        return self._decomposition()[0]

    @property
    def worst_pole(self) -> complex | None:
        """The pole that decides stability: largest |z| (sampled) or largest Re(s)."""
        return self._decomposition()[1]

    @property
    def worst_pole_description(self) -> str:
        """What that pole is (:func:`describe_pole`)."""
        return self._decomposition()[2]
