"""Controller files (docs/contract.md, Controller file): the law as it ran, in rip's frame."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rip_cli.core.errors import InputError
from rip_cli.loop.controller_file import (
    ControllerSpec,
    check_columns,
    check_log_timing,
    controller_from_dict,
    holds_controller,
    load_controller,
)
from tests.conftest import QUBE, ROOT

LAB = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"


def spec(**values) -> ControllerSpec:
    doc = {"sample_time": 0.002, "law": "pd", "kp": {"alpha": 2.0, "beta": 35.0}, "kd": {"alpha": 2.0, "beta": 3.0}}
    doc.update(values)
    return controller_from_dict(doc, "c.yaml")


def test_the_lab_controller_file_reads_as_its_readme_says():
    lab = load_controller(LAB)
    assert lab.sample_time == 0.002 and lab.law == "pd" and lab.K is None
    assert (lab.alpha_sign, lab.beta_sign, lab.beta_offset, lab.v_sign) == (1, -1, 0.0, 1)
    np.testing.assert_array_equal(lab.gains, [2.0, 35.0, 2.0, 3.0])
    assert lab.velocity_filter == "backward-euler" and lab.tau == 50.0
    assert lab.reference == {"alpha": "target_theta", "beta": "target_alpha"}
    assert lab.feedforward == "feedforward" and lab.v_max == 10.0 and lab.delay == 0.0
    assert lab.voltage == "applied" and lab.source == str(LAB) and lab.warnings == ()
    assert lab.columns() == ["target_theta", "target_alpha", "feedforward"]
    # In rip's frame (beta = -alpha_log) the lab's PD has the signs of rip's own LQR design
    # for the QUBE ([-2.24, 38.9, -1.38, 3.29]): a positive beta is corrected by a positive voltage.
    np.testing.assert_array_equal(lab.rip_gains(), [-2.0, 35.0, -2.0, 3.0])


def test_defaults_of_a_minimal_file():
    s = spec()
    assert s.velocity_filter == "matched" and s.tau == pytest.approx(2 * math.pi * 8.0)
    assert s.reference == {"alpha": 0.0, "beta": 0.0} and s.feedforward == 0.0
    assert s.v_max == math.inf and s.delay == 0.0 and s.voltage == "applied" and s.columns() == []
    assert s.to_dict()["v_max"] is None


def test_state_feedback_gains_are_minus_K():
    s = spec(law="state-feedback", K=[-2.2, 38.9, -1.4, 3.3], kp=None, kd=None)
    np.testing.assert_array_equal(s.K, [-2.2, 38.9, -1.4, 3.3])
    np.testing.assert_array_equal(s.gains, [2.2, -38.9, 1.4, -3.3])
    d = s.to_dict()
    assert d["kp"] is None and d["kd"] is None and d["K"] == [-2.2, 38.9, -1.4, 3.3]


def test_beta_offset_takes_pi_as_text_and_fractional_delays():
    s = spec(angles={"beta_offset": "pi", "v_sign": -1}, delay=1.5)
    assert s.beta_offset == math.pi and s.v_sign == -1 and s.delay == 1.5
    assert spec(angles={"beta_offset": "-pi rad"}).beta_offset == -math.pi


def _filtered(e: np.ndarray, p: float, T: float) -> np.ndarray:
    """``d_k = p d_{k-1} + (1 - p) (e_k - e_{k-1}) / T`` from rest (e_{-1} = e_0)."""
    d = np.zeros_like(e)
    for k in range(1, e.size):
        d[k] = p * d[k - 1] + (1 - p) * (e[k] - e[k - 1]) / T
    return d


@pytest.mark.parametrize("method", ["backward-euler", "tustin", "matched"])
def test_each_filter_is_the_textbook_discretization(method, rng):
    """The pole form equals the textbook recursion of tau s / (s + tau) on random data."""
    from scipy.signal import cont2discrete, lfilter

    tau, T = 50.0, 0.002
    s = spec(velocity={"filter": method, "tau": tau})
    e = rng.standard_normal(500)
    ours = _filtered(e, s.pole(), T)
    if method == "backward-euler":
        # d_k = tau/(1 + tau T) (e_k - e_{k-1}) + d_{k-1}/(1 + tau T), as the lab's C program writes it.
        textbook = np.zeros_like(e)
        for k in range(1, e.size):
            textbook[k] = tau / (1 + tau * T) * (e[k] - e[k - 1]) + textbook[k - 1] / (1 + tau * T)
    elif method == "tustin":
        num, den, _ = cont2discrete(([tau, 0.0], [1.0, tau]), T, method="bilinear")
        textbook = lfilter(np.ravel(num), den, e - e[0])
    else:
        from rip_cli.core.velocity_filter import VelocityFilter

        assert s.pole() == pytest.approx(VelocityFilter.from_cutoff(tau / (2 * math.pi), T).pole, rel=1e-14)
        textbook = lfilter([(1 - s.pole()) / T, -(1 - s.pole()) / T], [1.0, -s.pole()], e - e[0])
    np.testing.assert_allclose(ours, textbook, rtol=0, atol=1e-12 * np.abs(textbook).max())
    # backward_diff of scipy is the same backward Euler (s = (z - 1) / (T z)).
    if method == "backward-euler":
        num, den, _ = cont2discrete(([tau, 0.0], [1.0, tau]), T, method="backward_diff")
        np.testing.assert_allclose(ours, lfilter(np.ravel(num) / den[0], np.asarray(den) / den[0], e - e[0]),
                                   atol=1e-12 * np.abs(ours).max())


def test_pole_at_another_sample_time():
    s = spec(velocity={"filter": "backward-euler", "tau": 50.0})
    assert s.pole() == pytest.approx(1 / 1.1) and s.pole(0.004) == pytest.approx(1 / 1.2)


@settings(max_examples=40, deadline=None)
@given(
    alpha_sign=st.sampled_from([1, -1]), beta_sign=st.sampled_from([1, -1]), v_sign=st.sampled_from([1, -1]),
    beta_offset=st.sampled_from([0.0, math.pi, -0.3]), law=st.sampled_from(["pd", "state-feedback"]),
    method=st.sampled_from(["backward-euler", "matched", "tustin"]), seed=st.integers(0, 2**16),
)
def test_rip_gains_reproduce_the_law_computed_in_the_log_frame(alpha_sign, beta_sign, v_sign, beta_offset, law,
                                                               method, seed):
    """u_rip = -K_rip x_tilde + v_sign (ff - G . [r, d r]), the rates through the filter, equals
    v_sign times the law run on the log's own readings."""
    rng = np.random.default_rng(seed)
    gains = rng.normal(size=4) * [2, 30, 2, 3]
    extra = ({"K": (-gains).tolist(), "kp": None, "kd": None} if law == "state-feedback" else
             {"kp": {"alpha": gains[0], "beta": gains[1]}, "kd": {"alpha": gains[2], "beta": gains[3]}})
    s = controller_from_dict({"sample_time": 0.002, "law": law, **extra, "velocity": {"filter": method, "tau": 50.0},
                              "angles": {"alpha_sign": alpha_sign, "beta_sign": beta_sign, "beta_offset": beta_offset,
                                         "v_sign": v_sign}}, "c.yaml")
    n, T, p = 200, 0.002, s.pole()
    alpha, beta = np.cumsum(rng.normal(size=(2, n)) * 0.01, axis=1) + [[0.0], [beta_offset]]
    r = rng.normal(size=(2, n)) * 0.01
    ff = rng.normal(size=n)
    # The law as the controller ran it, on its own readings.
    y = np.stack([alpha_sign * alpha, beta_sign * (beta - beta_offset)])
    e = r - y
    d = np.stack([_filtered(e[i], p, T) for i in range(2)])
    u_log = -(gains[:2] @ e + gains[2:] @ d) + ff
    # The same in rip's frame.
    x_tilde = np.stack([alpha, beta - beta_offset, _filtered(alpha, p, T), _filtered(beta, p, T)])
    dr = np.stack([_filtered(r[i], p, T) for i in range(2)])
    u_rip = -s.rip_gains() @ x_tilde + v_sign * (ff - gains[:2] @ r - gains[2:] @ dr)
    np.testing.assert_allclose(u_rip, v_sign * u_log, atol=1e-9 * max(1.0, np.abs(u_log).max()))


def test_columns_are_in_order_without_duplicates():
    s = spec(reference={"alpha": "r", "beta": 0.01}, feedforward="r")
    assert s.columns() == ["r"]
    assert spec(reference={"beta": "rb", "alpha": "ra"}, feedforward="ff").columns() == ["ra", "rb", "ff"]


def test_check_columns_names_every_missing_column_and_its_key():
    s = load_controller(LAB)
    check_columns(s, ["t", "target_theta", "target_alpha", "feedforward"], "log a.csv")
    with pytest.raises(InputError) as err:
        check_columns(s, ["t", "theta", "alpha", "target_alpha"], "log a.csv")
    message = str(err.value)
    assert f"controller file {LAB}" in message
    assert "reference.alpha: column 'target_theta' not in log a.csv" in message
    assert "feedforward: column 'feedforward' not in log a.csv" in message
    assert "reference.beta" not in message and "(columns: t, theta, alpha, target_alpha)" in message


def test_check_sample_time_names_both():
    s = load_controller(LAB)
    check_log_timing(s, 0.002 * 1.005, "log a.csv")
    with pytest.raises(InputError, match=r"log a.csv: its sample time 0.001 s .* sample_time 0.002 s"):
        check_log_timing(s, 0.001, "log a.csv")
    with pytest.raises(InputError):
        check_log_timing(s, 0.0021, "log a.csv", rtol=0.01)


BAD = {
    "unknown top key": ({"gain": 1}, "unknown key 'gain'"),
    "missing sample_time": ({"sample_time": None}, "'sample_time' must be a number"),
    "sample time out of range": ({"sample_time": 2.0}, "'sample_time' must be between 1e-06 and 1 s, got 2"),
    "unknown law": ({"law": "lqr"}, "'law' must be one of pd, state-feedback, got 'lqr'"),
    "pd without kd": ({"kd": None}, "missing required key 'kd'"),
    "pd missing kd.beta": ({"kd": {"alpha": 1.0}}, "missing required key 'kd.beta'"),
    "pd with K": ({"K": [1, 2, 3, 4]}, "'K' is the gains of law state-feedback"),
    "kp not a number": ({"kp": {"alpha": "two", "beta": 35}}, "'kp.alpha' must be a number, got 'two'"),
    "kp quoted number": ({"kp": {"alpha": "2.0", "beta": 35}}, "(it is quoted: remove the quotes)"),
    "sign not 1": ({"angles": {"beta_sign": 2}}, "'angles.beta_sign' must be 1 or -1, got 2"),
    "v_sign not 1": ({"angles": {"v_sign": "minus"}}, "'angles.v_sign' must be 1 or -1"),
    "unknown angle key": ({"angles": {"gamma_sign": 1}}, "unknown key 'angles.gamma_sign'"),
    "bad beta offset": ({"angles": {"beta_offset": "half"}}, "'angles.beta_offset' must be an angle"),
    "tau zero": ({"velocity": {"filter": "tustin", "tau": 0}}, "'velocity.tau' must be a positive corner"),
    "unknown filter": ({"velocity": {"filter": "euler"}}, "'velocity.filter' must be one of backward-euler, matched, tustin"),
    "v_max negative": ({"v_max": -1}, "'v_max' must be a positive clamp in V"),
    "delay too long": ({"delay": 1000}, "'delay' must be a number of samples from 0 to 100"),
    "delay negative": ({"delay": -0.5}, "'delay' must be a number of samples from 0 to 100"),
    "voltage unknown": ({"voltage": "commanded"}, "'voltage' must be one of applied, excitation"),
    "reference a list": ({"reference": {"alpha": [1, 2]}}, "'reference.alpha' must name a log column (text) or be a number"),
    "reference empty": ({"reference": {"beta": " "}}, "'reference.beta' must name a log column or be a number"),
    "reference not a mapping": ({"reference": "target"}, "'reference' must be a mapping"),
    "feedforward a mapping": ({"feedforward": {"col": "ff"}}, "'feedforward' must name a log column (text) or be a number"),
    "feedforward infinite": ({"feedforward": math.inf}, "'feedforward' must be finite"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_each_bad_key_is_named(case):
    change, expected = BAD[case]
    with pytest.raises(InputError) as err:
        spec(**change)
    assert str(err.value).startswith("controller file c.yaml: ") and expected in str(err.value)


def test_state_feedback_needs_four_numbers_and_no_pd_gains():
    with pytest.raises(InputError, match="'K' must be a list of 4 numbers"):
        spec(law="state-feedback", K=[1, 2, 3], kp=None, kd=None)
    with pytest.raises(InputError, match="missing required key 'K'"):
        spec(law="state-feedback", kp=None, kd=None)
    with pytest.raises(InputError, match="'K.2' must be a number"):
        spec(law="state-feedback", K=[1, 2, "x", 4], kp=None, kd=None)
    with pytest.raises(InputError, match="'kp' is a gain of law pd"):
        spec(law="state-feedback", K=[1, 2, 3, 4], kd=None)


def test_every_bad_key_is_named_at_once():
    with pytest.raises(InputError) as err:
        controller_from_dict({"law": "pd", "kp": {"alpha": 1}, "velocity": {"filter": "fast", "tau": -1},
                              "voltage": 3, "extra": 1}, "c.yaml")
    message = str(err.value)
    assert message.startswith("controller file c.yaml: 7 problems: (1) unknown key 'extra'")
    for part in ("'sample_time'", "'kp.beta'", "'kd'", "'velocity.filter'", "'velocity.tau'", "'voltage'"):
        assert part in message


def test_a_rig_file_is_named_as_one(tmp_path):
    with pytest.raises(InputError, match=r"is a YAML rig file, not a YAML controller file"):
        load_controller(QUBE)
    flow = tmp_path / "flow.yaml"
    flow.write_text("{plant: {J0: 1}}\n")
    with pytest.raises(InputError, match=r"is a YAML rig file \(it has 'plant'\), not a YAML controller file"):
        load_controller(flow)
    assert not holds_controller(QUBE.read_bytes()) and holds_controller(LAB.read_bytes())
    assert not holds_controller(b"\x00\xff not yaml [") and not holds_controller(b"")


def test_a_controller_file_is_named_when_a_rig_is_expected():
    from rip_cli.plant.rig import load_rig

    with pytest.raises(InputError, match=r"rig file .*qube_decar_pd.yaml: is a YAML controller file, not a YAML rig"):
        load_rig(LAB)


def test_max_bytes(tmp_path):
    with pytest.raises(InputError, match="above the 100 bytes a controller file may have"):
        load_controller(LAB, max_bytes=100)


def test_warnings_for_a_filter_that_is_no_low_pass():
    s = spec(velocity={"filter": "tustin", "tau": 2000.0}, v_max=200)
    text = " ".join(s.warnings)
    assert "above the Nyquist frequency" in text and "negative pole" in text and "'v_max' = 200 V" in text
    assert s.to_dict()["warnings"] == list(s.warnings)


def test_spec_is_frozen_and_its_gains_read_only():
    s = spec()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.tau = 1.0
    with pytest.raises(ValueError):
        s.gains[0] = 0.0


_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30), st.floats(allow_nan=True),
                    st.text(max_size=8), st.lists(st.integers(), max_size=5),
                    st.dictionaries(st.sampled_from(["alpha", "beta", "filter", "tau", "x"]), st.floats(), max_size=3))
_KEYS = ["sample_time", "law", "kp", "kd", "K", "velocity", "reference", "feedforward", "v_max", "delay", "voltage",
         "angles", "extra"]


@settings(max_examples=200, deadline=None)
@given(changes=st.dictionaries(st.sampled_from(_KEYS), _VALUES, max_size=4))
def test_any_document_is_a_spec_or_one_input_error(changes):
    """Whatever a file holds, reading it gives a spec or an InputError naming the file, never another exception."""
    from rip_cli.core.yamlio import load_yaml

    doc = load_yaml(LAB.read_text(), str(LAB))
    doc.update(changes)
    try:
        s = controller_from_dict(doc, "c.yaml")
    except InputError as exc:
        assert str(exc).startswith("controller file c.yaml: ")
    else:
        assert np.all(np.isfinite(s.gains)) and s.sample_time > 0 and s.tau > 0 and s.v_max > 0
        s.to_dict()
