"""`rip sweep`: LQR weights × the same Monte Carlo per design; ranking, Pareto front, table, cluster."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from rip_cli.control.design import design_for
from rip_cli.core.errors import InputError
from rip_cli.plant.linearize import linearize
from rip_cli.verify.balance import verify
from rip_cli.verify.batches import Limits
from rip_cli.verify.sweep import DesignPoint, grid, pareto_front, parse_range, sweep
from tests.conftest import QUBE

KW = dict(duration=1.5, limits=Limits(settle_time=0.75), x0=[[0, 0.1, 0, 0]], spread=0.3, seed=5)


def test_parse_range():
    np.testing.assert_allclose(parse_range("1:100:3log", "--q1"), [1, 10, 100])
    np.testing.assert_allclose(parse_range("0:1:3", "--q1"), [0, 0.5, 1])
    np.testing.assert_allclose(parse_range("2,5", "--q1"), [2, 5])
    assert parse_range("7", "--r").tolist() == [7.0]
    for bad in ("a:b:3", "0:10:3log", "1:2:0", "", "nan", "__import__('os')"):
        with pytest.raises(InputError, match="--q1"):
            parse_range(bad, "--q1")


def test_grid_is_the_product_with_defaults():
    points = grid({"q1": np.array([1.0, 2.0]), "r": np.array([0.5, 1.0, 2.0])})
    assert len(points) == 6
    assert {p.q[0] for p in points} == {1.0, 2.0} and {p.r for p in points} == {0.5, 1.0, 2.0}
    assert all(p.q[1:] == (50.0, 0.1, 0.5) for p in points)  # rip design's defaults
    with pytest.raises(InputError, match="at most"):
        grid({name: np.arange(1.0, 12.0) for name in ("q1", "q2", "q3", "q4")})


def test_pareto_front():
    robust = np.array([0.9, 0.8, 0.9, 0.7, np.nan])
    fast = np.array([2.0, 1.0, 3.0, 1.5, 0.1])
    assert pareto_front(robust, fast).tolist() == [True, True, False, False, False]


@pytest.fixture(scope="module")
def result(qube_rig):
    # Weak to strong arm weights: the weak ones drop some plants within ±30 %.
    points = [DesignPoint(q=(q1, 50.0, 0.1, 0.5), r=r) for q1 in (0.5, 5.0, 50.0) for r in (1.0, 20.0)]
    return sweep(points, qube_rig, monte_carlo=300, **KW)


def test_each_row_is_the_design_and_verify_of_its_weights(result, qube_rig):
    row = result.rows[3]
    linear = linearize(qube_rig.plant.rho(), dt=qube_rig.sensors.sample_time, delay=qube_rig.actuator.delay)
    design = design_for(linear, q=(row["q1"], row["q2"], row["q3"], row["q4"]), r=row["r"])
    np.testing.assert_allclose([row[k] for k in ("k1", "k2", "k3", "k4")], design.K.ravel(), rtol=1e-12)
    one = verify(design.K, qube_rig, monte_carlo=300, **KW)
    mc = one.to_dict()["monte_carlo"]
    assert row["success_rate"] == mc["success_rate"] and [row["success_lo"], row["success_hi"]] == mc["success_interval"]
    assert row["worst_plant"] == mc["worst"]["plant"] and row["worst_upright"] == mc["worst_values"]["upright"]
    assert row["settling_time"] == max(run["settling_time"] for run in one.to_dict()["nominal"])
    assert row["phase_margin_deg"] == pytest.approx(design.run_loop.margins.phase)


def test_ranking_and_front(result):
    rows = result.rows
    assert sorted(row["rank"] for row in rows) == list(range(1, len(rows) + 1))
    rates = [row["success_rate"] for row in rows]
    assert min(rates) < max(rates)  # the sweep tells designs apart
    ranked = result.ranked
    assert all(a["success_lo"] >= b["success_lo"] for a, b in zip(ranked, ranked[1:]))
    front = [row for row in rows if row["pareto"]]
    assert front and ranked[0]["pareto"]
    for row in front:  # nothing on the front is dominated
        assert not any(o["success_lo"] >= row["success_lo"] and o["settling_time"] <= row["settling_time"]
                       and (o["success_lo"] > row["success_lo"] or o["settling_time"] < row["settling_time"])
                       for o in rows)


@pytest.mark.slow
def test_cluster_sweep_equals_in_process(result, qube_rig):
    distributed = pytest.importorskip("distributed")
    from rip_cli.verify.distributed import DaskExecutor

    points = [DesignPoint(q=(q1, 50.0, 0.1, 0.5), r=r) for q1 in (0.5, 5.0, 50.0) for r in (1.0, 20.0)]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=":0", silence_logs=50) as cluster, distributed.Client(cluster) as c:
        on_cluster = sweep(points, qube_rig, monte_carlo=300, chunk_size=250, executor=DaskExecutor(c), **KW)
    assert on_cluster.rows == result.rows


def test_cli_sweep_writes_table_plot_and_json(rip, tmp_path):
    table, plot = tmp_path / "sweep.csv", tmp_path / "pareto.png"
    res = rip("sweep", "--rig", QUBE, "--q1", "0.5:50:3log", "--r", "1,20", "--monte-carlo", "250", "--duration",
              "1.5", "--settle-time", "0.75", "--x0", "0,0.1,0,0", "--spread", "0.3", "--seed", "5",
              "-o", table, "--plot", plot, "--json")
    assert res.exit_code == 0, res.stderr
    out = res.json()
    assert out["designs"] == 6 and out["monte_carlo"] == 250 and out["best"]["rank"] == 1
    frame = pd.read_csv(table)
    assert len(frame) == 6 and {"k1", "poles", "success_lo", "success_hi", "pareto", "rank",
                                "gain_margin_upper", "worst_settled"} <= set(frame.columns)
    assert frame["pareto"].tolist() == [row["pareto"] for row in out["rows"]]
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    json.dumps(out, allow_nan=False)


def test_cli_sweep_designs_csv(rip, tmp_path, qube_rig):
    K = design_for(linearize(qube_rig.plant.rho(), dt=0.002)).K.ravel()
    designs = tmp_path / "designs.csv"
    designs.write_text("k1,k2,k3,k4\n" + ",".join(map(str, K)) + "\n" + ",".join(map(str, 0.5 * K)) + "\n")
    res = rip("sweep", "--rig", QUBE, "--designs", designs, "--monte-carlo", "250", "--duration", "1.5",
              "--settle-time", "0.75", "-o", tmp_path / "t.csv", "--json")
    assert res.exit_code == 0, res.stderr
    rows = res.json()["rows"]
    assert [row["k1"] for row in rows] == pytest.approx([K[0], 0.5 * K[0]]) and rows[0]["q1"] is None


@pytest.mark.parametrize("args, message", [
    (["--q1", "1:x:3"], "--q1"),
    (["--designs", "missing.csv"], "missing.csv"),
    (["--q1", "1", "--designs", "d.csv"], "not both"),
    (["--chunk-size", "100"], "--chunk-size"),
    (["--monte-carlo", "0"], "--monte-carlo"),
])
def test_cli_sweep_errors(rip, tmp_path, args, message, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d.csv").write_text("q1,q2,q3,q4,r\n1,2,3,4,5\n")
    res = rip("sweep", "--rig", QUBE, "-o", tmp_path / "t.csv", "--duration", "1", "--settle-time", "0.5", *args)
    assert res.exit_code == 1 and message in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "t.csv").exists()


def test_cli_sweep_parquet_needs_pyarrow(rip, tmp_path):
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        res = rip("sweep", "--rig", QUBE, "-o", tmp_path / "t.parquet", "--monte-carlo", "250")
        assert res.exit_code == 1 and "pip install pyarrow" in res.stderr
    else:
        res = rip("sweep", "--rig", QUBE, "-o", tmp_path / "t.parquet", "--monte-carlo", "250", "--duration", "1",
                  "--settle-time", "0.5", "--q1", "1,5")
        assert res.exit_code == 0 and len(pd.read_parquet(tmp_path / "t.parquet")) == 2


def test_a_refused_design_keeps_its_row_without_rank(qube_rig):
    points = [DesignPoint(q=(5.0, 50.0, 0.1, 0.5), r=1.0), DesignPoint(q=(5.0, 50.0, 0.1, 0.5), r=-1.0)]
    result = sweep(points, qube_rig, monte_carlo=250, **KW)
    good, bad = result.rows
    assert good["rank"] == 1 and good["error"] is None and good["pareto"]
    assert bad["rank"] is None and not bad["pareto"] and "-1" in bad["error"] and bad["success_rate"] is None
    assert result.to_dict()["designed"] == 1
