"""What fixes the expressions of a loop: its structure key, the configuration keys in which two
keys differ, and the RK4 sub-steps per sample.

Every number of a loop is a symbol, so one compiled loop serves every parameter set whose
:func:`structure_key` is the same (:mod:`flexdesign.closedloop` builds the loops by it, the batch
engine groups runs by it, the FMUs record it); :func:`structure_difference` says, by
configuration key, why two loops cannot share one.
"""

from __future__ import annotations

from math import ceil, pi

from .controllers import Law, law_config, law_for
from .params import ParameterSet
from .plant import Plant, build_plant

__all__ = ["default_substeps", "key_difference", "structure_difference", "law_structure",
           "structure_key"]


def default_substeps(params: ParameterSet, plant: Plant) -> int:
    """RK4 sub-steps per sample so that h_sub * (fastest rate of the plant) <= 0.5.

    The fastest rates are the highest modal frequency of the free-hub arm (estimated as 1.1 times
    the highest clamped-hub one, which it exceeds only slightly for the higher modes), the
    stick-arrest rate 1/t_stick of the static friction model, and, for LuGre, the bristle rates
    sigma_0 |v|/F_C (at 3 rad/s) and sigma_1 / J_h.
    """
    rates = [2 * pi * 1.1 * plant.modal_frequencies_hz().max()]
    fp = params.friction
    if fp.model == "lugre":
        rates += [fp.sigma_0 * 3.0 / max(params.plant.F_C, 1e-3), fp.sigma_1 / params.plant.J_h]
    else:
        rates.append(1.0 / fp.t_stick)
    return max(2, ceil(params.sensors.period * max(rates) / 0.5))


_KEY_FIELDS = ("modes", "friction model", "voltage saturation", "drive lag", "gauge filter",
               "controller law", "controller structure", "ideal sensors", "velocity estimator",
               "computation delay", "gauge A/D", "sample rate", "reference shaper", "reference kind",
               "RK4 substeps")


def key_difference(a: tuple, b: tuple) -> str:
    """The entries in which two structure keys differ, as ``name a vs b, ...``."""
    return ", ".join(f"{name} {x!r} vs {y!r}" for name, x, y in zip(_KEY_FIELDS, a, b, strict=True)
                     if x != y)


#: The configuration key behind each entry of :func:`structure_key`, and for a yes/no entry what
#: its key's value is when yes and when no.
_KEY_CONFIG: tuple[tuple[str, tuple[str, str] | None], ...] = (
    ("link.modes", None), ("friction.model", None),
    ("drive.u_max", ("finite (a voltage limit)", "inf (no limit)")),
    ("drive.tau_e", ("> 0 (a drive lag)", "0 (no lag)")),
    ("sensors.gauge_filter_hz", ("> 0 (a gauge filter)", "0 (no filter)")),
    ("controller.law", None), ("controller", None), ("sensors.ideal", None),
    ("sensors.velocity_estimator", None), ("sensors.computation_delay", None),
    ("sensors.gauge_adc_bits", ("> 0 (quantised)", "0 (not quantised)")),
    ("sensors.sample_rate", None), ("trajectory.shaper", None), ("trajectory.kind", None),
    ("RK4 sub-steps per sample (from the plant's fastest rate: link.f_1, link.f_2, link.modes, "
     "friction, sensors.sample_rate)", None),
)


def _plain(value):
    """A key's value as it comes back from JSON (lists for tuples)."""
    return [_plain(v) for v in value] if isinstance(value, list | tuple) else value


def _toml(value) -> str:
    return ("true" if value else "false") if isinstance(value, bool) else \
        repr(value) if isinstance(value, str) else f"{value:g}" if isinstance(value, float) else str(value)


def structure_difference(a, b, *, names: tuple[str, str] = ("", "")) -> list[str]:
    """The configuration keys in which two :func:`structure_key` values differ, each with both
    values (``a`` or ``b`` may have come back from JSON: lists for tuples).

    E.g. ``["link.modes: 3 in the FMU, 4 in the configuration"]`` with ``names=("in the FMU",
    "in the configuration")``; empty when the keys are equal.
    """
    a, b = _plain(a), _plain(b)
    if a == b:
        return []
    x, y = names

    def both(key: str, va: str, vb: str) -> str:
        return f"{key}: {va}{' ' + x if x else ''}, {vb}{' ' + y if y else ''}"

    if len(a) != len(_KEY_CONFIG) or len(b) != len(_KEY_CONFIG):
        return [both("structure", repr(a), repr(b))]
    out = []
    for i, ((key, flag), va, vb) in enumerate(zip(_KEY_CONFIG, a, b, strict=True)):
        # another law has other options; other modes or friction other sub-steps: said once
        if va == vb or key == "controller" and a[i - 1] != b[i - 1] or i == len(a) - 1 and out:
            continue
        if key != "controller":
            out.append(both(key, *((flag[0] if v else flag[1]) if flag else _toml(v)
                                   for v in (va, vb))))
            continue
        (ida, opts_a, na), (idb, opts_b, nb) = va, vb
        if ida != idb:  # the same law's name, another law's code
            out.append(both("controller.law", ".".join(map(str, ida[:2])), ".".join(map(str, idb[:2]))))
        opts_a, opts_b = dict(map(tuple, opts_a)), dict(map(tuple, opts_b))
        for k in sorted(set(opts_a) | set(opts_b), key=str):
            if opts_a.get(k) != opts_b.get(k):
                out.append(both(f"controller.{k}", *(_toml(o[k]) if k in o else "not a key"
                                                    for o in (opts_a, opts_b))))
        if ida == idb and opts_a == opts_b and na != nb:
            out.append(both("controller (the law's number of states)", str(na), str(nb)))
    return out


def law_structure(params: ParameterSet, law: Law) -> tuple:
    """What of a law fixes its expressions: its identity, its structural choices and its number of
    states."""
    config = law_config(params)
    options = tuple((q.key, config[q.key]) for q in law.parameters if q.structural)
    return law.identity, options, len(law.state_table(config))


def structure_key(params: ParameterSet, *, controller: str | None = None,
                  modes: int | None = None, ideal: bool | None = None,
                  substeps: int | None = None) -> tuple:
    """What fixes the expressions of the sampled loop (everything else is a parameter value).

    Two parameter sets with equal keys run on the same compiled loop: N, friction model, whether
    the drive has a voltage limit and a lag and the gauge an analogue filter
    (:attr:`~flexdesign.plant.Plant.structure`), the law and its structural choices, ideal sensors,
    velocity estimator, computation delay, whether the gauge has an A/D quantisation, sample rate,
    the reference shaper's kind, the reference's kind (the paper's, computed from t_k, or a
    file's, a per-sample input) and RK4 sub-steps (by default chosen from the plant's fastest
    rate, so it can depend on values: pass ``substeps`` to pin it).
    """
    plant = build_plant(params, modes=modes)
    law = law_for(params, controller)
    identity, options, n_states = law_structure(params, law)
    sp = params.sensors
    n_sub = default_substeps(params, plant) if substeps is None else int(substeps)
    return (*plant.structure, law.name, (identity, options, n_states),
            sp.ideal if ideal is None else bool(ideal), sp.velocity_estimator,
            sp.computation_delay, sp.gauge_adc_bits > 0, sp.sample_rate,
            params.trajectory.shaper, params.trajectory.kind, n_sub)
