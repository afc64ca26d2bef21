"""The binary's variable table against its description, for every variant.

The C table ``sources/fd_model.h`` (what the binary is compiled from) and ``modelDescription.xml``
(what an importer reads) are both generated from the model's tables; this reads the two back out
of the shipped FMU, independently of the generator, and requires that they agree variable by
variable: the same names in the same value-reference order, the same start values, ranges and
settability.  (The tests of the generator compare the XML with the Python tables; an importer that
trusts the XML and a binary built from another table would disagree silently.)
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

import pytest

from flexdesign.fmu.archive import read_member
from flexdesign.fmu.export import TIME_NAME

from .conftest import CONFIGS

#: (kind, FMI version, interface, timing): every variant the exporter makes.
VARIANTS = [(k, v, i, t) for k in ("closed-loop", "controller") for v in (2, 3)
            for i in ("cs", "me") for t in ("sampled", "continuous")] + [
           ("plant", v, i, "sampled") for v in (2, 3) for i in ("cs", "me")]
#: The variant of the quick subset (the one most tests export); the others are marked slow.
QUICK = {("closed-loop", 2, "cs", "sampled")}
#: Each variant from the preset and from the drive config (tests/fmu/conftest.py).
PARAMS = [pytest.param(*v, c, id="-".join(map(str, (*v, c))),
                       marks=() if v in QUICK else pytest.mark.slow)
          for v in VARIANTS for c in CONFIGS]

_ROW = re.compile(r'\{"(?P<name>[^"]*)", (?P<kind>FD_[A-Z_]+), (?P<flags>[A-Z_ |0]+), '
                  r'(?P<index>\d+), (?P<start>[^,]+), (?P<min>[^,]+), (?P<max>[^}]+)\}')
_C_NUMBER = {"INFINITY": math.inf, "(-INFINITY)": -math.inf, "NAN": math.nan}


def c_number(text: str) -> float:
    text = text.strip()
    return _C_NUMBER[text] if text in _C_NUMBER else float(text)


def c_table(fmu) -> list[dict]:
    """Rows of ``fd_variables`` in ``sources/fd_model.h``, in value-reference order."""
    header = read_member(fmu, "sources/fd_model.h").decode()
    body = header[header.index("fd_variables[FD_N_VAR] = {"):]
    body = body[:body.index("};")]
    rows = [m.groupdict() for m in _ROW.finditer(body)]
    declared = int(re.search(r"#define FD_N_VAR (\d+)", header).group(1))
    assert len(rows) == declared, "fd_model.h: rows and FD_N_VAR differ"
    for vr, row in enumerate(rows):
        row["vr"] = vr
        row["flags"] = {f.strip() for f in row["flags"].split("|")} - {"0"}
        for key in ("start", "min", "max"):
            row[key] = c_number(row[key])
    return rows


def xml_variables(fmu) -> tuple[int, list[dict]]:
    """FMI version and the model variables (attributes of the element and its type child)."""
    root = ET.fromstring(read_member(fmu, "modelDescription.xml"))
    version = int(root.get("fmiVersion")[0])
    out = []
    for el in root.find("ModelVariables"):
        merged = dict(el.attrib)
        for child in el:
            merged.update(child.attrib)
        merged["type"] = el[0].tag if version == 2 else el.tag
        out.append(merged)
    return version, out


def check_agreement(fmu, interface: str) -> None:
    version, described = xml_variables(fmu)
    table = c_table(fmu)
    by_name = {row["name"]: row for row in table}
    assert len(by_name) == len(table), "duplicate names in the C table"
    # every described variable is in the table, at its value reference
    for var in described:
        name = var["name"]
        assert name in by_name, f"{name}: in modelDescription.xml, not in the binary's table"
        row = by_name[name]
        assert int(var["valueReference"]) == row["vr"], f"{name}: value reference"
        assert var["type"] in ("Real", "Float64"), f"{name}: type {var['type']}"
        if "start" in var:
            assert float(var["start"]) == row["start"], (
                f"{name}: start {var['start']} in the description, {row['start']!r} in the binary")
        low = row["min"]
        if "FD_MIN_EXCLUSIVE" in row["flags"]:
            low = math.nextafter(low, math.inf)
        assert float(var.get("min", "-inf")) == low, f"{name}: min"
        assert float(var.get("max", "inf")) == row["max"], f"{name}: max"
        kind = row["kind"]
        causality = var.get("causality", "local")
        expected = {"FD_PARAMETER": "parameter", "FD_INPUT": "input", "FD_OUTPUT_CONT": "output",
                    "FD_OUTPUT_DISC": "output", "FD_TIME": "independent"}.get(kind, "local")
        assert causality == expected, f"{name}: causality {causality} for {kind}"
        if kind == "FD_PARAMETER":
            assert (var["variability"] == "fixed") == ("FD_FIXED" in row["flags"]), name
        if kind in ("FD_PARAMETER", "FD_INPUT", "FD_STATE"):
            assert "start" in var, f"{name}: a {kind} without a start value"
        if kind == "FD_DISCRETE_STATE":
            assert ("start" in var) == ("FD_SETTABLE" in row["flags"]), name
    # ... and every row of the table is described (FMI 2 leaves the time out; event indicators
    # are not variables; a Co-Simulation FMU does not describe the held voltage Model Exchange
    # integrates as a state)
    described_names = {v["name"] for v in described}
    hidden = {"FD_INDICATOR"} | ({"FD_HELD", "FD_HELD_DERIVATIVE"} if interface == "cs" else set())
    missing = [row["name"] for row in table if row["name"] not in described_names
               and row["kind"] not in hidden and not (version == 2 and row["name"] == TIME_NAME)]
    assert missing == [], f"in the binary's table but not described: {missing}"


@pytest.mark.parametrize(("kind", "version", "interface", "timing", "config"), PARAMS)
def test_c_table_agrees_with_the_model_description(export, kind, version, interface, timing,
                                                   config):
    fmu = export(kind, version, interface, timing, CONFIGS[config])
    check_agreement(fmu, interface)
    if config == "drive":   # the drive's limit is in the table, where the loop uses it
        rows = {row["name"]: row for row in c_table(fmu)}
        assert rows["u_max"]["start"] == 12.0 and rows["u_max"]["kind"] == "FD_PARAMETER"


def test_toy_c_table_agrees_with_the_model_description(toy_fmu):
    check_agreement(toy_fmu, "me")


def test_the_comparison_sees_a_wrong_start_value(export, tmp_path):
    """The check itself: a C table whose noise_seed start differs from the XML is refused."""
    import zipfile

    original = export("closed-loop", 2, "cs")
    forged = tmp_path / "forged.fmu"
    with zipfile.ZipFile(original) as src, zipfile.ZipFile(forged, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "sources/fd_model.h":
                text = data.decode()
                assert text.count('{"noise_seed", ') == 1
                data = re.sub(r'(\{"noise_seed", FD_PARAMETER, [^,]+, \d+, )([^,]+)',
                              lambda m: m.group(1) + "2010.0", text).encode()
            dst.writestr(item, data)
    with pytest.raises(AssertionError, match="noise_seed: start 2009.0 in the description, "
                                             "2010.0 in the binary"):
        check_agreement(forged, "cs")
