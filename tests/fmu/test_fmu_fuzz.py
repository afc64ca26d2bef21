"""The FMI API under fuzzing (AddressSanitizer + UndefinedBehaviorSanitizer), and the regression
tests of what the fuzzer found.

CI fuzzes every variant with 5 000 calls; ``benchmarks/fmu_fuzz.py`` makes the long run
(100 000 calls per variant).  Each finding has a test below that fails on the code before its
fix (a crash, a leak, or an accepted call that must be refused with a message).
"""

from __future__ import annotations

import ctypes
import zipfile
from pathlib import Path

import fmpy
import fmpy.fmi2
import fmpy.fmi3
import pytest

from flexdesign.fmu.errors import FmuExportError
from flexdesign.fmu.export import FMI_VERSIONS, INTERFACES, KINDS, TIMINGS
from flexdesign.fmu.fuzz import fuzz_fmu, harness

from .conftest import SHIPPED

VARIANTS = [(kind, timing, version, interface) for kind in KINDS for timing in TIMINGS
            if not (kind == "plant" and timing == "continuous")
            for version in FMI_VERSIONS for interface in INTERFACES]
CI_CALLS = 5000
#: The variants fuzzed in the quick subset (-m "not slow"): each kind, timing, FMI version and
#: interface, mostly on exports the quick FMU tests make anyway.  The fuzzing takes ~0.1 s; the
#: export of a variant ~1 s CPU (2-3 s with a cold compile cache): the others are marked slow.
QUICK_VARIANTS = {("closed-loop", "sampled", 2, "cs"), ("closed-loop", "sampled", 2, "me"),
                  ("closed-loop", "sampled", 3, "cs"), ("closed-loop", "sampled", 3, "me"),
                  ("controller", "sampled", 2, "cs"), ("controller", "continuous", 3, "me"),
                  ("plant", "sampled", 2, "cs")}


@pytest.fixture(scope="session")
def sanitizers() -> None:
    try:
        harness(2)
    except FmuExportError as exc:
        pytest.skip(f"no C compiler with AddressSanitizer/UBSan runtimes here: {exc}")


def test_the_quick_variants_cover_each_kind_timing_version_and_interface():
    assert QUICK_VARIANTS <= set(VARIANTS)
    for axis, values in enumerate((KINDS, TIMINGS, FMI_VERSIONS, INTERFACES)):
        assert {v[axis] for v in QUICK_VARIANTS} == set(values)


@pytest.mark.parametrize("kind, timing, version, interface",
                         [v if v in QUICK_VARIANTS else pytest.param(*v, marks=pytest.mark.slow)
                          for v in VARIANTS])
def test_fuzzed_api_every_variant(sanitizers, export, kind, timing, version, interface):
    """5 000 random calls on two interleaved instances: no sanitizer report, no crash, every
    refused call with a log message; and the run got deep enough to step or handle events."""
    fmu = export(kind, version, interface, timing)
    seed = VARIANTS.index((kind, timing, version, interface)) + 1
    report = fuzz_fmu(fmu, calls=CI_CALLS, seed=seed)
    assert report.clean, (report.violations, report.sanitizer, report.returncode)
    assert report.calls >= CI_CALLS
    assert report.ok > 500 and report.errors > 500          # both legal and illegal calls
    # the variant's own interface reached its stepping calls: doStep, or the event updates
    deep = (f"fmi{version}DoStep" if interface == "cs" else
            "fmi2NewDiscreteStates" if version == 2 else "fmi3UpdateDiscreteStates")
    assert report.functions[deep][1] > 20


# -- regression tests of the findings --------------------------------------------------------------

class _Log:
    """An FMI 2 logger callback that keeps the messages."""

    def __init__(self) -> None:
        self.messages: list[str] = []

        def log(env, name, status, category, message):
            self.messages.append(message.decode())

        self.callbacks = fmpy.fmi2.fmi2CallbackFunctions()
        self.callbacks.logger = fmpy.fmi2.fmi2CallbackLoggerTYPE(log)
        self.callbacks.allocateMemory = fmpy.fmi2.fmi2CallbackAllocateMemoryTYPE(
            fmpy.fmi2.calloc)
        self.callbacks.freeMemory = fmpy.fmi2.fmi2CallbackFreeMemoryTYPE(fmpy.fmi2.free)


def _fmi2(fmu: Path, cls=fmpy.fmi2.FMU2Slave):
    md = fmpy.read_model_description(str(fmu))
    unit = md.coSimulation or md.modelExchange
    instance = cls(guid=md.guid, unzipDirectory=fmpy.extract(str(fmu)),
                   modelIdentifier=unit.modelIdentifier, instanceName="regression")
    log = _Log()
    instance.instantiate(callbacks=log.callbacks)
    return instance, log


def _raw(instance, name: str, *argtypes):
    f = getattr(instance.dll, name)
    f.argtypes, f.restype = list(argtypes), ctypes.c_int
    return f


def test_null_size_pointer_is_refused_with_a_message(export):
    """Finding 1: fmi2SerializedFMUstateSize / fmi3SerializedFMUStateSize wrote through a NULL
    size pointer (UBSan: store to null pointer)."""
    fmu2 = export("closed-loop", 2, "cs")
    s, log = _fmi2(fmu2)
    size = _raw(s, "fmi2SerializedFMUstateSize", ctypes.c_void_p, ctypes.c_void_p,
                ctypes.c_void_p)
    assert size(s.component, None, None) == 3
    assert any("NULL size pointer" in m for m in log.messages)
    n = ctypes.c_size_t(0)
    assert size(s.component, None, ctypes.addressof(n)) == 0 and n.value > 0
    s.freeInstance()
    fmu3 = export("closed-loop", 3, "me")
    md = fmpy.read_model_description(str(fmu3))
    messages: list[str] = []
    model = fmpy.fmi3.FMU3Model(guid=md.guid, unzipDirectory=fmpy.extract(str(fmu3)),
                                modelIdentifier=md.modelExchange.modelIdentifier,
                                instanceName="regression")
    model.instantiate(logMessage=lambda env, status, category, message:
                      messages.append(message.decode()))
    for name in ("fmi3GetNumberOfContinuousStates", "fmi3GetNumberOfEventIndicators"):
        f = _raw(model, name, ctypes.c_void_p, ctypes.c_void_p)
        assert f(model.component, None) == 3
    f = _raw(model, "fmi3SerializedFMUStateSize", ctypes.c_void_p, ctypes.c_void_p,
             ctypes.c_void_p)
    assert f(model.component, None, None) == 3
    assert sum("NULL size pointer" in m for m in messages) == 3
    model.freeInstance()


def _serialized(s) -> bytes:
    state = s.getFMUState()
    data = bytes(s.serializeFMUState(state))
    s.freeFMUState(state)
    return data


@pytest.mark.parametrize("where", ["magic", "mode", "time", "checksum"])
def test_damaged_serialized_state_is_refused_and_nothing_allocated(export, where):
    """Finding 2: a buffer of the right size and token whose state was damaged was allocated and
    left behind when refused (LeakSanitizer).  Seen while fixing it: with an intact magic number
    a damaged mode would reach ``1u << mode`` (undefined).  A checksum now refuses every damaged
    byte, checked before anything is allocated: the output state pointer stays NULL."""
    fmu = export("closed-loop", 2, "cs")
    s, log = _fmi2(fmu)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.doStep(0.0, 1e-3)
    data = bytearray(_serialized(s))
    header = 64 + ctypes.sizeof(ctypes.c_ulong)
    offset = {"magic": header, "mode": header + 4, "time": header + 24,
              "checksum": len(data) - 1}[where]
    data[offset] ^= 0x40
    buffer = (ctypes.c_char * len(data)).from_buffer(data)
    out = ctypes.c_void_p(None)
    f = _raw(s, "fmi2DeSerializeFMUstate", ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t,
             ctypes.c_void_p)
    assert f(s.component, buffer, len(data), ctypes.addressof(out)) == 3
    assert out.value is None
    assert any("corrupt serialized state" in m for m in log.messages)
    data[offset] ^= 0x40  # the intact buffer is accepted
    assert f(s.component, buffer, len(data), ctypes.addressof(out)) == 0 and out.value
    s.setFMUState(out)
    s.freeFMUState(out)
    s.freeInstance()


def test_state_of_the_other_interface_is_refused(export):
    """A Model Exchange state deserialized into a Co-Simulation instance of the same binary
    would have put it in Event Mode, which a Co-Simulation instance does not have."""
    me_fmu = export("closed-loop", 2, "me")
    m, _ = _fmi2(me_fmu, fmpy.fmi2.FMU2Model)
    m.setupExperiment(startTime=0.0)
    m.enterInitializationMode()
    m.exitInitializationMode()
    data = _serialized(m)
    m.freeInstance()
    cs_fmu = export("closed-loop", 2, "cs")
    assert _token(cs_fmu) == _token(me_fmu)                  # one binary, one token
    s, log = _fmi2(cs_fmu)
    with pytest.raises(Exception, match="fmi2DeSerializeFMUstate"):
        s.deserializeFMUState(data)
    assert any("Model Exchange state given to a Co-Simulation instance" in m
               for m in log.messages)
    s.freeInstance()


def _token(fmu: Path) -> str:
    return fmpy.read_model_description(str(fmu)).guid


def test_null_event_indicator_array_is_refused(export):
    """Finding 3: fmi2GetEventIndicators(c, NULL, ni) with the right ni copied into NULL."""
    fmu = export("closed-loop", 2, "me")
    m, log = _fmi2(fmu, fmpy.fmi2.FMU2Model)
    ni = fmpy.read_model_description(str(fmu)).numberOfEventIndicators
    assert ni == 2
    f = _raw(m, "fmi2GetEventIndicators", ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t)
    assert f(m.component, None, ni) == 3
    assert any("NULL event indicator array" in msg for msg in log.messages)
    m.freeInstance()


def test_times_beyond_the_sample_grid_are_refused(export):
    """Start times, communication points and ME times beyond 1e9 periods are refused (the sample
    counter would overflow and a double no longer resolves the grid); Model Exchange refuses to
    catch up more than 1000 missed samples in one event."""
    s, log = _fmi2(export("closed-loop", 2, "cs"))
    with pytest.raises(Exception, match="fmi2SetupExperiment"):
        s.setupExperiment(startTime=1e300)
    assert any("beyond" in m for m in log.messages)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    with pytest.raises(Exception, match="fmi2DoStep"):
        s.doStep(0.0, 1e300)
    s.doStep(0.0, 1e-3)
    s.freeInstance()
    m, log = _fmi2(export("closed-loop", 2, "me"), fmpy.fmi2.FMU2Model)
    m.setupExperiment(startTime=0.0)
    m.enterInitializationMode()
    m.exitInitializationMode()
    m.newDiscreteStates()
    m.enterContinuousTimeMode()
    m.setTime(2.0)                                           # 2000 periods past the event
    m.enterEventMode()
    with pytest.raises(Exception, match="fmi2NewDiscreteStates"):
        m.newDiscreteStates()
    assert any("integrate at most to the next event" in msg for msg in log.messages)
    m.freeInstance()


def test_shipped_archives_hold_no_fuzzer(export):
    """The harness is a test tool: no FMU ships it."""
    names = zipfile.ZipFile(export("closed-loop", 2, "cs")).namelist()
    assert not [n for n in names if "fuzz" in n]
    assert SHIPPED > 0
