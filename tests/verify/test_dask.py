"""Monte Carlo in chunks: the same answer for every chunking and on a real Dask cluster.

A scheduler and two worker processes on 127.0.0.1 (a LocalCluster with Nannies) run
the chunks; a worker is killed in the middle of a run, once with retries (the answer
is unchanged) and once with none allowed (the run says how many plants ran, exit 1).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

import numpy as np
import pytest

from rip_cli.artefacts.store import save_artefact
from rip_cli.control.design import design_for
from rip_cli.core.errors import InputError
from rip_cli.plant.linearize import linearize
from rip_cli.verify.balance import verify
from rip_cli.verify.batches import Limits
from rip_cli.verify.montecarlo import BLOCK, IncompleteMonteCarlo, Reduction, run_chunk
from rip_cli.verify.robustness import balance_spec
from tests.conftest import QUBE

#: Long (swing-ups, Monte Carlo, clusters, real-log refinements): left out of the fast subset.
pytestmark = pytest.mark.slow

distributed = pytest.importorskip("distributed")

# Gains at 60 % on plants within ±30 %: a mixed sample, so counts and worst cases mean something.
SHORT = dict(duration=1.0, limits=Limits(settle_time=0.5), x0=[[0, 0.1, 0, 0]], spread=0.3, seed=3)
LONG = dict(SHORT, duration=2.0, limits=Limits(settle_time=1.0))


def _comparable(result) -> dict:
    out = result.to_dict()
    out["monte_carlo"].pop("chunks")
    out["monte_carlo"].pop("chunk_size")
    return out


@pytest.fixture(scope="module")
def gains(qube_rig):
    return design_for(linearize(qube_rig.plant.rho(), dt=qube_rig.sensors.sample_time)).K * 0.6


@pytest.fixture(scope="module")
def reference(qube_rig, gains):
    """600 plants in-process, in chunks of one block."""
    return verify(gains, qube_rig, monte_carlo=600, chunk_size=BLOCK, keep_plants=True, **SHORT)


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=":0", silence_logs=50) as cluster:
        with distributed.Client(cluster) as c:
            yield c


@pytest.fixture(scope="module")
def long_reference(qube_rig, gains):
    return _comparable(verify(gains, qube_rig, monte_carlo=1500, **LONG))


def _executor(client):
    from rip_cli.verify.distributed import DaskExecutor

    client.wait_for_workers(2, timeout=60)
    return DaskExecutor(client, address=client.scheduler.address)


# --------------------------------------------------------------------------------------
# In-process: chunking does not change the answer


def test_reference_is_a_mixed_sample(reference):
    mc = reference.monte_carlo
    assert 0 < mc.passed_plants < 600
    assert mc.to_dict()["plants_run"] == 600 and mc.chunks == 3
    lo, hi = mc.interval
    assert lo < mc.success_rate < hi
    # Reduced counts agree with the kept per-plant arrays.
    ratios = mc.ratios()
    assert mc.passed_plants == int(np.all(ratios <= 1.0, axis=(1, 2)).sum())
    assert ratios[mc.worst()["plant"]].max() == ratios.max()
    # The five worst cases: the largest descending-sorted ratios, ties to the highest index,
    # as if every plant had been kept (the chunks keep only their own five).
    flat = np.where(np.isnan(ratios), np.inf, ratios).reshape(600, -1)
    keys = [tuple(-np.sort(-row)) + (i,) for i, row in enumerate(flat)]
    expected = [k[-1] for k in sorted(keys, reverse=True)[:5]]
    assert [w["plant"] for w in mc.to_dict()["worst_cases"]] == expected
    assert mc.to_dict()["worst_cases"][0] == mc.to_dict()["worst"]
    assert mc.failures() == {name: int(np.any(ratios[:, :, c] > 1, axis=1).sum())
                             for c, name in enumerate(mc.failures())}


def test_sensitivity_is_the_correlation_with_the_stress_score(reference):
    """The streamed sums give numpy's correlation of each deviation with the capped mean ratio."""
    from rip_cli.verify.robustness import STRESS_CAP

    mc = reference.monte_carlo
    stress = np.minimum(mc.ratios().reshape(mc.n_plants, -1), STRESS_CAP).mean(axis=1)
    for i, name in enumerate(mc.parameter_names):
        assert mc.sensitivity[name] == pytest.approx(np.corrcoef(mc.deviations[:, i], stress)[0, 1], abs=1e-9)
    # A stronger motor (k) helps, more armature resistance (R) hurts.
    assert mc.sensitivity["k"] < -0.2 and mc.sensitivity["R"] > 0.2


@pytest.mark.parametrize("chunk_size", [2 * BLOCK, 4 * BLOCK])
def test_chunk_size_does_not_change_the_answer(qube_rig, gains, reference, chunk_size):
    other = verify(gains, qube_rig, monte_carlo=600, chunk_size=chunk_size, keep_plants=True, **SHORT)
    assert _comparable(other) == _comparable(reference)
    np.testing.assert_array_equal(other.monte_carlo.rho, reference.monte_carlo.rho)


def test_plant_i_does_not_depend_on_the_run_size(qube_rig, gains, reference):
    """The first 300 plants of a 300-plant run are the first 300 of the 600-plant run."""
    small = verify(gains, qube_rig, monte_carlo=300, keep_plants=True, **SHORT).monte_carlo
    np.testing.assert_array_equal(small.rho, reference.monte_carlo.rho[:300])
    np.testing.assert_array_equal(small.metrics.max_abs_beta, reference.monte_carlo.metrics.max_abs_beta[:300])


def test_noise_per_block_does_not_depend_on_chunking(qube_rig, gains):
    kw = dict(SHORT, monte_carlo=500, noise_std=2e-3)
    a = verify(gains, qube_rig, chunk_size=BLOCK, **kw)
    b = verify(gains, qube_rig, chunk_size=2 * BLOCK, **kw)
    quiet = verify(gains, qube_rig, chunk_size=2 * BLOCK, **dict(kw, noise_std=0.0))
    assert _comparable(a) == _comparable(b)
    assert a.monte_carlo.worst_values.tolist() != quiet.monte_carlo.worst_values.tolist()  # the noise is there


def test_reduction_folds_in_block_order_whatever_the_arrival(qube_rig, gains, reference):
    spec = reference.monte_carlo
    mc_spec = balance_spec(_loop_of(qube_rig, gains), np.array([[0, 0.1, 0, 0.0]]), _draws(qube_rig), 600, 3)
    chunks = [run_chunk(mc_spec, start, stop) for start, stop in mc_spec.chunks(BLOCK)]
    forward, backward = Reduction(mc_spec, BLOCK), Reduction(mc_spec, BLOCK)
    for c in chunks:
        forward.add(c)
    for c in reversed(chunks):
        backward.add(c)
    assert forward.result().to_dict() == backward.result().to_dict()
    assert forward.result().to_dict()["success_rate"] == spec.success_rate
    missing = Reduction(mc_spec, BLOCK)
    missing.add(chunks[0]), missing.add(chunks[2])
    with pytest.raises(IncompleteMonteCarlo, match="350 of 600 plants ran"):
        missing.result()


def _loop_of(rig, K):
    from rip_cli.loop.closed_loop import ClosedLoop
    from rip_cli.verify.batches import Batches

    return Batches(ClosedLoop.from_rig(rig, K), 500, SHORT["limits"])


def _draws(rig):
    from rip_cli.verify.plants import PlantDraws

    return PlantDraws("physical", plant=rig.plant, spread=0.3)


def test_chunk_size_must_be_whole_blocks(qube_rig, gains):
    with pytest.raises(InputError, match="--chunk-size must be a multiple of 250"):
        verify(gains, qube_rig, monte_carlo=10, chunk_size=300, **SHORT)


# --------------------------------------------------------------------------------------
# On a cluster: scheduler and two worker processes on 127.0.0.1


def test_cluster_gives_the_in_process_answer(client, qube_rig, gains, reference):
    on_cluster = verify(gains, qube_rig, monte_carlo=600, chunk_size=BLOCK, executor=_executor(client), **SHORT)
    assert _comparable(on_cluster) == _comparable(reference)


def _kill_a_busy_worker(client, killed: list) -> threading.Thread:
    """Once a chunk is running, SIGKILL the worker process running it (its Nanny restarts it)."""

    def kill():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            busy = [w for w, keys in client.processing().items() if keys]
            if busy:
                pids = client.run(os.getpid, workers=busy[:1])
                os.kill(pids[busy[0]], signal.SIGKILL)
                killed.append(busy[0])
                return
            time.sleep(0.05)

    thread = threading.Thread(target=kill, daemon=True)
    thread.start()
    return thread


def test_a_worker_killed_mid_run_has_its_chunks_rerun(client, qube_rig, gains, long_reference):
    executor = _executor(client)
    killed: list = []
    thread = _kill_a_busy_worker(client, killed)
    result = verify(gains, qube_rig, monte_carlo=1500, chunk_size=BLOCK, executor=executor, **LONG)
    thread.join()
    assert killed, "no worker was killed during the run"
    assert _comparable(result) == long_reference


def test_a_run_that_cannot_complete_says_how_many_plants_ran(client, rip, tmp_path, gains):
    executor = _executor(client)
    path = tmp_path / "gains.npz"
    save_artefact(path, "rip.gains/1", {"K": np.asarray(gains, float), "dt": np.array(0.0)}, {"tool": "test"})
    report = tmp_path / "report.json"
    client.run_on_scheduler(_set_allowed_failures, 0)
    try:
        killed: list = []
        thread = _kill_a_busy_worker(client, killed)
        res = rip("verify", path, "--rig", QUBE, "--monte-carlo", "1500", "--chunk-size", "250", "--duration", "2",
                  "--settle-time", "1", "--x0", "0,0.1,0,0", "--spread", "0.3", "--seed", "3", "--json",
                  "--report", report, "--dask", executor.address)
        thread.join()
    finally:
        client.run_on_scheduler(_set_allowed_failures, 3)
    assert killed
    assert res.exit_code == 1 and res.stdout == ""
    assert "Monte Carlo incomplete:" in res.stderr and "of 1500 plants ran" in res.stderr
    ran = int(res.stderr.split("Monte Carlo incomplete: ")[1].split()[0])
    assert 0 <= ran < 1500 and ran % BLOCK == 0
    lines = res.stderr.strip().splitlines()
    assert lines[-1].startswith("rip: error: Monte Carlo incomplete:") and "Traceback" not in res.stderr
    assert not report.exists()


def _set_allowed_failures(value, dask_scheduler=None):
    dask_scheduler.allowed_failures = value


def test_ctrl_c_cancels_the_futures(client, qube_rig, gains):
    executor = _executor(client)

    def interrupt(done, total):
        raise KeyboardInterrupt

    from rip_cli.verify.montecarlo import run

    spec = balance_spec(_loop_of(qube_rig, gains), np.array([[0, 0.1, 0, 0.0]]), _draws(qube_rig), 2000, 3)
    with pytest.raises(KeyboardInterrupt):
        run([spec], BLOCK, executor, progress=interrupt)
    deadline = time.monotonic() + 30
    while client.run_on_scheduler(_task_count) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert client.run_on_scheduler(_task_count) == 0


def _task_count(dask_scheduler=None):
    return len(dask_scheduler.tasks)


# --------------------------------------------------------------------------------------
# The command line


def test_cli_dask_local_matches_in_process(rip, tmp_path, gains):
    path = tmp_path / "gains.npz"
    save_artefact(path, "rip.gains/1", {"K": np.asarray(gains, float), "dt": np.array(0.0)}, {"tool": "test"})
    args = ["verify", path, "--rig", QUBE, "--monte-carlo", "300", "--duration", "1", "--settle-time", "0.5",
            "--x0", "0,0.1,0,0", "--spread", "0.3", "--seed", "3", "--json", "--chunk-size", "250"]
    local = rip(*args)
    dask = rip(*args, "--dask", "local:2")
    assert local.exit_code == dask.exit_code == 3  # a mixed sample fails monte_carlo_success
    assert local.json() == dask.json()
    assert "running on dask local:2 (2 workers)" in dask.stderr
    # The link only when the dashboard can be served (bokeh beside the local scheduler).
    import importlib.util

    assert ("; dashboard: http://127.0.0.1:" in dask.stderr) == (importlib.util.find_spec("bokeh") is not None)


@pytest.mark.parametrize("address", ["loco", "local:0", "tcp//host", "local:x"])
def test_cli_bad_address(rip, tmp_path, gains, address):
    path = tmp_path / "gains.npz"
    save_artefact(path, "rip.gains/1", {"K": np.asarray(gains, float), "dt": np.array(0.0)}, {"tool": "test"})
    res = rip("verify", path, "--rig", QUBE, "--monte-carlo", "10", "--duration", "1", "--settle-time", "0.5",
              "--dask", address)
    assert res.exit_code == 1 and "--dask" in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_cli_without_dask_says_how_to_install_it(rip, tmp_path, gains, monkeypatch):
    path = tmp_path / "gains.npz"
    save_artefact(path, "rip.gains/1", {"K": np.asarray(gains, float), "dt": np.array(0.0)}, {"tool": "test"})
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    res = rip("verify", path, "--rig", QUBE, "--monte-carlo", "10", "--duration", "1", "--settle-time", "0.5",
              "--dask", "local")
    assert res.exit_code == 1
    assert res.stderr.strip().splitlines() == ["rip: error: --dask needs dask.distributed, which is not installed: "
                                               "pip install 'rip-cli[dask]'"]
