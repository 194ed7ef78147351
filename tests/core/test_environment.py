"""The RIP_* variables' one parser (docs/contract.md, Every command): any text either gives a
positive, finite value within the table's largest (a whole one for a count), or one
InputError naming the variable."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rip_cli.core.environment import VARIABLES, env_flag, env_number
from rip_cli.core.errors import InputError

TEXTS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10**30, 10**30).map(str),
    st.sampled_from(["", " ", "abc", "1e-30", "1e400", "-0", "0.0", "nan", "inf", "-inf", "1_000", "0x10", "2.5"]),
    st.text(max_size=12),
)


@settings(max_examples=200, deadline=None)
@given(name=st.sampled_from(sorted(VARIABLES)), text=TEXTS)
def test_every_value_is_taken_within_its_range_or_refused_by_name(name, text):
    if "\x00" in text or any(0xD800 <= ord(c) <= 0xDFFF for c in text):
        return  # the environment cannot hold a NUL or a lone surrogate
    spec = VARIABLES[name]
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(name, text)
        try:
            value = env_number(name, default=None)
        except InputError as exc:
            value = exc
    if isinstance(value, InputError):
        exc = value
        assert str(exc).startswith(f"{name} must be a positive")
        return
    if not text.strip():
        assert value is None
        return
    assert math.isfinite(value) and 0 < value <= spec.most
    if spec.whole:
        assert isinstance(value, int)


@pytest.mark.parametrize("text, expected", [("1", True), ("TRUE", True), ("on", True), ("0", False),
                                            ("no", False), ("", False)])
def test_rip_strict_reads_the_usual_switch_words(monkeypatch, text, expected):
    monkeypatch.setenv("RIP_STRICT", text)
    assert env_flag("RIP_STRICT") is expected


def test_rip_strict_refuses_another_word(monkeypatch):
    monkeypatch.setenv("RIP_STRICT", "2")
    with pytest.raises(InputError, match="RIP_STRICT must be 1 or 0"):
        env_flag("RIP_STRICT")
