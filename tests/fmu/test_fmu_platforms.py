"""Binaries for Windows, Linux aarch64 and macOS in one FMU (``export-fmu --platforms``).

The Windows and aarch64 binaries run: a small FMI 2 / FMI 3 Co-Simulation master in C
(``tests/fmu/c/cs_master.c``), cross-compiled like the FMU, steps the closed loop 30 s at 1 ms
under wine (Windows) and qemu-user (aarch64) and is compared with the same master and FMU on
this machine.  The macOS binaries cannot run here: they are checked as Mach-O files (type,
architecture, every FMI function exported, nothing undefined outside libSystem).  Each test
skips when its cross tools are missing (``.ci/run`` installs them).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest

from flexdesign import cli
from flexdesign.fmu.build import fmi_include_dir, tool_cache
from flexdesign.fmu.errors import ToolchainMissing
from flexdesign.fmu.export import export_kind
from flexdesign.fmu.platforms import PLATFORMS, compiler_command, host_platform, resolve
from flexdesign.fmu.validate import validate_fmu_file

from .binaries import MH_DYLIB, elf_exports, fmi_functions, pe_exports, read_macho

pytestmark = pytest.mark.slow  # exports and runs FMUs / whole studies

MASTER = Path(__file__).parent / "c" / "cs_master.c"
DURATION, STEP = 30.0, 1e-3
WINE = next((p for p in (shutil.which("wine64"), "/usr/lib/wine/wine64", shutil.which("wine"))
             if p and Path(p).is_file()), None)
QEMU = shutil.which("qemu-aarch64-static") or shutil.which("qemu-aarch64")
AARCH64_SYSROOT = Path("/usr/aarch64-linux-gnu")


def _available() -> tuple[str, ...]:
    out = []
    for name in PLATFORMS:
        try:
            compiler_command(name)
        except ToolchainMissing:
            continue
        out.append(name)
    return tuple(out)


AVAILABLE = _available()


def _needs(name: str) -> None:
    if name not in AVAILABLE:
        pytest.skip(f"no compiler for {name}: install {PLATFORMS[name].install}")


@pytest.fixture(scope="module")
def multi(params, tmp_path_factory):
    """The closed-loop Co-Simulation FMU (FMI 2 and 3) with a binary for every platform whose
    compiler is here, and the same FMU with the native binary only."""
    folder = tmp_path_factory.mktemp("platforms")
    out = {}
    for version in (2, 3):
        out[version] = export_kind("closed-loop", params, folder / f"all{version}.fmu",
                                   fmi_version=version, platforms=AVAILABLE,
                                   reference_duration=1.0)
        out[f"native{version}"] = export_kind("closed-loop", params,
                                              folder / f"native{version}.fmu",
                                              fmi_version=version, reference_duration=1.0)
    return out


def _member(fmu: Path, version: int, name: str) -> bytes:
    md = fmpy.read_model_description(str(fmu), validate=False)
    identifier = md.coSimulation.modelIdentifier
    target = PLATFORMS[name]
    return zipfile.ZipFile(fmu).read(f"binaries/{target.folder(version)}/{identifier}"
                                     f"{target.suffix}")


def _extract(fmu: Path, version: int, name: str, folder: Path) -> Path:
    path = folder / f"fmu{version}_{name}{PLATFORMS[name].suffix}"
    path.write_bytes(_member(fmu, version, name))
    return path


# -- the archive -----------------------------------------------------------------------------------

@pytest.mark.parametrize("version", [2, 3])
def test_one_fmu_holds_every_available_platform_and_stays_valid(multi, version):
    """Binaries in the folders FMI 2 (linux64, win64, darwin64, else the FMI 3 tuple) and FMI 3
    name; FMPy's validation finds 0 problems; the shipped reference and the compatibility
    files are those of the native export."""
    fmu, native = multi[version], multi[f"native{version}"]
    names = zipfile.ZipFile(fmu).namelist()
    binaries = sorted(n.split("/")[1] for n in names if n.startswith("binaries/"))
    assert binaries == sorted(PLATFORMS[p].folder(version) for p in AVAILABLE)
    if version == 2:
        assert "linux64" in binaries and "x86_64-linux" not in binaries
    assert validate_fmu_file(fmu) == []
    ref, ref_native = (Path(str(f)[:-4] + "_ref.csv").read_bytes() for f in (fmu, native))
    assert ref == ref_native
    assert _member(fmu, version, host_platform()) == _member(native, version, host_platform())
    native_names = zipfile.ZipFile(native).namelist()
    assert [n for n in native_names if n.startswith("binaries/")] == [
        f"binaries/{PLATFORMS[host_platform()].folder(version)}/closed_loop"
        f"{PLATFORMS[host_platform()].suffix}"]


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("name", ["x86_64-linux", "x86_64-windows", "aarch64-linux"])
def test_elf_and_pe_binaries_export_every_fmi_function(multi, tmp_path, version, name):
    _needs(name)
    functions = fmi_functions(fmi_include_dir() / f"fmi{version}Functions.h", f"fmi{version}")
    assert len(functions) > 40
    lib = _extract(multi[version], version, name, tmp_path)
    if name.endswith("windows"):
        assert lib.read_bytes()[:2] == b"MZ"
        exported = pe_exports(lib)
    else:
        header = lib.read_bytes()[:20]
        assert header[:4] == b"\x7fELF"
        machine = int.from_bytes(header[18:20], "little")
        assert machine == (62 if name.startswith("x86_64") else 183)  # EM_X86_64, EM_AARCH64
        nm = "aarch64-linux-gnu-nm" if name.startswith("aarch64") else "nm"
        if not shutil.which(nm):
            pytest.skip(f"{nm} missing (binutils)")
        exported = elf_exports(lib, nm)
    assert functions <= exported
    assert not {s for s in exported if s.startswith("fd_")}   # the core stays private


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("name, cpu", [("x86_64-darwin", "x86_64"), ("aarch64-darwin", "arm64")])
def test_macos_binaries_are_dylibs_with_every_fmi_function(multi, version, name, cpu):
    """Not run (no macOS here): a Mach-O dylib of the right CPU that exports every FMI function
    and needs nothing but libSystem."""
    _needs(name)
    macho = read_macho(_member(multi[version], version, name))
    assert macho.filetype == MH_DYLIB
    assert macho.cpu == cpu
    functions = fmi_functions(fmi_include_dir() / f"fmi{version}Functions.h", f"fmi{version}")
    assert functions <= macho.exported
    assert not {s for s in macho.exported if s.startswith("fd_")}
    assert macho.dylibs == ("/usr/lib/libSystem.B.dylib",)
    assert macho.undefined and set(macho.undefined.values()) == {"/usr/lib/libSystem.B.dylib"}
    # its own name is no path of the machine that built it (it was the cache's temporary file)
    assert macho.install_name == "@rpath/closed_loop.dylib"


# -- running them: wine and qemu --------------------------------------------------------------------

def _master(version: int, name: str, folder: Path) -> Path:
    """cs_master.c compiled for a platform by that platform's compiler."""
    suffix = ".exe" if name.endswith("windows") else ""
    out = folder / f"cs_master{version}_{name}{suffix}"
    libs = [] if name.endswith("windows") else ["-ldl"]
    subprocess.run([*compiler_command(name), "-O2", "-Wall", "-Werror", f"-DFMI_VERSION={version}",
                    f"-I{fmi_include_dir()}", str(MASTER), "-o", str(out), *libs],
                   check=True, capture_output=True, text=True)
    return out


def _run_master(fmu: Path, version: int, name: str, folder: Path, runner: list[str],
                env: dict[str, str] | None = None, windows_paths: bool = False) -> np.ndarray:
    md = fmpy.read_model_description(str(fmu), validate=False)
    token = md.guid if version == 2 else md.instantiationToken
    vr = next(v.valueReference for v in md.modelVariables if v.name == "theta")
    lib = _extract(fmu, version, name, folder)
    out = folder / f"theta{version}_{name}.txt"
    master = _master(version, name, folder)

    def path(p: Path) -> str:
        return "Z:" + str(p.resolve()).replace("/", "\\") if windows_paths else str(p)

    proc = subprocess.run([*runner, path(master), path(lib), token, repr(DURATION), repr(STEP),
                           str(vr), path(out)], capture_output=True, text=True, timeout=600,
                          env=env, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return np.loadtxt(out)


@pytest.fixture(scope="module")
def native_theta(multi, tmp_path_factory):
    folder = tmp_path_factory.mktemp("native_runs")
    return {v: _run_master(multi[v], v, host_platform(), folder, []) for v in (2, 3)}


@pytest.mark.parametrize("version", [2, 3])
def test_windows_binary_under_wine_agrees_with_linux(multi, native_theta, tmp_path, version):
    """30 s at 1 ms: within 1e-9 rad of the Linux run (measured: 5.7e-15 rad; the two differ
    only in the C library's exp/cos/tanh, msvcrt's against glibc's)."""
    _needs("x86_64-windows")
    if WINE is None:
        pytest.skip("wine64 missing (Debian: wine64)")
    prefix = tool_cache() / "wine64"
    prefix.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, WINEPREFIX=str(prefix), WINEDEBUG="-all")
    theta = _run_master(multi[version], version, "x86_64-windows", tmp_path, [WINE], env=env,
                        windows_paths=True)
    reference = native_theta[version]
    assert theta.shape == reference.shape == (int(DURATION / STEP),)
    assert np.max(np.abs(reference)) > 1.0                  # the arm tracked the trajectory
    assert np.max(np.abs(theta - reference)) <= 1e-9


@pytest.mark.parametrize("version", [2, 3])
def test_aarch64_binary_under_qemu_agrees_with_linux(multi, native_theta, tmp_path, version):
    """30 s at 1 ms under qemu-user: the x86_64 numbers bit for bit (no contraction into fused
    multiply-adds, same glibc); the issue's bound is 1e-9 rad."""
    _needs("aarch64-linux")
    if QEMU is None or not AARCH64_SYSROOT.is_dir():
        pytest.skip("qemu-user (Debian: qemu-user-static) or the aarch64 C library "
                    "(libc6-arm64-cross) missing")
    theta = _run_master(multi[version], version, "aarch64-linux", tmp_path,
                        [QEMU, "-L", str(AARCH64_SYSROOT)])
    reference = native_theta[version]
    assert theta.shape == reference.shape
    assert np.max(np.abs(theta - reference)) <= 1e-9
    np.testing.assert_array_equal(theta, reference)


# -- the option ---------------------------------------------------------------------------------------

def test_platform_lists_resolve(monkeypatch):
    assert resolve("native") == (host_platform(),)
    assert resolve(f"native,{host_platform()}") == (host_platform(),)
    with pytest.raises(ValueError, match=r"^platforms: must be one of x86_64-linux, .*, native, all, "
                                         r"got 'x86_64-beos' \(did you mean 'x86_64-\w+'\?\)$"):
        resolve("native,x86_64-beos")
    with pytest.raises(ValueError, match=r"^platforms: must be a comma-separated list of names, "
                                         r"got 'native,,'$"):
        resolve("native,,")
    with pytest.raises(ValueError, match=r"^platforms: must be a comma-separated list of names, "
                                         r"got ''$"):
        resolve(())


def test_missing_cross_compiler_is_refused_with_exit_2(tmp_path, monkeypatch, capsys):
    """Without mingw on the PATH: exit 2, a message naming the platform and what to install,
    and no file written."""
    empty = tmp_path / "bin"
    empty.mkdir()
    monkeypatch.setenv("CC", shutil.which("cc") or shutil.which("gcc"))  # the native one stays
    monkeypatch.setenv("PATH", str(empty))
    out = tmp_path / "x.fmu"
    code = cli.main(["export-fmu", "--kind", "plant", "--platforms", "native,x86_64-windows",
                     "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert "no compiler for x86_64-windows" in err and "gcc-mingw-w64-x86-64" in err
    assert "Traceback" not in err and not out.exists()
    code = cli.main(["export-fmu", "--kind", "plant", "--platforms", "windows",
                     "--out", str(out)])
    assert code == 2 and ("platforms: must be one of x86_64-linux, x86_64-windows, aarch64-linux, "
                          "x86_64-darwin, aarch64-darwin, native, all, got 'windows' (did you mean "
                          "'x86_64-windows'?)\n") in capsys.readouterr().err
