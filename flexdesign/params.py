"""Parameter sets: the preset TOML files, user overrides and their validation.

Parameters exist once, in the preset TOML shipped in ``flexdesign/presets``.  A user's TOML file may
override any subset of keys.  Everything is loaded into frozen dataclasses that validate themselves on
construction; an unknown or misspelt key, a wrong type, NaN or a broken rule raises
:class:`~flexdesign.errors.ParameterError` naming the key (``section.key``) and the rule.

Each field carries its unit, description and rule as dataclass metadata (the vocabulary of
:mod:`flexdesign.schema`: :class:`FieldInfo`, :func:`check_value`, :data:`MAX_MODES`, re-exported
here); the symbolic models (:mod:`flexdesign.closedloop`) and the FMU export read units,
descriptions and admissible ranges from there, so they are written once.
"""

from __future__ import annotations

import math
import tomllib
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from .errors import ParameterError, RenamedKeyWarning
from .schema import MAX_MODES, FieldInfo, check_value, did_you_mean, field_info

__all__ = [
    "PlantParams",
    "DriveParams",
    "LinkParams",
    "FrictionParams",
    "ControllerParams",
    "TrajectoryParams",
    "SensorParams",
    "ParameterSet",
    "FieldInfo",
    "MAX_MODES",
    "RENAMED_KEYS",
    "assumed_keys",
    "effective_config",
    "field_info",
    "check_value",
    "key_info",
    "key_value",
    "load_params",
    "load_preset",
    "preset_names",
    "read_toml",
]


def _f(unit: str, doc: str, rule: str = "positive", **extra: Any) -> Any:
    return field(metadata={"info": FieldInfo(unit, doc, rule, **extra)})


def _zeta_mode(i: int) -> Any:
    return field(default=math.nan, metadata={"info": FieldInfo(
        "1", f"damping ratio of flexible mode {i} (unset: plant.zeta)", "ratio", optional=True)})


class _Validated:
    """Mixin: validate every field against its metadata on construction."""

    _section = ""

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            info = f.metadata.get("info")
            if info is None:
                continue
            value = check_value(self._section, f.name, info, getattr(self, f.name))
            object.__setattr__(self, f.name, value)
        self._check()

    def _check(self) -> None:
        """Cross-field rules (overridden where needed)."""


@dataclass(frozen=True)
class PlantParams(_Validated):
    """Hub, friction and motor parameters in the paper's voltage-scaled units (Table 1, (46)-(49))."""

    _section = "plant"
    J_h: float = _f("V.s2/rad", "hub inertia J_h* (46)")
    EI: float = _f("V.m", "flexural rigidity EI* (47)")
    F_C: float = _f("V", "Coulomb friction level F_C (8)", "nonnegative")
    F_SC: float = _f("V", "stiction excess F_SC = F_S - F_C (10)", "nonnegative")
    F_V: float = _f("V.s/rad", "viscous friction coefficient incl. back-EMF (48)", "nonnegative")
    theta_dot_s: float = _f("rad/s", "Stribeck velocity (8)")
    J_p: float = _f("V.s2/rad", "payload rotary inertia J_p*", "nonnegative")
    zeta: float = _f("1", "modal damping ratio of every flexible mode without its own zeta_i",
                     "ratio")
    # optional per-mode damping (NaN: plant.zeta), modes 1..MAX_MODES
    zeta_1: float = _zeta_mode(1)
    zeta_2: float = _zeta_mode(2)
    zeta_3: float = _zeta_mode(3)
    zeta_4: float = _zeta_mode(4)
    zeta_5: float = _zeta_mode(5)
    zeta_6: float = _zeta_mode(6)
    zeta_7: float = _zeta_mode(7)
    zeta_8: float = _zeta_mode(8)
    zeta_9: float = _zeta_mode(9)
    zeta_10: float = _zeta_mode(10)
    zeta_11: float = _zeta_mode(11)
    zeta_12: float = _zeta_mode(12)

    def mode_damping(self, i: int) -> float:
        """Damping ratio of flexible mode ``i`` (1-based): ``zeta_i`` when set, else ``zeta``."""
        value = getattr(self, f"zeta_{i}")
        return self.zeta if math.isnan(value) else value


@dataclass(frozen=True)
class DriveParams(_Validated):
    """The motor drive between the controller's voltage and the motor (:mod:`flexdesign.plant`).

    The commanded voltage is limited to +-``u_max`` and reaches the motor through a first-order lag
    ``tau_e``: the DC motor's electrical pole L/R, or an amplifier of bandwidth 1 / (2 pi tau_e).
    ``tau_e = 0`` and ``u_max = inf`` are the ideal drive of the paper's model.
    """

    _section = "drive"
    tau_e: float = _f("s", "electrical time constant of the drive: first-order lag from the "
                      "commanded to the applied voltage (motor L/R, or an amplifier's "
                      "1 / (2 pi bandwidth)); 0: none", "nonnegative", off=0.0)
    u_max: float = _f("V", "voltage limit of the drive (inf: none)", "positive_or_inf")

    @property
    def ideal(self) -> bool:
        """True for the paper's ideal drive (no lag, no limit)."""
        return not field_info(DriveParams, "tau_e").switched_on(self.tau_e) and math.isinf(
            self.u_max)


@dataclass(frozen=True)
class LinkParams(_Validated):
    """Material, geometry and calibration targets of the flexible link."""

    _section = "link"
    E: float = _f("Pa", "Young's modulus of the strip")
    density: float = _f("kg/m3", "density of the strip material")
    thickness: float = _f("m", "strip thickness")
    f_1: float = _f("Hz", "first clamped-hub natural frequency of link + payload (calibration)")
    f_2: float = _f("Hz", "second clamped-hub natural frequency of link + payload (calibration)")
    modes: int = _f("1", "number of assumed modes N", "count", max_count=MAX_MODES)
    length: float = _f("m", "link length l (calibrated when unset)", optional=True)
    tip_mass: float = _f("V.s2/m", "payload mass M_p* (calibrated when unset)", "nonnegative",
                         optional=True)

    def _check(self) -> None:
        if not self.f_2 > self.f_1:
            raise ParameterError(f"link.f_2: must be > link.f_1 ({self.f_1:g} Hz), got {self.f_2:g}")
        if math.isnan(self.length) != math.isnan(self.tip_mass):
            raise ParameterError("link.length, link.tip_mass: set both or neither (neither = calibrate)")
        try:
            c2 = self.stiffness_per_mass
        except OverflowError:  # thickness**2 beyond the floats
            c2 = math.inf
        if not (math.isfinite(c2) and c2 > 0):
            # the key that pushes EI/(rho A) out of the floats: the largest factor (or smallest)
            terms = {"E": math.log(self.E), "thickness": 2 * math.log(self.thickness),
                     "density": -math.log(12.0 * self.density)}
            big = c2 > 1
            key = (max if big else min)(terms, key=terms.__getitem__)
            raise ParameterError(
                f"link.{key}: {getattr(self, key):g} is too "
                f"{'large' if big != (key == 'density') else 'small'}: the "
                f"strip's EI/(rho A) = E thickness^2 / (12 density) must be a finite number > 0 "
                f"(the calibration divides by it); with link.E = {self.E:g}, link.thickness = "
                f"{self.thickness:g}, link.density = {self.density:g} it is {c2:g}")

    @property
    def calibrate(self) -> bool:
        """True when length and tip mass are to be calibrated from f_1, f_2."""
        return math.isnan(self.length)

    @property
    def stiffness_per_mass(self) -> float:
        """EI / (rho A) of a rectangular strip, m^4/s^2 (independent of the strip width)."""
        return self.E * self.thickness**2 / (12.0 * self.density)


@dataclass(frozen=True)
class FrictionParams(_Validated):
    """Choice of joint-friction model and its numerical/dynamic parameters."""

    _section = "friction"
    model: str = _f("", "friction model", "choice", choices=("static", "lugre"))
    v_stick: float = _f("rad/s", "half-width of the stick velocity band (static model)")
    t_stick: float = _f("s", "time constant removing a stuck hub's residual velocity")
    sigma_0: float = _f("V/rad", "LuGre bristle stiffness")
    sigma_1: float = _f("V.s/rad", "LuGre bristle damping", "nonnegative")


class ControllerParams:
    """The ``[controller]`` section: which control law, and its parameter values.

    ``law`` is a built-in law's name (:data:`flexdesign.controllers.LAWS`), ``"path.py:Class"``
    (a file, stored with its absolute path) or ``"package.module:Class"``; the other keys are the
    law's own (:class:`flexdesign.controllers.Parameter`), validated against its table on
    construction, missing ones at their defaults.  Keys read as attributes:
    ``params.controller.k_m``, ``params.controller.Gamma.F_C`` (a sub-table's keys).

    Parameters
    ----------
    law : str
        The law, as in the config.
    values : mapping
        The law's keys, nested like the TOML document (``{"Gamma": {"F_C": 11.48}}``).
    base_dir : path, optional
        Folder a relative law file is found in (the config file's folder; default the current
        folder).
    """

    __slots__ = ("law", "values")

    def __init__(self, law: str = "adaptive", values: Mapping[str, Any] | None = None, *,
                 base_dir: str | Path | None = None) -> None:
        # the laws are a lower layer (no cycle): imported on use only to keep CasADi and
        # python-control out of a plain ``import flexdesign.params`` (the CLI's start-up)
        from .controllers import law_table_values, resolve_spec

        if not isinstance(law, str):
            raise ParameterError(f"controller.law: expected a law name or 'file.py:Class', got "
                                 f"{type(law).__name__}")
        spec = resolve_spec(law, base_dir)
        object.__setattr__(self, "law", spec)
        object.__setattr__(self, "values", law_table_values(spec, values or {}))

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"ControllerParams is frozen: {name}")

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        sub = {k.split(".", 1)[1]: v for k, v in self.values if k.startswith(name + ".")}
        for key, value in self.values:
            if key == name:
                return value
        if sub:
            return _SubTable(sub)
        raise AttributeError(f"controller: law {self.law!r} has no key {name!r}")

    def __reduce__(self):
        return (_controller_from_state, (self.law, self.values))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ControllerParams) and (self.law, self.values) == \
            (other.law, other.values)

    def __hash__(self) -> int:
        return hash((self.law, self.values))

    def __repr__(self) -> str:
        return f"ControllerParams(law={self.law!r}, values={dict(self.values)!r})"

    def value(self, key: str) -> Any:
        """Value of a key of the law's table (dotted for a sub-table entry)."""
        for k, v in self.values:
            if k == key:
                return v
        raise KeyError(key)

    def as_dict(self) -> dict[str, Any]:
        """Nested plain-dict form (TOML layout), ``law`` first."""
        out: dict[str, Any] = {"law": self.law}
        for key, value in self.values:
            *path, name = key.split(".")
            table = out
            for part in path:
                table = table.setdefault(part, {})
            table[name] = value
        return out


class _SubTable:
    """Read-only attribute view of a sub-table of the controller keys (``controller.Gamma``)."""

    def __init__(self, values: dict[str, Any]) -> None:
        self.__dict__.update(values)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"controller sub-table is read-only: {name}")


def _controller_from_state(law: str, values: tuple) -> ControllerParams:
    obj = ControllerParams.__new__(ControllerParams)
    object.__setattr__(obj, "law", law)
    object.__setattr__(obj, "values", values)
    return obj


@dataclass(frozen=True)
class TrajectoryParams(_Validated):
    """Desired trajectory: the paper's (50)-(51), optionally shaped (:mod:`flexdesign.shaping`),
    or a reference read from a file (``kind = "file"``, :mod:`flexdesign.inputsignals`).

    ``file`` is stored as an absolute path: a relative one is found from the config file's folder
    (:func:`load_params`; the current folder for :meth:`ParameterSet.with_overrides` without
    ``base_dir``).  A file's reference is read when a loop is built from the parameter set.
    """

    _section = "trajectory"
    t_m: float = _f("s", "move duration t_m")
    t_f: float = _f("s", "half period t_f (move + dwell)")
    R: float = _f("rad", "move amplitude R", "any")
    shaper: str = _f("", "input shaper of the reference (flexdesign.shaping)", "choice",
                     choices=("none", "zv", "zvd", "ei"))
    shaper_frequency_hz: float = _f("Hz", "design frequency of the shaper (unset: from "
                                    "trajectory.shaper_mode)", optional=True)
    shaper_damping: float = _f("1", "design damping ratio of the shaper (unset: from "
                               "trajectory.shaper_mode)", "ratio", optional=True)
    shaper_mode: str = _f("", "where an unset shaper design mode comes from: 'loop', the "
                          "least-damped flexible pole of the linearised loop; 'residual', the "
                          "tip's ringing in the dwells of the nominal run "
                          "(flexdesign.analysis.shaping)", "choice", choices=("loop", "residual"))
    kind: str = field(default="paper", metadata={"info": FieldInfo(
        "", "the reference: the paper's trajectory (50)-(51) or a file's (trajectory.file)",
        "choice", choices=("paper", "file"))})
    file: str = field(default="", metadata={"info": FieldInfo(
        "", "the reference's file for kind = 'file': CSV or Parquet, columns t [s], theta_d "
        "[rad], optionally theta_d_dot [rad/s], theta_d_ddot [rad/s2] (docs/inputs.md)", "path")})

    def _check(self) -> None:
        if not self.t_f > self.t_m:
            raise ParameterError(f"trajectory.t_f: must be > trajectory.t_m ({self.t_m:g} s), "
                                 f"got {self.t_f:g}")
        if self.kind == "file" and not self.file:
            raise ParameterError("trajectory.file: kind = 'file' needs the reference's file "
                                 "(trajectory.file = \"ref.csv\"), got none")
        if self.kind == "paper" and self.file:
            raise ParameterError(f"trajectory.file: is read with kind = 'file' only; kind is "
                                 f"'paper' (set trajectory.kind = \"file\"), got {self.file!r}")
        if self.kind == "file" and self.shaper != "none":
            raise ParameterError(f"trajectory.shaper: shapes the paper's trajectory; with kind = "
                                 f"'file' shape the reference before writing the file (shaper = "
                                 f"\"none\"), got {self.shaper!r}")


@dataclass(frozen=True)
class SensorParams(_Validated):
    """Sampling, encoder, strain gauge and velocity estimation of the digital controller."""

    _section = "sensors"
    sample_rate: float = _f("Hz", "controller sampling rate")
    encoder_ppr: int = _f("1", "encoder pulses per motor revolution", "count")
    gear_ratio: float = _f("1", "motor revolutions per joint revolution")
    encoder_decoding: int = _f("1", "encoder counts per pulse", "count")
    strain_noise_std: float = _f("1/m", "RMS noise of the measured root curvature", "nonnegative")
    velocity_cutoff: float = _f("Hz", "cut-off of the velocity-estimate filter (0: none)",
                                "nonnegative")
    noise_seed: int = _f("1", "seed of the strain-gauge noise generator", "seed",
                         max_count=2**32 - 1)
    computation_delay: int = _f("1", "samples between measurement and the voltage being applied",
                                "seed", max_count=100)
    ideal: bool = _f("", "exact measurements at each sample", "bool")
    velocity_estimator: str = _f(
        "", "rates the controller uses: backward difference of the samples (low-pass filtered "
        "at velocity_cutoff) or the exact sampled rates", "choice", choices=("difference", "exact"))
    gauge_position: float = _f("m", "distance of the strain gauge from the hub along the link",
                               "nonnegative")
    gauge_filter_hz: float = _f("Hz", "cut-off of the strain gauge's analogue first-order "
                                "low-pass before the A/D (0: none)", "nonnegative", off=0.0)
    gauge_adc_bits: int = _f("1", "resolution of the strain gauge's A/D converter, bits (0: not "
                             "quantised)", "seed", max_count=32)
    gauge_adc_range: float = _f("1/m", "full scale of the strain gauge's A/D: it reads curvatures "
                                "in +-gauge_adc_range (the root moment is EI w''(0))")

    @property
    def gauge_adc_step(self) -> float:
        """Curvature quantum of the gauge's A/D, 1/m: 2 range / 2^bits (0 when not quantised)."""
        if self.gauge_adc_bits == 0:
            return 0.0
        return 2.0 * self.gauge_adc_range / 2.0 ** self.gauge_adc_bits

    @property
    def encoder_resolution(self) -> float:
        """Joint-angle quantum of the encoder, rad."""
        return 2.0 * math.pi / (self.encoder_ppr * self.encoder_decoding * self.gear_ratio)

    @property
    def period(self) -> float:
        """Sampling period, s."""
        return 1.0 / self.sample_rate


_SECTIONS: dict[str, type] = {
    "plant": PlantParams,
    "drive": DriveParams,
    "link": LinkParams,
    "friction": FrictionParams,
    "controller": ControllerParams,
    "trajectory": TrajectoryParams,
    "sensors": SensorParams,
}


@dataclass(frozen=True)
class ParameterSet:
    """A complete, validated parameter set (one preset plus user overrides)."""

    name: str
    plant: PlantParams
    drive: DriveParams
    link: LinkParams
    friction: FrictionParams
    controller: ControllerParams
    trajectory: TrajectoryParams
    sensors: SensorParams

    def with_overrides(self, overrides: Mapping[str, Any], *,
                       base_dir: str | Path | None = None) -> ParameterSet:
        """Return a copy with overrides given as a nested mapping like a TOML document.

        A ``controller.law`` that names a file is found relative to ``base_dir`` (default: the
        current folder); naming another law replaces the controller keys by that law's defaults.
        """
        return _build(self.name, _merge_config(self.as_dict(), overrides, base_dir))

    def as_dict(self) -> dict[str, Any]:
        """Nested plain-dict form (TOML layout)."""
        out: dict[str, Any] = {}
        for section in _SECTIONS:
            obj = getattr(self, section)
            out[section] = obj.as_dict() if section == "controller" else \
                {f.name: getattr(obj, f.name) for f in fields(obj)}
        return out


#: Keys that were renamed: old dotted name -> new one.  A config, an override or a spec that uses
#: the old name still works (it is mapped to the new key with a :class:`RenamedKeyWarning`).
RENAMED_KEYS: dict[str, str] = {"plant.u_max": "drive.u_max"}


def _warn_renamed(old: str) -> str:
    new = RENAMED_KEYS[old]
    warnings.warn(f"{old}: renamed {new}; the old name is mapped to it (write {new})",
                  RenamedKeyWarning, stacklevel=4)
    return new


def _renamed_keys(doc: Mapping[str, Any]) -> Mapping[str, Any]:
    """A user document with the renamed keys moved to their new names (a copy when any is)."""
    out = None
    for old, new in RENAMED_KEYS.items():
        (s_old, k_old), (s_new, k_new) = old.split("."), new.split(".")
        section = doc.get(s_old) if out is None else out.get(s_old)
        if not isinstance(section, Mapping) or k_old not in section:
            continue
        out = {k: dict(v) if isinstance(v, Mapping) else v for k, v in (out or doc).items()}
        value = out[s_old].pop(k_old)
        _warn_renamed(old)
        target = out.setdefault(s_new, {})
        if not isinstance(target, dict):
            raise ParameterError(f"{s_new}: expected a table, got {type(target).__name__}")
        if k_new in target and target[k_new] != value:
            raise ParameterError(f"{old}, {new}: both given with different values ({old} is the "
                                 f"old name of {new}); give {new} only")
        target[k_new] = value
    return doc if out is None else out


def _merge(base: dict[str, Any], override: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    """Merge ``override`` into ``base`` (deep copy), rejecting unknown keys."""
    out = dict(base)
    for key, value in override.items():
        path = f"{prefix}{key}"
        if key not in base:
            raise ParameterError(f"{path}: unknown key{did_you_mean(key, list(base))}")
        if isinstance(base[key], dict):
            if not isinstance(value, Mapping):
                raise ParameterError(f"{path}: expected a table, got {type(value).__name__}")
            out[key] = _merge(base[key], value, f"{path}.")
        else:
            if isinstance(value, Mapping):
                raise ParameterError(f"{path}: expected a value, got a table")
            out[key] = value
    return out


def _merge_config(base: Mapping[str, Any], override: Mapping[str, Any],
                  base_dir: str | Path | None) -> dict[str, Any]:
    """Merge a user document into a whole one.

    The ``[controller]`` keys are the law's: they are merged here and checked against the law's
    table when the section is built (unknown keys, designed ones, rules); an override naming
    another law starts from that law's defaults.
    """
    base, override = dict(base), dict(_renamed_keys(override))
    for key, value in override.items():  # a section's name is checked against every section's
        if key not in base and isinstance(value, Mapping):
            raise ParameterError(f"[{key}]: unknown section{did_you_mean(key, list(base), section=True)}")
    ctrl = dict(base.pop("controller", {}))
    new = override.pop("controller", {})
    if not isinstance(new, Mapping):
        raise ParameterError(f"controller: expected a table, got {type(new).__name__}")
    new = dict(new)
    law = ControllerParams(ctrl.pop("law", "adaptive")).law
    if "law" in new:
        named = ControllerParams(new.pop("law"), base_dir=base_dir).law
        if named != law:
            law, ctrl = named, {}
    out = _merge(base, override, "")
    out["controller"] = {"law": law, **_update(ctrl, new)}
    traj = override.get("trajectory")
    if isinstance(traj, Mapping) and isinstance(traj.get("file"), str) and traj["file"]:
        # a relative reference file is the config's: found from its folder, stored absolute
        path = Path(traj["file"]).expanduser()
        out["trajectory"]["file"] = str(path if path.is_absolute() else
                                        Path(base_dir or Path.cwd()).resolve() / path)
    return out


def _update(base: Mapping[str, Any], new: Mapping[str, Any]) -> dict[str, Any]:
    """Nested update of plain dicts (no key checks: the controller's table does them)."""
    out = dict(base)
    for key, value in new.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _update(out[key], value)
        else:
            out[key] = value
    return out


def _build(name: str, data: Mapping[str, Any]) -> ParameterSet:
    sections: dict[str, Any] = {}
    for section, cls in _SECTIONS.items():
        raw = dict(data[section])
        if cls is ControllerParams:
            sections[section] = ControllerParams(raw.pop("law", "adaptive"), raw)
        else:
            sections[section] = cls(**raw)
    return ParameterSet(name=name, **sections)


def key_info(params: ParameterSet, key: str) -> FieldInfo:
    """Unit, description and rule of a dotted configuration key (``plant.F_C``,
    ``controller.Gamma.F_C``: the controller keys are those of the configured law).

    Raises
    ------
    ParameterError
        An unknown key (with a suggestion) or a table given where a key is expected.

    A renamed key (:data:`RENAMED_KEYS`) is mapped to its new name with a
    :class:`~flexdesign.errors.RenamedKeyWarning`.
    """
    if key in RENAMED_KEYS:
        key = _warn_renamed(key)
    section, _, rest = key.partition(".")
    if section not in _SECTIONS:
        raise ParameterError(f"{key}: unknown key{did_you_mean(section, list(_SECTIONS))}")
    if section == "controller":
        from .controllers import get_law  # on use, as in ControllerParams

        table = {p.key: p.info for p in get_law(params.controller.law).parameters
                 if not p.designed}
    else:
        table = {f.name: f.metadata["info"] for f in fields(_SECTIONS[section])
                 if "info" in f.metadata}
    if rest in table:
        return table[rest]
    if any(k.startswith(rest + ".") for k in table):
        raise ParameterError(f"{key}: is a table, not a key: name each of its keys")
    options = [f"{section}.{k}" for k in table]
    raise ParameterError(f"{key}: unknown key{did_you_mean(key, options)}")


def key_value(params: ParameterSet, key: str) -> Any:
    """Value of a dotted configuration key (checked with :func:`key_info`)."""
    key_info(params, key)
    key = RENAMED_KEYS.get(key, key)
    section, _, rest = key.partition(".")
    if section == "controller":
        return params.controller.value(rest)
    return getattr(getattr(params, section), rest)


def preset_names() -> list[str]:
    """Names of the presets shipped with the package."""
    root = resources.files("flexdesign") / "presets"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def _read_toml(text: str, source: str, error: type[ParameterError] = ParameterError) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: not valid TOML ({exc})") from None


def read_toml(path: str | Path, *, what: str,
              error: type[ParameterError] = ParameterError) -> dict[str, Any]:
    """The TOML document in the file ``path``.  Every TOML file a user gives (a config, an
    uncertainty spec, a tune spec, a law's config for ``compare``) is read here.

    Parameters
    ----------
    what : str
        What the file is, to start the message with (``config``, ``--laws`` ...).
    error : type
        :class:`~flexdesign.errors.ParameterError` or a subclass, raised instead.

    Raises
    ------
    ParameterError
        ``<what>: ...`` naming the file: it cannot be read (missing, a folder), is not UTF-8
        text, or is not valid TOML.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise error(f"{what}: cannot read {path} ({exc.strerror or exc})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what}: {path} is not UTF-8 text (byte {data[exc.start]:#04x} at offset "
                    f"{exc.start}); TOML files are UTF-8: save it as UTF-8") from None
    return _read_toml(text, f"{what}: {path}", error)


def _preset_dict(name: str) -> dict[str, Any]:
    if name not in preset_names():
        raise ParameterError(f"preset: unknown preset {name!r}{did_you_mean(name, preset_names())}")
    text = (resources.files("flexdesign") / "presets" / f"{name}.toml").read_text("utf-8")
    data = _read_toml(text, f"preset {name}")
    # optional keys (NaN: derived -- the link calibrated, a mode's damping from plant.zeta)
    for section, cls in _SECTIONS.items():
        for f in (fields(cls) if cls is not ControllerParams else ()):
            info = f.metadata.get("info")
            if info is not None and info.optional:
                data[section].setdefault(f.name, math.nan)
    return data


def assumed_keys(name: str = "erfanian2009") -> dict[str, str]:
    """The keys whose preset value the paper does not give: dotted key -> the preset's reason,
    read from its comments (``key = value  # ...; ASSUMED reason``, continued on the indented
    comment lines below it), the one place the reasons are written."""
    if name not in preset_names():
        raise ParameterError(f"preset: unknown preset {name!r}{did_you_mean(name, preset_names())}")
    text = (resources.files("flexdesign") / "presets" / f"{name}.toml").read_text("utf-8")
    notes: dict[str, str] = {}
    section = key = ""
    for line in text.splitlines():
        head, _, comment = line.partition("#")
        if head.strip().startswith("["):
            section, key = head.strip().strip("[]").strip(), ""
        elif "=" in head:
            key = f"{section}.{head.partition('=')[0].strip()}"
            notes[key] = comment.strip()
        elif key and line[:1].isspace() and comment:  # a key's comment continued below it
            notes[key] += " " + comment.strip()
        else:
            key = ""
    return {k: c[c.index("ASSUMED"):] for k, c in notes.items() if "ASSUMED" in c}


def effective_config(params: ParameterSet) -> list[dict[str, Any]]:
    """Every key of ``params`` with its effective value, whether it differs from its preset's
    (``source``: ``preset`` or ``config``) and, for a preset value the paper does not give, the
    preset's reason (``assumed``; :func:`assumed_keys`)."""
    def flat(doc: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in doc.items():
            out.update(flat(v, f"{prefix}{k}.") if isinstance(v, Mapping) else {f"{prefix}{k}": v})
        return out

    preset = flat(load_preset(params.name).as_dict()) if params.name in preset_names() else {}
    assumed = assumed_keys(params.name) if preset else {}

    def same(a: Any, b: Any) -> bool:
        return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a)
                          and math.isnan(b))

    rows = []
    for key, value in flat(params.as_dict()).items():
        from_preset = key in preset and same(preset[key], value)
        rows.append({"key": key, "value": value, "source": "preset" if from_preset else "config",
                     "assumed": assumed.get(key, "") if from_preset else ""})
    return rows


def load_preset(name: str = "erfanian2009") -> ParameterSet:
    """Load a shipped preset by name."""
    return _build(name, _merge_config(_preset_dict(name), {}, None))


def load_params(config: str | Path | None = None, *, preset: str = "erfanian2009") -> ParameterSet:
    """Load a preset and apply a user's TOML overrides.

    Parameters
    ----------
    config : path, optional
        User TOML file overriding any subset of the preset's keys (same layout).  It may name a
        different base preset with a top-level ``preset = "name"`` key.
    preset : str
        Base preset when ``config`` does not name one.

    Raises
    ------
    ParameterError
        Unknown/misspelt key, wrong type, NaN, broken rule, unreadable file.
    """
    if config is None:
        return load_preset(preset)
    path = Path(config)
    user = read_toml(path, what="config")
    base_name = user.pop("preset", preset)
    if not isinstance(base_name, str):
        raise ParameterError("preset: expected a preset name (string)")
    base = _preset_dict(base_name)
    return _build(base_name, _merge_config(base, user, path.resolve().parent))
