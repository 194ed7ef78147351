"""identify's closed-loop validation table says whether a replay far below 0 % is a loop that
runs away or a model that drifts: the controller's loop on each model, computed
(docs/contract.md, "Closed-loop validation"), never guessed."""

from __future__ import annotations

import io

from rich.console import Console

from rip_cli.cli.render import replay_table


def _text(renderable) -> str:
    out = io.StringIO()
    Console(file=out, width=200, color_system=None).print(renderable)
    return out.getvalue()


def _scores(fit: float, radius: float | None) -> dict:
    scores = {"alpha_fit": 80.0, "beta_fit": fit, "alpha_rmse": 0.01, "beta_rmse": 0.02, "windows": 10,
              "window_s": 2.0, "start_s": 4.0, "diverged_windows": 0}
    if radius is not None:
        scores["loop_spectral_radius"] = radius
    return scores


def test_an_unstable_loop_on_the_datasheet_is_said_with_its_radius():
    text = _text(replay_table(_scores(80.0, 0.997), _scores(-2807.0, 1.0123), "qube-servo-2"))
    assert "the controller's loop on qube-servo-2 is unstable: spectral radius 1.0123" in text
    assert "the model is unstable" not in text and "likely" not in text


def test_a_stable_loop_that_replays_far_below_zero_is_a_drift_not_a_runaway():
    text = _text(replay_table(_scores(80.0, 0.997), _scores(-2807.0, 0.9975), "qube-servo-2"))
    assert "qube-servo-2's replay fit -2807 % is far below 0 %" in text
    assert "its loop is stable (spectral radius 0.9975" in text and "unstable" not in text


def test_without_a_radius_nothing_is_claimed_about_the_loop():
    text = _text(replay_table(_scores(80.0, None), _scores(-2807.0, None), "qube-servo-2"))
    assert "far below 0 %" in text and "stable" not in text
