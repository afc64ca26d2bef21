"""Rig logs: the voltage, encoder and strain-gauge signals a rig records, in the format people have.

A rig log is a time-series table (:mod:`flexdesign.timeseries`: CSV with a header row, or
Parquet) with one row per controller sample: time, the voltage, the hub angle and the gauge.  How
its columns are named and in which units they are is a small ``[log]`` table in a TOML file of its
own -- next to the log with the same name (``rig.csv`` -> ``rig.toml``), or given with
``--log-spec`` -- since one rig writes all its logs the same way::

    [log]
    time = "t"              # column of the time
    time_unit = "s"         # "s", "ms" or "us"
    voltage = "u"           # column of the voltage, V
    voltage_is = "commanded"  # "commanded" (what the controller asked the drive for) or "applied"
    angle = "theta"         # column of the hub angle
    angle_unit = "rad"      # "rad", "deg" or "counts" (encoder counts, times angle_scale)
    angle_scale = 1.0e-4    # rad per count (unset: the configured encoder's, 2 pi / (ppr x
                            # decoding x gear ratio))
    gauge = "w0pp"          # column of the gauge
    gauge_unit = "1/m"      # "1/m" (curvature) or "counts" (A/D counts)
    gauge_scale = 1.0e-4    # curvature per count, 1/m (needed with counts)
    gauge_offset = 2048.0   # the reading at zero curvature, in the column's unit

Every key is optional; without a spec the log is read with the defaults above (SI units, columns
``t, u, theta, w0pp``), which is what ``flexdesign run`` writes (:func:`write_log`): the
commanded voltage and what the digital controller read, the encoder's quantised angle and the
gauge's noisy reading, so a user can rehearse the whole chain on the model.

Besides the checks of every table (:func:`flexdesign.timeseries.read_table`), a log must be at the
controller's sample period (``sensors.sample_rate``), and its angle and gauge must be plausible
in the units the spec states: whole numbers beyond 100 rad read as radians are encoder counts
read as radians, and a curvature beyond the strip's elastic limit (1 % strain at its surface,
|w''| > 0.02 / ``link.thickness``) is A/D counts read as curvature.  Each is a
:class:`~flexdesign.errors.ParameterError` naming the column and the rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from .errors import ParameterError
from .files import write_atomic
from .params import ParameterSet, read_toml
from .schema import FieldInfo, check, did_you_mean
from .timeseries import read_table

__all__ = ["LogSpec", "RigLog", "LOG_KEYS", "load_log_spec", "spec_for", "read_log",
           "write_log", "MAX_STRAIN"]

#: Largest strain at the strip's surface a curvature reading may imply (an elastic limit): a
#: reading beyond it is not a curvature.
MAX_STRAIN = 0.01
_TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
_ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0, "counts": math.nan}


#: The keys of a ``[log]`` table and their rules.
LOG_KEYS: dict[str, FieldInfo] = {
    "time": FieldInfo("", "column of the time", "choice"),  # a column name
    "time_unit": FieldInfo("", "unit of the time column", "choice", choices=tuple(_TIME_UNITS)),
    "voltage": FieldInfo("", "column of the voltage, V", "choice"),  # a column name
    "voltage_is": FieldInfo("", "what the voltage column is: what the controller commanded, or "
                            "what reached the motor", "choice", choices=("commanded", "applied")),
    "angle": FieldInfo("", "column of the hub angle", "choice"),  # a column name
    "angle_unit": FieldInfo("", "unit of the angle column", "choice",
                            choices=tuple(_ANGLE_UNITS)),
    "angle_scale": FieldInfo("rad", "radians per encoder count (unset: the configured "
                             "encoder's)", "positive", optional=True),
    "gauge": FieldInfo("", "column of the gauge", "choice"),  # a column name
    "gauge_unit": FieldInfo("", "unit of the gauge column", "choice", choices=("1/m", "counts")),
    "gauge_scale": FieldInfo("1/m", "curvature per A/D count", "positive", optional=True),
    "gauge_offset": FieldInfo("", "the gauge reading at zero curvature, in the column's unit",
                              "any"),
}


@dataclass(frozen=True)
class LogSpec:
    """How a rig's logs are laid out (module docstring); the defaults are what
    :func:`write_log` writes."""

    time: str = "t"
    time_unit: str = "s"
    voltage: str = "u"
    voltage_is: str = "commanded"
    angle: str = "theta"
    angle_unit: str = "rad"
    angle_scale: float = math.nan
    gauge: str = "w0pp"
    gauge_unit: str = "1/m"
    gauge_scale: float = math.nan
    gauge_offset: float = 0.0

    def as_toml(self) -> str:
        """The ``[log]`` table of this spec (unset scales left out)."""
        lines = ["[log]"]
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and math.isnan(value):
                continue
            text = f'"{value}"' if isinstance(value, str) else repr(float(value))
            lines.append(f"{f.name} = {text:<12}  # {LOG_KEYS[f.name].doc}")
        return "\n".join(lines) + "\n"


def load_log_spec(path: str | Path) -> LogSpec:
    """Read the ``[log]`` table of a TOML file.

    Raises
    ------
    ParameterError
        No ``[log]`` table, an unknown key (with a suggestion), a value breaking its rule.
    """
    doc = read_toml(path, what="log spec")
    table = doc.get("log")
    if not isinstance(table, dict):
        raise ParameterError(f"log spec: {path}: has no [log] table"
                             f"{did_you_mean('log', doc, section=True)}")
    values = {}
    for key, value in table.items():
        if key not in LOG_KEYS:
            raise ParameterError(f"log.{key}: unknown key{did_you_mean(key, LOG_KEYS)}")
        info = LOG_KEYS[key]
        if info.rule == "choice" and not info.choices:  # a column's name
            if not isinstance(value, str) or not value.strip():
                raise ParameterError(f"log.{key}: must name a column (a non-empty string), "
                                     f"got {value!r}")
            values[key] = value.strip()
        else:
            values[key] = check(f"log.{key}", info, value)
    spec = LogSpec(**values)
    if spec.gauge_unit == "counts" and math.isnan(spec.gauge_scale):
        raise ParameterError("log.gauge_scale: must be set when log.gauge_unit = \"counts\" "
                             "(curvature per A/D count, 1/m)")
    return spec


def spec_for(log: str | Path, spec: str | Path | None = None) -> LogSpec:
    """The spec of a log: ``spec`` when given, else the TOML next to the log with its name
    (``rig.csv`` -> ``rig.toml``) when there is one, else the defaults."""
    if spec is not None:
        return load_log_spec(spec)
    beside = Path(log).with_suffix(".toml")
    return load_log_spec(beside) if beside.is_file() else LogSpec()


@dataclass(frozen=True)
class RigLog:
    """One log in the model's units at the controller's sample times.

    Attributes
    ----------
    t, u, theta, gauge : ndarray
        Times [s] (uniform, the configured sample period), commanded voltage [V], hub angle
        [rad], gauge curvature [1/m].
    name : str
        Where it came from (the file), for messages and reports.
    voltage_is : str
        ``"commanded"`` or ``"applied"`` (:class:`LogSpec`).
    """

    t: np.ndarray
    u: np.ndarray
    theta: np.ndarray
    gauge: np.ndarray
    name: str = "log"
    voltage_is: str = "commanded"

    def __len__(self) -> int:
        return int(self.t.size)

    def window(self, start: int, stop: int) -> RigLog:
        """Samples ``start`` to ``stop`` (exclusive)."""
        return RigLog(self.t[start:stop], self.u[start:stop], self.theta[start:stop],
                      self.gauge[start:stop], self.name, self.voltage_is)


def _check_period(t: np.ndarray, period: float, what: str) -> None:
    step = np.diff(t)
    bad = np.abs(step - period) > 1e-3 * period
    if bad.any():
        i = int(np.argmax(bad))
        raise ParameterError(f"{what}: rows {i + 1}-{i + 2}: a log has one row per controller "
                             f"sample, every {period:g} s (sensors.sample_rate = "
                             f"{1 / period:g} Hz), got a step of {step[i]:.6g} s (log the "
                             "controller's samples, or set sensors.sample_rate to the log's "
                             "rate)")


def read_log(path: str | Path, params: ParameterSet, spec: LogSpec | None = None) -> RigLog:
    """Read a rig log in the model's units (module docstring).

    Raises
    ------
    ParameterError
        Every problem of the file (:func:`flexdesign.timeseries.read_table`), a sample step that
        is not the controller's, an angle or gauge implausible in the spec's units.
    """
    spec = spec or spec_for(path)
    what = f"--data {path}"
    cols = read_table(path, columns=[spec.time, spec.voltage, spec.angle, spec.gauge],
                      what="--data")
    t = cols[spec.time] * _TIME_UNITS[spec.time_unit]
    _check_period(t, params.sensors.period, what)
    raw = cols[spec.angle]
    if spec.angle_unit == "counts":
        scale = (params.sensors.encoder_resolution if math.isnan(spec.angle_scale)
                 else spec.angle_scale)
        theta = raw * scale
    else:
        whole = np.all(raw == np.round(raw))
        if spec.angle_unit == "rad" and whole and np.abs(raw).max() > 100.0:
            raise ParameterError(f"{what}: column {spec.angle!r}: holds whole numbers up to "
                                 f"{np.abs(raw).max():.0f}, read as radians: encoder counts read "
                                 "as radians? set angle_unit = \"counts\" in the [log] table "
                                 "(and angle_scale, rad per count)")
        theta = raw * _ANGLE_UNITS[spec.angle_unit]
    gauge = cols[spec.gauge] - spec.gauge_offset
    if spec.gauge_unit == "counts":
        gauge = gauge * spec.gauge_scale
    limit = 2.0 * MAX_STRAIN / params.link.thickness
    worst = float(np.abs(gauge).max())
    if worst > limit:
        raise ParameterError(f"{what}: column {spec.gauge!r}: a curvature of {worst:.4g} 1/m "
                             f"strains the {params.link.thickness * 1e3:g} mm strip beyond "
                             f"{MAX_STRAIN:.0%} at its surface (|w''| <= {limit:.3g} 1/m): A/D "
                             "counts read as curvature? set gauge_unit = \"counts\" and "
                             "gauge_scale in the [log] table")
    return RigLog(t, cols[spec.voltage], theta, gauge, str(path), spec.voltage_is)


def write_log(path: str | Path, *, t: np.ndarray, u: np.ndarray, theta: np.ndarray,
              gauge: np.ndarray, note: str = "") -> list[Path]:
    """Write a rig log (CSV with the default spec's columns and units in the header) and its
    spec next to it (``<name>.toml``); returns both paths.  Each file is written whole."""
    path = Path(path)
    data = np.column_stack([t, u, theta, gauge])
    lines = [f"# {note}"] if note else []
    lines.append("t [s],u [V],theta [rad],w0pp [1/m]")
    lines += [",".join(f"{v:.17g}" for v in row) for row in data]
    write_atomic(path, ("\n".join(lines) + "\n").encode())
    spec = path.with_suffix(".toml")
    write_atomic(spec, (f"# the layout of {path.name} (flexdesign.rig)\n"
                        + LogSpec().as_toml()).encode())
    return [path, spec]
