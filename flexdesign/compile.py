"""Compile CasADi Functions to native code (C code generation + the system C compiler), cached.

The generated C source is hashed; the shared library is kept in a cache folder
(``$FLEXDESIGN_CACHE`` or ``~/.cache/flexdesign``) so that a second run with the same model structure
loads it instantly.  Parameters are inputs of the compiled functions, so changing a parameter value
never requires a recompilation.  Without a working C compiler the CasADi virtual machine is used
(same results, 10-100x slower) and a warning says so.

Strict mode (CI): with the environment variable ``FLEXDESIGN_STRICT=1`` (:data:`STRICT_ENV`) a
missing compiler, a ``$CC`` that is not found, or a failed compilation raises
:class:`flexdesign.errors.CompilerError` instead of falling back, so that a broken toolchain fails
the run rather than slowing it down unnoticed.  ``.ci/run`` sets it; users keep the fallback.

A compilation is a :func:`flexdesign.progress.step`: when reporting is on (the command line),
one line says what is compiled, roughly how long it takes and where it is cached, and one its
time; a cache hit says nothing.  The estimate is the size of the generated C over the rate of the
last compilation in the cache folder (:func:`estimate_seconds`).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import tempfile
import time
import warnings
from pathlib import Path

import casadi as ca

from .errors import CompilerError
from .files import write_json
from .progress import format_seconds, step

__all__ = ["COMPILER_FLAGS", "STRICT_ENV", "DEFAULT_COMPILE_RATE", "compile_function", "cache_dir",
           "estimate_seconds", "record_rate", "find_compiler", "strict"]

#: Environment variable of strict mode (module docstring): ``1`` turns every fallback into an error.
STRICT_ENV = "FLEXDESIGN_STRICT"

#: Flags of every compilation of generated code (in-process loops and FMU binaries alike, so that
#: both compute the same numbers).  ``-fno-semantic-interposition`` lets the compiler inline the
#: generated helpers (``casadi_sq``, ...) that a shared library would otherwise call through the
#: PLT: about 14 % off a 30 s sampled run (benchmarks/simulation.py), with the same floating-point
#: operations (no fast-math, no contraction).
COMPILER_FLAGS: tuple[str, ...] = ("-O3", "-fno-semantic-interposition")

#: Bytes of generated C compiled per second with :data:`COMPILER_FLAGS` before the cache folder
#: holds a measured rate (one idle x86_64 core: 44 kB, the paper's loop at N = 3, in 0.63 s; its
#: 84 kB at N = 5 in 1.1 s).  A loaded machine is slower: the measured rate then takes over.
DEFAULT_COMPILE_RATE = 70e3
_RATE_FILE = "compile-rate.json"


def cache_dir() -> Path:
    """Folder holding compiled functions."""
    root = os.environ.get("FLEXDESIGN_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "flexdesign"


def estimate_seconds(nbytes: int) -> float:
    """Rough time to compile ``nbytes`` of generated C: at the rate of the last compilation
    recorded in :func:`cache_dir` (:func:`record_rate`), else :data:`DEFAULT_COMPILE_RATE`."""
    try:
        rate = float(json.loads((cache_dir() / _RATE_FILE).read_text("utf-8"))["bytes_per_s"])
    except (OSError, ValueError, KeyError, TypeError):
        rate = DEFAULT_COMPILE_RATE
    return nbytes / (rate if rate > 0 else DEFAULT_COMPILE_RATE)


def record_rate(nbytes: int, seconds: float) -> None:
    """Keep the rate of a compilation (``nbytes`` of C in ``seconds``) for the next estimate."""
    if nbytes > 0 and seconds > 0:
        try:
            write_json(cache_dir() / _RATE_FILE, {"bytes_per_s": nbytes / seconds})
        except OSError:
            pass  # an estimate is not worth an error


def strict() -> bool:
    """Whether strict mode is on (``$FLEXDESIGN_STRICT`` is ``1``; ``0`` or unset: off)."""
    value = os.environ.get(STRICT_ENV, "").strip()
    if value not in ("", "0", "1"):
        raise CompilerError(f"{STRICT_ENV}: must be 0 or 1, got {value!r}")
    return value == "1"


def find_compiler() -> str | None:
    """The C compiler: ``$CC``, else cc, gcc or clang on the PATH (None when there is none).

    In strict mode a ``$CC`` that is set but not found gives None (no other compiler is tried).
    """
    cc = os.environ.get("CC")
    if cc and not shutil.which(cc) and strict():
        return None
    for name in (cc, "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def _fallback(fun: ca.Function, reason: str) -> ca.Function:
    """``fun`` itself (CasADi's virtual machine) with a warning; in strict mode an error."""
    if strict():
        raise CompilerError(f"{reason} ({STRICT_ENV}=1: no fallback to the CasADi virtual "
                            "machine)")
    warnings.warn(f"{reason}: using the CasADi virtual machine (slower)", RuntimeWarning,
                  stacklevel=3)
    return fun


def compile_function(fun: ca.Function, *, what: str | None = None,
                     derivatives: tuple[ca.Function, ...] = ()) -> ca.Function:
    """Return a natively compiled equivalent of ``fun`` (or ``fun`` itself without a compiler).

    ``what`` names it in the progress line of a compilation (default: the Function's name).
    ``derivatives`` are compiled into the same library: Functions with CasADi's names for the
    derivatives of ``fun`` (``jac_<name>`` with the signature of ``fun.jacobian()``,
    ``fwd1_<name>``, ``adj1_<name>``), which the loaded Function then uses when it is
    differentiated (without them CasADi would fall back to finite differences).

    Raises
    ------
    CompilerError
        In strict mode (module docstring), when there is no compiler or the compilation fails.
    """
    cc = find_compiler()
    if cc is None:
        cc_env = os.environ.get("CC")
        return _fallback(fun, f"CC: {cc_env!r} not found" if cc_env and strict()
                         else "no C compiler found (CC, cc, gcc, clang)")
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator(f"{fun.name()}.c", {"with_header": False})
        for f in (fun, *derivatives):
            gen.add(f)
        src = Path(tmp) / f"{fun.name()}.c"
        gen.generate(tmp + os.sep)
        code = src.read_bytes()
    flags = " ".join(COMPILER_FLAGS).encode()
    digest = hashlib.sha256(code + flags + ca.__version__.encode()).hexdigest()[:20]
    folder = cache_dir()
    lib = folder / f"{fun.name()}_{digest}.so"
    if not lib.exists():
        folder.mkdir(parents=True, exist_ok=True)
        about = format_seconds(estimate_seconds(len(code)), rough=True)
        with (step(f"compiling {what or fun.name()}", f"first run for this model structure, "
                   f"{about}; cached in {folder}") as compiling,
              tempfile.TemporaryDirectory(dir=folder) as tmp):
            c_file = Path(tmp) / "f.c"
            c_file.write_bytes(code)
            out = Path(tmp) / "f.so"
            start = time.perf_counter()
            proc = subprocess.run([cc, *COMPILER_FLAGS, "-shared", "-fPIC", str(c_file), "-o",
                                   str(out), "-lm"], capture_output=True, text=True, check=False)
            if proc.returncode == 0:
                record_rate(len(code), time.perf_counter() - start)
                os.replace(out, lib)  # atomic: a concurrent run sees the whole library or none
            else:
                compiling.outcome = "failed"
        if proc.returncode != 0:
            return _fallback(fun, f"C compilation of {fun.name()} with {cc} failed: "
                                  f"{proc.stderr.strip()[:500]}")
    return ca.external(fun.name(), str(lib))
