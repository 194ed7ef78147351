"""`rip identify --hold-out`: experiments of the fitted logs held out and scored (docs/contract.md,
"rip identify", "Held out inside the logs"): the same score as --validate with those logs,
open or closed loop as the logs are; every error path exits 1 naming the option."""

from __future__ import annotations

import pytest

from tests.conftest import QUBE, ROOT, run_rip

CONTROLLER = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"
UPRIGHT = sorted((ROOT / "data" / "qube2_decar_upright").glob("*.csv.gz"))
READ = ["--alpha-col", "theta", "--beta-col", "alpha", "--v-col", "plant_input"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A folder of four 3 s runs of the QUBE, and the same runs as one file keyed by 'segment'."""
    base = tmp_path_factory.mktemp("runs")
    folder = base / "runs"
    folder.mkdir()
    rows, header = [], None
    for seed in range(1, 5):
        path = folder / f"run{seed}.csv"
        assert run_rip("simulate", QUBE, "-o", path, "--duration", 3, "--seed", seed, "-q").exit_code == 0
        lines = path.read_text().splitlines()
        header = lines[0]
        rows += [f"{line},r{seed}" for line in lines[1:] if line and not line[0].isalpha()]
    (base / "one.csv").write_text(f"{header},segment\n" + "\n".join(rows) + "\n")
    return base


def _same(a: dict) -> dict:
    """A validation object with its logs named alike (held-out experiments are read as "log …",
    --validate ones as "validation log …")."""
    return {k: ({**v, "segment": v["segment"].replace("validation log ", "log ")} if k.endswith("worst_window") else v)
            for k, v in a.items()}


def _validation(res):
    assert res.exit_code == 0, res.stderr
    return res.json()


def test_every_kth_run_of_a_folder_is_scored_as_validate_scores_it(runs):
    folder = runs / "runs"
    held = _validation(run_rip("identify", folder, "--hold-out", "every:2", "--compare", QUBE, "--json"))
    assert held["hold_out"]["rule"] == "every:2" and held["hold_out"]["fitted"] == 2
    assert [name.rsplit("/", 1)[-1] for name in held["hold_out"]["held_out"]] == ["run2.csv", "run4.csv"]
    given = _validation(run_rip("identify", folder / "run1.csv", folder / "run3.csv", "--validate", folder / "run2.csv",
                                "--validate", folder / "run4.csv", "--compare", QUBE, "--json"))
    assert held["rho"] == given["rho"] and held["samples"] == given["samples"]
    assert _same(held["validation"]) == _same(given["validation"])
    assert _same(held["compare"]["validation"]) == _same(given["compare"]["validation"])


def test_named_experiments_of_one_file_are_held_out(runs):
    by_key = _validation(run_rip("identify", runs / "one.csv", "--hold-out", "r2,r4", "--json"))
    assert by_key["hold_out"]["held_out"] == [f"log {runs / 'one.csv'} segment r2", f"log {runs / 'one.csv'} segment r4"]
    every = _validation(run_rip("identify", runs / "one.csv", "--hold-out", "every:2", "--json"))
    assert every["validation"] == by_key["validation"] and every["rho"] == by_key["rho"]
    folder = _validation(run_rip("identify", runs / "runs", "--hold-out", "run2,run4.csv", "--json"))
    assert folder["validation"]["windows"] == by_key["validation"]["windows"]
    table = run_rip("identify", runs / "one.csv", "--hold-out", "every:2").stdout
    assert "held out (--hold-out every:2): 2 experiment(s) scored, 2 fitted" in table


@pytest.mark.parametrize("value, extra, message", [
    ("every:1", [], "every:K needs a whole K of at least 2"),
    ("every:x", [], "every:K needs a whole K of at least 2"),
    ("every:9", [], "the logs hold 4; give a smaller K"),
    ("r9", [], "no log or experiment is named 'r9' (the names: one, r1, r2, r3, r4)"),
    ("r1,r2,r3,r4", [], "holds out every experiment: leave some to fit"),
    (",", [], "takes every:K or the names of experiments"),
    ("every:2", ["--validate", "VALIDATE"], "--hold-out and --validate both give held-out logs"),
])
def test_bad_hold_outs_exit_1_naming_the_option(runs, value, extra, message, tmp_path):
    extra = [str(runs / "runs" / "run1.csv") if e == "VALIDATE" else e for e in extra]
    out = tmp_path / "rho.npz"
    res = run_rip("identify", runs / "one.csv", "--hold-out", value, *extra, "-o", out)
    assert res.exit_code == 1 and message in res.stderr and "Traceback" not in res.stderr, res.stderr
    assert not out.exists()


def test_balancing_runs_held_out_are_scored_by_closed_loop_replay(tmp_path):
    """Under the lab's controller the held-out runs are replayed in closed loop, as --validate does."""
    out = tmp_path / "rho.npz"
    d = _validation(run_rip("identify", *UPRIGHT[:5], *READ, "--controller", CONTROLLER, "--compare", QUBE,
                            "--hold-out", "every:5", "--json", "-o", out, "--allow-inconsistent"))
    assert d["validation"]["method"] == "closed-loop replay" and d["validation"]["windows"] > 0
    assert d["hold_out"]["fitted"] == 4 and d["hold_out"]["held_out"] == [f"log {UPRIGHT[4]}"]
    given = _validation(run_rip("identify", *UPRIGHT[:4], *READ, "--controller", CONTROLLER, "--compare", QUBE,
                                "--validate", UPRIGHT[4], "--json", "--allow-inconsistent"))
    assert _same(d["validation"]) == _same(given["validation"])
    from rip_cli.artefacts.store import load_artefact

    assert load_artefact(out, "rip.rho/1").meta["hold_out"]["rule"] == "every:5"
