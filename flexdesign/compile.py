"""Compile CasADi Functions to native code (C code generation + the system C compiler), cached.

The generated C source is hashed; the shared library is kept in a cache folder
(``$FLEXDESIGN_CACHE`` or ``~/.cache/flexdesign``) so that a second run with the same model structure
loads it instantly.  Parameters are inputs of the compiled functions, so changing a parameter value
never requires a recompilation.  Without a working C compiler the CasADi virtual machine is used
(same results, slower) and a warning says so.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca

__all__ = ["compile_function", "cache_dir"]


def cache_dir() -> Path:
    """Folder holding compiled functions."""
    root = os.environ.get("FLEXDESIGN_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "flexdesign"


def _compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def compile_function(fun: ca.Function, *, opt_level: str = "-O3") -> ca.Function:
    """Return a natively compiled equivalent of ``fun`` (or ``fun`` itself without a compiler)."""
    cc = _compiler()
    if cc is None:
        warnings.warn("no C compiler found: using the CasADi virtual machine (slower)",
                      RuntimeWarning, stacklevel=2)
        return fun
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator(f"{fun.name()}.c", {"with_header": False})
        gen.add(fun)
        src = Path(tmp) / f"{fun.name()}.c"
        gen.generate(tmp + os.sep)
        code = src.read_bytes()
    digest = hashlib.sha256(code + opt_level.encode() + ca.__version__.encode()).hexdigest()[:20]
    folder = cache_dir()
    lib = folder / f"{fun.name()}_{digest}.so"
    if not lib.exists():
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            c_file = Path(tmp) / "f.c"
            c_file.write_bytes(code)
            out = Path(tmp) / "f.so"
            proc = subprocess.run([cc, opt_level, "-shared", "-fPIC", str(c_file), "-o", str(out),
                                   "-lm"], capture_output=True, text=True, check=False)
            if proc.returncode != 0:
                warnings.warn(f"C compilation failed, using the CasADi virtual machine: "
                              f"{proc.stderr.strip()[:500]}", RuntimeWarning, stacklevel=2)
                return fun
            os.replace(out, lib)  # atomic: a concurrent run sees the whole library or none
    return ca.external(fun.name(), str(lib))
