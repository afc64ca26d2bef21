"""Sampled timing: the FMUs run the in-process digital loop -- controller at every multiple of the
period, ZOH, sensors with their noise generator, computation delay, RK4 sub-steps."""

from __future__ import annotations

import numpy as np
import pytest

from flexdesign.closedloop import sampled_loop
from flexdesign.errors import SimulationDiverged
from flexdesign.fmu.errors import FmuSimulationError
from flexdesign.fmu.validate import ME_REFINEMENT, simulate_fmu_file
from flexdesign.simulate import simulate

from .conftest import IDEAL

H = 1e-3  # sampling period of the preset [s]


def _on_samples(run, ref):
    """Indices (FMU rows, in-process samples) of the communication points on the sample grid."""
    k = np.rint(run.time / H).astype(int)
    on = (np.abs(run.time - k * H) <= 1e-12) & (k < ref.t.size)
    return np.flatnonzero(on), k[on]


@pytest.fixture(scope="module")
def in_process(params):
    """The in-process sampled loop over 30 s, ideal and realistic sensors."""
    return {True: simulate(params.with_overrides(IDEAL), duration=30.0),
            False: simulate(params, duration=30.0)}


@pytest.mark.parametrize("version, step", [(2, 1e-3), (2, 1e-2), (2, 2e-2), (3, 1e-3),
                                           (3, 1e-2)])
@pytest.mark.slow
@pytest.mark.parametrize("ideal", [True, False])
def test_cs_closed_loop_equals_in_process_loop(export, in_process, version, step, ideal):
    """30 s, communication steps that are multiples of the period: bit for bit, sensors
    (quantisation, noise generator, velocity filter) included."""
    fmu = export("closed-loop", version, "cs", overrides=IDEAL if ideal else None)
    run = simulate_fmu_file(fmu, duration=30.0, output_interval=step)
    ref = in_process[ideal]
    rows, k = _on_samples(run, ref)
    assert rows.size == int(round(30.0 / step))               # every point but t = 30 s
    assert np.max(np.abs(run["theta"][rows] - ref["theta"][k])) <= 1e-9
    np.testing.assert_array_equal(run["theta"][rows], ref["theta"][k])
    np.testing.assert_array_equal(run["u"][rows], ref["u"][k])
    np.testing.assert_array_equal(run["u_command"][rows], ref["u"][k])   # delay 0: held = u
    np.testing.assert_array_equal(run["u_applied"][rows], ref["u"][k])   # no drive limit or lag
    np.testing.assert_array_equal(run["F_C_hat"][rows], ref["F_C_hat"][k])


def _exact_between_samples(params, t_points, duration):
    """theta at arbitrary instants: the in-process loop's states at the last sample, integrated
    to the instant with the held voltage by 64 RK4 sub-steps (the exact ZOH response)."""
    loop = sampled_loop(params.with_overrides(IDEAL))
    parts, n, p = loop.parts, loop.n_plant, loop.p0
    steps = int(round(duration / H))
    acc = loop.step.mapaccum("acc", steps)
    xs, sig = acc(loop.x0, np.arange(steps) * H, np.tile(p[:, None], (1, steps)))
    states = np.hstack([loop.x0[:, None], np.asarray(xs)])
    u = np.asarray(sig)[[v.name for v in loop.signals].index("u")]   # held over each period
    out = []
    for t in t_points:
        k = int(np.floor(t / H + 1e-9))
        x = states[:n, k]
        tau = t - k * H
        for _ in range(64):
            x = np.asarray(parts.substep(x, u[k], 0.0, p, tau / 64)).ravel()
        out.append(x[0])
    return np.array(out)


@pytest.mark.slow
@pytest.mark.parametrize("step", [4e-4, 2.5e-3])
def test_cs_communication_points_inside_periods(export, params, in_process, step):
    """Steps that are not multiples of the period: the controller still updates on its grid
    (the samples stay bit-identical), the plant is integrated to the communication point."""
    duration = 3.0
    run = simulate_fmu_file(export("closed-loop", 2, "cs", overrides=IDEAL),
                            duration=duration, output_interval=step)
    ref = in_process[True]
    rows, k = _on_samples(run, ref)
    assert rows.size >= int(duration / (5 * step)) - 1
    assert np.max(np.abs(run["theta"][rows] - ref["theta"][k])) <= 1e-6
    np.testing.assert_array_equal(run["theta"][rows], ref["theta"][k])
    between = np.setdiff1d(np.arange(run.time.size), rows)
    between = between[(run.time[between] > 0.7) & (run.time[between] < 1.5)][::7]  # moving
    exact = _exact_between_samples(params, run.time[between], duration=1.6)
    assert np.max(np.abs(run["theta"][between] - exact)) <= 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("version", [2, 3])
def test_me_closed_loop_through_cvode(export, params, version):
    """Model Exchange: the controller at the time events, CVode (rtol 1e-8) integrates only the
    plant; against the in-process loop with the plant integrated 8 times finer."""
    duration = 3.0
    fmu = export("closed-loop", version, "me", overrides=IDEAL)
    run = simulate_fmu_file(fmu, duration=duration, output_interval=0.01)
    p = params.with_overrides(IDEAL)
    fine = simulate(p, duration=duration, substeps=sampled_loop(p).substeps * ME_REFINEMENT)
    rows, k = _on_samples(run, fine)
    assert rows.size == int(round(duration / 0.01))
    assert np.max(np.abs(run["theta"][rows] - fine["theta"][k])) <= 1e-5
    np.testing.assert_array_equal(run["theta_d"][rows], fine["theta_d"][k])


@pytest.mark.slow
def test_noise_same_seed_same_output_across_versions_and_interfaces(export, params):
    """One generator (MRG32k3a inside the step) serves simulate and every FMU: until the hub
    breaks away (0.53 s with these sensors) the plant rests, so even ME and CS see the same
    measurements and their noisy voltages agree sample for sample; another seed gives other
    noise."""
    t_end = 0.5
    runs = {(v, i): simulate_fmu_file(export("closed-loop", v, i), duration=t_end,
                                      output_interval=0.01 if i == "me" else 1e-3)
            for v in (2, 3) for i in ("cs", "me")}
    ref = simulate(params, duration=t_end)
    for run in runs.values():
        rows, k = _on_samples(run, ref)
        np.testing.assert_array_equal(run["u"][rows], ref["u"][k])
    other = simulate_fmu_file(export("closed-loop", 2, "cs"), duration=t_end,
                              output_interval=1e-3, start_values={"noise_seed": 7.0})
    assert np.max(np.abs(other["u"] - runs[(2, "cs")]["u"])) > 1e-3
    np.testing.assert_array_equal(
        other["u"], simulate_fmu_file(export("closed-loop", 2, "cs"), duration=t_end,
                                      output_interval=1e-3,
                                      start_values={"noise_seed": 7.0})["u"])


@pytest.mark.slow
@pytest.mark.parametrize("version", [2, 3])
def test_delay_one_diverges_when_the_in_process_loop_does(export, params, version):
    """Paper gains with one sample of computation delay: unstable (as analysis predicts); the
    FMU stops with an error status at the in-process divergence time and logs why."""
    delayed = {"sensors": {"computation_delay": 1}}
    with pytest.raises(SimulationDiverged) as in_process:
        simulate(params.with_overrides(delayed), duration=2.0)
    with pytest.raises(FmuSimulationError, match="status 3") as info:
        simulate_fmu_file(export("closed-loop", version, "cs", overrides=delayed),
                          duration=2.0, output_interval=1e-3)
    assert str(in_process.value) in info.value.messages[-1]
    assert f"t = {in_process.value.time:.4f} s" in info.value.messages[-1]
    assert 0.8 < in_process.value.time < 0.9


def test_controller_rejects_a_step_that_is_not_the_period(export):
    with pytest.raises(FmuSimulationError) as info:
        simulate_fmu_file(export("controller", 2, "cs"), duration=0.1, output_interval=2e-3)
    assert any("not the sampling period" in m for m in info.value.messages)


@pytest.mark.slow
def test_controller_outputs_one_step_later(export, params):
    """The update from the inputs at t_k is an output at t_(k+1) (CS) and at t_k (ME)."""
    from flexdesign.fmu.export import kind_model
    from flexdesign.fmu.reference import excitation, sampled_reference

    model, loop = kind_model("controller", params)
    inputs = excitation("controller", model)
    me = sampled_reference(model, loop, loop.p0, duration=0.5, inputs=inputs, interface="me")
    cs = simulate_fmu_file(export("controller", 3, "cs"), duration=0.5, output_interval=H,
                           start_values=inputs)
    np.testing.assert_allclose(cs["u_command"][1:], me.outputs["u_command"][:-1], rtol=0,
                               atol=1e-12)
    assert cs["u_command"][0] == 0.0
