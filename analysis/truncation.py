"""The linear loops of every N up to N_top assumed modes from one linearisation at N_top.

In the assumed-modes model (:mod:`flexdesign.plant`)

    M [theta_ddot; q_ddot] + diag(0, D) [theta_dot; q_dot] + diag(0, K) [theta; q] = [Q - F; 0]

every block is indexed by the clamped modes, and the first N clamped mode shapes (eigenvalues,
coupling c_i, curvature at the gauge, tip deflection, damping zeta_i) do not depend on N.  The
N-mode model is therefore the N_top-mode model without the rows and columns of modes N+1 .. N_top
in M, D, K, the input and the output matrices.  The linearised state matrix holds M^-1 in its
acceleration rows (theta_ddot, q_ddot), so the truncation is taken in force form: those rows are
multiplied by M_top, the modes dropped, and the result divided by M_N; every other row (positions,
LuGre bristle state, the drive's lag and the gauge's analogue filter, controller, sensors, delay
line) only loses the columns of the dropped modes.
The controller does not depend on N (it sees the measured signals only), nor does the operating
point (hub on the reference, link undeformed), so one linearisation serves every N: the tests
check the truncated loops against direct linearisations at N to rounding.

This holds for the friction treatments the check uses (``"sliding"``, and the LuGre model): the
``"stuck"`` hub row holds J_eff = J_h + rho l^3 (1/3 + mu + eta - |c|^2), a sum over the N modes,
and does not truncate.

The sampled loop of N modes is the sampled loop at N_top with its plant block replaced by the
zero-order hold of the truncated plant (the other blocks see the plant through its outputs only,
so they lose the columns of the dropped modes, as above).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import control as ct
import numpy as np

from flexdesign.params import ParameterSet

from .crossovers import eigenvalues
from .errors import AnalysisInputError
from .linearize import LinearModel, ModalEnergy, SampledModel, discretise, linearise, zero_order_hold

__all__ = ["kept_states", "truncate", "TruncatedLoop", "TruncatedLoops", "LoopFamily",
           "loop_family"]


def kept_states(top_modes: int, modes: int, n_states: int) -> np.ndarray:
    """Indices of the states of the ``modes``-mode system among those of the ``top_modes``-mode one
    (plant states first, in the order of :mod:`flexdesign.plant`; everything after the plant's
    velocities is kept)."""
    nb = top_modes
    return np.concatenate([np.arange(modes + 1), np.arange(nb + 1, nb + 2 + modes),
                           np.arange(2 * nb + 2, n_states)])


def truncate(a: np.ndarray, b: np.ndarray, c: np.ndarray, *, top_modes: int, modes: int,
             mass: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of ``modes`` assumed modes from those of ``top_modes`` (module docstring).

    Parameters
    ----------
    a, b, c : ndarray
        State-space matrices whose first states are the plant's (theta, q_1 .. q_top, theta_dot,
        q_1_dot .. q_top_dot), continuous time.
    top_modes, modes : int
        N_top and N <= N_top.
    mass : ndarray (top_modes + 1, top_modes + 1)
        Mass matrix of the plant (any constant multiple, e.g.
        :attr:`flexdesign.analysis.linearize.ModalEnergy.mass`).
    """
    if not 1 <= modes <= top_modes:
        raise AnalysisInputError(f"modes: must be in 1..{top_modes}, got {modes!r}")
    if modes == top_modes:
        return a.copy(), b.copy(), c.copy()
    keep = kept_states(top_modes, modes, a.shape[0])
    acc_top = slice(top_modes + 1, 2 * top_modes + 2)
    acc = slice(modes + 1, 2 * modes + 2)
    m_n = mass[:modes + 1, :modes + 1]
    at = a[np.ix_(keep, keep)]
    bt = b[keep, :]
    forces = (mass[:modes + 1] @ np.hstack([a[acc_top][:, keep], b[acc_top]]))
    acc_rows = np.linalg.solve(m_n, forces)
    at[acc] = acc_rows[:, :keep.size]
    bt[acc] = acc_rows[:, keep.size:]
    return at, bt, c[:, keep]


@dataclass(frozen=True)
class TruncatedLoop:
    """One loop of N modes as matrices (no ``control.StateSpace``).

    Attributes
    ----------
    closed_a : ndarray
        State matrix of the closed loop, A - B C.
    loop : tuple of ndarray
        (A, B, C, D) of L = -K P broken at the plant input (same states; D = 0).
    poles : ndarray
        Eigenvalues of A: those of the plant block and those of the rest (A is block lower
        triangular, the plant being driven by the voltage only).
    states : tuple of str
        State names.
    dt : float
        Sampling period (0: continuous).
    delay_samples : int
        Computation delay of a sampled loop.
    """

    closed_a: np.ndarray
    loop: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    poles: np.ndarray
    states: tuple[str, ...]
    dt: float
    delay_samples: int


@dataclass(frozen=True)
class TruncatedLoops:
    """The loops of one operating point at N modes.

    Attributes
    ----------
    modes : int
        N.
    continuous : TruncatedLoop or None
        :attr:`flexdesign.analysis.linearize.LinearModel.loop` at N (None for a discrete-time
        law, which has no continuous-time loop).
    sampled : TruncatedLoop or None
        :attr:`flexdesign.analysis.linearize.SampledModel.loop` at N (None when not asked for).
    modal_frequencies_hz : tuple of float
        Clamped-hub frequencies of the N modes.
    energy : ModalEnergy
        Energy weights of the N-mode plant.
    """

    modes: int
    continuous: TruncatedLoop | None
    sampled: TruncatedLoop | None
    modal_frequencies_hz: tuple[float, ...]
    energy: ModalEnergy


class LoopFamily:
    """One operating point linearised at N_top, for the loops of any N <= N_top (:meth:`loops`).

    Parameters
    ----------
    model : LinearModel
        Linearisation at N_top.
    sampled : SampledModel, optional
        Its sampled-data loop (None: continuous loops only).
    """

    def __init__(self, model: LinearModel, sampled: SampledModel | None = None) -> None:
        self.model = model
        self.sampled = sampled
        self._models: dict[int, LinearModel] = {}
        self._plant_states = model.plant.nstates
        pa, pb, _, _ = _matrices(model.plant)
        self._plant = (pa, pb[:, [0]], np.zeros((1, pa.shape[0])))  # driven by u only
        if model.loop is not None:
            self._cont = _matrices(model.loop)
            self._cont_labels = tuple(model.loop.state_labels)
            self._cont_rest = eigenvalues(self._cont[0][self._plant_states:, self._plant_states:])
        if sampled is not None:
            self._samp = _matrices(sampled.loop)
            self._samp_labels = tuple(sampled.loop.state_labels)
            self._samp_rest = eigenvalues(self._samp[0][self._plant_states:, self._plant_states:])

    def same_loops(self, other: LoopFamily) -> bool:
        """Whether ``other`` has this family's loops at every N, to the bit: the same matrices of
        the plant, the controller and the loops at N_top, the same state names, mass matrix,
        modal frequencies and sampling (what :meth:`loops` and :meth:`linear_model`'s loops are
        computed from).  The two operating points of the check often are: with the link
        undeformed at both and a friction slope that differs by nothing the linearisation keeps,
        the dwell and the peak velocity give the same loops for the paper's law (not for pd_strain
        and lqg: the slope of their feed-forward tanh(theta_d_dot/gamma_ff) differs there)."""
        def systems(f: LoopFamily) -> list:
            out = [f.model.plant, f.model.controller, f.model.loop,
                   None if f.sampled is None else f.sampled.loop]
            return [None if s is None else (_matrices(s), tuple(s.state_labels), s.dt)
                    for s in out]

        def same(x, y) -> bool:
            if x is None or y is None:
                return x is y
            (mx, lx, dx), (my, ly, dy) = x, y
            return lx == ly and dx == dy and all(
                a.shape == b.shape and np.array_equal(a, b) for a, b in zip(mx, my, strict=True))

        mine, theirs = self.model, other.model
        return (mine.modes == theirs.modes
                and mine.modal_frequencies_hz == theirs.modal_frequencies_hz
                and np.array_equal(mine.energy.mass, theirs.energy.mass)
                and mine.energy.hub == theirs.energy.hub
                and (self.sampled is None) == (other.sampled is None)
                and (self.sampled is None or (self.sampled.period, self.sampled.delay_samples)
                     == (other.sampled.period, other.sampled.delay_samples))
                and all(same(x, y) for x, y in zip(systems(self), systems(other), strict=True)))

    def linear_model(self, modes: int) -> LinearModel:
        """The linearisation at ``modes`` assumed modes: the N_top model's plant, loop and closed
        loop truncated (module docstring), its controller, operating point and values as they are
        (the plant state at the point truncated); what the lag margin of the check searches
        (:func:`flexdesign.analysis.lag.loop_lag_margin`).  Built once per ``modes``."""
        if modes not in self._models:
            self._models[modes] = self._model(modes)
        return self._models[modes]

    def _model(self, modes: int) -> LinearModel:
        top = self.model
        nb = top.modes
        mass = top.energy.mass
        if modes == nb:
            return top

        def cut(sys):
            a, b, c, d = _matrices(sys)
            at, bt, ct_ = truncate(a, b, c, top_modes=nb, modes=modes, mass=mass)
            keep = kept_states(nb, modes, a.shape[0])
            labels = list(sys.state_labels)
            return ct.ss(at, bt, ct_, d, sys.dt, states=[labels[i] for i in keep],
                         inputs=list(sys.input_labels), outputs=list(sys.output_labels),
                         name=sys.name)

        keep = kept_states(nb, modes, self._plant_states)
        point = replace(top.point, plant_state=tuple(top.point.plant_state[i] for i in keep))
        return replace(top, point=point, plant=cut(top.plant),
                       loop=None if top.loop is None else cut(top.loop),
                       closed_loop=None if top.closed_loop is None else cut(top.closed_loop),
                       modes=modes, modal_frequencies_hz=top.modal_frequencies_hz[:modes],
                       energy=ModalEnergy(mass=mass[:modes + 1, :modes + 1], hub=top.energy.hub))

    def loops(self, modes: int) -> TruncatedLoops:
        """The continuous (and sampled) loop at ``modes`` assumed modes."""
        top = self.model
        nb = top.modes
        mass = top.energy.mass
        npl = self._plant_states - 2 * (nb - modes)
        cont = None
        if top.loop is not None:
            a0, b0, c0, d0 = self._cont
            a, b, c = truncate(a0, b0, c0, top_modes=nb, modes=modes, mass=mass)
            # the loop's plant block is the plant's (driven by u), truncated alike
            pa, pb = a[:npl, :npl], b[:npl]
            plant_poles = eigenvalues(pa)
            keep = kept_states(nb, modes, a0.shape[0])
            cont = TruncatedLoop(closed_a=a - b @ c, loop=(a, b, c, d0),
                                 poles=np.concatenate([plant_poles, self._cont_rest]),
                                 states=tuple(self._cont_labels[i] for i in keep), dt=0.0,
                                 delay_samples=0)
        else:  # a discrete-time law: the plant alone
            pa, pb, _ = truncate(*self._plant, top_modes=nb, modes=modes, mass=mass)
            plant_poles = eigenvalues(pa)
        samp = None
        if self.sampled is not None:
            h = self.sampled.period
            a0, b0, c0, d0 = self._samp
            keep = kept_states(nb, modes, a0.shape[0])
            sa = a0[np.ix_(keep, keep)]
            sb = b0[keep, :]
            sc = c0[:, keep]
            # the plant block: the ZOH of the truncated plant (the loop's plant rows are the plant's)
            sa[:npl, :npl], sb[:npl, :] = zero_order_hold(pa, pb, h)
            samp = TruncatedLoop(closed_a=sa - sb @ sc, loop=(sa, sb, sc, d0),
                                 poles=np.concatenate([np.exp(plant_poles * h), self._samp_rest]),
                                 states=tuple(self._samp_labels[i] for i in keep), dt=h,
                                 delay_samples=self.sampled.delay_samples)
        return TruncatedLoops(modes=modes, continuous=cont, sampled=samp,
                              modal_frequencies_hz=top.modal_frequencies_hz[:modes],
                              energy=ModalEnergy(mass=mass[:modes + 1, :modes + 1],
                                                 hub=top.energy.hub))


def _matrices(sys) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return tuple(np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))


def loop_family(params: ParameterSet, *, point: str, top_modes: int, controller: str | None = None,
                delay_samples: int = 1, sampled: bool = True,
                design: Mapping[str, float] | None = None,
                model: LinearModel | None = None) -> LoopFamily:
    """Linearise ``point`` once at ``top_modes`` assumed modes (and discretise it), for
    :meth:`LoopFamily.loops` of every N <= ``top_modes``.

    Parameters
    ----------
    params : ParameterSet
        Parameter set.
    point : str
        Operating point (:data:`flexdesign.analysis.linearize.POINTS`).
    top_modes : int
        N_top.
    controller : str, optional
        A law with the configured keys (default: the configured law).
    delay_samples : int
        Computation delay of the sampled loop.
    sampled : bool
        Also the sampled-data loop.
    design : mapping, optional
        Designed values held fixed (:func:`flexdesign.analysis.linearize.linearise`).
    model : LinearModel, optional
        That linearisation, made already (the check's, whose points it checks first).
    """
    if model is None:
        model = linearise(params, point=point, controller=controller, modes=top_modes,
                          design=design, closed_loop=False)
    return LoopFamily(model=model, sampled=discretise(model, delay_samples=delay_samples,
                                                      closed_loop=False) if sampled else None)
