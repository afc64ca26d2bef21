"""Defaults shared by several commands and library functions, each typed here and nowhere else.

Library functions take these as their keyword defaults; the command line's options default to
``None`` and leave the value to the library (their help text quotes the values from here).
"""

from __future__ import annotations

import math

__all__ = [
    "DURATION_S",
    "MIN_PHASE_MARGIN_DEG",
    "MIN_GAIN_MARGIN_DB",
    "DELAY_SAMPLES",
    "MAX_CHECK_MODES",
    "POINT_VOLTAGE_BOUND_V",
    "POINT_EQUILIBRIUM_TOLERANCE",
    "TUNE_MIN_POPULATION",
    "TUNE_RANGE_FACTOR",
    "OUT_DIR",
    "FMI_VERSION",
    "FMU_INTERFACE",
    "FMU_TIMING",
    "C_REAL",
    "COMPARE_LAWS",
    "UNCERTAINTY_RUNS",
    "UNCERTAINTY_SEED",
    "IDENTIFY_INTERVAL_S",
    "IDENTIFY_WINDOWS_S",
    "IDENTIFY_SCREEN_S",
    "IDENTIFY_REGULARISATION",
    "IDENTIFY_MAX_ITERATIONS",
    "IDENTIFY_MAX_RELATIVE_ERROR",
    "IDENTIFY_RESTARTS",
    "IDENTIFY_RESTART_SPREAD",
    "IDENTIFY_MAX_DEFECT",
    "IDENTIFY_MAX_REFINEMENTS",
    "IDENTIFY_SETTLED",
    "FRF_SEGMENT_S",
    "FRF_MIN_COHERENCE",
    "FRF_SLIDING_VELOCITY",
    "WHITENESS_LAGS",
    "WHITENESS_ALPHA",
    "EXCITE_BAND_LOW_HZ",
    "EXCITE_BAND_MODE_FACTOR",
    "EXCITE_AMPLITUDE_BREAKAWAY_FRACTION",
    "EXCITE_REFERENCE_AMPLITUDE_RAD",
    "EXCITE_REVERSAL_PERIOD_S",
    "EXCITE_BREAKAWAY_FACTOR",
    "EXCITE_ANGLE_RANGE_RAD",
    "EXCITE_MODE",
    "EXCITE_KEYS",
]

#: Simulated time of one run, s: the paper's 30 s experiment (reproduce, studies, FMU references).
DURATION_S = 30.0
#: Required phase margin of the stability check, deg (the classic 30 deg of a robust single loop).
MIN_PHASE_MARGIN_DEG = 30.0
#: Required |gain margin| of the stability check, dB (a factor of 2).
MIN_GAIN_MARGIN_DB = 6.0
#: Computation delay of the check's sampled loop, samples (the digital controller's output is
#: applied one sample after the measurement it is computed from).
DELAY_SAMPLES = 1
#: Cap of the check's convergence study in the number of assumed modes (the model allows up to
#: :data:`flexdesign.params.MAX_MODES`).
MAX_CHECK_MODES = 8
#: Plausibility bound of the law's voltage at an operating point of the check when the drive has
#: no limit (``drive.u_max = inf``), V: about 150 times the preset's Coulomb friction torque
#: (5.47 V); a voltage beyond it is a fault of the law, not an operating point.
POINT_VOLTAGE_BOUND_V = 1000.0
#: Relative tolerance of the check's dwell as an equilibrium of the loop: the law's voltage there
#: within this fraction of the holding voltage (at least of 1 V), and each law state's change over
#: one sample within this fraction of its value (at least of 1 in its unit).
POINT_EQUILIBRIUM_TOLERANCE = 1e-9
#: Smallest CMA-ES population of a tuning spec (CMA-ES needs two candidates per generation to rank
#: them); a tuning budget is at least the spec's population, one generation.
TUNE_MIN_POPULATION = 2
#: Range of a tuning spec's variable that gives no bounds and has no ``Parameter.tune`` range of its
#: law: start / factor .. start * factor (docs/tune.md).
TUNE_RANGE_FACTOR = 10.0
#: Folder the commands write into unless told otherwise (``--out``): each command its own
#: ``OUT_DIR/<command>`` (:func:`flexdesign.options.out_default`).
OUT_DIR = "results"
#: FMI version of an exported FMU (2.0: what nearly every importer reads).
FMI_VERSION = 2
#: FMU interface: ``"cs"`` Co-Simulation (what co-simulation tools can count on) or ``"me"``.
FMU_INTERFACE = "cs"
#: Timing of the controller in an FMU: ``"sampled"`` (the 1 kHz digital controller) or
#: ``"continuous"``.
FMU_TIMING = "sampled"
#: Precision of the standalone controller library (``flexdesign export-c --real``): ``"double"``
#: (the in-process numbers bit for bit) or ``"float"`` (a single-precision FPU).
C_REAL = "double"
#: Laws of ``flexdesign compare`` unless ``--laws`` names others: the paper's law and the field's
#: standard designs, each at its defaults.
COMPARE_LAWS = ("adaptive", "pd_strain", "lqg")
#: Runs of an uncertainty spec that states none, and its master seed.
UNCERTAINTY_RUNS = 100
UNCERTAINTY_SEED = 0
#: Length of a shooting interval of the identification, s (flexdesign.analysis.identify): short
#: enough that an error in the parameters cannot carry the model far from the measured path within
#: one, long enough that the nodes stay few (1200 for a minute's log).
IDENTIFY_INTERVAL_S = 0.05
#: Lengths of each log's first window, s, that the identification's multiple-shooting phase fits
#: (flexdesign.analysis.identify), one fit each: the single-shooting phase then grows the horizon
#: from each by a factor sqrt(2) a step, each step from the last one's estimate.  Short enough
#: that an open-loop hub's drift cannot carry the estimate into another stick-slip basin before
#: the data pin it, long enough for several stick events; two lengths, because a fit that one
#: window leads into a local minimum the other rarely does (benchmarks/identify.py).
IDENTIFY_WINDOWS_S = (3.0, 4.0)
#: Horizon, s, at which the fits from the windows are compared (the lowest cost kept, and grown
#: alone to the whole log): screening costs two short fits, not two fits of the whole log.
IDENTIFY_SCREEN_S = 12.0
#: Levenberg-Marquardt term added to the Gauss-Newton Hessian (per unit of the mean squared
#: weighted residual), which bounds the steps in directions the data do not see.
IDENTIFY_REGULARISATION = 1e-6
#: Iterations of the identification's multiple-shooting phase (IPOPT) from one start: it brings
#: the estimate near the optimum, the single-shooting phase finishes it.
IDENTIFY_MAX_ITERATIONS = 25
#: Largest continuity defect (in units of each state's scale) the multiple-shooting phase may
#: leave for its first node to be a start of a log's initial state in the single-shooting phase
#: (beyond it, the log starts at rest at its first angle).
IDENTIFY_MAX_DEFECT = 0.05
#: Evaluations of the single-shooting phase (each one pass of the model and its sensitivities).
IDENTIFY_MAX_REFINEMENTS = 80
#: The single-shooting phase has settled when its last eight evaluations lowered the weighted cost
#: 1/2 sum r^2 by less than this (the cost's derivative jumps at the stick band, so the gradient
#: never vanishes; moving one key by d standard errors changes the cost by d^2 / 2, so 0.05 is a
#: third of a standard error).
IDENTIFY_SETTLED = 0.05
#: A key whose standard error exceeds this fraction of its estimate is reported unidentifiable.
IDENTIFY_MAX_RELATIVE_ERROR = 0.5
#: Restarts of the identification's fit at the screening horizon (IDENTIFY_SCREEN_S) from its
#: estimate moved by a random draw from its covariance (flexdesign.analysis.identify): a stick
#: event made or unmade makes local minima a few standard errors from the truth's, which a
#: restart can leave.
IDENTIFY_RESTARTS = 8
#: Spread of those restarts, in standard errors.
IDENTIFY_RESTART_SPREAD = 3.0
#: Welch segment of a frequency-response estimate, s (``analysis.frf``): a resolution of 0.05 Hz,
#: so that the half-power band 2 zeta f_n of the preset's first mode while the hub slides (3.4 Hz,
#: zeta 0.05: 0.34 Hz) spans about 7 bins and the Hann window's bias on the peak is about 2 %
#: (Bendat & Piersol: -(B_e / B_r)^2 / 3 with B_e = 1.5 x the resolution); a 60 s log averages 5
#: half-overlapping segments.  At most half the record is used, so that 3 are averaged.
FRF_SEGMENT_S = 20.0
#: Least coherence at a peak of a measured response for it to be read as a mode.
FRF_MIN_COHERENCE = 0.8
#: Hub velocity of the steady slide the model's frequency response is linearised at, rad/s: ten
#: times the preset's Stribeck velocity, where the static friction's slope is the viscous F_V.
FRF_SLIDING_VELOCITY = 1.0
#: Lags of the residuals' autocorrelation and of the Ljung-Box statistic (``analysis.residuals``).
WHITENESS_LAGS = 25
#: Significance level of the whiteness test: white when the Ljung-Box p-value exceeds it.
WHITENESS_ALPHA = 0.05

# -- flexdesign excite: the identification experiment (flexdesign.analysis.excite, docs/excite.md) --
#: Lowest frequency of the multisine, Hz (below it the slow reversals carry the signal).
EXCITE_BAND_LOW_HZ = 0.5
#: Highest frequency of the multisine: this factor times the configured arm's second free-hub
#: natural frequency (its N-mode model, flexdesign.frequencies), so the band holds both modes the
#: hub sees when it slides, and their upper flanks.
EXCITE_BAND_MODE_FACTOR = 1.5
#: Peak of the open-loop multisine: this fraction of the breakaway level F_C + F_SC, V.
EXCITE_AMPLITUDE_BREAKAWAY_FRACTION = 0.5
#: Peak of the closed-loop multisine on the reference, rad.
EXCITE_REFERENCE_AMPLITUDE_RAD = 0.02
#: Period of the slow reversals, s: the hub reverses every half period.
EXCITE_REVERSAL_PERIOD_S = 5.0
#: Peak of the open-loop reversals: this factor times the breakaway level F_C + F_SC (the hub
#: breaks away near each peak and sticks again near each zero: through the Stribeck region twice
#: per half period).
EXCITE_BREAKAWAY_FACTOR = 1.1
#: Hub-angle range the experiment stays within, rad, about the start angle 0: a quarter turn
#: either way (the paper's move amplitude R = pi/2).
EXCITE_ANGLE_RANGE_RAD = (-math.pi / 2, math.pi / 2)
#: Open loop (a voltage) or closed loop (a reference for the configured law):
#: :data:`flexdesign.schema.EXCITATION_MODE`.  The experiment lasts :data:`DURATION_S` unless
#: told otherwise.
EXCITE_MODE = "open-loop"
#: Keys whose predicted standard errors the experiment reports unless told others: the friction
#: law, the hub inertia and the damping of the two modes in the band.
EXCITE_KEYS = ("plant.F_C", "plant.F_SC", "plant.F_V", "plant.theta_dot_s", "plant.J_h",
               "plant.zeta_1", "plant.zeta_2")
