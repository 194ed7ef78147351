"""Every default rip uses, defined once.

The core's functions and dataclasses take their defaults from here, and the command
line builds its options from the same names, so ``rip identify --help`` shows the value
:func:`rip_cli.identify.pipeline.identify` uses. Plain Python only: the CLI imports this module
to build its options without loading NumPy (``rip --help`` stays fast).

The bounds and messages of the options rip checks are in :mod:`rip_cli.core.options`, whose
specs take their defaults from here: one place for each default, one for each check.
Tests hold every CLI default to its core default (``tests/cli/test_commands.py``,
``tests/core/test_options.py``) and to docs/contract.md's option tables
(``tests/cli/test_contract_options.py``).
"""

from __future__ import annotations

import math
from typing import Any

# --------------------------------------------------------------------------------------
# Runs: simulate, verify, report

#: Length of a ``rip simulate`` run [s]: 20 s of the default multisine identify well.
SIMULATE_DURATION_S = 20.0
#: Length of each ``rip verify`` (and ``rip report``) run [s].
VERIFY_DURATION_S = 10.0
#: Excitation of ``rip simulate``: a multisine of 5 V over 0.5–3 Hz swings both shipped
#: pendulums ±1.4 rad or more (README, benchmarks).
EXCITATION = "multisine"
AMPLITUDE_V = 5.0
BAND_HZ = (0.5, 3.0)
#: Frequency of the ``square`` excitation [Hz].
SQUARE_FREQUENCY_HZ = 0.5
#: Coulomb friction on the arm [N m] and samples lost, in ``rip simulate``: none unless asked.
COULOMB_NM = 0.0
DROPOUTS = 0
#: ``rip simulate --feedback`` (alias ``--hidden-gains``): the simulated logging controller's
#: reference (``--feedback-about``) and its voltage offset (``--feedback-v0``): a lab's logging
#: controller about the hanging rest (docs/contract.md, rip simulate).
SIMULATED_FEEDBACK_ABOUT = "hanging"
FEEDBACK_V0_V = 0.0
#: Initial state of ``rip simulate``: the hanging rest ``(alpha, beta, alpha_dot, beta_dot)``.
HANGING_REST = (0.0, math.pi, 0.0, 0.0)
#: Seed of every random choice (excitation phases, noise, Monte Carlo draws).
SEED = 0
#: Gaussian angle noise before quantization [rad].
NOISE_STD = 0.0
#: Cut-off of a controller's velocity filter [Hz]: the QUBE courseware's 50 s / (s + 50)
#: on the encoder differences (50 rad/s).
VELOCITY_CUTOFF_HZ = 8.0

# --------------------------------------------------------------------------------------
# Reading logs (identify, report)

#: How a log is read when no option says otherwise (fields of ``logs.LogOptions``).
LOG_OPTIONS: dict[str, Any] = {
    "time_col": "t",
    "alpha_col": "alpha",
    "beta_col": "beta",
    "v_col": "v",
    "segment_col": None,
    "dt": None,
    "alpha_cpr": None,
    "beta_cpr": None,
    "alpha_sign": 1,
    "beta_sign": 1,
    "beta_offset": 0.0,
    "v_sign": 1,
    "delay": 0,
    "skip": 0,
    "time_tolerance": 0.05,
    "time_unit": None,
}

# --------------------------------------------------------------------------------------
# Identification

#: Cut-off of the low-pass applied to every regressor and target [Hz].
FILTER_CUTOFF_HZ = 3.0
#: The same under a balancing controller (``identify --controller``): the closed loop's
#: motion lies above 3 Hz, which would filter away what tells the arm equation apart.
CLOSED_LOOP_CUTOFF_HZ = 10.0
#: Order of that low-pass (Butterworth, run forwards and backwards).
FILTER_ORDER = 4
#: The differentiator ``identify`` uses (a name in ``differentiate.DIFFERENTIATORS``).
DIFFERENTIATOR = "savgol"
#: Window of the output-error refinement [s].
REFINE_WINDOW_S = 0.5
#: The refinement's loss (``linear``: squared errors, outlying windows trimmed; or ``soft_l1``).
REFINE_LOSS = "linear"
#: Most cost evaluations of the refinement per start.
REFINE_MAX_NFEV = 100
#: Prediction window of ``--validate`` [s].
VALIDATE_WINDOW_S = 1.0
#: ``rip identify --feedback``: the known controller's reference state (``--feedback-about``) when
#: no log says otherwise; identify takes the side its logs sit on (:func:`rip_cli.loop.law.side_of`).
FEEDBACK_ABOUT = "upright"

# --------------------------------------------------------------------------------------
# Design

#: Default LQR weights: diag(Q) on [alpha, beta, alpha_dot, beta_dot] and R on the voltage.
LQR_Q = (5.0, 50.0, 0.1, 0.5)
LQR_R = 1.0

# --------------------------------------------------------------------------------------
# Verification

#: Pass/fail limits of ``rip verify`` (fields of ``rip_cli.verify.batches.Limits``).
LIMITS: dict[str, Any] = {
    "max_beta": 0.35,
    "settle_band": 0.02,
    "settle_time": 3.0,
    "max_alpha": 1.0,
    "max_saturation": 0.05,
    "max_spectral_radius": 1.0,
    "min_success": 0.95,
    "min_region": None,
}
#: Monte Carlo plants drawn around the nominal (0: none).
MONTE_CARLO = 0
#: Monte Carlo plants of the verify run ``rip report`` makes without ``--verify``: a report
#: never states a verdict without robustness unless asked (``--monte-carlo 0``).
REPORT_MONTE_CARLO = 100
#: Physical Monte Carlo: each parameter scaled within ±SPREAD.
SPREAD = 0.1
#: Largest tilt the region-of-attraction search tries [rad].
REGION_MAX_RAD = 0.8
#: Monte Carlo plants per chunk (a multiple of ``montecarlo.BLOCK``); never changes the answer.
CHUNK_PLANTS = 2000
#: Monte Carlo plants per design of ``rip sweep`` (the same plants for every design).
SWEEP_MONTE_CARLO = 1000

# --------------------------------------------------------------------------------------
# Swing-up and catch (design --swing-up, verify --x0 hanging; rip_cli.loop.swingup_law)

#: verify --x0 hanging: caught for good within this time [s] (--catch-time) and the
#: catches allowed (--max-attempts); the runs last SWINGUP_CATCH_TIME_S + SWINGUP_BALANCE_S.
SWINGUP_CATCH_TIME_S = 10.0
SWINGUP_MAX_ATTEMPTS = 2
SWINGUP_BALANCE_S = 5.0
#: The checks' other limits from hanging (the swing-up's own, not the balance loop's):
#: None means the design's (its fall angle, its arm limit).
SWINGUP_LIMITS: dict[str, Any] = {
    "catch_time": SWINGUP_CATCH_TIME_S,
    "max_beta": None,
    "settle_band": 0.05,
    "settle_time": 2.0,
    "arm_limit": None,
    "max_saturation": 0.2,
    "max_attempts": SWINGUP_MAX_ATTEMPTS,
    "min_success": 0.95,
}
#: Arm travel assumed when neither the user nor the rig gives one [rad].
SWINGUP_ARM_LIMIT = math.pi / 2
