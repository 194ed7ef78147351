"""``rip verify --x0 hanging``: every option of verify acts in the mode or is refused (docs/contract.md, rip verify).

The swing-up's Monte Carlo runs in chunks of plants, in this process or on a Dask cluster,
with the same answer for any chunking (without encoder noise); the memory guard and the
chunk-size check apply before anything runs; options that have no meaning from hanging
are refused with a message, never silently ignored.
"""

from __future__ import annotations

import numpy as np
import pytest

from rip_cli.artefacts.store import save_artefact
from rip_cli.swingup.checks import SwingUpLimits
from rip_cli.swingup.verify import swingup_figure, verify_swingup
from rip_cli.verify.montecarlo import BLOCK
from tests.conftest import QUBE

from .test_swingup import design

#: Long (swing-ups, Monte Carlo, clusters, real-log refinements): left out of the fast subset.
pytestmark = pytest.mark.slow

# A short swing-up: caught within 3 s, balanced for 1 s after. Enough to tell plants apart.
SHORT = dict(duration=4.0, limits=SwingUpLimits(catch_time=3.0, settle_time=0.5), seed=4)


def _mc(result) -> dict:
    out = result.to_dict()
    return {"checks": out["checks"], "nominal": out["nominal"], "monte_carlo": out["monte_carlo"]}


@pytest.fixture(scope="module")
def swing(qube_rig):
    return design(qube_rig)


@pytest.fixture(scope="module")
def reference(qube_rig, swing):
    """BLOCK + 3 plants in one chunk, in this process."""
    K, d = swing
    return verify_swingup(K, d.params, d.rho, qube_rig, monte_carlo=BLOCK + 3, chunk_size=2 * BLOCK, **SHORT)


def test_chunking_does_not_change_the_answer(qube_rig, swing, reference):
    K, d = swing
    chunked = verify_swingup(K, d.params, d.rho, qube_rig, monte_carlo=BLOCK + 3, chunk_size=BLOCK, **SHORT)
    assert _mc(chunked) == _mc(reference)
    # The plot's envelope is block 0's, whatever the chunking, and says so.
    assert chunked.envelope["plants"] == reference.envelope["plants"] == BLOCK
    np.testing.assert_array_equal(chunked.envelope["abs_beta"], reference.envelope["abs_beta"])
    labels = {text.get_text() for ax in swingup_figure(chunked).axes for text in ax.get_legend().get_texts()}
    assert f"Monte Carlo 5–95 % (first {BLOCK} plants)" in labels


def test_with_noise_the_chunk_size_does_not_change_the_answer(qube_rig, swing):
    """Plant i, its state near hanging and its encoder noise come from block i // BLOCK's own
    stream (rip_cli/verify/montecarlo.py): with noise too, two chunk sizes give one answer."""
    K, d = swing
    kw = dict(SHORT, monte_carlo=BLOCK + 3, noise_std=2e-3)
    one = verify_swingup(K, d.params, d.rho, qube_rig, chunk_size=2 * BLOCK, **kw)
    two = verify_swingup(K, d.params, d.rho, qube_rig, chunk_size=BLOCK, **kw)
    assert _mc(one) == _mc(two)
    quiet = verify_swingup(K, d.params, d.rho, qube_rig, chunk_size=BLOCK, **dict(kw, noise_std=0.0))
    assert _mc(quiet)["monte_carlo"] != _mc(one)["monte_carlo"]  # the noise is there


def test_plant_i_does_not_depend_on_the_run_size(qube_rig, swing, reference):
    """The first 20 plants (and their states near hanging) of a 20-plant run are the reference's first 20."""
    K, d = swing
    small = verify_swingup(K, d.params, d.rho, qube_rig, monte_carlo=20, **SHORT).monte_carlo
    np.testing.assert_array_equal(small.rho, reference.monte_carlo.rho[:20])
    np.testing.assert_array_equal(small.x0, reference.monte_carlo.x0[:20])
    np.testing.assert_array_equal(small.metrics.catch_time, reference.monte_carlo.metrics.catch_time[:20])


def test_a_mixed_sample(reference):
    """The reference can tell a wrong merge: some plants pass, the counts add up."""
    mc = reference.to_dict()["monte_carlo"]
    assert mc["plants"] == BLOCK + 3 and sum(mc["attempts"]) == BLOCK + 3
    assert 0 < mc["passed_plants"] <= BLOCK + 3


def test_the_chunks_run_on_a_dask_cluster(qube_rig, swing, reference):
    distributed = pytest.importorskip("distributed")
    from rip_cli.verify.distributed import DaskExecutor

    K, d = swing
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=":0", silence_logs=50) as cluster:
        with distributed.Client(cluster) as client:
            client.wait_for_workers(2, timeout=60)
            with distributed.get_task_stream(client) as stream:
                result = verify_swingup(K, d.params, d.rho, qube_rig, monte_carlo=BLOCK + 3, chunk_size=BLOCK,
                                        executor=DaskExecutor(client), **SHORT)
    assert _mc(result) == _mc(reference)
    ran = [task["key"] for task in stream.data if "run_chunk" in str(task["key"])]
    assert len(ran) == 2  # the two chunks, on the cluster


@pytest.fixture(scope="module")
def swing_gains(tmp_path_factory, swing):
    """The module's swing-up as a gains artefact, as ``design --swing-up`` writes its arrays."""
    from rip_cli.artefacts.store import save_artefact

    K, d = swing
    path = tmp_path_factory.mktemp("hanging") / "gains.npz"
    save_artefact(path, "rip.gains/1", {"K": np.asarray(K, float), "dt": np.array(0.0), **d.arrays()},
                  {"tool": "test"})
    return path


HANGING_ARGS = ("--x0", "hanging", "--duration", "4", "--catch-time", "3", "--settle-time", "0.5", "--json")


def test_cli_dask_is_used_from_hanging(rip, swing_gains):
    pytest.importorskip("distributed")
    args = ("verify", swing_gains, "--rig", QUBE, *HANGING_ARGS, "--monte-carlo", "3")
    local = rip(*args)
    dask = rip(*args, "--dask", "local:1")
    assert local.exit_code == dask.exit_code
    assert local.json() == dask.json()
    # The options given act (they were once compared with another click's enum, and ignored).
    limits, loop = local.json()["limits"], local.json()["loop"]
    assert limits["settle_time"] == 0.5 and limits["catch_time"] == 3.0
    assert loop["duration"] == pytest.approx(4.0, abs=0.01)
    assert "running on dask local:1 (1 workers)" in dask.stderr


@pytest.mark.parametrize("extra, message", [
    (("--inner-loop",), "--inner-loop does not apply to --x0 hanging"),
    (("--region-max", "0.5"), "--region"),
    (("--region",), "--region"),
    (("--chunk-size", "100"), "--chunk-size must be a multiple of 250"),
])
def test_cli_options_without_meaning_from_hanging_are_refused(rip, swing_gains, tmp_path, extra, message):
    res = rip("verify", swing_gains, "--rig", QUBE, *HANGING_ARGS, "--report", tmp_path / "v.json", *extra)
    assert res.exit_code == 1
    assert res.stderr.strip().splitlines() == [line for line in res.stderr.strip().splitlines()
                                               if line.startswith("rip: error: ")]
    assert message in res.stderr and not (tmp_path / "v.json").exists()


def test_cli_memory_guard_applies_from_hanging(rip, swing_gains, monkeypatch):
    monkeypatch.setenv("RIP_MAX_MEMORY_MB", "1")
    res = rip("verify", swing_gains, "--rig", QUBE, *HANGING_ARGS, "--monte-carlo", "2000")
    assert res.exit_code == 1 and "--monte-carlo 2000" in res.stderr and "--chunk-size" in res.stderr


def test_cli_dask_without_monte_carlo_says_it_is_unused(rip, swing_gains):
    res = rip("verify", swing_gains, "--rig", QUBE, *HANGING_ARGS, "--dask", "local:1")
    assert "--dask runs the Monte Carlo plants" in res.stderr
    assert "running on dask" not in res.stderr
    assert np.isfinite(res.json()["nominal"][0]["max_abs_alpha"])


def test_swing_up_gains_balance_on_their_gains_without_x0_hanging(swing_gains, swing, tmp_path):
    """Without --x0 hanging, a swing-up artefact is verified at the top: what balances is its
    balance gains as u = -K x (registry: LoopController.balancing), the same checks as those
    gains in an artefact of their own."""
    from rip_cli.artefacts.store import save_artefact
    from rip_cli.loop.controllers import StateFeedback
    from rip_cli.loop.registry import load_controller_source
    from rip_cli.plant.rig import load_rig
    from rip_cli.verify.balance import verify_files
    from rip_cli.verify.batches import Limits
    from rip_cli.verify.runs import BalanceOptions

    source = load_controller_source(swing_gains, rig=load_rig(QUBE))
    balancing = source.balancing()
    assert source.kind == "swing-up" and balancing.kind == "gains"
    assert isinstance(balancing.controller, StateFeedback) and balancing.artefact is source.artefact
    K, _ = swing
    plain = tmp_path / "plain.npz"
    save_artefact(plain, "rip.gains/1", {"K": np.asarray(K, float), "dt": np.array(0.0)}, {"tool": "test"})
    common = BalanceOptions(duration=2.0, limits=Limits(settle_time=1.0))
    swung, alone = verify_files(swing_gains, QUBE, run=common), verify_files(plain, QUBE, run=common)
    assert swung.to_dict()["checks"] == alone.to_dict()["checks"]
    assert swung.to_dict()["nominal"] == alone.to_dict()["nominal"]


def test_cli_from_hanging_reads_the_gains_and_the_rig_once(rip, swing_gains, monkeypatch):
    """Each input file is read once per run (docs/contract.md, Artefacts): the gains' kind,
    swing-up and lineage, the rig's values and sha256."""
    from rip_cli.core import inputs

    seen: list[str] = []
    real = inputs.read_limited
    monkeypatch.setattr(inputs, "read_limited",
                        lambda handle, limit, where: seen.append(where) or real(handle, limit, where))
    res = rip("verify", swing_gains, "--rig", QUBE, *HANGING_ARGS)
    assert res.exit_code in (0, 3), res.stderr
    assert sum(w.endswith(f" {swing_gains}") for w in seen) == 1, seen
    assert sum(w.endswith(f" {QUBE}") for w in seen) == 1, seen


def test_the_json_says_which_loop_the_catch_predicts(rip, swing_gains, tmp_path, qube_rig):
    """The plant runs an identified model's delay; the catch test predicts the rig's loop, as the
    exported controller does (docs/contract.md, verify from hanging: ``loop.catch_timing``)."""
    rho = tmp_path / "rho.npz"
    save_artefact(rho, "rip.rho/1", {"rho": qube_rig.plant.rho(), "rho_cov": np.eye(7) * 1e-12,
                                     "delay": np.array(1.5), "delay_std": np.array(0.01)}, {})
    result = rip("verify", swing_gains, "--rig", QUBE, "--model", rho, *HANGING_ARGS)
    assert result.exit_code in (0, 3), result.stderr
    loop = result.json()["loop"]
    assert loop["delay"] == 1.5
    assert loop["catch_timing"] == {"sample_time": qube_rig.sensors.sample_time, "delay": qube_rig.actuator.delay}
