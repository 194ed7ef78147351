"""Third hardening round, run through the command line as a user would (docs/contract.md,
Outputs, Every command, Exit codes, Encoder log, rip identify).

Each test is a reproducer of an attack that got through: an output that is standard output
while ``--json`` prints there, a JSON that cannot be printed after the outputs were written,
the commit's last window, bad ``RIP_*`` values, logs whose memory or header would be
unbounded, the same log twice through compression, a log sampled at 1 ps, and the smaller
messages that named the wrong thing.
"""

from __future__ import annotations

import gzip
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import QUBE, run_rip

ROOT = Path(__file__).resolve().parents[2]
#: A verify run of a fraction of a second.
SHORT = ("--duration", "0.5", "--settle-time", "0.1")


def rip_subprocess(*args, env: dict | None = None, stdout=subprocess.PIPE, cwd=None, prelude: str = "",
                   timeout: float = 300) -> subprocess.CompletedProcess:
    """``rip ARGS`` in a fresh interpreter, after ``prelude`` (Python run first: a limit, a patch)."""
    code = prelude + "\nimport sys\nsys.argv = ['rip'] + sys.argv[1:]\nfrom rip_cli.cli.app import entry\nentry()\n"
    full = {**os.environ, **(env or {})}
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], stdout=stdout, stderr=subprocess.PIPE,
                          env=full, cwd=cwd, timeout=timeout)


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> Path:
    """A short simulated QUBE log (2 s at the rig's 2 ms)."""
    path = tmp_path_factory.mktemp("log") / "log.csv"
    res = run_rip("simulate", QUBE, "-o", path, "--duration", "2", "-q")
    assert res.exit_code == 0, res.stderr
    return path


# -- Outputs: standard output has one owner ------------------------------------------------

@pytest.mark.parametrize("name", ["-", "/dev/stdout", "/proc/self/fd/1"])
def test_an_output_that_is_standard_output_is_refused_under_json(chain, tmp_path, name):
    res = rip_subprocess("verify", chain / "gains.npz", "--rig", QUBE, *SHORT, "--report", name,
                         "--json")
    err = res.stderr.decode()
    assert res.returncode == 1, err
    assert "standard output" in err and "--json" in err, err
    assert "Traceback" not in err and res.stdout == b""
    if name == "-":  # the message names the flag given, not -o
        assert "--json and '--report -' both want standard output" in err, err


def test_an_output_that_is_the_file_stdout_goes_to_is_refused_under_json(chain, tmp_path):
    target = tmp_path / "both.json"
    with open(target, "wb") as handle:
        res = rip_subprocess("verify", chain / "gains.npz", "--rig", QUBE, *SHORT, "--report", target,
                             "--json", stdout=handle)
    err = res.stderr.decode()
    assert res.returncode == 1 and "is standard output" in err, err
    assert target.read_bytes() == b""


def test_dev_null_stays_an_output_when_stdout_is_dev_null_too(chain, tmp_path):
    with open(os.devnull, "wb") as handle:
        res = rip_subprocess("verify", chain / "gains.npz", "--rig", QUBE, *SHORT, "--report",
                             os.devnull, "--json", "--monte-carlo", "0", stdout=handle)
    assert res.returncode in (0, 3) and "standard output" not in res.stderr.decode(), res.stderr.decode()


# -- Exit codes: 1 means nothing was written ------------------------------------------------

def test_json_that_cannot_be_printed_fails_the_run_before_any_output_is_replaced(log, tmp_path):
    out = tmp_path / "rr.npz"
    out.write_bytes(b"previous")
    with open("/dev/full", "wb") as full:
        res = rip_subprocess("identify", log, "-o", out, "--json", stdout=full)
    err = res.stderr.decode()
    assert res.returncode == 1, err
    assert "could not be printed" in err and "no output was written" in err, err
    assert out.read_bytes() == b"previous"
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


# -- Outputs: the commit's last window -------------------------------------------------------

#: Patches os.replace so that its K-th rename of an output (H1_AT=K) is met by SIGTERM just
#: before or just after it (H1_WHEN=before|after), or by an interruption raised right after
#: it (raise: a signal that is not held, landing between the rename and its record).
INTERRUPT_RENAME = """
import os, signal
_real, _count = os.replace, [0]
_at, _when = int(os.environ["H1_AT"]), os.environ["H1_WHEN"]
def _replace(src, dst, *args, **kwargs):
    if os.path.basename(str(src)).startswith(".rip-previous"):
        return _real(src, dst, *args, **kwargs)  # putting a previous file back
    _count[0] += 1
    hit = _count[0] == _at
    if hit and _when == "before":
        os.kill(os.getpid(), signal.SIGTERM)
    done = _real(src, dst, *args, **kwargs)
    if hit and _when == "after":
        os.kill(os.getpid(), signal.SIGTERM)
    if hit and _when == "raise":
        raise KeyboardInterrupt
    return done
os.replace = _replace
"""


@pytest.mark.parametrize("when", ["before", "after", "raise"])
@pytest.mark.parametrize("at", [1, 2])
def test_a_signal_at_any_rename_of_the_commit_loses_no_output(chain, tmp_path, at, when):
    report, plot = tmp_path / "r.json", tmp_path / "p.png"
    report.write_bytes(b"old report")
    plot.write_bytes(b"old plot")
    res = rip_subprocess("verify", chain / "gains.npz", "--rig", QUBE, *SHORT, "--monte-carlo", "0",
                         "--report", report, "--plot", plot, "-q", prelude=INTERRUPT_RENAME,
                         env={"H1_AT": str(at), "H1_WHEN": when})
    err = res.stderr.decode()
    assert res.returncode == 130, err
    assert "Traceback" not in err
    old = report.read_bytes() == b"old report" and plot.read_bytes() == b"old plot"
    new = report.read_bytes().startswith(b"{") and plot.read_bytes().startswith(b"\x89PNG")
    if when == "raise":  # not held: the renames made are put back
        assert old and "no output written" in err, err
    else:  # held until every output is new
        assert new and "after its outputs were written" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.png", "r.json"]


# -- Every command: RIP_* variables through one parser ------------------------------------

@pytest.mark.parametrize("name, value, expected", [
    ("RIP_MAX_MEMORY_MB", "inf", "RIP_MAX_MEMORY_MB must be a positive number of megabytes"),
    ("RIP_MAX_MEMORY_MB", "1e400", "RIP_MAX_MEMORY_MB must be a positive number of megabytes"),
    ("RIP_MAX_MEMORY_MB", "-5", "RIP_MAX_MEMORY_MB must be a positive number of megabytes"),
    ("RIP_MAX_MEMORY_MB", "nan", "RIP_MAX_MEMORY_MB must be"),
    ("RIP_MAX_INPUT_MB", "abc", "RIP_MAX_INPUT_MB must be a positive number of megabytes"),
    ("RIP_MAX_INPUT_MB", "0", "RIP_MAX_INPUT_MB must be"),
    ("RIP_MAX_PLANTS", "1e-30", "RIP_MAX_PLANTS must be a positive whole number of plants"),
    ("RIP_MAX_PLANTS", "2.5", "RIP_MAX_PLANTS must be a positive whole number"),
    ("RIP_MAX_DESIGNS", "many", "RIP_MAX_DESIGNS must be"),
    ("RIP_MAX_WORKERS", "0", "RIP_MAX_WORKERS must be"),
    ("RIP_MAX_YAML_NODES", "-1", "RIP_MAX_YAML_NODES must be"),
    ("RIP_MAX_LOG_FILES", "1.5", "RIP_MAX_LOG_FILES must be a positive whole number"),
    ("RIP_MAX_LOGS_MB", "inf", "RIP_MAX_LOGS_MB must be"),
    ("RIP_MAX_UNPACKED_MB", "1e300", "at most 1e+09"),
    ("RIP_DASK_TIMEOUT", "99999999999", "RIP_DASK_TIMEOUT must be a positive number of seconds, at most"),
    ("RIP_STRICT", "maybe", "RIP_STRICT must be 1 or 0"),
])
def test_a_bad_rip_variable_is_one_error_naming_it(chain, monkeypatch, name, value, expected):
    monkeypatch.setenv(name, value)
    for args in (("simulate", QUBE, "-o", "/dev/null", "--duration", "0.1"),
                 ("verify", chain / "gains.npz", "--rig", QUBE, *SHORT, "--dask", "tcp://127.0.0.1:1")):
        res = run_rip(*args)
        assert res.exit_code == 1, (args, res.stderr)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("rip: error: ") and expected in lines[0], (args, lines)
        assert "--max-input-mb" not in lines[0] and "available" not in lines[0]


def test_rip_memory_limit_inf_through_the_dask_bound_is_one_error(chain):
    res = rip_subprocess("verify", chain / "gains.npz", "--rig", QUBE, *SHORT, "--dask", "local:1",
                         env={"RIP_MAX_MEMORY_MB": "inf"})
    err = res.stderr.decode()
    assert res.returncode == 1 and "Traceback" not in err and "OverflowError" not in err, err
    assert err.strip().splitlines() == [err.strip()] and "RIP_MAX_MEMORY_MB must be" in err


# -- Encoder log: the sample-time range applies to a time column ----------------------------

@pytest.mark.parametrize("step", [1e-12, 1e-7])
def test_a_log_sampled_outside_the_sample_time_range_is_refused(tmp_path, step):
    import numpy as np

    k = np.arange(600)
    rows = "\n".join(f"{float(i * step)!r},{0.001 * np.sin(i / 30):.6f},{np.pi + 0.01 * np.sin(i / 20):.6f},"
                     f"{np.sin(i / 10):.4f}" for i in k)
    log = tmp_path / "fast.csv"
    log.write_text("t,alpha,beta,v\n" + rows + "\n")
    res = run_rip("identify", log, "-o", tmp_path / "rho.npz")
    assert res.exit_code == 1, res.stderr
    assert "the sample time of column 't' must be between 1e-06 and 1 s" in res.stderr, res.stderr
    assert not (tmp_path / "rho.npz").exists()


# -- rip identify: the same log twice, one copy compressed -----------------------------------

def test_a_log_and_its_compressed_copy_are_the_same_data(log, tmp_path):
    import lzma

    plain = tmp_path / "run.csv"
    plain.write_bytes(log.read_bytes())
    (tmp_path / "run.csv.gz").write_bytes(gzip.compress(log.read_bytes()))
    (tmp_path / "copy.csv.xz").write_bytes(lzma.compress(log.read_bytes()))
    for args in ((plain, tmp_path / "run.csv.gz"), (tmp_path / "run.csv.gz", tmp_path / "copy.csv.xz"), (tmp_path,)):
        res = run_rip("identify", *args, "-o", tmp_path / "rho.npz")
        assert res.exit_code == 1, (args, res.stderr)
        assert "holds the same data as log" in res.stderr and "once decompressed" in res.stderr, res.stderr
        assert "give each experiment once" in res.stderr
    assert not (tmp_path / "rho.npz").exists()


# -- Every command: a log's memory estimated before it is parsed -----------------------------

#: An address-space limit of what the interpreter holds once rip's libraries are loaded,
#: plus 400 MB: the run has that much room, never the machine's.
ADDRESS_LIMIT = """
import os, resource
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy, pandas, scipy.linalg, scipy.optimize  # noqa: F401  (loaded before the limit)
import rip_cli.cli.app, rip_cli.identify.files  # noqa: F401
with open("/proc/self/status") as handle:
    size = next(int(line.split()[1]) * 1024 for line in handle if line.startswith("VmSize:"))
resource.setrlimit(resource.RLIMIT_AS, (size + 400 * 2**20, resource.RLIM_INFINITY))
"""


def short_rows(n: int) -> bytes:
    """A log of ``n`` short rows (20-odd bytes each, as a logger of few digits writes)."""
    return ("t,alpha,beta,v\n" + "".join(f"{0.002 * i:.3f},0.01,3.14,0.5\n" for i in range(n))).encode()


@pytest.mark.parametrize("packed", [False, True])
def test_a_log_too_large_for_memory_is_refused_before_parsing(tmp_path, packed):
    data = short_rows(1_500_000)
    log = tmp_path / ("big.csv.gz" if packed else "big.csv")
    log.write_bytes(gzip.compress(data, 1) if packed else data)
    res = rip_subprocess("identify", log, "-o", tmp_path / "rho.npz", prelude=ADDRESS_LIMIT,
                         env={"OPENBLAS_NUM_THREADS": "1"})
    err = res.stderr.decode()
    assert res.returncode == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert f"log {log} (1,500,001 lines" in err and "needs about" in err and "RIP_MAX_MEMORY_MB" in err, err
    assert "--refine-window" not in err
    assert not (tmp_path / "rho.npz").exists()


# -- Encoder log: a wide header is bounded before it is parsed -------------------------------

@pytest.mark.parametrize("make, expected", [
    (lambda: b"t" + b"," * 1_000_000 + b"\n", "line 1 is 1,000,001 characters long"),
    (lambda: b"," * 10_000_000 + b"\n", "line 1 is 10,000,000 characters long"),
    (lambda: (",".join(f"c{i}" for i in range(2_000_000)) + "\n").encode(), "characters long"),
    (lambda: (",".join(f"c{i}" for i in range(1500)) + "\n" + ",".join(["1"] * 1500) + "\n").encode(),
     "the table has 1,500 columns"),
])
@pytest.mark.parametrize("packed", [False, True])
def test_a_wide_header_is_refused_before_it_is_parsed(tmp_path, make, expected, packed):
    import lzma

    data = make()
    log = tmp_path / ("wide.csv.xz" if packed else "wide.csv")
    log.write_bytes(lzma.compress(data, preset=0) if packed else data)  # preset 0: the bound, not the codec, is under test
    res = rip_subprocess("identify", log, "-o", tmp_path / "rho.npz", prelude=ADDRESS_LIMIT,
                         env={"OPENBLAS_NUM_THREADS": "1"}, timeout=120)
    err = res.stderr.decode()
    assert res.returncode == 1, err
    assert len(err.strip().splitlines()) == 1 and expected in err and "RIP_MAX_COLUMNS=N" in err, err


def test_rip_max_columns_raises_the_column_bound(tmp_path, monkeypatch):
    log = tmp_path / "wide.csv"
    names = ["t", "alpha", "beta", "v"] + [f"extra{i}" for i in range(1200)]
    log.write_text(",".join(names) + "\n" + ",".join(["1"] * len(names)) + "\n")
    assert "the table has 1,204 columns" in run_rip("identify", log, "-o", tmp_path / "r.npz").stderr
    monkeypatch.setenv("RIP_MAX_COLUMNS", "2000")
    res = run_rip("identify", log, "-o", tmp_path / "r.npz")
    assert res.exit_code == 1 and "has 1 sample" in res.stderr and "RIP_MAX_COLUMNS" not in res.stderr, res.stderr


# -- The smaller ones: each message names what is wrong --------------------------------------

def rewritten(source: Path, target: Path, **changes) -> Path:
    """``source`` (an artefact) with arrays replaced: what a damaged or forged file holds."""
    import numpy as np

    with np.load(source, allow_pickle=False) as npz:
        arrays = {key: npz[key] for key in npz.files}
    arrays.update({key: np.array(value) for key, value in changes.items()})
    with open(target, "wb") as handle:
        np.savez(handle, **arrays)
    return target


def test_a_gains_artefact_with_a_negative_delay_is_refused(chain, tmp_path):
    gains = rewritten(chain / "gains.npz", tmp_path / "g.npz", delay=-5.0)
    res = run_rip("verify", gains, "--rig", QUBE, *SHORT, "--monte-carlo", "0")
    assert res.exit_code == 1, res.stderr
    assert f"artefact {gains}: 'delay' must be a number of samples from 0 to 100, got -5" in res.stderr


def test_a_linear_artefact_sampled_at_1e300_s_names_its_dt_not_the_option(chain, tmp_path):
    linear = rewritten(chain / "linear.npz", tmp_path / "l.npz", dt=1e300)
    res = run_rip("design", linear, "-o", tmp_path / "g.npz")
    assert res.exit_code == 1, res.stderr
    assert f"artefact {linear}: 'dt' must be between 1e-06 and 1 s, got 1e+300" in res.stderr
    assert "--dt" not in res.stderr


def test_refine_max_nfev_zero_names_the_option(log, tmp_path):
    res = run_rip("identify", log, "-o", tmp_path / "rho.npz", "--refine", "--refine-max-nfev", "0")
    assert res.exit_code == 1 and "--refine-max-nfev must be a whole number" in res.stderr, res.stderr
    assert "max_nfev must" not in res.stderr.replace("--refine-max-nfev must", "")


def test_a_cell_beyond_the_float_range_is_not_reported_as_inf(tmp_path):
    log = tmp_path / "huge.csv"
    log.write_text("t,alpha,beta,v\n" + "".join(f"{0.002 * i:.3f},0.01,3.14,{'9' * 400 if i == 50 else '0.5'}\n"
                                                 for i in range(100)))
    res = run_rip("identify", log, "-o", tmp_path / "rho.npz")
    assert res.exit_code == 1 and "column 'v', row 52 holds a number beyond the float range" in res.stderr, res.stderr
    assert "'inf'" not in res.stderr


def test_many_initial_states_without_monte_carlo_get_advice_about_the_states(chain, monkeypatch):
    monkeypatch.setenv("RIP_MAX_MEMORY_MB", "20")
    x0 = [arg for _ in range(10_000) for arg in ("--x0", "0,0.01,0,0")]
    res = run_rip("verify", chain / "gains.npz", "--rig", QUBE, "--monte-carlo", "0", *x0)
    assert res.exit_code == 1 and "10000 initial states (--x0)" in res.stderr, res.stderr
    assert "fewer --x0 states" in res.stderr and "--chunk-size" not in res.stderr


def test_a_subnormal_pendulum_mass_is_not_an_encoder_counting_the_other_way(tmp_path):
    import re

    rig = tmp_path / "tiny.yaml"
    rig.write_text(re.sub(r"(?m)^(\s*)m1:.*$", r"\1m1: 5.0e-324", QUBE.read_text()))
    res = run_rip("linearize", rig, "-o", tmp_path / "l.npz")
    assert res.exit_code == 1, res.stderr
    assert "'plant.m1' = 4.94066e-324 [kg] is too small to compute with" in res.stderr, res.stderr
    assert "counts the other way" not in res.stderr


def test_a_vanishing_rho2_is_named_as_such():
    from rip_cli.plant.model import consistency_problems

    problems = " ".join(consistency_problems([1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]))
    assert "does not couple to the arm" in problems and "counts the other way" not in problems
    assert "counts the other way" in " ".join(consistency_problems([1.0, -0.1, 0.0, 1.0, 1.0, 1.0, 1.0]))


#: SIGTERM just after the K-th call of os.H1_FUNC (fsync: a temporary file written; link:
#: a previous file kept, inside the renames).
INTERRUPT_CALL = """
import os, signal
_name, _at, _count = os.environ["H1_FUNC"], int(os.environ["H1_AT"]), [0]
_real = getattr(os, _name)
def _call(*args, **kwargs):
    done = _real(*args, **kwargs)
    _count[0] += 1
    if _count[0] == _at:
        os.kill(os.getpid(), signal.SIGTERM)
    return done
setattr(os, _name, _call)
"""


@pytest.mark.parametrize("func, at, outcome", [("fsync", 1, "old"), ("fsync", 2, "old"), ("link", 1, "new"),
                                               ("link", 2, "new")])
def test_a_signal_at_other_points_of_the_commit_loses_no_output(chain, tmp_path, func, at, outcome):
    report, plot = tmp_path / "r.json", tmp_path / "p.png"
    report.write_bytes(b"old report")
    plot.write_bytes(b"old plot")
    res = rip_subprocess("verify", chain / "gains.npz", "--rig", QUBE, *SHORT, "--monte-carlo", "0",
                         "--report", report, "--plot", plot, "-q", prelude=INTERRUPT_CALL,
                         env={"H1_FUNC": func, "H1_AT": str(at)})
    err = res.stderr.decode()
    assert res.returncode == 130 and "Traceback" not in err, err
    if outcome == "old":
        assert report.read_bytes() == b"old report" and plot.read_bytes() == b"old plot"
        assert "no output written" in err
    else:
        assert report.read_bytes().startswith(b"{") and plot.read_bytes().startswith(b"\x89PNG")
        assert "after its outputs were written" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.png", "r.json"]
