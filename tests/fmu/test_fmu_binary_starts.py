"""The running binary against its description, for every variant: after instantiation, in
Initialization Mode, every variable with a start value reads back (through FMPy's FMI calls, by the
value reference FMPy's parser found) as exactly the start value modelDescription.xml declares.

Nothing is set before reading, unlike ``flexdesign validate-fmu`` and the SSP master, which set
parameters such as ``noise_seed`` themselves and so cannot see a binary whose own start values
differ from its description.
"""

from __future__ import annotations

import pytest
from fmpy import read_model_description
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    defaultCallbacks,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi3 import FMU3Model, FMU3Slave

from flexdesign.fmu.archive import safe_extract

from .conftest import CONFIGS

VARIANTS = [(k, v, i, t) for k in ("closed-loop", "controller") for v in (2, 3)
            for i in ("cs", "me") for t in ("sampled", "continuous")] + [
           ("plant", v, i, "sampled") for v in (2, 3) for i in ("cs", "me")]
#: The variant of the quick subset (the one most tests export); the others are marked slow.
QUICK = {("closed-loop", 2, "cs", "sampled")}
#: Each variant from the preset and from the drive config (tests/fmu/conftest.py).
PARAMS = [pytest.param(*v, c, id="-".join(map(str, (*v, c))),
                       marks=() if v in QUICK else pytest.mark.slow)
          for v in VARIANTS for c in CONFIGS]
_CLASSES = {(2, "cs"): FMU2Slave, (2, "me"): FMU2Model, (3, "cs"): FMU3Slave, (3, "me"): FMU3Model}


def read_starts(fmu, tmp) -> tuple[dict[str, float], dict[str, float]]:
    """(declared start values, the values the binary reports for them in Initialization Mode)."""
    root = safe_extract(fmu, tmp)
    md = read_model_description(str(root))
    version = int(md.fmiVersion[0])
    interface = "cs" if md.coSimulation is not None else "me"
    info = md.coSimulation or md.modelExchange
    cls = _CLASSES[(version, interface)]
    guid = md.guid if version == 2 else md.instantiationToken
    fmu_instance = cls(guid=guid, unzipDirectory=str(root), modelIdentifier=info.modelIdentifier,
                       instanceName="starts")
    declared = {v.name: float(v.start) for v in md.modelVariables
                if v.start is not None and v.name != "time"}
    vrs = [next(v.valueReference for v in md.modelVariables if v.name == n) for n in declared]
    log: list[str] = []
    if version == 2:  # our own logger, kept alive here (FMPy's default goes through a C proxy)
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg:
                                                  log.append(msg.decode()))
        callbacks.allocateMemory = defaultCallbacks.allocateMemory
        callbacks.freeMemory = defaultCallbacks.freeMemory
        fmu_instance.instantiate(callbacks=callbacks)
    else:
        fmu_instance.instantiate(logMessage=lambda env, status, cat, msg: log.append(msg))
    try:
        if version == 2:
            fmu_instance.setupExperiment(startTime=0.0)
            fmu_instance.enterInitializationMode()
            values = fmu_instance.getReal(vrs)
        else:
            fmu_instance.enterInitializationMode(startTime=0.0)
            values = fmu_instance.getFloat64(vrs)
        fmu_instance.exitInitializationMode()
        fmu_instance.terminate()
    finally:
        fmu_instance.freeInstance()
    return declared, dict(zip(declared, values, strict=True))


@pytest.mark.parametrize(("kind", "version", "interface", "timing", "config"), PARAMS)
def test_binary_reports_the_declared_start_values(export, tmp_path, kind, version, interface,
                                                  timing, config):
    declared, reported = read_starts(export(kind, version, interface, timing, CONFIGS[config]),
                                     tmp_path / "fmu")
    assert ("noise_seed" in declared) == (kind != "plant" and timing == "sampled")
    if config == "drive":   # every FMU of the loop sees the limit (the controller's anti-windup)
        assert declared["u_max"] == 12.0
    differ = {n: (declared[n], reported[n]) for n in declared if reported[n] != declared[n]}
    assert differ == {}, f"(description, binary): {differ}"


def test_toy_binary_reports_the_declared_start_values(toy_fmu, tmp_path):
    declared, reported = read_starts(toy_fmu, tmp_path / "toy")
    assert declared and reported == declared
