"""Rig files as people type them, and YAML that must not be read."""

from __future__ import annotations

import pytest

from rip_cli.core.errors import InputError
from rip_cli.core.yamlio import MAX_DEPTH, load_yaml
from rip_cli.plant.rig import load_rig
from tests.conftest import QUBE

TEXT = QUBE.read_text()


@pytest.mark.parametrize("typed, value", [
    ("5e-5", 5e-5), ("5E-5", 5e-5), ("1e-3", 1e-3), ("1E3", 1e3), ("+2.5e+3", 2500.0), (".5", 0.5),
    ("5.0e-5", 5e-5), ("1_000", 1000), ("-.5e-1", -0.05),
])
def test_numbers_as_people_type_them(typed, value):
    assert load_yaml(f"x: {typed}\n", "f") == {"x": value}


def test_quoted_numbers_stay_text_and_the_error_says_so(tmp_path):
    assert load_yaml("x: '5e-5'\n", "f") == {"x": "5e-5"}
    path = tmp_path / "rig.yaml"
    path.write_text(TEXT.replace("C1: 5.0e-5", "C1: '5e-5'"))
    with pytest.raises(InputError, match=r"'plant.C1' must be a number, got '5e-5' \(it is quoted"):
        load_rig(path)


def test_a_rig_file_with_typed_exponents_loads(tmp_path):
    path = tmp_path / "rig.yaml"
    path.write_text(TEXT.replace("C1: 5.0e-5", "C1: 5e-5").replace("C0: 1.0e-3", "C0: 1e-3")
                    .replace("J_M: 4.0e-6", "J_M: 4E-6"))
    rig = load_rig(path)
    assert (rig.plant.C1, rig.plant.C0, rig.plant.J_M) == (5e-5, 1e-3, 4e-6)


def test_duplicate_keys_are_an_error_naming_the_key(tmp_path):
    path = tmp_path / "rig.yaml"
    path.write_text(TEXT.replace("  C1: 5.0e-5", "  C1: 5.0e-5\n  C1: 5.0e-4"))
    with pytest.raises(InputError, match=r"rig.yaml, line \d+: duplicate key 'C1' \(first at line \d+\)"):
        load_rig(path)


def test_every_bad_key_is_reported_at_once(tmp_path):
    path = tmp_path / "rig.yaml"
    path.write_text(TEXT.replace("  m1: 0.024", "  m1: heavy").replace("  R: 8.4", "  R: -1")
                    .replace("  g: 9.81", "  g: 9.81\n  mass: 2").replace("sample_time: 0.002", "sample_time: 0"))
    with pytest.raises(InputError) as info:
        load_rig(path)
    message = str(info.value)
    assert "4 problems" in message
    for part in ("unknown key 'plant.mass'", "'plant.m1' must be a number", "'plant.R' must be positive",
                 "'sensors.sample_time' must be between"):
        assert part in message


@pytest.mark.parametrize("key, typed, shown", [
    ("l1: 0.0645", "l1: 1000", "'plant.l1' = 1000 m is outside the range of lab pendulums (0.01 to 1 m)"),
    ("m1: 0.024", "m1: 1e-30", "'plant.m1' = 1e-30 kg is outside the range of lab pendulums (0.001 to 5 kg)"),
    ("sample_time: 0.002", "sample_time: 0.5", "'sensors.sample_time' = 0.5 s is outside"),
])
def test_implausible_values_are_warned_with_the_range(tmp_path, key, typed, shown):
    path = tmp_path / "rig.yaml"
    path.write_text(TEXT.replace(key, typed))
    try:
        rig = load_rig(path)
    except InputError as exc:  # a value so far off that the whole is no pendulum
        pytest.fail(str(exc))
    assert any(shown in warning for warning in rig.warnings), rig.warnings


def test_the_shipped_rigs_are_plausible():
    from tests.conftest import SRV02

    assert load_rig(QUBE).warnings == () and load_rig(SRV02).warnings == ()


def test_an_alias_bomb_is_refused_quickly(tmp_path):
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 10)]
    path = tmp_path / "bomb.yaml"
    path.write_text(TEXT.replace("name: qube-servo-2", "\n".join(lines) + "\nname: *a9"))
    with pytest.raises(InputError, match="expands to more than") as refused:
        load_rig(path)
    # The unbounded version formatted the expanded value (9^10 items) into its message.
    assert len(str(refused.value)) < 1000


def test_small_aliases_are_fine():
    assert load_yaml("a: &v 1.5e-3\nb: *v\n", "f") == {"a": 1.5e-3, "b": 1.5e-3}


@pytest.mark.parametrize("text, message", [
    ("x: " + "[" * 50_000, f"nested more than {MAX_DEPTH} levels deep"),
    ("x: " + "9" * 5000, "an integer of 5000 digits"),
    ("a: &a [*a]", "refers to the mapping or list that contains it"),
    ("? [1]\n: 2", "mapping key is itself a list"),
    ("x: \x07", "characters YAML does not allow"),
    ("x: !!python/object/apply:os.system [true]", "not valid YAML"),
])
def test_hostile_yaml_is_one_message(text, message):
    with pytest.raises(InputError, match=message):
        load_yaml(text, "rig file f.yaml")


def test_swapped_files_are_named(tmp_path, rip):
    gains = tmp_path / "gains.npz"
    assert rip("linearize", QUBE, "-o", tmp_path / "l.npz", "-q").exit_code == 0
    assert rip("design", tmp_path / "l.npz", "-o", gains, "-q").exit_code == 0
    res = rip("verify", QUBE, "--rig", gains)
    assert res.exit_code == 1 and "codec" not in res.stderr
    assert "is a .npz artefact (rip.gains/1), not a YAML rig file (arguments swapped?)" in res.stderr
    log = tmp_path / "log.csv"
    log.write_text("t,alpha,beta,v\n0,0,0,0\n")
    res = rip("simulate", log, "-o", tmp_path / "x.csv")
    assert res.exit_code == 1 and "is CSV text (an encoder log?), not a YAML rig file" in res.stderr
    res = rip("design", QUBE, "-o", tmp_path / "g.npz")
    assert res.exit_code == 1 and "not a .npz artefact; it is a YAML rig file (arguments swapped?)" in res.stderr
