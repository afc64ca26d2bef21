"""Modes read from a simulated rig log against the model's: the FRF cross-check of `identify`.

An open-loop log of the configured arm (the plant's own CasADi step, ``sampled_loop(...).parts``,
RK4 sub-steps, mapaccum over the record) driven by a random-phase multisine voltage on top of a
slow square wave that keeps the hub sliding; the encoder quantises the angle and the gauge adds
its configured noise.  From it: the Welch H1 responses u -> theta_dot and u -> w''(0)
(``flexdesign.analysis.frf``), the modes read from u -> w''(0) by the local second-order fit and
by the half-power bandwidth, against the poles of the model linearised at a steady slide (the
free-hub modes damped by the viscous friction F_V; the clamped-hub frequencies of the preset are
2.5 and 36.2 Hz).  The baseline is the plain simulation of the same log, timed in the same run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
from scipy import signal

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _record import Record  # noqa: E402

from flexdesign.analysis.frf import (  # noqa: E402
    arm_frf,
    estimate_frf,
    frf_plot,
    modal_estimates,
    model_frf,
    model_modes,
)
from flexdesign.analysis.residuals import whiteness  # noqa: E402
from flexdesign.closedloop import sampled_loop  # noqa: E402
from flexdesign.frequencies import natural_frequencies  # noqa: E402
from flexdesign.params import ParameterSet, load_params  # noqa: E402


def excitation(t: np.ndarray, *, square_v: float, square_period: float, rms_v: float,
               band: tuple[float, float], seed: int) -> np.ndarray:
    """Square wave (edges through a 2nd-order 0.5 Hz low-pass) plus a random-phase multisine
    whose lines are the harmonics of the whole record, ``rms_v`` RMS over ``band``."""
    fs = 1 / (t[1] - t[0])
    rng = np.random.default_rng(seed)
    sq = square_v * np.sign(np.sin(2 * np.pi * t / square_period) + 1e-12)
    sq = signal.lfilter(*signal.butter(2, 0.5, fs=fs), sq)
    df = 1 / (t.size / fs)
    lines = np.arange(np.ceil(band[0] / df), np.floor(band[1] / df) + 1) * df
    spectrum = np.zeros(t.size // 2 + 1, complex)
    spectrum[np.rint(lines / df).astype(int)] = np.exp(2j * np.pi * rng.random(lines.size))
    ms = np.fft.irfft(spectrum, n=t.size)
    return sq + rms_v * ms / ms.std()


def open_loop_log(params: ParameterSet, u: np.ndarray, *, seed: int) -> dict[str, np.ndarray]:
    """theta (encoder-quantised) and w0pp (with the gauge noise) of the plant driven by ``u``
    (one value per sample, held)."""
    loop = sampled_loop(params, ideal=True)
    parts, n, h, m = loop.parts, loop.n_plant, loop.period, loop.substeps
    xp, uu, p = ca.SX.sym("xp", n), ca.SX.sym("u"), ca.SX.sym("p", len(loop.parameters))
    x = xp
    for _ in range(m):
        x = parts.substep(x, uu, 0.0, p, h / m)
    step = ca.Function("sample", [xp, uu, p], [x, parts.measure(xp, p)])
    _, y = step.mapaccum("record", u.size)(loop.x0[:n], u[None, :], loop.p0)
    y = np.array(y)
    res = params.sensors.encoder_resolution
    rng = np.random.default_rng(seed)
    return {"theta": res * np.floor(y[0] / res + 0.5),
            "w0pp": y[2] + rng.normal(0.0, params.sensors.strain_noise_std, u.size),
            "theta_true": y[0], "theta_dot_true": y[1], "w0pp_true": y[2]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None, help="config TOML (default: the preset)")
    ap.add_argument("--duration", type=float, default=60.0, help="log length, s (default 60)")
    ap.add_argument("--seeds", type=int, default=10, help="logs (multisine phases, noise) (10)")
    ap.add_argument("--square", type=float, default=8.0, help="square-wave amplitude, V (8)")
    ap.add_argument("--period", type=float, default=20.0, help="square-wave period, s (20)")
    ap.add_argument("--rms", type=float, default=3.0, help="multisine RMS, V (3)")
    ap.add_argument("--plot", default=None, help="folder for the Bode plots of the first log")
    args = ap.parse_args(argv)
    params = load_params(args.config)
    rec = Record("frf", __doc__)
    fs = params.sensors.sample_rate
    t = np.arange(int(round(args.duration * fs))) / fs
    truth = model_modes(params)[:2]
    nf = natural_frequencies(params)
    rec.line("model: clamped hub " + ", ".join(f"{v:.3f}" for v in nf.clamped_exact[:2])
             + " Hz; free hub " + ", ".join(f"{v:.3f}" for v in nf.free_exact[:2])
             + " Hz; sliding model (poles) " + ", ".join(
                 f"{m.frequency_hz:.3f} Hz zeta {m.damping:.4f}" for m in truth))
    rec.line(f"log {args.duration:g} s at {fs:g} Hz; square {args.square:g} V period "
             f"{args.period:g} s; multisine {args.rms:g} V RMS over 0.5-80 Hz; {args.seeds} seeds")
    rec.table(["seed", "mode", "model f_n [Hz]", "fit f_n [Hz]", "fit zeta (model)",
               "half-power f_n", "half-power zeta"], title="modes from u -> w0pp")
    err: dict[str, list[float]] = {"f1": [], "z1": [], "f2": [], "z2": []}
    err_hp: dict[str, list[float]] = {"f1": [], "z1": [], "f2": [], "z2": []}
    vel: dict[str, list[float]] = {"j_omega": [], "central_difference": []}
    white: dict[str, list[tuple[float, float, float]]] = {"theta": [], "w0pp": []}
    searched: list[bool] = []  # the search without bands found the two modes and nothing else
    sim_s = est_s = 0.0
    for seed in range(args.seeds):
        u = excitation(t, square_v=args.square, square_period=args.period, rms_v=args.rms,
                       band=(0.5, 80.0), seed=seed)
        t0 = time.perf_counter()
        log = open_loop_log(params, u, seed=seed)
        t1 = time.perf_counter()
        est = arm_frf(t, u, theta=log["theta"], w0pp=log["w0pp"])
        # the residuals of the true model: the encoder's quantisation, the gauge's noise
        for name in white:
            w = whiteness(log[name] - log[f"{name}_true"])
            white[name].append((w.p_value, float(w.autocorrelation[1]), w.outside))
        fit = modal_estimates(est["w0pp"], bands=[(2.0, 6.0), (30.0, 45.0)])
        hp = modal_estimates(est["w0pp"], bands=[(2.0, 6.0), (30.0, 45.0)], method="half_power")
        auto = modal_estimates(est["w0pp"])
        searched.append(len(auto) == 2 and all(
            abs(a.frequency_hz / m.frequency_hz - 1) < 0.05 for a, m in zip(auto, truth, strict=True)))
        rec.line(f"seed {seed} search without bands: " + ", ".join(
            f"{m.frequency_hz:.2f} Hz (zeta {m.damping:.4f})" for m in auto))
        est_s += time.perf_counter() - t1
        sim_s += t1 - t0
        for i, (mt, mf, mh) in enumerate(zip(truth, fit, hp, strict=True)):
            err[f"f{i + 1}"].append(mf.frequency_hz / mt.frequency_hz - 1)
            err[f"z{i + 1}"].append(mf.damping / mt.damping - 1)
            err_hp[f"f{i + 1}"].append(mh.frequency_hz / mt.frequency_hz - 1)
            err_hp[f"z{i + 1}"].append(mh.damping / mt.damping - 1)
            rec.row([str(seed), str(i + 1), f"{mt.frequency_hz:.3f}",
                     f"{mf.frequency_hz:.3f} +- {mf.frequency_std_hz:.3f}",
                     f"{mf.damping:.4f} +- {mf.damping_std:.4f} ({mt.damping:.4f})",
                     f"{mh.frequency_hz:.3f}", f"{mh.damping:.4f}"])
        if seed == 0 and args.plot:
            from flexdesign.plots import save_figure
            out = Path(args.plot)
            out.mkdir(parents=True, exist_ok=True)
            for name, e in est.items():
                hm = model_frf(params, e.f, output=name, sample_time=1 / fs)
                save_figure(frf_plot(e, models={"model (sliding)": hm},
                                     modal=fit if name == "w0pp" else ()), out / f"frf_{name}.png")
        # theta_dot two ways (j omega times u -> theta, and a central difference of the log):
        # their gain against the sampled model over 40-80 Hz
        hi = (est["theta_dot"].f > 40) & (est["theta_dot"].f < 80)
        hm = model_frf(params, est["theta_dot"].f[hi], output="theta_dot", sample_time=1 / fs)
        diff = estimate_frf(t, u, np.gradient(log["theta"], 1 / fs), output="theta_dot")
        for key, h in (("j_omega", est["theta_dot"].H[hi]), ("central_difference", diff.H[hi])):
            vel[key].append(float(np.mean(np.abs(h / hm) - 1)))
        sel = (est["theta_dot"].f > 1) & (est["theta_dot"].f < 60)
        for name, e in est.items():
            hm = model_frf(params, e.f[sel], output=name, sample_time=1 / fs)
            rel = np.abs(e.H[sel] / hm - 1)
            rec.line(f"seed {seed} u -> {name}: |H/H_model - 1| over 1-60 Hz median "
                     f"{np.median(rel):.3f}, 90th percentile {np.percentile(rel, 90):.3f}; "
                     f"median coherence {np.median(e.coherence[sel]):.3f}")
    for method, errors in (("fit", err), ("half_power", err_hp)):
        for key, values in errors.items():
            v = np.abs(values)
            rec.figure(f"max_rel_error_{key}_{method}", float(v.max()),
                       f"{v.max():.4f} (mean {np.mean(values):+.4f})")
    for key, values in vel.items():
        rec.figure(f"theta_dot_gain_error_40_80hz_{key}", float(np.mean(values)),
                   f"{np.mean(values):+.4f} (mean of |H| / |H_model| - 1 over the band and the "
                   "seeds)")
    for name, values in white.items():
        v = np.array(values)
        rec.figure(f"true_model_{name}_residual_white_fraction", float(np.mean(v[:, 0] > 0.05)),
                   f"{np.mean(v[:, 0] > 0.05):.2f} of the logs white (Ljung-Box p > 0.05, 25 "
                   f"lags); median p {np.median(v[:, 0]):.3g}, r_1 {np.median(v[:, 1]):+.4f}, "
                   f"{np.median(v[:, 2]):.0%} of the lags outside the band")
    rec.figure("search_without_bands_exact", float(np.mean(searched)),
               f"{sum(searched)} of {len(searched)} logs: the two modes and nothing else")
    rec.figure("simulate_s_per_log", sim_s / args.seeds, f"{sim_s / args.seeds:.2f}")
    rec.figure("estimate_s_per_log", est_s / args.seeds, f"{est_s / args.seeds:.2f}")
    rec.write()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
