"""Generated run-time checks hooked into CasADi's FMI 3 wrapper.

CasADi's ``DaeBuilder.export_fmu`` writes a generic FMI 3 Model Exchange wrapper
(``<model>_wrap.c``) around the generated model code.  As of CasADi 3.8.2 that wrapper performs no
range checking and has a few gaps an importer can trip over:

* ``fmi3SetFloat64`` stores any value, NaN and out-of-range parameters included, and never
  validates value references (an unknown one reads past the end of a table);
* ``fmi3SetTime`` does not mark the cached evaluation stale and the independent variable is never
  updated, so reading an output right after ``fmi3SetTime`` or reading ``time`` returns old values;
* ``fmi3GetEventIndicators`` returns ``fmi3Fatal`` when the model has no event indicators, which
  stops fixed-step importers such as FMPy's Euler solver;
* the directional-derivative functions pass ``t = 0`` to the generated derivative code;
* ``fmi3CompletedIntegratorStep`` leaves its output flags unset and the ``logMessage`` callback is
  dropped, so nothing can be reported.

This module generates ``<model>_guard.h`` from the variable tables of the exported system (names,
ranges, which value references may be set) and hooks it into the wrapper with a handful of
checked, anchored text edits: the guarded FMI functions are renamed ``fd_unchecked_*`` in the
wrapper and re-defined in the header as thin checking front-ends that call them.  Only the tables
are model specific; the C front-ends are the same for every model.  Each anchor must match exactly
as often as expected, otherwise :class:`~fmu.errors.FmuExportError` is raised instead of silently
producing a different FMU.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

from fmu.errors import FmuExportError

__all__ = ["GuardEntry", "GUARDED_FUNCTIONS", "guard_header", "patch_wrapper"]

#: FMI functions of the CasADi wrapper replaced by checking front-ends (renamed ``fd_unchecked_*``).
GUARDED_FUNCTIONS: tuple[str, ...] = (
    "fmi3InstantiateModelExchange",
    "fmi3Reset",
    "fmi3EnterInitializationMode",
    "fmi3SetTime",
    "fmi3SetFloat64",
    "fmi3GetFloat64",
    "fmi3GetContinuousStateDerivatives",
    "fmi3GetEventIndicators",
    "fmi3CompletedIntegratorStep",
    "fmi3GetDirectionalDerivative",
    "fmi3GetAdjointDerivative",
)


@dataclass(frozen=True)
class GuardEntry:
    """What the guard knows about one value reference of the FMU.

    Attributes
    ----------
    name : str
        Variable name (used in log messages).
    settable : bool
        True for parameters, inputs and continuous states (may be set through ``fmi3SetFloat64``).
    min, max : float
        Admissible range, ``-inf``/``inf`` when unbounded.
    min_exclusive : bool
        True when ``min`` itself is not admissible.
    listed : bool
        False for CasADi helper variables that the repaired model description no longer lists;
        their value references are then treated as unknown.
    """

    name: str
    settable: bool
    min: float = -math.inf
    max: float = math.inf
    min_exclusive: bool = False
    listed: bool = True


def _c_double(value: float) -> str:
    if math.isinf(value):
        return "INFINITY" if value > 0 else "(-INFINITY)"
    if math.isnan(value):
        raise FmuExportError("a NaN bound cannot be written to the guard table")
    return repr(float(value))


def _c_string(text: str) -> str:
    out = []
    for ch in text:
        if ch in '\\"':
            out.append("\\" + ch)
        elif 32 <= ord(ch) < 127:
            out.append(ch)
        else:
            out.append(f"\\{ord(ch) & 0xFF:03o}" if ord(ch) < 256 else "?")
    return '"' + "".join(out) + '"'


def _table(ctype: str, name: str, items: Sequence[str]) -> str:
    rows = [", ".join(items[i:i + 6]) for i in range(0, len(items), 6)]
    body = ",\n  ".join(rows)
    return f"static const {ctype} {name}[FD_N_VAR] = {{\n  {body}\n}};\n"


_FRONT_ENDS = r"""
static void fd_log(casadi_fmi_memory* m, fmi3Status status, const char* fmt, ...) {
  char buffer[512];
  va_list ap;
  if (!m || !m->fd_logger) return;
  va_start(ap, fmt);
  vsnprintf(buffer, sizeof(buffer), fmt, ap);
  va_end(ap);
  m->fd_logger(m->fd_env, status,
               status == fmi3Error ? "logStatusError" : "logStatusWarning", buffer);
}

/* Reason why value v may not be stored at value reference vr, or NULL when it may. */
static const char* fd_rejection(fmi3ValueReference vr, double v) {
  if (!fd_settable[vr]) return "the variable cannot be set (not a parameter, input or state)";
  if (isnan(v)) return "NaN is not admissible";
  if (isinf(v)) return "an infinite value is not admissible";
  if (v < fd_min[vr] || (fd_min_exclusive[vr] && v == fd_min[vr]))
    return "the value is below the admissible range";
  if (v > fd_max[vr]) return "the value is above the admissible range";
  return 0;
}

static int fd_check_references(casadi_fmi_memory* m, const char* function,
                               const fmi3ValueReference vr[], size_t n) {
  size_t i;
  if (n > 0 && !vr) {
    fd_log(m, fmi3Error, "%s: NULL value reference array", function);
    return 0;
  }
  for (i = 0; i < n; ++i) {
    if (vr[i] >= FD_N_VAR || !fd_listed[vr[i]]) {
      fd_log(m, fmi3Error, "%s: unknown value reference %u", function, (unsigned)vr[i]);
      return 0;
    }
  }
  return 1;
}

FMI3_Export fmi3Instance fmi3InstantiateModelExchange(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage) {
  casadi_fmi_memory* m;
  if (instantiationToken && strcmp(instantiationToken, FD_INSTANTIATION_TOKEN) != 0) {
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                               "fmi3InstantiateModelExchange: instantiation token mismatch");
    return 0;
  }
  m = (casadi_fmi_memory*)fd_unchecked_fmi3InstantiateModelExchange(
      instanceName, instantiationToken, resourcePath, visible, loggingOn, instanceEnvironment,
      logMessage);
  if (!m) {
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                               "fmi3InstantiateModelExchange: out of memory");
    return 0;
  }
  m->fd_logger = logMessage;
  m->fd_env = instanceEnvironment;
  snprintf(m->fd_instance_name, sizeof(m->fd_instance_name), "%s",
           instanceName ? instanceName : "");
  m->instance_name = m->fd_instance_name;
  return m;
}

FMI3_Export fmi3Status fmi3Reset(fmi3Instance instance) {
  casadi_fmi_memory* m = (casadi_fmi_memory*)instance;
  fmi3Status status;
  if (!m) return fmi3Error;
  status = fd_unchecked_fmi3Reset(instance);
  m->t = 0.0;
  m->v[FD_TIME_VR] = m->t;
  m->up_to_date = 0;
  return status;
}

FMI3_Export fmi3Status fmi3EnterInitializationMode(
    fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
    fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
  casadi_fmi_memory* m = (casadi_fmi_memory*)instance;
  fmi3Status status;
  if (!m) return fmi3Error;
  if (!isfinite(startTime)) {
    fd_log(m, fmi3Error, "fmi3EnterInitializationMode: start time %g is not finite", startTime);
    return fmi3Error;
  }
  status = fd_unchecked_fmi3EnterInitializationMode(instance, toleranceDefined, tolerance,
                                                     startTime, stopTimeDefined, stopTime);
  m->v[FD_TIME_VR] = m->t;
  m->up_to_date = 0;
  return status;
}

FMI3_Export fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
  casadi_fmi_memory* m = (casadi_fmi_memory*)instance;
  if (!m) return fmi3Error;
  if (!isfinite(time)) {
    fd_log(m, fmi3Error, "fmi3SetTime: time %g is not finite", time);
    return fmi3Error;
  }
  m->v[FD_TIME_VR] = time;
  m->up_to_date = 0;
  return fd_unchecked_fmi3SetTime(instance, time);
}

FMI3_Export fmi3Status fmi3SetFloat64(
    fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
    const fmi3Float64 values[], size_t nValues) {
  casadi_fmi_memory* m = (casadi_fmi_memory*)instance;
  const char* why;
  size_t i;
  fmi3ValueReference vr;
  if (!m) return fmi3Error;
  if (nValues != nValueReferences || (nValues > 0 && !values)) {
    fd_log(m, fmi3Error, "fmi3SetFloat64: %lu values for %lu value references",
           (unsigned long)nValues, (unsigned long)nValueReferences);
    return fmi3Error;
  }
  if (!fd_check_references(m, "fmi3SetFloat64", valueReferences, nValueReferences))
    return fmi3Error;
  /* Check every value before storing any, so that a rejected call changes nothing. */
  for (i = 0; i < nValueReferences; ++i) {
    vr = valueReferences[i];
    why = fd_rejection(vr, values[i]);
    if (why) {
      fd_log(m, fmi3Error,
             "fmi3SetFloat64: rejected %s = %.17g: %s (admissible: %s%.17g, %.17g])",
             fd_name[vr], values[i], why, fd_min_exclusive[vr] ? "(" : "[", fd_min[vr],
             fd_max[vr]);
      return fmi3Error;
    }
  }
  return fd_unchecked_fmi3SetFloat64(instance, valueReferences, nValueReferences, values,
                                     nValues);
}

FMI3_Export fmi3Status fmi3GetFloat64(
    fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
    fmi3Float64 values[], size_t nValues) {
  casadi_fmi_memory* m = (casadi_fmi_memory*)instance;
  fmi3Status status;
  size_t i;
  if (!m) return fmi3Error;
  if (nValues != nValueReferences || (nValues > 0 && !values)) {
    fd_log(m, fmi3Error, "fmi3GetFloat64: room for %lu values, %lu value references",
           (unsigned long)nValues, (unsigned long)nValueReferences);
    return fmi3Error;
  }
  if (!fd_check_references(m, "fmi3GetFloat64", valueReferences, nValueReferences))
    return fmi3Error;
  m->v[FD_TIME_VR] = m->t;
  status = fd_unchecked_fmi3GetFloat64(instance, valueReferences, nValueReferences, values,
                                       nValues);
  if (status != fmi3OK) {
    fd_log(m, fmi3Error, "fmi3GetFloat64: model evaluation failed at t = %.17g", m->t);
    return fmi3Error;
  }
  for (i = 0; i < nValueReferences; ++i) {
    if (!isfinite(values[i])) {
      fd_log(m, fmi3Error, "fmi3GetFloat64: %s is not finite (%g) at t = %.17g",
             fd_name[valueReferences[i]], values[i], m->t);
      return fmi3Error;
    }
  }
  return fmi3OK;
}

FMI3_Export fmi3Status fmi3GetContinuousStateDerivatives(
    fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates) {
  casadi_fmi_memory* m = (casadi_fmi_memory*)instance;
  if (!m) return fmi3Error;
  if (nContinuousStates != N_X) {
    fd_log(m, fmi3Error, "fmi3GetContinuousStateDerivatives: %lu states requested, model has %d",
           (unsigned long)nContinuousStates, (int)N_X);
    return fmi3Error;
  }
  return fd_unchecked_fmi3GetContinuousStateDerivatives(instance, derivatives,
                                                        nContinuousStates);
}

FMI3_Export fmi3Status fmi3GetEventIndicators(
    fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
  casadi_fmi_memory* m = (casadi_fmi_memory*)instance;
  if (!m) return fmi3Error;
  if (nEventIndicators != N_ZERO) {
    fd_log(m, fmi3Error, "fmi3GetEventIndicators: %lu indicators requested, model has %d",
           (unsigned long)nEventIndicators, (int)N_ZERO);
    return fmi3Error;
  }
  if (N_ZERO == 0) return fmi3OK;
  return fd_unchecked_fmi3GetEventIndicators(instance, eventIndicators, nEventIndicators);
}

FMI3_Export fmi3Status fmi3CompletedIntegratorStep(
    fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
    fmi3Boolean* enterEventMode, fmi3Boolean* terminateSimulation) {
  if (!instance) return fmi3Error;
  if (enterEventMode) *enterEventMode = fmi3False;
  if (terminateSimulation) *terminateSimulation = fmi3False;
  return fd_unchecked_fmi3CompletedIntegratorStep(instance, noSetFMUStatePriorToCurrentPoint,
                                                  enterEventMode, terminateSimulation);
}

FMI3_Export fmi3Status fmi3GetDirectionalDerivative(
    fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
    fmi3Float64 sensitivity[], size_t nSensitivity) {
  casadi_fmi_memory* m = (casadi_fmi_memory*)instance;
  if (!m) return fmi3Error;
  if (nSeed != nKnowns || nSensitivity != nUnknowns) {
    fd_log(m, fmi3Error, "fmi3GetDirectionalDerivative: inconsistent array sizes");
    return fmi3Error;
  }
  if (!fd_check_references(m, "fmi3GetDirectionalDerivative", unknowns, nUnknowns) ||
      !fd_check_references(m, "fmi3GetDirectionalDerivative", knowns, nKnowns))
    return fmi3Error;
  return fd_unchecked_fmi3GetDirectionalDerivative(instance, unknowns, nUnknowns, knowns,
                                                   nKnowns, seed, nSeed, sensitivity,
                                                   nSensitivity);
}

FMI3_Export fmi3Status fmi3GetAdjointDerivative(
    fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
    fmi3Float64 sensitivity[], size_t nSensitivity) {
  casadi_fmi_memory* m = (casadi_fmi_memory*)instance;
  if (!m) return fmi3Error;
  if (nSeed != nUnknowns || nSensitivity != nKnowns) {
    fd_log(m, fmi3Error, "fmi3GetAdjointDerivative: inconsistent array sizes");
    return fmi3Error;
  }
  if (!fd_check_references(m, "fmi3GetAdjointDerivative", unknowns, nUnknowns) ||
      !fd_check_references(m, "fmi3GetAdjointDerivative", knowns, nKnowns))
    return fmi3Error;
  return fd_unchecked_fmi3GetAdjointDerivative(instance, unknowns, nUnknowns, knowns, nKnowns,
                                               seed, nSeed, sensitivity, nSensitivity);
}
"""

_STRUCT_ANCHOR = "  const char* instance_name;\n"
_STRUCT_FIELDS = (
    "  // flexdesign guard: log callback, its environment, a copy of the instance name\n"
    "  fmi3LogMessageCallback fd_logger;\n"
    "  fmi3InstanceEnvironment fd_env;\n"
    "  char fd_instance_name[128];\n"
)
_INCLUDE_ANCHOR = "} casadi_fmi_memory;\n"
_TIME_ARG = "m->arg[i++] = 0;  // t\n"
_TIME_ARG_FIXED = "m->arg[i++] = &m->t;  // t (flexdesign guard: time of this instance)\n"


def guard_header(*, model_identifier: str, instantiation_token: str,
                 entries: Sequence[GuardEntry], time_vr: int) -> str:
    """Return the C text of ``<model>_guard.h``.

    Parameters
    ----------
    model_identifier : str
        FMI model identifier (file names, comments).
    instantiation_token : str
        The ``instantiationToken`` of the model description; instantiation with another token is
        refused.
    entries : sequence of GuardEntry
        One entry per value reference, in value-reference order (index = value reference).
    time_vr : int
        Value reference of the independent variable.

    Returns
    -------
    str
        Header text; it is included by the wrapper after its memory struct.
    """
    if not entries:
        raise FmuExportError("the guard table is empty")
    n = len(entries)
    lines = [
        f"/* {model_identifier}_guard.h -- generated by flexdesign (fmu.guard); do not edit.\n"
        " * Range and finiteness checks for the FMI setters, generated from the variable\n"
        " * tables of the exported system, and checking front-ends for CasADi's FMI 3\n"
        " * wrapper, whose original functions are renamed fd_unchecked_*.  Included by the\n"
        " * wrapper right after its memory struct. */\n",
        "#include <math.h>\n#include <stdarg.h>\n#include <stdio.h>\n#include <string.h>\n\n",
        f"#define FD_N_VAR {n}\n",
        f"#define FD_TIME_VR {int(time_vr)}\n",
        f"#define FD_INSTANTIATION_TOKEN {_c_string(instantiation_token)}\n",
        "/* The tables are indexed by value reference; every variable is a scalar. */\n",
        "typedef char fd_table_matches_wrapper[\n"
        "    (FD_N_VAR == N_VAR && SZ_MEM == N_VAR) ? 1 : -1];\n\n",
        _table("char* const", "fd_name", [_c_string(e.name) for e in entries]),
        _table("unsigned char", "fd_settable", ["1" if e.settable else "0" for e in entries]),
        _table("double", "fd_min", [_c_double(e.min) for e in entries]),
        _table("double", "fd_max", [_c_double(e.max) for e in entries]),
        _table("unsigned char", "fd_min_exclusive",
               ["1" if e.min_exclusive else "0" for e in entries]),
        _table("unsigned char", "fd_listed", ["1" if e.listed else "0" for e in entries]),
        "\n",
    ]
    lines += [f"static {name}TYPE fd_unchecked_{name};\n" for name in GUARDED_FUNCTIONS]
    lines.append(_FRONT_ENDS)
    return "".join(lines)


def _replace_exactly(text: str, old: str, new: str, count: int, what: str) -> str:
    found = text.count(old)
    if found != count:
        raise FmuExportError(
            f"CasADi FMI wrapper template changed: expected {count} occurrence(s) of the {what} "
            f"anchor {old.strip()!r}, found {found}")
    return text.replace(old, new)


def patch_wrapper(text: str, *, model_identifier: str) -> str:
    """Hook ``<model>_guard.h`` into CasADi's generated ``<model>_wrap.c``.

    Parameters
    ----------
    text : str
        Wrapper source as written by ``DaeBuilder.export_fmu``.
    model_identifier : str
        FMI model identifier; the header is included as ``"<model_identifier>_guard.h"``.

    Returns
    -------
    str
        Patched source.

    Raises
    ------
    FmuExportError
        If an anchor is missing or ambiguous (the wrapper template changed).
    """
    text = _replace_exactly(text, _STRUCT_ANCHOR, _STRUCT_ANCHOR + _STRUCT_FIELDS, 1,
                            "memory struct")
    text = _replace_exactly(text, _INCLUDE_ANCHOR,
                            _INCLUDE_ANCHOR + f'#include "{model_identifier}_guard.h"\n', 1,
                            "include")
    text = _replace_exactly(text, _TIME_ARG, _TIME_ARG_FIXED, 2, "derivative time argument")
    for name in GUARDED_FUNCTIONS:
        pattern = re.compile(
            rf"^(?:FMI3_Export\s+)?(fmi3Status|fmi3Instance)\s+{name}\(", re.MULTILINE)
        text, found = pattern.subn(rf"static \1 fd_unchecked_{name}(", text)
        if found != 1:
            raise FmuExportError(
                f"CasADi FMI wrapper template changed: expected one definition of {name}, "
                f"found {found}")
    return text
