"""One vocabulary, one message: every table of keys the toolkit reads -- the config sections, each
built-in law's parameter table, the uncertainty spec, the tune spec, the command line's options,
the batch engine's options, the check's criteria -- states its rules in ``schema.RULES``, and a
bad value of each rule reads ``<where>: <rule sentence>, got <value>``, both from
:func:`flexdesign.schema.check` and from the real entry point that reads the table."""

from __future__ import annotations

import math
from dataclasses import fields, is_dataclass

import pytest

from flexdesign import cli, options
from flexdesign.analysis import tune
from flexdesign.analysis.check import check_stability
from flexdesign.batch import BatchOptions
from flexdesign.controllers import get_law
from flexdesign.controllers.loader import LAWS
from flexdesign.errors import ParameterError
from flexdesign.fmu.inputs import INPUTS as FMU_INPUTS
from flexdesign.params import _SECTIONS, load_preset
from flexdesign.schema import (
    CHECK_CRITERIA,
    DURATION,
    INTEGER_RULES,
    NUMERIC_RULES,
    RULES,
    FieldInfo,
    check,
    from_text,
    rule_text,
    shown,
)
from flexdesign.uncertainty import SPEC_KEYS as UNCERTAINTY_KEYS
from flexdesign.uncertainty import nest_overrides, parse_uncertainty

BASE = load_preset()


def _infos(cls: type) -> dict[str, FieldInfo]:
    if not is_dataclass(cls):  # the [controller] section: the law's table
        return {}
    return {f.name: f.metadata["info"] for f in fields(cls) if "info" in f.metadata}


def _schemas() -> dict[str, dict[str, FieldInfo]]:
    """Every table of keys, by its name: where -> FieldInfo."""
    out = {f"config [{s}]": {f"{s}.{k}": v for k, v in _infos(cls).items()}
           for s, cls in _SECTIONS.items() if _infos(cls)}
    for name in LAWS:
        if get_law(name).parameters:  # open_loop has no keys
            out[f"law {name}"] = {f"controller.{p.key}": p.info for p in get_law(name).parameters}
    out["uncertainty spec"] = dict(UNCERTAINTY_KEYS)
    out["tune spec"] = dict(tune.SPEC_KEYS)
    out["command line"] = {"--" + k.replace("_", "-"): v for k, v in options.RULES_OF.items()}
    out["BatchOptions"] = _infos(BatchOptions)
    out["check criteria"] = dict(CHECK_CRITERIA)
    out["FMU inputs"] = dict(FMU_INPUTS)
    return out


SCHEMAS = _schemas()
ENTRIES = [(where, info) for table in SCHEMAS.values() for where, info in table.items()]


def _bad(info: FieldInfo):
    """A value that breaks ``info``'s rule (by its range, not by its type)."""
    if info.rule in INTEGER_RULES:
        return (1 if info.rule == "count" else 0) - 1 if info.min_count is None else info.min_count - 1
    return {"positive": -1.0, "nonnegative": -1.0, "any": math.inf, "ratio": 1.0, "fraction": 0.0,
            "probability": 1.5, "positive_or_inf": 0.0, "choice": "qqq", "bool": 1,
            "names": "a,,b", "path": 1.0}[info.rule]


def test_every_table_is_walked():
    assert {"config [plant]", "config [link]", "config [sensors]", "law adaptive", "law lqg",
            "law pd_strain", "uncertainty spec", "tune spec", "command line", "BatchOptions",
            "check criteria", "FMU inputs"} <= set(SCHEMAS)
    assert all(SCHEMAS.values())
    assert len(ENTRIES) > 100


@pytest.mark.parametrize("where, info", ENTRIES, ids=[w for w, _ in ENTRIES])
def test_each_rule_is_in_the_vocabulary_and_a_bad_value_reads_the_one_shape(where, info):
    assert info.rule in RULES
    if info.rule == "choice":
        assert info.choices
    sentence = rule_text(info)
    assert sentence.startswith("must ")
    bad = _bad(info)
    with pytest.raises(ParameterError) as exc:
        check(where, info, bad)
    assert str(exc.value) == f"{where}: {sentence}, got {shown(bad)}"
    if info.rule in NUMERIC_RULES:  # a wrong type: the same shape, the sentence of a number
        with pytest.raises(ParameterError, match=rf"^{where}: must be a number, got 'x'$"):
            check(where, info, "x")


def test_a_value_within_the_rule_passes_and_is_normalised():
    assert check("k", FieldInfo("", "", "positive"), 2) == 2.0
    assert isinstance(check("k", FieldInfo("", "", "positive"), 2), float)
    assert check("k", FieldInfo("", "", "names"), " a, b") == ["a", "b"]
    assert check("k", FieldInfo("", "", "count", max_count=3), 3) == 3
    assert check("k", FieldInfo("", "", "ratio", optional=True), math.nan) != 0  # NaN: not set
    assert from_text(FieldInfo("", "", "seed"), "0") == 0
    with pytest.raises(ParameterError, match=r"^must be an integer >= 0, got 1\.5$"):
        from_text(FieldInfo("", "", "seed"), "1.5")
    with pytest.raises(ValueError, match="rule 'sometimes' is not one of"):
        rule_text(FieldInfo("", "", "sometimes"))


# -- the same message from the entry points -------------------------------------------------------

def _text(value) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


@pytest.mark.parametrize("dest", sorted(options.RULES_OF))
def test_every_command_line_rule_reads_the_shape_at_the_option(dest, capsys):
    info, flag = options.RULES_OF[dest], "--" + dest.replace("_", "-")
    parser = cli._build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    command = next(c for c, p in sub.choices.items()
                   if any(flag in a.option_strings for a in p._actions))
    bad = _text(_bad(info))
    with pytest.raises(SystemExit) as stop:
        parser.parse_args([command, flag, bad])
    assert stop.value.code == options.EXIT_BAD_INPUT
    assert f"error: {flag}: {rule_text(info)}, got {bad}\n" in capsys.readouterr().err


@pytest.mark.parametrize("name", sorted(_infos(BatchOptions)))
def test_every_batch_option_reads_the_shape(name):
    info = _infos(BatchOptions)[name]
    with pytest.raises(ParameterError) as exc:
        BatchOptions(**{name: _bad(info)})
    assert str(exc.value) == f"{name}: {rule_text(info)}, got {shown(_bad(info))}"


@pytest.mark.parametrize("where", sorted(w for t, s in SCHEMAS.items() if t.startswith("config")
                                         for w in s))
def test_every_config_key_reads_the_shape(where):
    info = next(s[where] for s in SCHEMAS.values() if where in s)
    with pytest.raises(ParameterError) as exc:
        BASE.with_overrides(nest_overrides({where: _bad(info)}))
    assert f"{where}: {rule_text(info)}, got {shown(_bad(info))}" in str(exc.value)


@pytest.mark.parametrize("law, key", [(n, p.key) for n in ("adaptive", "pd_strain", "lqg")
                                      for p in get_law(n).parameters if not p.designed])
def test_every_law_parameter_reads_the_shape(law, key):
    info = next(p.info for p in get_law(law).parameters if p.key == key)
    base = BASE.with_overrides({"controller": {"law": law}})
    with pytest.raises(ParameterError) as exc:
        base.with_overrides(nest_overrides({f"controller.{key}": _bad(info)}))
    assert f"controller.{key}: {rule_text(info)}, got {shown(_bad(info))}" in str(exc.value)


@pytest.mark.parametrize("key", sorted(CHECK_CRITERIA))
def test_every_check_criterion_reads_the_shape(key):
    info = CHECK_CRITERIA[key]
    with pytest.raises(ParameterError) as exc:
        check_stability(BASE, **{key: _bad(info)})
    assert str(exc.value) == f"{key}: {rule_text(info)}, got {shown(_bad(info))}"


_DIST = {"distribution": "normal", "std": 0.1, "low": 0.5, "high": 1.5, "relative": True}
_LOGNORMAL = {"distribution": "lognormal", "sigma": 0.1, "low": 0.5, "high": 1.5, "relative": True}


@pytest.mark.parametrize("key", sorted(UNCERTAINTY_KEYS))
def test_every_uncertainty_key_reads_the_shape(key):
    info = UNCERTAINTY_KEYS[key]
    top = key in ("runs", "seed", "noise")
    dist = (_LOGNORMAL if key in ("median", "sigma") else _DIST) | ({} if top else {key: _bad(info)})
    spec = {"plant": {"F_C": dist}} | ({key: _bad(info)} if top else {})
    where = f"spec: {key}" if top else f"spec: plant.F_C.{key}"
    with pytest.raises(ParameterError) as exc:
        parse_uncertainty(spec, BASE, source="spec")
    assert str(exc.value) == f"{where}: {rule_text(info)}, got {shown(_bad(info))}"


_SPEC = {"variables": {"controller": {"k": {}}}, "objective": {"weights": {"u_peak_V": 1.0}},
         "budget": 20, "population": 10}


@pytest.mark.parametrize("key", sorted(k for k in tune.SPEC_KEYS if "." not in k
                                       or k.startswith("constraints.") and k.count(".") == 1))
def test_every_tune_spec_key_reads_the_shape(key):
    info = tune.SPEC_KEYS[key]
    section, _, name = key.rpartition(".")
    spec = _SPEC | ({section: {name: _bad(info)}} if section else {key: _bad(info)})
    with pytest.raises(ParameterError) as exc:
        tune.parse_tune_spec(spec, BASE, source="t.toml")
    assert str(exc.value) == f"t.toml: {key}: {rule_text(info)}, got {shown(_bad(info))}"


def _fmu_entry_points(tmp) -> dict:
    """Each FMU input -> (what the message names, a call of the function that reads it); every
    call fails on the bad value before it reads a file or builds anything."""
    from flexdesign.fmu import cosim, export, fmusim, fuzz, ssp, standalone, stress, validate

    fmu = tmp / "x.fmu"
    kind = export.export_kind
    run = validate.simulate_fmu_file
    return {
        "kind": ("kind", lambda v: kind(v, BASE, fmu)),
        "fmi_version": ("fmi_version", lambda v: kind("plant", BASE, fmu, fmi_version=v)),
        "interface": ("interface", lambda v: kind("plant", BASE, fmu, interface=v)),
        "timing": ("timing", lambda v: kind("closed-loop", BASE, fmu, timing=v)),
        "platforms": ("platforms", lambda v: kind("plant", BASE, fmu, platforms=v)),
        "reference_duration": ("reference_duration",
                               lambda v: kind("plant", BASE, fmu, reference_duration=v)),
        "real": ("real", lambda v: standalone.export_c(BASE, tmp / "c", real=v)),
        "path": ("path", lambda v: export.export_model(None, v, variant=export.Variant(),
                                                       stop_time=1.0)),
        "ssp_path": ("out", lambda v: ssp.export_ssp(BASE, v)),
        "stop_time": ("stop_time", lambda v: ssp.export_ssp(BASE, tmp / "x.ssp", stop_time=v)),
        "duration": ("duration", lambda v: validate.validate_against_simulation(fmu, BASE,
                                                                                duration=v)),
        "output_interval": ("output_interval", lambda v: run(fmu, duration=1.0, output_interval=v)),
        "solver": ("solver", lambda v: run(fmu, duration=1.0, output_interval=0.1, solver=v)),
        "step_size": ("step_size", lambda v: run(fmu, duration=1.0, output_interval=0.1,
                                                 solver="Euler", step_size=v)),
        "tolerance.atol": ("tolerance.atol", lambda v: validate.Tolerance(atol=v, rtol=1.0)),
        "tolerance.rtol": ("tolerance.rtol", lambda v: validate.Tolerance(atol=1.0, rtol=v)),
        "step": ("step", lambda v: cosim.run_cs_master({}, (), duration=1.0, step=v)),
        "order": ("order", lambda v: cosim.run_cs_master({}, (), duration=1.0, step=1e-3, order=v)),
        "fmusim.solver": ("solver", lambda v: fmusim.Fmusim(tmp, solver=v)),
        "fmusim.tolerance": ("tolerance", lambda v: fmusim.Fmusim(tmp, tolerance=v)),
        "relative_tolerance": ("relative_tolerance",
                               lambda v: run(fmu, duration=1.0, output_interval=0.1,
                                             relative_tolerance=v)),
        "calls": ("calls", lambda v: fuzz.fuzz_fmu(fmu, calls=v)),
        "seed": ("seed", lambda v: fuzz.fuzz_fmu(fmu, seed=v)),
        "timeout": ("timeout", lambda v: fuzz.fuzz_fmu(fmu, timeout=v)),
        "cycles": ("cycles", lambda v: stress.instance_cycles(fmu, cycles=v)),
        "warmup": ("warmup", lambda v: stress.instance_cycles(fmu, warmup=v)),
    }


@pytest.mark.parametrize("key", sorted(FMU_INPUTS))
def test_every_fmu_input_reads_the_shape(key, tmp_path):
    """A bad value of each FMU input, given to the function that reads it, is refused with the
    key's rule: ``<key>: <rule sentence>, got <value>``, an FmuInputError (exit 2)."""
    from flexdesign.fmu.errors import FmuInputError

    entry = _fmu_entry_points(tmp_path)
    assert set(entry) == set(FMU_INPUTS)
    where, call = entry[key]
    info = FMU_INPUTS[key]
    bad = str((tmp_path / "x.zip").resolve()) if info.rule == "path" else _bad(info)
    with pytest.raises(FmuInputError) as exc:
        call(bad)
    assert str(exc.value) == f"{where}: {rule_text(info)}, got {shown(bad)}"
    assert list(tmp_path.iterdir()) == []  # refused before anything is written


@pytest.mark.parametrize("call, message", [
    (lambda: check("kind", FMU_INPUTS["kind"], "closed_loop"),
     "kind: must be one of closed-loop, plant, controller, got 'closed_loop' (did you mean "
     "'closed-loop'?)"),
    (lambda: check("platforms", FMU_INPUTS["platforms"], "x86_64-linx"),
     "platforms: must be one of x86_64-linux, x86_64-windows, aarch64-linux, x86_64-darwin, "
     "aarch64-darwin, native, all, got 'x86_64-linx' (did you mean 'x86_64-linux'?)"),
    (lambda: check("fmi_version", FMU_INPUTS["fmi_version"], 2.0),
     "fmi_version: must be one of 2, 3, got 2.0"),
    (lambda: from_text(FMU_INPUTS["interface"], "mex"),
     "must be one of cs, me, got mex (did you mean 'me'?)"),
])
def test_an_unknown_choice_gets_the_closest_one_and_a_choice_keeps_its_type(call, message):
    with pytest.raises(ParameterError) as exc:
        call()
    assert str(exc.value) == message
    assert from_text(FMU_INPUTS["fmi_version"], "3") == 3  # an integer choice from its text
    assert check("fmi_version", FMU_INPUTS["fmi_version"], 3) == 3


def test_the_rules_between_two_fmu_arguments_read_the_same_shape(tmp_path):
    """A duration that is no whole number of steps, an output interval past the duration, ...:
    ``<key>: <sentence naming the other>, got <value>``, before any file is read."""
    from flexdesign.fmu import cosim, stress, validate
    from flexdesign.fmu.errors import FmuInputError

    fmu = tmp_path / "x.fmu"
    cases = [
        (lambda: cosim.run_cs_master({}, (), duration=0.0105, step=1e-3),
         "duration: must be a multiple of step 0.001, got 0.0105"),
        (lambda: cosim.run_cs_master({"plant": fmu}, (), duration=0.01, step=1e-3,
                                     sequence=["plnt"]),
         "sequence: must name each of ['plant'] once, got ['plnt']"),
        (lambda: validate.simulate_fmu_file(fmu, duration=1.0, output_interval=2.0),
         "output_interval: must not exceed duration 1, got 2"),
        (lambda: validate.Tolerance(), "tolerance: atol and rtol must not both be 0"),
        (lambda: stress.instance_cycles(fmu, cycles=20, warmup=20),
         "cycles: must exceed warmup 20, got 20"),
        (lambda: stress.run_instances(fmu, [{}], duration=1e-4, step=1e-3),
         "duration: must be >= step 0.001, got 0.0001"),
        (lambda: stress.run_instances(fmu, [], duration=1.0, step=1e-3),
         "start_values: must give the start values of at least one instance, got []"),
    ]
    for call, message in cases:
        with pytest.raises(FmuInputError) as exc:
            call()
        assert str(exc.value) == message
    assert list(tmp_path.iterdir()) == []


def test_the_duration_rule_is_one():
    assert options.RULES_OF["duration"] is DURATION is _infos(BatchOptions)["duration"]
    assert tune.SPEC_KEYS["duration"] is DURATION
    assert {options.RULES_OF[k] for k in ("min_phase_margin", "min_gain_margin", "delay_samples",
                                          "max_modes")} == set(CHECK_CRITERIA.values())


def test_a_structural_none_is_declared_once_and_out_of_range_where_its_part_is_in():
    """drive.tau_e = 0 (no lag) and sensors.gauge_filter_hz = 0 (no filter) are the keys'
    ``off`` values: they decide the structure, and where the part is in the model (a symbol of
    it, a parameter of its FMU) the range is open at 0 (a lag of time constant 0 divides by
    zero); the other keys' ranges stay as their rules say."""
    from flexdesign.params import DriveParams, SensorParams, field_info, load_params
    from flexdesign.plant import build_plant

    for cls, key in ((DriveParams, "tau_e"), (SensorParams, "gauge_filter_hz")):
        info = field_info(cls, key)
        assert info.off == 0.0 and info.rule == "nonnegative" and not info.min_exclusive
        assert info.min_exclusive_when_on and not info.switched_on(0.0) and info.switched_on(1e-9)
    base = load_params(None)
    assert not {"tau_e", "gauge_filter_hz"} & {v.name for v in build_plant(base).parameter_variables()}
    hardware = base.with_overrides({"drive": {"tau_e": 1e-3, "u_max": 12.0},
                                    "sensors": {"gauge_filter_hz": 1000.0}})
    plant = build_plant(hardware)
    assert plant.drive_lag and plant.gauge_filter
    table = {v.name: v for v in plant.parameter_variables()}
    for key in ("tau_e", "gauge_filter_hz"):
        assert (table[key].min, table[key].min_exclusive) == (0.0, True), key
    assert (table["F_C"].min, table["F_C"].min_exclusive) == (0.0, False)   # a friction of 0 is fine
