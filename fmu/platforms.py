"""Target platforms of FMU binaries and the compilers that build them (``export-fmu --platforms``).

Every binary of an FMU is compiled from the same shipped ``sources/`` with the same flags
(:data:`flexdesign.fmu.build.COMPILER_FLAGS`); only the compiler differs:

============== ================= ============== =========================================
platform       FMI 2 folder      FMI 3 folder   compiler
============== ================= ============== =========================================
x86_64-linux   ``linux64``       x86_64-linux   the C compiler (``$CC``, cc, gcc, clang)
x86_64-windows ``win64``         x86_64-windows ``x86_64-w64-mingw32-gcc`` (Debian:
                                                ``gcc-mingw-w64-x86-64``)
aarch64-linux  aarch64-linux     aarch64-linux  ``aarch64-linux-gnu-gcc`` (Debian:
                                                ``gcc-aarch64-linux-gnu``)
x86_64-darwin  ``darwin64``      x86_64-darwin  ``zig cc -target x86_64-macos`` (PyPI: ``ziglang``)
aarch64-darwin aarch64-darwin    aarch64-darwin ``zig cc -target aarch64-macos``
============== ================= ============== =========================================

FMI 2.0 names only ``win32/win64/linux32/linux64/darwin32/darwin64``; for the other platforms its
binaries use the FMI 3.0 tuple, as FMPy and the Reference FMUs do.  The macOS binaries are
cross-linked against zig's libSystem stubs and cannot be run here.
"""

from __future__ import annotations

import platform as _platform
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass

from flexdesign.fmu.errors import FmuInputError, ToolchainMissing
from flexdesign.schema import FieldInfo, check

__all__ = ["PLATFORMS", "PLATFORM", "Platform", "compiler_command", "compiler_version", "host_platform",
           "link_flags", "resolve"]


@dataclass(frozen=True)
class Platform:
    """One target: its FMI folder names, library suffix and how to get its compiler."""

    name: str
    fmi2: str
    fmi3: str
    suffix: str
    install: str

    def folder(self, fmi_version: int) -> str:
        """``binaries/<folder>`` of this platform in an FMU of the given FMI version."""
        return self.fmi2 if fmi_version == 2 else self.fmi3


#: The platforms an FMU's binary can be built for, by name.
PLATFORMS: dict[str, Platform] = {p.name: p for p in (
    Platform("x86_64-linux", "linux64", "x86_64-linux", ".so",
             "a C compiler (Debian: build-essential), or set CC"),
    Platform("x86_64-windows", "win64", "x86_64-windows", ".dll",
             "Debian's gcc-mingw-w64-x86-64 (x86_64-w64-mingw32-gcc)"),
    Platform("aarch64-linux", "aarch64-linux", "aarch64-linux", ".so",
             "Debian's gcc-aarch64-linux-gnu (aarch64-linux-gnu-gcc)"),
    Platform("x86_64-darwin", "darwin64", "x86_64-darwin", ".dylib",
             "PyPI's ziglang (pip install ziglang: zig cc)"),
    Platform("aarch64-darwin", "aarch64-darwin", "aarch64-darwin", ".dylib",
             "PyPI's ziglang (pip install ziglang: zig cc)"),
)}
#: The rule of one name of ``--platforms`` (:data:`flexdesign.fmu.inputs.INPUTS`): a platform,
#: ``native`` (this machine's) or ``all``.
PLATFORM = FieldInfo("", "a platform of the FMU's binaries", "choice",
                     choices=(*PLATFORMS, "native", "all"))
_LIST = FieldInfo("", "the platforms of the FMU's binaries", "names")
_CROSS = {"x86_64-windows": "x86_64-w64-mingw32-gcc", "aarch64-linux": "aarch64-linux-gnu-gcc"}
_ZIG_TARGET = {"x86_64-darwin": "x86_64-macos", "aarch64-darwin": "aarch64-macos"}


def host_platform() -> str:
    """The platform this Python runs on (``--platforms native``)."""
    machine = {"amd64": "x86_64", "arm64": "aarch64"}.get(_platform.machine().lower(),
                                                          _platform.machine().lower())
    system = {"linux": "linux", "win32": "windows", "darwin": "darwin"}.get(sys.platform,
                                                                           sys.platform)
    return f"{machine}-{system}"


def _zig() -> list[str] | None:
    try:
        import ziglang  # noqa: F401
    except ImportError:
        found = shutil.which("zig")
        return [found] if found else None
    return [sys.executable, "-m", "ziglang"]


def compiler_command(name: str) -> list[str]:
    """The command (and target options) that compiles C for platform ``name``.

    Raises
    ------
    ToolchainMissing
        When that compiler is not installed (the message says what to install).
    FmuInputError
        For an unknown platform.
    """
    from flexdesign import compile as _compile

    if name not in PLATFORMS:
        check("platforms", PLATFORM, name, error=FmuInputError)  # native, all: not a platform
        raise FmuInputError(f"platforms: {name!r} names a set of platforms, not one")
    if name == host_platform():
        cc = _compile.find_compiler()
        if cc is not None:
            return [cc]
    elif name in _CROSS and shutil.which(_CROSS[name]):
        return [shutil.which(_CROSS[name])]
    elif name in _ZIG_TARGET:
        zig = _zig()
        if zig is not None:
            return [*zig, "cc", "-target", _ZIG_TARGET[name]]
    raise ToolchainMissing(f"platforms: no compiler for {name} here; install "
                           f"{PLATFORMS[name].install}")


def resolve(spec: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """The platforms of ``--platforms``: ``native``, ``all`` or a comma-separated list (names
    of :data:`PLATFORMS`; ``native`` may appear in it), each checked for its compiler.  This
    machine's platform is always among them: its binary is what ``validate-fmu`` (and the
    export's own checks) run here.

    Returns
    -------
    tuple of str
        Platform names, the host platform first, without duplicates.

    Raises
    ------
    FmuInputError
        An empty or unknown name.
    ToolchainMissing
        A platform whose compiler is missing.
    """
    names = check("platforms", _LIST, spec if isinstance(spec, str) else ",".join(spec),
                  error=FmuInputError)
    for n in names:
        check("platforms", PLATFORM, n, error=FmuInputError)
    host = host_platform()
    out: list[str] = [host] if host in PLATFORMS else []
    for n in names:
        expanded = list(PLATFORMS) if n == "all" else [host_platform() if n == "native" else n]
        for e in expanded:
            if e not in out:
                out.append(e)
    for n in out:
        compiler_command(n)
    return tuple(sorted(out, key=lambda n: (n != host, list(PLATFORMS).index(n)
                                            if n in PLATFORMS else 0)))


def compiler_version(command: list[str]) -> str:
    """First line of ``command --version`` (part of the binary cache key).  Run in a temporary
    folder: ``zig cc --version`` leaves an empty ``a.o`` in its working directory."""
    try:
        with tempfile.TemporaryDirectory(prefix="flexdesign_cc_") as tmp:
            proc = subprocess.run([*command, "--version"], capture_output=True, text=True,
                                  timeout=60, check=False, cwd=tmp)
    except (OSError, subprocess.TimeoutExpired):
        return ""
    return (proc.stdout or proc.stderr).strip().split("\n", 1)[0]


def link_flags(name: str, identifier: str) -> tuple[str, ...]:
    """Options that make a shared library for the platform (besides the common flags), one that
    carries nothing of the machine or the moment that built it, so that the same sources give
    the same bytes anywhere: a DLL has no link time stamp (``--no-insert-timestamp``), no image
    base hashed from the output path (``--disable-auto-image-base``) and no symbol or debug
    tables (``-s``; its exports are in its export table); a dylib's install name
    (``LC_ID_DYLIB``, by default the output path in the build machine's cache) is
    ``@rpath/<identifier>.dylib`` and it has no debug map (``-g0``, ``-Wl,-S``: zig cc records
    the build folder, the source path and its object cache there)."""
    if name.endswith("-windows"):
        # -static-libgcc: no libgcc DLL to ship next to the FMU's
        return ("-shared", "-static-libgcc", "-s", "-Wl,--no-insert-timestamp",
                "-Wl,--disable-auto-image-base")
    if name.endswith("-darwin"):
        return ("-shared", "-fPIC", "-g0", "-Wl,-S", f"-Wl,-install_name,@rpath/{identifier}.dylib")
    return ("-shared", "-fPIC")
