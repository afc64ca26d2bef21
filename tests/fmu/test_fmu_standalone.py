"""The standalone C controller (``flexdesign export-c``, :mod:`flexdesign.fmu.standalone`): the host
build fed the readings of the in-process run reproduces its voltages bit for bit over the paper's
30 s, for every built-in law and the example user law; what the library promises (no mutable
global state, run-time parameters with range checks, reset); the errors of bad input."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from flexdesign.cli import main
from flexdesign.fmu.errors import FmuInputError
from flexdesign.fmu.standalone import LIBRARY_FILES, build_host, export_c, read_outputs, replay
from flexdesign.params import load_params
from flexdesign.simulate import simulate

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "controllers"
#: Every built-in law with feedback, and the example user law.
LAWS = {"adaptive": None, "pd_strain": EXAMPLES / "pd_strain.toml", "lqg": EXAMPLES / "lqg.toml",
        "pid_notch": EXAMPLES / "pid_notch.toml"}
DURATION = 30.0

needs_cc = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                              reason="no C compiler")


@pytest.fixture(scope="module", params=sorted(LAWS))
def exported(request, tmp_path_factory):
    """(law, params, library, the in-process run, the replay's outputs) of each law."""
    params = load_params(LAWS[request.param])
    library = export_c(params, tmp_path_factory.mktemp(request.param) / "controller-c",
                       duration=DURATION)
    exe = build_host(library.folder)
    outputs = replay(exe, library.folder / "trace.csv", library.folder / "outputs.csv")
    return request.param, params, library, simulate(params, duration=DURATION), outputs


@needs_cc
@pytest.mark.slow
def test_double_host_build_reproduces_the_run_bit_for_bit(exported):
    law, params, library, run, outputs = exported
    n = int(round(DURATION * params.sensors.sample_rate))
    assert outputs.shape[0] == n == run.t.size
    names = ["k", "u_drive", *(v.name for v in library.model.discrete_outputs)]
    # no computation delay and no drive limit in these configs: the drive gets the law's u
    assert params.sensors.computation_delay == 0
    np.testing.assert_array_equal(outputs[:, names.index("u_drive")], run["u"], err_msg=law)
    for name in ("u", "e", "theta_m", "w0pp_m"):
        np.testing.assert_array_equal(outputs[:, names.index(name)], run[name],
                                      err_msg=f"{law}: {name}")
    assert np.ptp(run["u"]) > 1.0  # the law drove the arm through the trajectory


@needs_cc
@pytest.mark.slow
def test_library_keeps_no_mutable_global_state(exported):
    """No data or bss of the library's object (only constants in rodata), as it claims."""
    _, _, library, _, _ = exported
    obj = library.folder / "lib.o"
    # -fno-pic: a position-independent object keeps its constant tables of pointers in
    # .data.rel.ro (relocated once at load, read-only after), which nm lists as data
    subprocess.run(["cc", "-std=c99", "-O2", "-fno-pic", "-c", "-o", str(obj),
                    str(library.folder / "fdc_controller.c")], check=True)
    symbols = subprocess.run(["nm", str(obj)], capture_output=True, text=True,
                             check=True).stdout
    writable = [line for line in symbols.splitlines() if re.match(r"^\S+ [bBdD] ", line)]
    assert writable == []
    text = (library.folder / "fdc_controller.c").read_text() + (library.folder / "fdc_model.c").read_text()
    assert "malloc" not in text and "printf" not in text


def test_unwritable_out_fails_before_any_work(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code = main(["export-c", "--out", str(blocker / "controller-c")])
    err = capsys.readouterr().err
    assert code == 2
    assert "--out" in err and "is a file" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_bad_precision_is_refused(tmp_path, capsys):
    code = main(["export-c", "--real", "half", "--out", str(tmp_path / "c")])
    assert code == 2
    assert "--real: must be one of double, float, got half\n" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()
    with pytest.raises(FmuInputError, match=r"^real: must be one of double, float, got 'half'$"):
        export_c(load_params(None), tmp_path / "c", real="half")


@needs_cc
def test_cli_writes_the_folder_and_make_check_passes(tmp_path, capsys):
    """The command as a user runs it (a short trace), then the folder's own `make check`."""
    out = tmp_path / "controller-c"
    assert main(["export-c", "--duration", "0.5", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "adaptive controller as standalone C (double)" in printed and "wrote" in printed
    assert sorted(p.name for p in out.iterdir()) == sorted(LIBRARY_FILES)
    header = (out / "fdc_controller.h").read_text()
    assert "int32_t encoder_count;" in header and "fdc_real Gamma_F_C;" in header
    assert "typedef double fdc_real;" in header
    assert "designed by adaptive's design step" in (out / "fdc_model.c").read_text()
    check = subprocess.run(["make", "-s", "-C", str(out), "check"], capture_output=True,
                           text=True, check=False)
    assert check.returncode == 0, check.stderr
    assert "every voltage equals reference.csv" in check.stdout
    assert read_outputs(out / "outputs.csv").shape[0] == 500


CALLBACK_LAW = '''
import casadi as ca
from flexdesign.controllers import Law, Outputs, Parameter, State


class _Gain(ca.Callback):
    def __init__(self):
        ca.Callback.__init__(self)
        self.construct("lookup_gain", {})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def eval(self, arg):
        return [2.0 * arg[0]]


GAIN = _Gain()


class Lookup(Law):
    name = "lookup"
    description = "P on the hub angle through a Python lookup table"
    time = "discrete"
    parameters = (Parameter("K_p", "V/rad", "gain", 20.0),)
    states = (State("x_i", "rad", "held"),)

    def equations(self, x, y, p):
        return Outputs(u=-p["K_p"] * GAIN(y.theta - y.theta_d), next=x)
'''


def test_a_law_without_c_code_generation_exits_2_naming_it(tmp_path, capsys):
    (tmp_path / "lookup.py").write_text(CALLBACK_LAW)
    config = tmp_path / "lookup.toml"
    config.write_text('[controller]\nlaw = "lookup.py:Lookup"\n')
    out = tmp_path / "c"
    assert main(["export-c", "--config", str(config), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "law 'lookup'" in err and "lookup_gain (CallbackInternal) has no C code generation" \
        in err and "Traceback" not in err
    assert not out.exists()
