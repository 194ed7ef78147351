"""Held-out logs in small, through the command line: a lab's folders of logs
(``bench/bench_heldout_reallogs.py`` at full scale), the held-out score of the fitted
model and of the datasheet (``--compare`` with ``--validate``), folders and quoted
patterns as log arguments, and the advice on a fractional input delay."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rip_cli.identify.logs import LogOptions, read_log, split_at_dropouts
from rip_cli.identify.prediction import judge_held_out, validate
from rip_cli.loop.law import LinearLaw
from tests.conftest import QUBE
from tests.reallogs import LAB_OPTIONS, at_rate, experiments, hanging_lqr, log_bytes, write_lab_logs

#: Long (swing-ups, Monte Carlo, clusters, real-log refinements): left out of the fast subset.
pytestmark = pytest.mark.slow

WINDOW = "0.256"


def _not_the_datasheet(rig):
    """A rig off its datasheet as real ones are (more inertia and damping, a weaker motor)."""
    p = rig.plant
    return dataclasses.replace(rig, plant=dataclasses.replace(p, J0=1.08 * p.J0, J1=1.04 * p.J1, C0=1.6 * p.C0,
                                                              C1=1.6 * p.C1, k=0.95 * p.k, R=1.05 * p.R))


@pytest.fixture(scope="module")
def lab(tmp_path_factory, qube_rig):
    """8 fitted and 4 held-out experiments of the bench's stand-in, one lab-logger CSV each."""
    rig = _not_the_datasheet(at_rate(qube_rig))
    hidden = LinearLaw.from_feedback(hanging_lqr(rig.plant.rho()), about="hanging")
    sims = experiments(rig, 12, hidden=hidden, dropouts=[1, 0, 0, 2, 0, 0, 0, 0, 0, 1, 0, 0], coulomb=2e-3,
                       input_delay=1.5, seed0=40)
    folder = tmp_path_factory.mktemp("lab")
    for name, part in (("train", sims[:8]), ("held", sims[8:])):
        (folder / name).mkdir()
        write_lab_logs(part, folder / name)
    return folder


def _identify(rip, lab, *extra):
    result = rip("identify", lab / "train", *LAB_OPTIONS, "--refine", "--refine-delay", "--validate", lab / "held",
                 "--validate-window", WINDOW, "--compare", QUBE, "--json", *extra)
    assert result.exit_code == 0, result.stderr
    return result.json()


def test_held_out_score_beats_the_datasheet_and_more_so_with_the_feedback(rip, lab, tmp_path):
    """Without a feedback option the refined model is physical and predicts the held-out
    logs better than the datasheet; with --estimate-feedback much better (README, Benchmarks).
    The artefact written goes on down the chain (its covariance exactly symmetric)."""
    plain = _identify(rip, lab)
    rho = tmp_path / "rho.npz"
    looped = _identify(rip, lab, "--estimate-feedback", "--feedback-about", "hanging", "--v-max", "10", "-o", rho)
    cov = np.load(rho)["rho_cov"]
    assert np.array_equal(cov, cov.T)
    result = rip("linearize", rho, "--dt", "0.008", "-o", tmp_path / "lin.npz", "--json")
    assert result.exit_code == 0, result.stderr
    assert result.json()["discrete"]["delay"] == pytest.approx(looped["delay"]["samples"])
    datasheet = plain["compare"]["validation"]["beta_rmse"]
    # The datasheet is scored on the same windows whatever the model (nothing estimated).
    assert looped["compare"]["validation"] == plain["compare"]["validation"]
    assert plain["validation"]["windows"] == plain["compare"]["validation"]["windows"] > 30
    assert plain["consistent"] and plain["refine"]["converged"]
    assert plain["validation"]["beta_rmse"] < 0.8 * datasheet
    assert looped["consistent"] and looped["refine"]["converged"]
    assert looped["validation"]["beta_rmse"] < 0.5 * datasheet
    assert looped["validation"]["beta_rmse"] < 0.5 * plain["validation"]["beta_rmse"]


def test_the_datasheet_score_is_the_free_run_of_its_model(rip, lab, qube_rig):
    """``compare.validation`` is the nominal rho run over the held-out windows (core
    ``validate`` on the logs split at their dropouts), and it is what its name says: on
    clean logs of the datasheet rig itself (ideal encoders) it predicts to micro-radians."""
    result = _identify(rip, lab)
    options = LogOptions(time_col="time", alpha_col="theta", beta_col="alpha", v_col="vm", alpha_cpr=2048,
                         beta_cpr=2048, beta_offset=math.pi).check()
    segments = []
    for path in sorted((lab / "held").glob("*.csv")):
        segments += read_log(path.read_bytes(), f"validation log {path}", options)
    pieces = [s for s in split_at_dropouts(segments)[0] if (len(s) - 1) * s.dt >= float(WINDOW)]
    direct = validate(qube_rig.plant.rho(), pieces, float(WINDOW))
    assert result["compare"]["validation"]["beta_rmse"] == pytest.approx(float(direct.pooled_rmse[1]), rel=1e-9)

    clean = lab / "clean"
    clean.mkdir()
    rig = at_rate(qube_rig, cpr=None)
    (clean / "fit.csv").write_bytes(log_bytes(experiments(rig, 2, seed0=70)))
    (clean / "held.csv").write_bytes(log_bytes(experiments(rig, 2, seed0=71)))
    result = rip("identify", clean / "fit.csv", "--validate", clean / "held.csv", "--validate-window", WINDOW,
                 "--compare", QUBE, "--json")
    assert result.exit_code == 0, result.stderr
    assert result.json()["compare"]["validation"]["beta_rmse"] < 1e-4


def test_a_written_model_is_scored_as_identify_scored_it(rip, lab, tmp_path):
    """``rip report`` rebuilds what ``identify --validate`` ran the model with (its refined
    delay, pendulum zero and estimated inner loop) from the artefact alone
    (``identify_files.validation_options``): the same held-out score, to rounding."""
    from rip_cli.artefacts.store import load_artefact
    from rip_cli.identify.files import validation_options
    from rip_cli.verify.plants import IdentifiedModel

    rho = tmp_path / "rho.npz"
    result = _identify(rip, lab, "--estimate-feedback", "--feedback-about", "hanging", "--v-max", "10", "-o", rho)
    model = IdentifiedModel.from_artefact(rho)
    options = validation_options(load_artefact(rho, "rip.rho/1").meta, model)
    assert options.delay == pytest.approx(result["delay"]["samples"]) and options.v_max == 10  # read with no --delay
    assert options.feedback is not None and options.feedback.estimated
    segments = []
    for path in sorted((lab / "held").glob("*.csv")):
        segments += read_log(path.read_bytes(), f"validation log {path}", LogOptions(
            time_col="time", alpha_col="theta", beta_col="alpha", v_col="vm", alpha_cpr=2048, beta_cpr=2048,
            beta_offset=math.pi).check())
    pieces = [s for s in split_at_dropouts(segments)[0] if (len(s) - 1) * s.dt >= float(WINDOW)]
    rebuilt = judge_held_out(model.rho, pieces, float(WINDOW), None, options)
    assert float(rebuilt.pooled_rmse[1]) == pytest.approx(result["validation"]["beta_rmse"], rel=1e-9)
    # Without them the score is another one: what report showed before.
    bare = validate(model.rho, pieces, float(WINDOW))
    assert float(bare.pooled_rmse[1]) != pytest.approx(result["validation"]["beta_rmse"], rel=1e-3)


def test_folders_and_quoted_patterns_are_read_as_their_logs(rip, lab):
    train = sorted((lab / "train").glob("*.csv"))
    by_folder = rip("identify", lab / "train", *LAB_OPTIONS, "--json").json()
    by_pattern = rip("identify", str(lab / "train" / "exp_*.csv"), *LAB_OPTIONS, "--json").json()
    by_files = rip("identify", *train, *LAB_OPTIONS, "--json").json()
    assert [log["path"] for log in by_folder["logs"]] == [str(p) for p in train]
    assert by_folder["rho"] == by_pattern["rho"] == by_files["rho"]


def test_a_shell_expanded_validate_pattern_is_named(rip, lab):
    """``--validate held/*.csv`` unquoted: the option gets the first file, the rest are fitted."""
    held = sorted((lab / "held").glob("*.csv"))
    result = rip("identify", lab / "train", *LAB_OPTIONS, "--validate", *held, "--json")
    assert result.exit_code == 0, result.stderr
    warnings = [w for w in result.json()["warnings"] if "--validate got one log" in w]
    assert len(warnings) == 1 and "quote the pattern" in warnings[0]
    # Given as intended, nothing is said.
    result = rip("identify", lab / "train", *LAB_OPTIONS, "--validate", str(lab / "held" / "*.csv"), "--json")
    assert not any("--validate got one log" in w for w in result.json()["warnings"])


@pytest.mark.parametrize("argument, message", [("empty", "is a folder without *.csv files"),
                                               ("nothing_*.csv", "no file matches the pattern")])
def test_a_folder_or_pattern_without_logs_is_one_error(rip, lab, tmp_path, argument, message):
    (tmp_path / "empty").mkdir()
    out = tmp_path / "rho.npz"
    result = rip("identify", lab / "train", *LAB_OPTIONS, "--validate", tmp_path / argument, "-o", out)
    assert result.exit_code == 1
    assert result.stderr.count("rip: error:") == 1 and message in result.stderr and "--validate" in result.stderr
    assert not out.exists()


@pytest.mark.parametrize("read_delay", [0, 1])
def test_a_fractional_delay_is_advised_as_such(qube_rig, read_delay):
    """1.5 samples of delay: the advice names 1.5, the whole part for --delay and
    --refine-delay for the fraction (never a rounded whole delay)."""
    from rip_cli.identify.pipeline import identify

    sims = experiments(at_rate(qube_rig), 4, input_delay=1.5, seed0=30)
    segments = read_log(log_bytes(sims), "log d.csv", LogOptions(delay=read_delay))
    advice = [w for w in identify(segments, delay=read_delay).warnings if "delay" in w]
    assert len(advice) == 1, advice
    assert "about 1.5 samples" in advice[0] and "--delay 1 with --refine --refine-delay" in advice[0]
    # A whole delay keeps its plain advice.
    sims = experiments(at_rate(qube_rig), 4, input_delay=1.0, seed0=30)
    advice = [w for w in identify(read_log(log_bytes(sims), "log d.csv")).warnings if "delay" in w]
    assert len(advice) == 1 and advice[0].endswith("pass --delay 1"), advice


@pytest.mark.parametrize("delay, advice", [(2.5, "about 2.5 samples: pass --delay 2 with --refine --refine-delay"),
                                           (3.0, "pass --delay 3")])
def test_a_long_delay_is_named_as_a_delay_not_a_controller(qube_rig, delay, advice):
    """Read without --delay, a command reaching the motor 2.5 or 3 samples late leaves the
    arm equation unexplained as a hidden controller would; the delay that makes it fit is
    named, and neither --estimate-feedback nor a wider excitation band."""
    from rip_cli.identify.pipeline import identify

    sims = experiments(at_rate(qube_rig), 4, input_delay=delay, seed0=30)
    warnings = identify(read_log(log_bytes(sims), "log d.csv", LogOptions())).warnings
    assert any(advice in w for w in warnings), warnings
    assert not any("--estimate-feedback" in w or "excite the arm" in w for w in warnings), warnings


def test_a_hidden_controller_is_still_named_with_a_delay_too(qube_rig):
    """A controller on the motor (and 1.5 samples of delay): no shift explains the arm
    equation, the controller does."""
    from rip_cli.identify.pipeline import identify

    rig = at_rate(qube_rig)
    hidden = LinearLaw.from_feedback(hanging_lqr(rig.plant.rho()), about="hanging")
    sims = experiments(rig, 4, hidden=hidden, input_delay=1.5, seed0=30)
    warnings = identify(read_log(log_bytes(sims), "log d.csv", LogOptions())).warnings
    assert any("--estimate-feedback --feedback-about hanging" in w for w in warnings), warnings
