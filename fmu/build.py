"""Compiling and packing FMUs: the binary from the shipped sources, the archive written whole.

The binary is compiled from exactly the files the FMU ships in ``sources/`` (the FMI layer, which
includes the core and the generated model), with the optimisation flags of
:func:`flexdesign.compile.compile_function`, so that the FMU computes what the in-process
simulation computes, bit for bit on the same machine.  The same sources and flags give the
binaries of the other platforms (:mod:`flexdesign.fmu.platforms`: mingw-w64, the aarch64 GNU
cross compiler, ``zig cc`` for macOS).  Binaries are cached by the hash of their sources, flags,
platform and compiler in ``flexdesign.compile.cache_dir() / "fmu"``: the Model Exchange and
Co-Simulation FMUs of one model and FMI version share one compilation.

A compilation, the packing and the validation are :func:`flexdesign.progress.step` s (a line
each when the command line reports; a cached binary is a :func:`~flexdesign.progress.note`).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
import time
import zipfile
from collections.abc import Mapping
from pathlib import Path

from flexdesign import compile as _compile
from flexdesign.files import atomic_path
from flexdesign.fmu.errors import FmuExportError, FmuValidationError
from flexdesign.progress import format_seconds, note, step

__all__ = [
    "COMPILER_FLAGS",
    "LINKER_FLAGS",
    "STATIC_SOURCES",
    "binary_member",
    "compile_binary",
    "fmi_include_dir",
    "pack_fmu",
    "static_sources",
    "tool_cache",
]

#: Optimisation flags: those of :func:`flexdesign.compile.compile_function` (one definition), and
#: no floating-point contraction, spelled out: x86_64's baseline has no fused multiply-add, but
#: GCC on aarch64 and clang (zig cc) contract ``a * b + c`` into one by default, which rounds
#: differently; without it every platform computes the numbers of the x86_64 build.
COMPILER_FLAGS: tuple[str, ...] = (*_compile.COMPILER_FLAGS, "-ffp-contract=off")
#: Linker flags (the generated code calls libm).
LINKER_FLAGS: tuple[str, ...] = ("-lm",)
#: The static C files of every FMU (``fmu/c``), shipped in ``sources/``.
STATIC_SOURCES: tuple[str, ...] = ("fd_core.h", "fd_core.c", "fd_digital.h", "fd_fmi2.c",
                                   "fd_fmi3.c")


#: Environment variable naming the folder of built tools and tool caches that outlive a run
#: (fmusim, zig's cache, wine's prefix); default ``~/.cache/flexdesign/tools``.
TOOL_CACHE_ENV = "FLEXDESIGN_TOOL_CACHE"


def tool_cache() -> Path:
    """Folder of built test tools and of the cross compilers' own caches (see
    ``TOOL_CACHE_ENV``): unlike ``FLEXDESIGN_CACHE``, which CI makes fresh per run, it is
    kept, and everything in it is keyed by its sources or safe to share."""
    root = os.environ.get(TOOL_CACHE_ENV)
    return Path(root) if root else Path.home() / ".cache" / "flexdesign" / "tools"


def fmi_include_dir() -> Path:
    """Directory holding the FMI 2 and FMI 3 headers (the copy FMPy ships in ``fmpy/c-code``)."""
    import fmpy

    path = Path(fmpy.__file__).parent / "c-code"
    if not (path / "fmi3Functions.h").is_file() or not (path / "fmi2Functions.h").is_file():
        raise FmuExportError(f"FMI headers not found in {path} (FMPy installation incomplete)")
    return path


def static_sources(layer: str) -> dict[str, bytes]:
    """The static C files an FMU of the given layer ships (the other layer is left out)."""
    folder = Path(__file__).parent / "c"
    names = [n for n in STATIC_SOURCES if not n.startswith("fd_fmi") or n == layer]
    return {name: (folder / name).read_bytes() for name in names}


def binary_member(identifier: str, fmi_version: int, platform: str | None = None) -> str:
    """Archive member of the binary for a platform (default: this one; FMI 2 and FMI 3 name
    platforms differently, see :mod:`flexdesign.fmu.platforms`)."""
    from flexdesign.fmu.platforms import PLATFORMS, host_platform

    target = PLATFORMS[platform or host_platform()]
    return f"binaries/{target.folder(fmi_version)}/{identifier}{target.suffix}"


def compile_binary(sources: Mapping[str, bytes], *, layer: str, identifier: str,
                   platform: str | None = None) -> Path:
    """Compile the FMU binary from its sources (cached).

    Parameters
    ----------
    sources : mapping
        File name -> content of every file of ``sources/``.
    layer : str
        The file to compile (``fd_fmi2.c`` or ``fd_fmi3.c``).
    identifier : str
        Model identifier (file name of the binary).
    platform : str, optional
        Target (:data:`flexdesign.fmu.platforms.PLATFORMS`; default: this machine's).

    Returns
    -------
    Path
        The shared library in the cache.

    Raises
    ------
    FmuExportError
        Without a C compiler, or when compilation fails (with the compiler's message).
    ToolchainMissing
        When the cross compiler of ``platform`` is not installed.
    """
    from flexdesign.fmu.platforms import (
        PLATFORMS,
        compiler_command,
        compiler_version,
        host_platform,
        link_flags,
    )

    target = platform or host_platform()
    if target == host_platform() and _compile.find_compiler() is None:
        raise FmuExportError("no C compiler found (set CC): an FMU needs a compiled binary")
    cc = compiler_command(target)
    include = fmi_include_dir()
    digest = hashlib.sha256()
    for name in sorted(sources):
        digest.update(name.encode() + b"\0" + sources[name] + b"\0")
    tool = [*cc, compiler_version(cc)] if target != host_platform() else cc
    for part in (*COMPILER_FLAGS, *link_flags(target, identifier), *LINKER_FLAGS, *tool, layer, target,
                 (include / "fmi2Functions.h").read_bytes().hex()[:64],
                 (include / "fmi3Functions.h").read_bytes().hex()[:64]):
        digest.update(str(part).encode() + b"\0")
    folder = _compile.cache_dir() / "fmu"
    suffix = PLATFORMS[target].suffix
    lib = folder / f"{identifier}_{digest.hexdigest()[:24]}{suffix}"
    if lib.exists():
        note(f"binary for {target}: cached (same sources, flags and compiler)")
        return lib
    folder.mkdir(parents=True, exist_ok=True)
    size = sum(len(data) for data in sources.values())
    native = target == host_platform()
    about = format_seconds(_compile.estimate_seconds(size), rough=True) + "; " if native else ""
    with (step(f"compiling the binary for {target}", f"{about}cached in {folder}"),
          tempfile.TemporaryDirectory(dir=folder) as tmp):
        src = Path(tmp) / "sources"
        src.mkdir()
        for name, data in sources.items():
            (src / name).write_bytes(data)
        out = Path(tmp) / f"binary{suffix}"
        cmd = [*cc, *COMPILER_FLAGS, *link_flags(target, identifier), f"-I{src}", f"-I{include}",
               str(src / layer), "-o", str(out), *LINKER_FLAGS]
        # zig keeps its own cache (its libc stubs and compiler-rt, built once per target): in
        # the tool cache, which outlives CI's fresh FLEXDESIGN_CACHE
        env = dict(os.environ, ZIG_GLOBAL_CACHE_DIR=str(tool_cache() / "zig"),
                   ZIG_LOCAL_CACHE_DIR=str(tool_cache() / "zig"))
        start = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env)
        if proc.returncode != 0:
            raise FmuExportError(f"{identifier}: C compilation for {target} failed: "
                                 f"{proc.stderr.strip()[:2000]}")
        if native:
            _compile.record_rate(size, time.perf_counter() - start)
        os.replace(out, lib)  # atomic: a concurrent export sees the whole library or none
    return lib


def pack_fmu(path: Path, members: Mapping[str, bytes]) -> Path:
    """Zip the members into ``path`` atomically after validating the result with FMPy.

    Raises
    ------
    FmuValidationError
        When ``fmpy.validation.validate_fmu`` reports problems (``.problems``); nothing is
        written then.
    """
    import fmpy.validation

    path = Path(path)
    with atomic_path(path) as tmp:
        with (step(f"packing {path.name}", f"{len(members)} files"),
              zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as archive):
            for name, data in members.items():
                archive.writestr(name, data)
        with step("validating the model description (FMPy)"):
            problems = fmpy.validation.validate_fmu(str(tmp))
        if problems:
            raise FmuValidationError(f"{path.name}: {len(problems)} validation problem(s)",
                                     problems=problems)
    return path
