"""The advice's own rules (docs/contract.md, "rip identify", "The logs' own structure", "Input
delay advice"): options already given are not advised, controller-file keys stand for the
options a controller file refuses, the figures are the table's, and the cut-off's step is flat."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rip_cli.identify.advice import (
    delay_options,
    first_row_advice,
    given_refine,
    poorly_determined,
    rho3_prior,
    rho3_prior_note,
    smooth_step,
    to_controller_file,
)
from rip_cli.identify.logs import Segment
from rip_cli.identify.pipeline import IdentifySettings

ADVICE = ("the input delay is about 1.5 samples: pass --delay 1 with --refine --refine-delay, which estimates "
          "the fraction")


def test_a_delay_advice_names_only_the_refinement_options_not_given():
    assert given_refine(ADVICE, IdentifySettings()) == ADVICE
    assert "with --refine-delay, which" in given_refine(ADVICE, IdentifySettings(refine=True))
    both = given_refine(ADVICE, IdentifySettings(refine=True, refine_delay=True))
    assert "--refine " not in both and "(--refine-delay, given, estimates the fraction)" in both
    assert delay_options(IdentifySettings(), 0) == "try --delay N, or --refine --refine-delay"
    assert delay_options(IdentifySettings(refine=True), 2) == "--refine-delay"
    assert "--refine-delay" not in delay_options(IdentifySettings(refine=True, refine_delay=True), 1)


def test_under_a_controller_file_the_angle_options_are_its_keys():
    assert to_controller_file("rho6 < 0: the voltage is probably logged with the opposite sign; pass --v-sign -1") \
        .endswith("correct the controller file's angles.v_sign to -1")
    assert to_controller_file("rho7 < 0: …; pass --beta-offset pi (beta must be 0 upright)") \
        .endswith("correct the controller file's angles.beta_offset to pi (beta must be 0 upright)")
    assert to_controller_file("check the input delay (--delay)").endswith("(the controller file's delay)")


def test_poorly_determined_quotes_the_tables_rel_column_and_skips_held():
    rho = np.array([3.0, 1.0, 0.75, 0.3, 0.2, 90.0, 70.0])
    std = np.array([0.438, 0.001, 0.06, 0.125, 0.01, 1.0, 0.1])
    (warning,) = poorly_determined(rho, std, held=[2])
    assert warning.startswith("rho1, rho4 are poorly determined by the refinement (std 14.60%, 41.67% of the values)")
    assert poorly_determined(rho, np.zeros(7)) == []


def test_rho3s_prior_is_the_rigs_else_a_uniform_rods():
    assert rho3_prior(np.array([3, 1, 0.8, 1, 1, 1, 1])) == pytest.approx((0.8, 0.02 * 0.8))
    assert rho3_prior(None) == pytest.approx((0.75, 0.015))
    assert rho3_prior(np.array([3, 1, 1.4, 1, 1, 1, 1]))[0] == 0.75  # no pendulum has rho3 >= 1
    assert rho3_prior_note(0.74, 0.01, (0.75, 0.075), True) == []
    (note,) = rho3_prior_note(0.74, 0.06, (0.75, 0.075), False)
    assert "rho3 = 0.74 ± 0.06 is mostly its prior's, 0.75 ± 0.075 (a uniform rod's)" in note


@given(st.floats(-1.0, 2.0), st.floats(-1.0, 2.0))
def test_the_smooth_step_is_monotone_within_0_and_1(x, y):
    lo, hi = sorted((x, y))
    assert 0.0 <= smooth_step(lo) <= smooth_step(hi) <= 1.0


def test_the_smooth_step_is_flat_at_its_ends():
    """One encoder count (3 mrad) past either end moves the cut-off by nothing a double holds."""
    count = 2 * math.pi / 2048 / (0.5 * math.pi - 0.3)
    assert smooth_step(count) < 1e-170 and 1.0 - smooth_step(1.0 - count) < 1e-170
    assert 10.0 * 0.3 ** smooth_step(count) == 10.0 and 10.0 * 0.3 ** smooth_step(1.0 - count) == 3.0
    assert smooth_step(0.5) == 0.5


def _segment(alpha, beta, v, name="s"):
    return Segment(0.002, np.asarray(alpha, float), np.asarray(beta, float), np.asarray(v, float), name,
                   alpha_step=2 * math.pi / 2048, beta_step=2 * math.pi / 2048)


def test_an_initial_row_is_advised_once_with_the_skip_that_drops_it():
    t = np.arange(200) * 0.002
    alpha, beta, v = 0.3 + 0.1 * np.sin(5 * t), 0.05 * np.sin(7 * t), np.sin(3 * t)
    clean = [_segment(alpha, beta, v, f"s{i}") for i in range(3)]
    assert first_row_advice(clean) == []
    zeroed = []
    for i in range(3):
        a, b, u = alpha.copy(), beta.copy(), v.copy()
        a[0] = b[0] = u[0] = 0.0
        zeroed.append(_segment(a, b, u, f"s{i}"))
    (advice,) = first_row_advice(zeroed + clean[:1], skip=0, delay=1)
    assert advice.startswith("3 of 4 experiments start with a row") and "(3 of them an all-zero row" in advice
    assert advice.endswith("pass --skip 2")
