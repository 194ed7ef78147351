"""Every controller the loop runs comes from one registry (rip_cli/loop/registry.py)."""

from __future__ import annotations

import numpy as np
import pytest

from rip_cli.artefacts.store import save_artefact
from rip_cli.core.errors import InputError
from rip_cli.loop.controllers import KnownInput, StateFeedback
from rip_cli.loop.feedback import ExcitedFeedback, InnerLoop
from rip_cli.loop.law import LawController, LinearLaw
from rip_cli.loop.registry import (
    feedback_controller,
    gains_controller,
    known_input_controller,
    load_controller_source,
)
from tests.conftest import ROOT

K = np.array([[-2.236, 49.121, -1.854, 4.294]])
CONTROLLER_FILE = ROOT / "configs/controllers/qube_decar_pd.yaml"


def _gains(tmp_path, **extra):
    path = tmp_path / "gains.npz"
    save_artefact(path, "rip.gains/1", {"K": K, "dt": np.array(0.002), "delay": np.array(1), **extra}, {})
    return path


def test_a_gains_artefact_is_state_feedback_with_its_timing(tmp_path):
    source = load_controller_source(_gains(tmp_path))
    assert source.kind == "gains" and isinstance(source.controller, StateFeedback)
    assert (source.gains_dt, source.gains_delay) == (0.002, 1)
    np.testing.assert_array_equal(source.K, K)
    assert source.velocity_cutoff(0.002, 8.0) == 8.0  # the option's filter


def test_a_controller_file_is_its_law_with_its_own_filter():
    source = load_controller_source(CONTROLLER_FILE)
    assert source.kind == "controller file" and isinstance(source.controller, LawController)
    assert source.own_filter and source.gains_dt == 0.002 and source.gains_delay == 0
    assert source.velocity_cutoff(0.002, 8.0) == pytest.approx(source.law.velocity_filter.cutoff)
    np.testing.assert_array_equal(source.K, source.law.K.reshape(1, 4))


def test_an_inner_loop_under_gains_is_seen_by_the_linear_checks_as_their_sum(tmp_path):
    inner = LinearLaw.from_feedback(K=[-1.0, 2.0, -0.1, 0.2], about="upright")
    source = load_controller_source(_gains(tmp_path), feedback=inner)
    assert source.kind == "inner loop" and isinstance(source.controller, InnerLoop)
    np.testing.assert_allclose(source.K, K + inner.K[None, :])
    assert source.feedback is inner
    with pytest.raises(InputError, match="--inner-loop with a controller file"):
        load_controller_source(CONTROLLER_FILE, feedback=inner)


def test_the_kinds_made_in_memory():
    fb = LinearLaw.from_feedback(K=[-1.0, 2.0, -0.1, 0.2])
    excited = feedback_controller(fb, np.zeros(3))
    assert isinstance(excited.controller, ExcitedFeedback) and excited.kind == "feedback"
    replay = known_input_controller(np.zeros(3))
    assert isinstance(replay.controller, KnownInput) and replay.kind == "known input"
    assert gains_controller(K).kind == "gains"


def test_a_file_of_neither_kind_is_named(tmp_path):
    bad = tmp_path / "notes.txt"
    bad.write_text("hello\n")
    with pytest.raises(InputError, match="notes.txt"):
        load_controller_source(bad)


#: The modules that read the files a controller is built from.
#: The modules that read input files (controller files are read through plant.rig.read_yaml_file).
READERS = ("rip_cli.artefacts.store", "rip_cli.plant.rig", "rip_cli.loop.registry")


def _refuse(path, what="input"):
    raise AssertionError(f"{what} {path} read again")


def test_a_files_kind_is_known_from_one_read(tmp_path, monkeypatch):
    """The kind comes from the bytes read once; building the controller reads nothing again."""
    from rip_cli.loop import registry

    reads = []
    real = registry.read_input_bytes
    monkeypatch.setattr(registry, "read_input_bytes", lambda path, what="input": reads.append(str(path)) or real(path, what))
    for path, kind in ((CONTROLLER_FILE, "controller file"), (_gains(tmp_path), "gains")):
        reads.clear()
        file = registry.read_controller_input(path)
        assert file.kind == kind and reads == [str(path)]
        with monkeypatch.context() as m:
            for module in READERS:
                m.setattr(f"{module}.read_input_bytes", _refuse)
            assert registry.load_controller_source(file).kind == kind


def test_an_unreadable_file_is_refused_by_the_gains_loader(tmp_path):
    """Its kind is not refused (the command's other checks come first): loading it names the file."""
    from rip_cli.loop.registry import read_controller_input

    file = read_controller_input(tmp_path / "missing.npz")
    assert file.kind == "gains" and file.data is None
    with pytest.raises(InputError, match=r"artefact .*missing\.npz: no such file"):
        load_controller_source(file)
