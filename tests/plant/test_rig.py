"""Rig files: the shipped rigs load, and every kind of bad value names its key."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from rip_cli.core.errors import InputError
from rip_cli.plant.model import PLANT_KEYS, Plant
from rip_cli.plant.rig import load_rig, rig_from_dict
from tests.conftest import QUBE, SRV02

QUBE_DOC = yaml.safe_load(QUBE.read_text())


def test_shipped_qube_has_spec_values(qube_rig):
    p = qube_rig.plant
    assert (p.J0, p.J1, p.m1, p.L0, p.l1) == (2.2879e-4, 3.3282e-5, 0.024, 0.085, 0.0645)
    assert (p.k, p.R, p.J_M, p.B_M, p.g) == (0.042, 8.4, 4.0e-6, 0.0, 9.81)
    assert qube_rig.sensors.sample_time == 0.002
    assert qube_rig.sensors.alpha_cpr == qube_rig.sensors.beta_cpr == 2048
    assert qube_rig.actuator.v_max == 10.0 and qube_rig.actuator.delay == 0


def test_shipped_rigs_differ_in_scale(qube_rig, srv02_rig):
    # The second rig is a geared rig with a long arm and a heavier pendulum.
    assert srv02_rig.plant.L0 > 2 * qube_rig.plant.L0
    assert srv02_rig.plant.m1 > 4 * qube_rig.plant.m1
    assert srv02_rig.plant.J_M > 100 * qube_rig.plant.J_M


def test_phi_and_rho_by_hand(qube_rig):
    p = qube_rig.plant
    phi = p.phi()
    expected = [
        p.J_M + p.J0 + p.m1 * p.L0**2,
        p.m1 * p.L0 * p.l1,
        p.m1 * p.l1**2,
        p.C0 + p.k**2 / p.R - p.B_M,
        p.C1,
        p.k / p.R,
        p.m1 * p.g * p.l1,
    ]
    np.testing.assert_allclose(phi, expected, rtol=1e-15)
    np.testing.assert_allclose(p.rho(), np.array(expected) / (p.J1 + expected[2]), rtol=1e-15)
    # Hand-computed figures for the QUBE: rho2 = m1 L0 l1 / (J1 + m1 l1^2).
    assert p.rho()[1] == pytest.approx(0.024 * 0.085 * 0.0645 / (3.3282e-5 + 0.024 * 0.0645**2), rel=1e-12)


def test_plant_broadcasts_over_batches(qube_rig):
    factors = np.array([0.9, 1.0, 1.1])
    batch = qube_rig.plant.scaled({"m1": factors})
    rho = batch.rho()
    assert rho.shape == (3, 7)
    for i, f in enumerate(factors):
        single = qube_rig.plant.scaled({"m1": f}).rho()
        np.testing.assert_allclose(rho[i], single, rtol=1e-14)
    np.testing.assert_allclose(rho[1], qube_rig.plant.rho(), rtol=1e-14)


def test_a_loaded_rig_carries_the_sha256_of_the_bytes_it_was_read_from():
    """Provenance and the gains' lineage compare it: the file is not read again."""
    import hashlib

    assert load_rig(QUBE).sha256 == hashlib.sha256(QUBE.read_bytes()).hexdigest()
    assert rig_from_dict(yaml.safe_load(QUBE.read_text())).sha256 == ""  # made in memory: no file
    assert load_rig(QUBE) == load_rig(QUBE)


def test_g_is_optional():
    doc = copy.deepcopy(QUBE_DOC)
    del doc["plant"]["g"]
    assert rig_from_dict(doc).plant.g == 9.81


def test_null_cpr_means_ideal_sensor():
    doc = copy.deepcopy(QUBE_DOC)
    doc["sensors"]["alpha_cpr"] = None
    rig = rig_from_dict(doc)
    assert rig.sensors.alpha_step is None
    assert rig.sensors.beta_step == pytest.approx(2 * np.pi / 2048)


@pytest.mark.parametrize("key", [k for k in PLANT_KEYS if k != "g"])
def test_missing_plant_key_is_named(key):
    doc = copy.deepcopy(QUBE_DOC)
    del doc["plant"][key]
    with pytest.raises(InputError, match=rf"missing required key 'plant\.{key}'"):
        rig_from_dict(doc, source="x.yaml")


@pytest.mark.parametrize("key", ["J0", "J1", "m1", "L0", "l1", "k", "R"])
@pytest.mark.parametrize("value", [0, -1.0])
def test_non_positive_values_are_named(key, value):
    doc = copy.deepcopy(QUBE_DOC)
    doc["plant"][key] = value
    with pytest.raises(InputError, match=rf"'plant\.{key}' must be positive"):
        rig_from_dict(doc)


@pytest.mark.parametrize(
    "section, key, value, message",
    [
        ("sensors", "sample_time", 0, "'sensors.sample_time' must be between"),
        ("sensors", "sample_time", -0.001, "'sensors.sample_time' must be between"),
        ("sensors", "alpha_cpr", 0, "'sensors.alpha_cpr' must be a positive whole number"),
        ("sensors", "beta_cpr", 20.5, "'sensors.beta_cpr' must be a positive whole number"),
        ("actuator", "v_max", -3, "'actuator.v_max' must be positive"),
        ("actuator", "delay", -1, "'actuator.delay' must be a whole number"),
        ("actuator", "delay", 1.5, "'actuator.delay' must be a whole number"),
        ("actuator", "arm_limit", 0.0, "'actuator.arm_limit' must be an angle in"),
        ("actuator", "arm_limit", 7.0, "'actuator.arm_limit' must be an angle in"),
        ("actuator", "arm_limit", "wide", "'actuator.arm_limit' must be a number"),
        ("plant", "C0", -1e-3, "'plant.C0' must be zero or positive"),
        ("plant", "m1", "heavy", "'plant.m1' must be a number"),
        ("plant", "m1", True, "'plant.m1' must be a number"),
        ("plant", "R", float("nan"), "'plant.R' must be finite"),
    ],
)
def test_bad_values_are_named(section, key, value, message):
    doc = copy.deepcopy(QUBE_DOC)
    doc[section][key] = value
    with pytest.raises(InputError, match=message.replace(".", r"\.")):
        rig_from_dict(doc)


@pytest.mark.parametrize("where", ["", "plant", "sensors", "actuator"])
def test_unknown_keys_are_named(where):
    doc = copy.deepcopy(QUBE_DOC)
    (doc[where] if where else doc)["mass"] = 1.0
    prefix = f"{where}." if where else ""
    with pytest.raises(InputError, match=rf"unknown key '{prefix}mass'"):
        rig_from_dict(doc)


def test_sections_optional_but_required_on_demand():
    doc = copy.deepcopy(QUBE_DOC)
    del doc["sensors"], doc["actuator"]
    rig = rig_from_dict(doc, source="bare.yaml")
    with pytest.raises(InputError, match="bare.yaml: has no 'sensors' section, which verify needs"):
        rig.require("sensors", "verify")


@pytest.mark.parametrize(
    "text, message",
    [
        ("plant: [1, 2", "not valid YAML at line"),
        ("- 1\n- 2\n", "expected a mapping"),
        ("plant: 3\n", "'plant' must be a mapping"),
        ("name: x\n", "missing required section 'plant'"),
        ("!!python/object/apply:os.system ['true']\n", "not valid YAML"),
    ],
)
def test_malformed_files(tmp_path, text, message):
    path = tmp_path / "rig.yaml"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        load_rig(path)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_rig(tmp_path / "nope.yaml")


@settings(max_examples=60, deadline=None)
@given(
    key=st.sampled_from([k for k in PLANT_KEYS]),
    value=st.one_of(st.text(max_size=5), st.none(), st.lists(st.integers(), max_size=2), st.floats(allow_nan=True)),
)
def test_any_plant_value_is_validated_or_accepted(key, value):
    doc = copy.deepcopy(QUBE_DOC)
    doc["plant"][key] = value
    try:
        rig = rig_from_dict(doc)
    except InputError as exc:
        # Either the value itself is named, or the plant it makes is not a pendulum.
        assert f"plant.{key}" in str(exc) or "do not describe a physical pendulum" in str(exc)
    else:
        # Accepted values are finite numbers within range.
        got = getattr(rig.plant, key)
        assert np.isfinite(got)
        assert isinstance(value, float)


def test_plant_scaled_rejects_unknown_keys(qube_rig):
    with pytest.raises(InputError, match="unknown plant parameter"):
        qube_rig.plant.scaled({"mass": 2.0})


def test_srv02_loads():
    rig = load_rig(SRV02)
    assert rig.actuator.delay == 1
    assert isinstance(rig.plant, Plant)
