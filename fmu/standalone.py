"""The controller as the code that runs on the rig: ``flexdesign export-c``.

A standalone C99 library of the configured law (any law with feedback, the user's included),
from the same expressions and the same C core as the controller FMU:

* the model is :func:`flexdesign.fmu.model.deployed_controller` -- the loop's controller sample
  (:attr:`flexdesign.closedloop.SampledParts.rig_update`: the law, its sensor front end, its
  state update with the anti-windup of a drive limit, the delay line) fed with what the rig's
  I/O reads (encoder count, gauge A/D reading; :func:`flexdesign.sensors.rig_reading_variables`)
  instead of the true signals;
* CasADi generates its C (:func:`flexdesign.fmu.generate.casadi_source`, in ``double`` or
  ``float``), and the sample is the FMU core's (``fmu/c/fd_digital.h``, which ``fd_core.c``
  runs too); ``fmu/c/fdc_controller.c`` is the library's life cycle around it, and this module
  writes the header (:func:`header`: sizes, the input and parameter structs) and the table of
  parameters (:func:`model_source`: designed values named in a comment, ranges, names).

The folder holds the library, an example ``main`` (``replay``: an input trace in, the voltages
out), a Makefile and a README; :func:`export_c` writes it whole (a temporary folder renamed
into place).  :func:`build_host` compiles it here with the flags of the in-process simulation,
:func:`replay` runs a trace through it, :func:`sampled_inputs` turns an in-process run into the
trace its controller read (the readings of its simulated sensors).
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from string import Template
from typing import Any

import numpy as np

from flexdesign import compile as _compile
from flexdesign.defaults import C_REAL
from flexdesign.fmu import generate
from flexdesign.fmu.build import COMPILER_FLAGS
from flexdesign.fmu.errors import FmuExportError, FmuInputError
from flexdesign.fmu.inputs import REALS, check_input
from flexdesign.fmu.model import FmuModel, deployed_controller
from flexdesign.progress import step
from flexdesign.system import Variable

__all__ = [
    "LIBRARY_FILES",
    "REALS",
    "CLibrary",
    "build_host",
    "export_c",
    "header",
    "library_model",
    "model_source",
    "read_outputs",
    "readings",
    "replay",
    "sampled_inputs",
    "state_starts",
    "write_trace",
]

# REALS (the precisions of export-c --real): flexdesign.fmu.inputs's, re-exported.
#: Static files of the library (``fmu/c``) and their names in the folder.
_STATIC = {"fdc_controller.c": "fdc_controller.c", "fd_digital.h": "fd_digital.h",
           "fdc_main.c": "main.c", "fdc_m4_startup.c": "fdc_m4_startup.c",
           "fdc_m4.ld": "fdc_m4.ld"}
_TEMPLATES = {"fdc_Makefile.in": "Makefile", "fdc_README.md.in": "README.md"}
#: Every file of an exported folder.
LIBRARY_FILES: tuple[str, ...] = ("fdc_controller.h", "fdc_controller.c", "fdc_model.c",
                                  "fdc_casadi.c", "fd_digital.h", "main.c",
                                  "fdc_m4_startup.c", "fdc_m4.ld", "Makefile",
                                  "README.md", "trace.csv", "reference.csv")
_C_DIR = Path(__file__).parent / "c"


@dataclass(frozen=True)
class CLibrary:
    """An exported library.

    Attributes
    ----------
    folder : Path
        Where it is.
    model : FmuModel
        The deployed controller it is generated from.
    real : str
        ``"double"`` or ``"float"``.
    designed : dict of str to str
        Designed parameters (by C name) and what designed them.
    """

    folder: Path
    model: FmuModel
    real: str
    designed: dict[str, str]

    @property
    def files(self) -> list[Path]:
        """The files of the folder (and ``precision.json`` once the float library has been
        measured: :mod:`flexdesign.fmu.precision`)."""
        extra = [self.folder / "precision.json"] if (self.folder / "precision.json").exists() \
            else []
        return [self.folder / name for name in LIBRARY_FILES] + extra

    def summary(self) -> str:
        """What was exported, in a few lines (the command line prints it)."""
        m = self.model
        lines = [f"{m.metadata.get('controller')} controller as standalone C ({self.real}): "
                 f"{len(m.inputs)} readings ({', '.join(v.name for v in m.inputs)}), "
                 f"{len(m.discrete_states)} states, {len(m.parameters)} run-time parameters, "
                 f"1 sample every {m.period * 1e3:g} ms",
                 "designed parameters: " + (", ".join(f"{k} ({v})" for k, v in
                                                      self.designed.items()) or "none")]
        return "\n".join(lines)


def library_model(params: Any) -> tuple[FmuModel, Any]:
    """The deployed controller of a parameter set and its sampled loop.

    Raises
    ------
    FmuInputError
        A law driven by a voltage signal (no feedback to deploy), a reference from a file, a
        state of the law whose start value is not a finite number.
    """
    from flexdesign import closedloop
    from flexdesign.controllers import law_for
    from flexdesign.sensors import rig_calibration_variables

    law = law_for(params)
    if law.voltage_input:
        raise FmuInputError(f"controller.law: {law.name!r} is driven by a voltage signal and "
                            "reads no sensor: there is no controller to deploy")
    if params.trajectory.kind != "paper":
        raise FmuInputError(f"trajectory.kind: the library computes the paper's reference "
                            f"(50)-(51) from the sample count; a reference from a file is not an "
                            f"input of it yet, got {params.trajectory.kind!r}")
    loop = closedloop.sampled_loop(params)
    curvature = float(np.asarray(loop.parts.measure(loop.x0[:loop.n_plant], loop.p0))[2, 0])
    calibration = rig_calibration_variables(params, initial_curvature=curvature,
                                            ideal=loop.ideal)
    model = deployed_controller(loop, calibration, identifier="fdc")
    for v in model.discrete_states:
        if not math.isfinite(float(v.value)):
            raise FmuInputError(f"controller: law {law.name!r}: state {v.name} starts at "
                                f"{v.value!r}: the library cannot initialise it (a state must "
                                "start at a finite number or a parameter's value)")
    return model, loop


def _c_real(value: float) -> str:
    return generate._c_double(float(value))


def _c_name(name: str) -> str:
    return name.replace(".", "_")


def _int_reading(v: Variable, params: Any) -> bool:
    """A reading that is a whole number of counts (an int32_t field)."""
    return v.name == "encoder_count" or (v.name == "gauge_reading"
                                         and params.sensors.gauge_adc_bits > 0)


def state_starts(params: Any, loop: Any) -> dict[int, Variable]:
    """The law's states that start from a parameter key (the adaptive law's initial
    estimates): position in the controller's state -> the run-time parameter holding the start
    (named by the key, with its configured value), so that ``fdc_reset`` starts them from
    ``fdc_params``.

    Raises
    ------
    FmuInputError
        A start key whose configured value is not a finite number: the library cannot
        initialise that state from its parameters.
    """
    from flexdesign.controllers import law_config

    config = law_config(params)
    out: dict[int, Variable] = {}
    for i, st in enumerate(loop.law.state_table(config)):
        if not isinstance(st.initial, str):
            continue
        value = config.get(st.initial)
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value):
            raise FmuInputError(f"controller: law {loop.law.name!r}: state {st.name} starts "
                                f"from {st.initial} = {value!r}, not a finite number: the library "
                                "cannot initialise it from its parameters")
        out[i] = Variable(_c_name(st.initial), st.unit, f"start value of state {st.name}",
                          float(value))
    return out


def _designed(params: Any, loop: Any) -> dict[str, str]:
    from flexdesign.controllers import law_config

    table = loop.law.parameter_table(law_config(params))
    return {q.symbol: f"designed by {loop.law.name}'s design step on the configured plant "
                      f"(basis: {q.basis})" for q in table if q.designed and q.in_loop}


def header(model: FmuModel, params: Any, *, real: str,
           starts: dict[int, Variable] | None = None) -> str:
    """``fdc_controller.h``: the public interface (sizes, the input, parameter and instance
    structs, the functions)."""
    sizes = generate._sizes(model)
    n_r, n_z, n_yd = len(model.inputs), len(model.discrete_states), len(model.discrete_outputs)
    n_p = len(model.parameters) + len(model.constants)
    inputs = "\n".join(
        f"  {'int32_t' if _int_reading(v, params) else 'fdc_real'} {v.name}; "
        f"/* {v.unit or '1'}: {v.description} */" for v in model.inputs)
    fields = "\n".join(f"  fdc_real {_c_name(v.name)}; /* {v.unit or '1'}: {v.description} */"
                       for v in (*model.parameters, *(starts or {}).values()))
    text = Template(_read("fdc_controller.h.in")).substitute(
        law=model.metadata.get("controller", "?"), description=model.description,
        real=real, single=int(real == "float"), period=_c_real(model.period),
        n_r=n_r, n_r1=max(n_r, 1), n_z=n_z, n_z1=max(n_z, 1), n_yd=n_yd, n_yd1=max(n_yd, 1),
        n_p=n_p, n_p1=max(n_p, 1), n_tunable=len(model.parameters),
        sz_arg=sizes["FD_SZ_ARG"], sz_res=sizes["FD_SZ_RES"], sz_iw=sizes["FD_SZ_IW"],
        sz_w=sizes["FD_SZ_W"], inputs=inputs, fields=fields)
    return text


def model_source(model: FmuModel, params: Any, designed: dict[str, str],
                 starts: dict[int, Variable] | None = None) -> str:
    """``fdc_model.c``: the designed defaults (each designed value named in a comment), the
    admissible ranges, the constants derived from the parameter set, the names, the readings."""
    lines = ["/* Generated by flexdesign (flexdesign.fmu.standalone) from the configured law: "
             "the parameter table and the readings of fdc_controller.c. */", "",
             "void fdc_default_params(fdc_params* prm) {"]
    starts = starts or {}
    calibration = {"encoder_offset", "gauge_scale", "gauge_offset", "gauge_initial"}
    for v in (*model.parameters, *starts.values()):
        note = designed.get(v.name, "calibration as modelled" if v.name in calibration
                            else "configured value")
        lines.append(f"  prm->{_c_name(v.name)} = {_c_real(v.value)}; /* {note} */")
    lines += ["}", ""]
    lines.append("/* the parameters derived from the parameter set (modal data, encoder "
                 "resolution): fixed by the export */")
    consts = ", ".join(_c_real(v.value) for v in model.constants) or "0"
    lines.append(f"static const fdc_real fdc_constants[{max(len(model.constants), 1)}] = "
                 f"{{{consts}}};")
    names = ", ".join(generate._c_string(v.name) for v in model.parameters) or '""'
    lines.append(f"const char* const fdc_param_names[{max(len(model.parameters), 1)}] = "
                 f"{{{names}}};")
    signals = ", ".join(generate._c_string(v.name) for v in model.discrete_outputs)
    lines.append(f"const char* const fdc_signal_names[FDC_NYD1] = {{{signals or chr(34) * 2}}};")
    readings = ", ".join(generate._c_string(v.name) for v in model.inputs)
    lines.append(f"const char* const fdc_reading_names[FDC_NR1] = {{{readings}}};")
    values = ", ".join(_c_real(v.value) for v in model.discrete_states) or "0"
    lines += [f"static const fdc_real fdc_state_start[FDC_NZ1] = {{{values}}};", "",
              "/* the state at the first sample, before the sensors' start: the table's values, "
              "and the parameters of fdc_params that hold a state's start */",
              "static void fdc_state_starts(const fdc_params* prm, fdc_real* z) {",
              "  int i;",
              "  for (i = 0; i < FDC_NZ1; ++i) z[i] = fdc_state_start[i];"]
    lines += [f"  z[{i}] = prm->{v.name};" for i, v in starts.items()]
    lines += ["  (void)prm;" if not starts else "", "}", "",
              "/* 0, or the 1-based position in fdc_params of the first value out of its range "
              "(or not finite) */",
              "static int fdc_check_params(const fdc_params* prm) {"]
    for i, v in enumerate(model.parameters):
        name = _c_name(v.name)
        tests = [f"!isfinite(prm->{name})"]
        if v.min is not None and math.isfinite(v.min):
            tests.append(f"prm->{name} {'<=' if v.min_exclusive else '<'} {_c_real(v.min)}")
        if v.max is not None and math.isfinite(v.max):
            tests.append(f"prm->{name} > {_c_real(v.max)}")
        lines.append(f"  if ({' || '.join(tests)}) return {i + 1};")
    for j, v in enumerate(starts.values()):
        lines.append(f"  if (!isfinite(prm->{v.name})) return {len(model.parameters) + j + 1};")
    lines += ["  return 0;", "}", "", "static void fdc_pack_params(const fdc_params* prm, "
              "fdc_real* p) {"]
    lines += [f"  p[{i}] = prm->{_c_name(v.name)};" for i, v in enumerate(model.parameters)]
    lines += [f"  p[{len(model.parameters) + j}] = fdc_constants[{j}];"
              for j in range(len(model.constants))]
    if not (model.parameters or model.constants):
        lines.append("  (void)prm; (void)p;")
    lines += ["}", "", "static void fdc_readings(const fdc_input* in, fdc_real* r) {"]
    lines += [f"  r[{i}] = (fdc_real)in->{v.name};" for i, v in enumerate(model.inputs)]
    lines += ["}", "", "void fdc_input_from(const double* v, fdc_input* in) {"]
    for i, v in enumerate(model.inputs):
        cast = "(int32_t)" if _int_reading(v, params) else "(fdc_real)"
        lines.append(f"  in->{v.name} = {cast}v[{i}];")
    lines += ["}", ""]
    return "\n".join(lines)


def _read(name: str) -> str:
    return (_C_DIR / name).read_text(encoding="utf-8")


def _library_model_functions(model: FmuModel) -> FmuModel:
    """The model with the functions the library calls (start and update) only."""
    return replace(model, functions={k: f for k, f in model.functions.items()
                                     if k in ("fd_start", "fd_update")})


def export_c(params: Any, out: Path, *, real: str = C_REAL, duration: float | None = None,
             flags: tuple[str, ...] = COMPILER_FLAGS) -> CLibrary:
    """Write the standalone C library of the configured law (``flexdesign export-c``).

    Parameters
    ----------
    params
        Parameter set.
    out : Path
        The folder (created; an existing one is replaced whole, atomically).
    real : {"double", "float"}
        The precision the library computes in.
    duration : float, optional
        Length of the shipped trace (``trace.csv``: the readings of the in-process run's
        sensors; ``reference.csv``: its voltages), s (default the paper's 30 s).
    flags : tuple of str
        Not used for writing; recorded in the Makefile (the flags of the in-process build).

    Raises
    ------
    FmuInputError
        ``real`` not one of :data:`REALS`; a law the library cannot carry
        (:func:`library_model`); something with no C code generation.
    """
    from flexdesign.defaults import DURATION_S
    from flexdesign.simulate import simulate

    check_input("real", real)
    out = Path(out)
    with step("building the deployed controller"):
        model, loop = library_model(params)
        designed = _designed(params, loop)
        starts = state_starts(params, loop)
    with step("generating C", f"{real}"):
        casadi_c = generate.casadi_source(_library_model_functions(model), real=real)
        files = {"fdc_controller.h": header(model, params, real=real, starts=starts),
                 "fdc_model.c": model_source(model, params, designed, starts),
                 "fdc_casadi.c": casadi_c}
    files |= {target: _read(source) for source, target in _STATIC.items()}
    words = {"law": loop.law.name, "real": real, "period_ms": f"{loop.period * 1e3:g}",
             "readings": ", ".join(f"`{v.name}` ({v.unit})" for v in model.inputs),
             "signals": ", ".join(f"`{v.name}`" for v in model.discrete_outputs),
             "cflags": " ".join(flags), "single": "-fsingle-precision-constant"
             if real == "float" else "", "n_params": str(len(model.parameters) + len(starts)),
             "designed": ", ".join(f"`{k}`" for k in designed) or "none",
             "exact": "1" if real == "double" else "0"}
    files |= {target: Template(_read(source)).substitute(words)
              for source, target in _TEMPLATES.items()}
    with step("simulating the reference run", f"{duration or DURATION_S:g} s"):
        run = simulate(params, duration=duration or DURATION_S)
        trace = sampled_inputs(model, loop, run)
        files["trace.csv"] = _trace_text(model, trace)
        files["reference.csv"] = _reference_text(loop, run)
    _write_folder(out, files)
    return CLibrary(folder=out, model=model, real=real, designed=designed)


def _write_folder(out: Path, files: dict[str, str]) -> None:
    """The folder whole: written beside it, then renamed over it."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        for name, text in files.items():
            (tmp / name).write_text(text, encoding="utf-8")
        os.chmod(tmp, 0o777 & ~_umask())
        if out.exists():
            old = out.with_name(f".{out.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def sampled_inputs(model: FmuModel, loop: Any, run: Any) -> np.ndarray:
    """The readings the controller of an in-process run read, one row per sample in the order
    of the library's inputs (:func:`readings`)."""
    return readings(model, loop, run["theta_m"], run["w0pp_m"], run)


def readings(model: FmuModel, loop: Any, theta_m: Any, w0pp_m: Any,
             true: Any) -> np.ndarray:
    """What a deployed controller reads when its simulated sensors read ``theta_m`` (quantised
    angle) and ``w0pp_m`` (noisy curvature): the encoder count and the gauge's reading (in
    counts of its A/D, or the curvature without one) by the calibration's defaults, and the
    exact signals (``true[name]``) where it reads those; one row per sample."""
    by_name = {v.name: v for v in loop.parameters}
    cal = {v.name: float(v.value) for v in model.parameters}
    theta_m, w0pp_m = np.atleast_1d(theta_m), np.atleast_1d(w0pp_m)
    cols = []
    for v in model.inputs:
        if v.name == "encoder_count":
            res = float(by_name["encoder_resolution"].value)
            cols.append(np.rint(theta_m / res) + cal["encoder_offset"])
        elif v.name == "gauge_reading":
            reading = w0pp_m / cal["gauge_scale"]
            cols.append((np.rint(reading) if "gauge_adc_step" in by_name else reading)
                        + cal["gauge_offset"])
        else:
            cols.append(np.atleast_1d(true[v.name]))
    return np.column_stack(cols)


def _trace_text(model: FmuModel, rows: np.ndarray) -> str:
    lines = [",".join(v.name for v in model.inputs)]
    lines += [",".join(repr(float(x)) for x in row) for row in rows]
    return "\n".join(lines) + "\n"


def write_trace(path: Path, model: FmuModel, rows: np.ndarray) -> Path:
    """Write an input trace the example ``main`` replays."""
    path = Path(path)
    path.write_text(_trace_text(model, rows), encoding="utf-8")
    return path


def _reference_text(loop: Any, run: Any) -> str:
    applied = _applied(loop, run["u"])
    lines = ["k,u_drive,u"]
    lines += [f"{k},{float(a)!r},{float(u)!r}" for k, (a, u) in enumerate(zip(applied, run["u"],
                                                                             strict=True))]
    return "\n".join(lines) + "\n"


def _applied(loop: Any, u: np.ndarray) -> np.ndarray:
    """The voltage sent to the drive at each sample: the law's u delayed by the computation
    delay (the delay line starts at zero), within the drive's limit."""
    d = loop.n_delay
    applied = np.concatenate([np.zeros(d), u[:len(u) - d]]) if d else np.asarray(u, float)
    if loop.plant.saturated:
        u_max = next(v.value for v in loop.parameters if v.name == "u_max")
        applied = np.minimum(np.maximum(applied, -u_max), u_max)
    return applied


def build_host(folder: Path, *, target: str = "replay") -> Path:
    """Compile the library's ``make`` target here (``replay``: the example main; ``shared``: a
    shared library for ctypes), with the compiler and flags of the in-process simulation.

    Raises
    ------
    FmuExportError
        No C compiler, or the build failed (with the compiler's message).
    """
    cc = _compile.find_compiler()
    if cc is None:
        raise FmuExportError("no C compiler found (set CC): the library cannot be built here")
    folder = Path(folder)
    proc = subprocess.run(["make", "-s", "-C", str(folder), target, f"CC={cc}"],
                          capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise FmuExportError(f"{folder}: make {target} failed: "
                             f"{(proc.stderr or proc.stdout).strip()[:2000]}")
    return folder / ("replay" if target == "replay" else "libfdc.so")


def replay(exe: Path, trace: Path, out: Path, *, runner: tuple[str, ...] = ()) -> np.ndarray:
    """Run a trace through a built ``replay`` (``runner``: an emulator command in front) and
    return its outputs (:func:`read_outputs`)."""
    proc = subprocess.run([*runner, str(exe), str(trace), str(out)], capture_output=True,
                          text=True, check=False, cwd=Path(exe).parent)
    if proc.returncode != 0:
        raise FmuExportError(f"{exe}: replay failed ({proc.returncode}): "
                             f"{(proc.stderr or proc.stdout).strip()[:2000]}")
    return read_outputs(out)


def read_outputs(path: Path) -> np.ndarray:
    """The outputs of a replay: one row per sample (k, u_drive, the law's signals)."""
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
