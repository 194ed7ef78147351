"""What `rip report` says: the summary, held-out fit, Monte Carlo with its interval, margins,
responses, verify's own warnings and no PASSED for mismatched artefacts; and what it looks
like, from a screenshot in headless Chromium (skipped without Chromium)."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess

import numpy as np
import pytest

from tests.conftest import QUBE, SRV02, run_rip

from .test_report import CHROMIUM_FLAGS

#: Each test runs verify and renders the report: left out of the fast subset.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A QUBE chain with a held-out log and a verify report with Monte Carlo; and SRV02 gains."""
    d = tmp_path_factory.mktemp("lab")
    steps = [
        ("simulate", QUBE, "-o", d / "log.csv", "--duration", "8", "--seed", "1"),
        ("simulate", QUBE, "-o", d / "held.csv", "--duration", "4", "--seed", "7", "--excitation", "chirp"),
        ("identify", d / "log.csv", "-o", d / "rho.npz", "--validate", d / "held.csv"),
        ("linearize", d / "rho.npz", "-o", d / "linear.npz", "--dt", "0.002"),
        ("design", d / "linear.npz", "-o", d / "gains.npz", "--discrete"),
        ("linearize", SRV02, "-o", d / "srv02_linear.npz"),
        ("design", d / "srv02_linear.npz", "-o", d / "srv02_gains.npz", "--discrete"),
    ]
    for args in steps:
        res = run_rip(*args, "--quiet")
        assert res.exit_code == 0, (args, res.stderr)
    res = run_rip("verify", d / "gains.npz", "--rig", QUBE, "--model", d / "rho.npz", "--monte-carlo", "12",
                  "--duration", "4", "--report", d / "verify.json", "--quiet")
    assert res.exit_code == 0, res.stderr
    return d


def report(lab, *args, name="r.html"):
    out = lab / name
    res = run_rip("report", "--rig", QUBE, "-o", out, *args, "--json")
    return res, out


def test_summary_answers_the_labs_questions(lab):
    res, out = report(lab, "--gains", lab / "gains.npz", "--model", lab / "rho.npz", "--verify", lab / "verify.json")
    assert res.exit_code == 0, res.stderr
    d = res.json()
    assert d["verdict"] == "passed" and d["verify_passed"] is True and d["mismatches"] == []
    s = d["summary"]
    # which logs (found from the model's meta, as they are unchanged), and the held-out fit
    assert s["identified_from"] == [str(lab / "log.csv")]
    fit = s["validation_fit"]
    assert fit["logs"] == [str(lab / "held.csv")] and fit["windows"] == 4
    # The simulated rig is the model's own family: the prediction is close, but not perfect
    # (encoder quantization), and it is identify's own score.
    identify = run_rip("identify", lab / "log.csv", "--validate", lab / "held.csv", "--json").json()["validation"]
    assert fit["alpha"] == pytest.approx(1 - identify["alpha_nrmse"], rel=1e-9)
    assert fit["beta"] == pytest.approx(1 - identify["beta_nrmse"], rel=1e-9)
    assert 0.9 < fit["beta"] < 1.0 and 0.9 < fit["alpha"] < 1.0
    page = out.read_text()
    assert "fit of <b>" in page and "Held-out data." in page
    assert page.index("Summary") < page.index("Identification")
    # Monte Carlo taken from verify.json, with its exact (Clopper-Pearson) interval
    saved = json.loads((lab / "verify.json").read_text())
    mc = s["verify"]["monte_carlo"]
    assert mc["plants"] == 12 == saved["monte_carlo"]["plants"] and mc["passed"] == saved["monte_carlo"]["passed_plants"]
    from scipy.stats import binomtest

    ci = binomtest(mc["passed"], mc["plants"]).proportion_ci(confidence_level=0.95, method="exact")
    assert mc["ci95"] == pytest.approx([ci.low, ci.high], rel=1e-9)
    assert "Clopper-Pearson" in page and f"{mc['passed']} of 12 plants pass" in page
    assert s["verify"]["source"].startswith(f"from {lab / 'verify.json'}")
    # margins of the sampled loop, as design computes them
    from rip_cli.artefacts.gains import load_gains
    from rip_cli.control.stability import analyse
    from rip_cli.plant.linearize import discretize, state_matrices
    from rip_cli.verify.plants import IdentifiedModel

    K = load_gains(lab / "gains.npz").K
    A, B = state_matrices(IdentifiedModel.from_artefact(lab / "rho.npz").rho)
    Ad, Bd = discretize(A, B, 0.002)
    expected = analyse(Ad, Bd, K, 0.002).margins.to_dict()
    margins = s["design"]["margins"]
    for key in ("gain_lower", "gain_upper", "phase_deg", "disk", "delay_s"):
        assert margins[key] == pytest.approx(expected[key], rel=1e-12)
    assert 0.3 < margins["disk"] < 2 and 20 < margins["phase_deg"] < 90
    # step and disturbance responses settle; the arm reaches its set point
    step, pulse = s["design"]["step"], s["design"]["pulse"]
    assert 0 < step["settling_time"] < 5 and step["peak_u"] > 0
    assert 0 < pulse["peak_beta"] < 0.2 and 0 < pulse["recovery_time"] < 5
    # the quantization ripple of the command is explained with its size
    assert s["verify"]["ripple"]["beta_v"] == pytest.approx(
        abs(K[0, 1]) * 2 * math.pi / 2048
        + abs(K[0, 3]) * (1 - math.exp(-2 * math.pi * 8 * 0.002)) * 2 * math.pi / 2048 / 0.002, rel=1e-12)
    assert "quantization through the velocity filter" in page.replace("encoders' quantization", "quantization")


def test_sampled_responses_known_answer():
    """x+ = Ad x + Bd (u + d), u = -K (x - r): the step reaches r, the pulse decays."""
    from rip_cli.report.loop import PULSE_S, STEP_RAD, sampled_responses

    # An arm alone (double integrator, ZOH at dt) under PD: linear and exactly computable.
    dt = 0.01
    Ad = np.eye(4)
    Ad[0, 2] = Ad[1, 3] = dt
    Bd = np.array([[dt**2 / 2], [0.0], [dt], [0.0]])
    K = np.array([[40.0, 0.0, 12.0, 0.0]])
    Ad[1, 1] = Ad[3, 3] = 0.5  # the pendulum states decay on their own
    step, pulse = sampled_responses(Ad, Bd, K, dt)
    assert step["alpha"][-1] == pytest.approx(STEP_RAD, rel=2e-3)  # 8 time constants of the slowest pole
    # one step of the recursion by hand
    x1 = Ad @ np.zeros(4) + Bd[:, 0] * (K[0, 0] * STEP_RAD)
    assert step["alpha"][1] == pytest.approx(x1[0], rel=1e-14)
    assert step["u"][0] == pytest.approx(K[0, 0] * STEP_RAD)
    n_pulse = round(PULSE_S / dt)
    assert pulse["u"][0] == 0.0 and pulse["alpha"][n_pulse] > 0 > pulse["u"][n_pulse]
    assert abs(pulse["alpha"][-1]) < 1e-2 * pulse["peak_alpha"]


def test_another_rigs_gains_are_not_passed_and_warn_as_verify_does(lab):
    gains = lab / "srv02_gains.npz"
    verify = run_rip("verify", gains, "--rig", QUBE, "--duration", "4", "--monte-carlo", "5", "--json")
    expected = verify.json()["warnings"]
    assert len(expected) == 2
    res, out = report(lab, "--gains", gains, "--duration", "4", "--monte-carlo", "5", name="srv02.html")
    assert res.exit_code == 0, res.stderr
    d = res.json()
    assert d["warnings"] == expected and d["mismatches"] == expected
    assert d["verdict"] == "mismatch" and d["verify_passed"] is False
    for message in expected:
        assert f"warning: {message}" in res.stderr
    page = out.read_text()
    assert "NOT VERIFIED" in page and "verify: PASSED" not in page and "class='verdict pass'" not in page
    assert "data-verdict='mismatch'" in page
    # A verify.json of other gains is not a report of these
    res, _ = report(lab, "--gains", gains, "--verify", lab / "verify.json", name="other.html")
    assert res.exit_code == 0, res.stderr
    assert any(m.startswith(f"{lab / 'verify.json'} checked the gains K =") for m in res.json()["mismatches"])
    assert res.json()["verdict"] == "mismatch"


def test_verify_json_is_held_to_what_it_says(lab, tmp_path):
    saved = json.loads((lab / "verify.json").read_text())
    saved["checks"][1]["value"] = saved["checks"][1]["value"] * 3 + 0.001  # 'settled', edited
    forged = tmp_path / "forged.json"
    forged.write_text(json.dumps(saved))
    res, _ = report(lab, "--gains", lab / "gains.npz", "--model", lab / "rho.npz", "--verify", forged, name="f.html")
    assert res.exit_code == 0, res.stderr
    assert any("check 'settled' was" in m and "re-run on these artefacts" in m for m in res.json()["mismatches"])


def test_the_page_shows_what_the_verify_report_holds_and_says_what_it_recomputes(lab, tmp_path):
    """The verification section describes the loop the file's checks ran on (its v_max here,
    edited, so a mismatch), not the re-run's; the re-computed figures say so
    (docs/contract.md, rip report)."""
    saved = json.loads((lab / "verify.json").read_text())
    saved["loop"]["v_max"] = 7.25
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(saved))
    res, out = report(lab, "--gains", lab / "gains.npz", "--model", lab / "rho.npz", "--verify", edited,
                      name="edited.html")
    assert res.exit_code == 0, res.stderr
    assert any("ran with v_max = 7.25" in m for m in res.json()["mismatches"])
    page = out.read_text()
    assert "saturation at ±7.25 V" in page
    for said in ("Computed here: the gains artefact stores K", "Re-computed here: the model artefact does not store",
                 "The nominal runs are re-run here for this picture", f"held to those of <code>{edited}</code>"):
        assert said in page, said


@pytest.mark.parametrize("content, message", [
    (b"\xff\xfe", "not a JSON file"),
    (b"[1, 2]", "not a rip verify report"),
    (b'{"passed": true, "checks": [{"name": 1}], "K": [], "rho": {}, "loop": {}, "limits": {}, "nominal": []}',
     "a rip verify report with missing or malformed entries"),
    (b"[" * 100000, "not a JSON file"),
    ("limits", "its loop, limits or initial states are not those of a rip verify report"),
    ("x0", "its loop, limits or initial states are not those of a rip verify report"),
    ("K", "a rip verify report with missing or malformed entries"),
    ("value", "a rip verify report with missing or malformed entries"),
    ("worst", "a rip verify report with missing or malformed entries"),
    ("v_max", "a rip verify report with missing or malformed entries"),
])
def test_bad_verify_reports_are_named(lab, tmp_path, content, message):
    bad = tmp_path / "bad.json"
    if isinstance(content, str):  # a real report with one entry spoilt
        saved = json.loads((lab / "verify.json").read_text())
        if content == "limits":
            saved["limits"]["no_such_limit"] = 1
        elif content == "x0":
            saved["nominal"][0]["x0"] = ["a", "b", "c", "d"]
        elif content == "K":
            saved["K"] = ["1", 2, 3, 4]
        elif content == "value":
            saved["checks"][0]["value"] = "big"
        elif content == "v_max":  # the page shows the file's loop: its entries must be numbers
            saved["loop"]["v_max"] = "12 V"
        else:
            saved["monte_carlo"]["worst"]["values"]["upright"] = [1]
        content = json.dumps(saved).encode()
    bad.write_bytes(content)
    out = tmp_path / "r.html"
    res = run_rip("report", "--gains", lab / "gains.npz", "--rig", QUBE, "--verify", bad, "-o", out)
    assert res.exit_code == 1 and f"--verify {bad}: {message}" in res.stderr
    assert not out.exists()


def test_run_settings_do_not_mix_with_a_verify_report(lab, tmp_path):
    out = tmp_path / "r.html"
    res = run_rip("report", "--gains", lab / "gains.npz", "--rig", QUBE, "--verify", lab / "verify.json",
                  "--monte-carlo", "5", "-o", out)
    assert res.exit_code == 1 and "--monte-carlo would not apply" in res.stderr and not out.exists()
    res = run_rip("report", "--gains", lab / "gains.npz", "--rig", QUBE, "--validate", lab / "held.csv", "-o", out)
    assert res.exit_code == 1 and "give the model with --model" in res.stderr


def test_a_fitted_log_is_not_a_held_out_one(lab):
    res, _ = report(lab, "--gains", lab / "gains.npz", "--model", lab / "rho.npz", "--verify", lab / "verify.json",
                    "--validate", lab / "log.csv", name="v.html")
    assert res.exit_code == 0
    assert "is one" in res.stderr and "not a held-out score" in res.stderr


def _chromium():
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        if os.environ.get("CI"):
            pytest.fail("CI must install Debian's chromium (see .ci/run)")
        pytest.skip("chromium is not installed")
    return browser


def _screenshot(browser, page, png, profile, height=2400):
    subprocess.run(
        [browser, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--virtual-time-budget=10000",
         "--hide-scrollbars", f"--window-size=1200,{height}", f"--screenshot={png}", page.as_uri()],
        capture_output=True, text=True, timeout=120,
    )
    from PIL import Image

    return np.asarray(Image.open(png).convert("RGB")).astype(int)


def _has_colour(image, rgb, tol=3, least=400) -> bool:
    return int(np.sum(np.all(np.abs(image - np.array(rgb)) <= tol, axis=-1))) >= least


def test_screenshot_shows_the_verdict_and_the_pictures(lab, tmp_path):
    browser = _chromium()
    res, good = report(lab, "--gains", lab / "gains.npz", "--model", lab / "rho.npz", "--verify", lab / "verify.json",
                       name="shot.html")
    assert res.exit_code == 0
    res, bad = report(lab, "--gains", lab / "srv02_gains.npz", "--duration", "4", "--monte-carlo", "3",
                      name="shot_bad.html")
    assert res.exit_code == 0
    top = _screenshot(browser, good, tmp_path / "good.png", tmp_path / "p1", height=900)
    # the green verdict badge (#e6f4ea) and the summary box (#f7f9fc) near the top
    assert _has_colour(top, (0xE6, 0xF4, 0xEA)) and _has_colour(top, (0xF7, 0xF9, 0xFC), least=20000)
    assert not _has_colour(top, (0xFD, 0xE8, 0xEC))
    whole = _screenshot(browser, good, tmp_path / "whole.png", tmp_path / "p2", height=9000)
    # the pictures drew: matplotlib's default blue lines and the orange dashed predictions
    assert _has_colour(whole, (0x1F, 0x77, 0xB4), tol=10, least=2000)
    assert _has_colour(whole, (0xFF, 0x7F, 0x0E), tol=10, least=1000)
    shot = _screenshot(browser, bad, tmp_path / "bad.png", tmp_path / "p3", height=900)
    # another rig's gains: a red badge and the amber warnings box, no green badge
    assert _has_colour(shot, (0xFD, 0xE8, 0xEC)) and _has_colour(shot, (0xFF, 0xFA, 0xF0))
    assert not _has_colour(shot, (0xE6, 0xF4, 0xEA))


def test_a_loop_that_never_settles_stays_valid_json():
    """A marginal sampled loop: settling times are infinite, and the summary says null."""
    from rip_cli.report.loop import response_scalars, sampled_responses

    dt = 0.01
    Ad = np.eye(4)
    Ad[0, 2] = dt
    Bd = np.array([[0.0], [0.0], [dt], [0.0]])
    K = np.array([[0.0, 0.0, 0.0, 0.0]])  # no feedback: the arm never reaches the set point
    step, pulse = sampled_responses(Ad, Bd, K, dt)
    assert math.isinf(step["settling_time"])
    merits = response_scalars(step)
    assert merits["settling_time"] is None and "alpha" not in merits
    json.dumps(merits, allow_nan=False)


def test_without_monte_carlo_the_verdict_says_nominal_only(lab):
    res, out = report(lab, "--gains", lab / "gains.npz", "--model", lab / "rho.npz", "--monte-carlo", "0",
                      "--duration", "4", name="nomc.html")
    assert res.exit_code == 0, res.stderr
    d = res.json()
    assert d["verdict"] == "passed" and d["summary"]["verify"]["monte_carlo"] is None
    assert "monte_carlo" not in d["sections"]
    page = out.read_text()
    assert "PASSED on the nominal plant only (no Monte Carlo)" in page and "class='verdict caution'" in page
    assert d["summary"]["verify"]["source"] == "run here, without Monte Carlo"


def test_a_failed_verify_report_is_failed_and_says_by_how_much(lab, tmp_path):
    failed = tmp_path / "failed.json"
    res = run_rip("verify", lab / "gains.npz", "--rig", QUBE, "--model", lab / "rho.npz", "--duration", "4",
                  "--settle-band", "0.0005", "--report", failed, "--quiet")
    assert res.exit_code == 3
    res, out = report(lab, "--gains", lab / "gains.npz", "--model", lab / "rho.npz", "--verify", failed,
                      name="failed.html")
    assert res.exit_code == 0, res.stderr
    d = res.json()
    assert d["verdict"] == "failed" and d["verify_passed"] is False and d["mismatches"] == []
    closest = d["summary"]["verify"]["closest"]
    assert closest["name"] == "settled" and closest["ratio"] > 1
    page = out.read_text()
    assert "verify: FAILED" in page and "the furthest over its limit is <code>settled</code>" in page
