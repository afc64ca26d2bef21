"""Fuzzing the FMI API of an FMU under AddressSanitizer and UndefinedBehaviorSanitizer.

The FMU's binary is rebuilt from the sources it ships with ``-fsanitize=address,undefined,
float-cast-overflow -fno-sanitize-recover=all`` (so the first report aborts the run), and a C
harness (``fmu/c/fd_fuzz.c``, built with the same sanitizers) makes random but type-correct FMI
calls on it: every function of the standard in any order and state, two interleaved instances
created and freed again and again, random value references, NaN/inf/huge values, wrong array
sizes, FMU states set and serialized, deserialized from truncated, oversized, mutated and foreign
buffers.  The harness checks that every call refused with Error/Fatal logged a message; the
sanitizers check the rest.

* :func:`fuzz_fmu` -- run the harness on one FMU: a :class:`FuzzReport`;
* ``benchmarks/fmu_fuzz.py`` -- every variant, 100 000 calls each by default (``--calls``).

Needs a C compiler with the sanitizer runtimes (GCC's libasan/libubsan; Linux).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from flexdesign import compile as _compile
from flexdesign.fmu.archive import read_member, safe_extract
from flexdesign.fmu.build import fmi_include_dir
from flexdesign.fmu.errors import FmuExportError, FmuInputError
from flexdesign.fmu.inputs import check_input

__all__ = ["SANITIZER_FLAGS", "FuzzReport", "fuzz_fmu", "harness", "sanitized_binary"]

#: Compiler flags of the sanitized FMU binary and of the harness: -O0 compiles the large
#: generated model quickly and keeps every access checked.
SANITIZER_FLAGS: tuple[str, ...] = (
    "-O0", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined,float-cast-overflow",
    "-fno-sanitize-recover=all")
_HARNESS = Path(__file__).parent / "c" / "fd_fuzz.c"


@dataclass(frozen=True)
class FuzzReport:
    """Outcome of :func:`fuzz_fmu`.

    Attributes
    ----------
    fmu : Path
        The FMU fuzzed.
    calls, ok, errors : int
        FMI calls made, and how many returned OK/Warning and Error/Fatal.
    functions : dict of str to (int, int, int)
        Per function: calls, OK/Warning, Error/Fatal.
    violations : tuple of str
        The harness's findings (an error status without a log message, a wrong answer).
    sanitizer : str
        The sanitizer's report when it aborted the run (empty otherwise).
    returncode : int
        Exit status of the harness (0: no finding).
    """

    fmu: Path
    calls: int
    ok: int
    errors: int
    functions: dict[str, tuple[int, int, int]] = field(default_factory=dict)
    violations: tuple[str, ...] = ()
    sanitizer: str = ""
    returncode: int = 0

    @property
    def clean(self) -> bool:
        """No violation, no sanitizer report, a normal exit."""
        return self.returncode == 0 and not self.violations and not self.sanitizer


def _compiler() -> str:
    cc = _compile.find_compiler()
    if cc is None:
        raise FmuExportError("no C compiler found (set CC): the fuzzer builds with sanitizers")
    return cc


def _cached(name: str, parts: list[bytes], build) -> Path:
    digest = hashlib.sha256(b"\0".join([*parts, " ".join(SANITIZER_FLAGS).encode(),
                                        _compiler().encode()])).hexdigest()[:24]
    folder = _compile.cache_dir() / "fuzz"
    target = folder / f"{name}_{digest}"
    if target.exists():
        return target
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        out = Path(tmp) / name
        build(Path(tmp), out)
        os.replace(out, target)
    return target


def _run(cmd: list[str], what: str) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise FmuExportError(f"{what}: compilation failed: {proc.stderr.strip()[:2000]}")


def sanitized_binary(fmu: Path) -> Path:
    """The FMU's binary rebuilt from its ``sources/`` with :data:`SANITIZER_FLAGS` (cached)."""
    root = ET.fromstring(read_member(Path(fmu), "modelDescription.xml"))
    version = 2 if root.get("fmiVersion", "").startswith("2") else 3
    layer = f"fd_fmi{version}.c"
    with tempfile.TemporaryDirectory(prefix="flexdesign_fuzz_") as tmp:
        unzip = safe_extract(Path(fmu), Path(tmp))
        sources = unzip / "sources"
        if not (sources / layer).is_file():
            raise FmuInputError(f"{fmu}: no sources/{layer} (not an FMU of flexdesign)")
        parts = [p.name.encode() + p.read_bytes() for p in sorted(sources.iterdir())]

        def build(_: Path, out: Path) -> None:
            _run([_compiler(), *SANITIZER_FLAGS, "-shared", "-fPIC", f"-I{sources}",
                  f"-I{fmi_include_dir()}", str(sources / layer), "-o", str(out), "-lm"],
                 f"{fmu.name} (sanitized)")

        return _cached(f"fmi{version}_{root.get('modelName')}.so", parts, build)


def harness(fmi_version: int) -> Path:
    """The harness for FMI 2 or 3, built with :data:`SANITIZER_FLAGS` (cached)."""
    check_input("fmi_version", fmi_version)

    def build(_: Path, out: Path) -> None:
        _run([_compiler(), *SANITIZER_FLAGS, f"-DFMI_VERSION={fmi_version}",
              f"-I{fmi_include_dir()}", str(_HARNESS), "-o", str(out), "-ldl", "-lm"],
             "fd_fuzz.c")

    return _cached(f"fd_fuzz{fmi_version}", [_HARNESS.read_bytes()], build)


def _description(fmu: Path) -> tuple[int, str, int, int, int, float, str]:
    """FMI version, token, number of value references, states, event indicators, period and
    interface (``cs`` or ``me``)."""
    root = ET.fromstring(read_member(Path(fmu), "modelDescription.xml"))
    version = 2 if root.get("fmiVersion", "").startswith("2") else 3
    token = root.get("guid" if version == 2 else "instantiationToken", "")
    vrs = [int(v.get("valueReference")) for v in root.iter() if v.get("valueReference")]
    structure = root.find("ModelStructure")
    if version == 2:
        derivatives = structure.find("Derivatives") if structure is not None else None
        nx = len(derivatives) if derivatives is not None else 0
        nz = int(root.get("numberOfEventIndicators", "0"))
    else:
        nx = len(structure.findall("ContinuousStateDerivative")) if structure is not None else 0
        nz = len(structure.findall("EventIndicator")) if structure is not None else 0
    experiment = root.find("DefaultExperiment")
    period = float(experiment.get("stepSize", "1e-3")) if experiment is not None else 1e-3
    interface = "cs" if root.find("CoSimulation") is not None else "me"
    return version, token, max(vrs) + 1, nx, nz, period, interface


def fuzz_fmu(fmu: Path, *, calls: int = 5000, seed: int = 1, timeout: float = 1800.0) -> FuzzReport:
    """Fuzz one FMU's API (see the module docstring).

    Parameters
    ----------
    fmu : Path
        An FMU exported by flexdesign (its sources are rebuilt with sanitizers).
    calls : int
        Number of FMI calls to make.
    seed : int
        Seed of the harness's random sequence (the same seed makes the same calls).
    timeout : float
        Wall-clock limit of the run [s]; reaching it is a finding (a hang).

    Returns
    -------
    FuzzReport
    """
    for name, value in (("calls", calls), ("seed", seed), ("timeout", timeout)):
        check_input(name, value)
    version, token, nvars, nx, nz, period, interface = _description(fmu)
    library = sanitized_binary(fmu)
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:halt_on_error=1:abort_on_error=0",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    cmd = [str(harness(version)), str(library), token, str(calls), str(seed), str(nvars),
           str(nx), str(nz), repr(period), interface]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env,
                              check=False)
    except subprocess.TimeoutExpired:
        return FuzzReport(Path(fmu), 0, 0, 0, violations=(f"no answer within {timeout:g} s "
                                                          f"(seed {seed}): a hang",),
                          returncode=-1)
    total = ok = errors = 0
    functions: dict[str, tuple[int, int, int]] = {}
    violations = []
    for line in proc.stdout.splitlines():
        words = line.split()
        if line.startswith("violation:"):
            violations.append(line[len("violation:"):].strip())
        elif words[:1] == ["calls"] and len(words) == 6:
            total, ok, errors = int(words[1]), int(words[3]), int(words[5])
        elif words[:1] == ["function"] and len(words) == 5:
            functions[words[1]] = (int(words[2]), int(words[3]), int(words[4]))
    sanitizer = "\n".join(line for line in proc.stderr.splitlines()
                          if "Sanitizer" in line or "runtime error" in line or "#" in line[:6])
    if proc.returncode != 0 and not violations and not sanitizer:
        sanitizer = proc.stderr.strip()[-4000:] or f"exit status {proc.returncode}"
    return FuzzReport(Path(fmu), total, ok, errors, functions, tuple(violations), sanitizer,
                      proc.returncode)
