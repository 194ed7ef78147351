"""``rip sweep``: a grid of LQR weights, each design verified under the same Monte Carlo.

Each design is ``rip design``'s (:func:`~rip_cli.control.design.design_for`) on the model
linearized at the rig's sample time and the loop's input delay (an identified model's own,
fractional kept, as ``rip verify`` runs it; else the rig's ``actuator.delay``); each is then verified the way ``rip
verify`` does: its nominal runs (all designs in one vectorised batch) and a Monte Carlo
of the same plants for every design (the same seed: common random numbers, so designs
are compared on the same sample), whose chunks share one executor (in-process or Dask,
:mod:`rip_cli.verify.montecarlo`).

The table has, per design: weights, ``K``, closed-loop poles, margins at the plant
input, the nominal settling time (the response time), the Monte Carlo success rate with
its interval, worst-case values, a rank and whether it is on the Pareto front of
robustness (success rate, higher is better) against response time (lower is better).

The core never prints: :func:`sweep` returns a :class:`Sweep`.
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence, cast

import numpy as np

from rip_cli.control.design import DEFAULT_Q, DEFAULT_R, design_for
from rip_cli.control.sampled_loop import SampledPlant
from rip_cli.core import defaults as D
from rip_cli.core import options
from rip_cli.core.checks import check_gains, finite_or_none
from rip_cli.core.csvtable import numeric_column, read_csv_bytes
from rip_cli.core.errors import DesignError, InputError
from rip_cli.core.inputs import env_limit
from rip_cli.core.transaction import atomic_write
from rip_cli.plant.linearize import linearize
from rip_cli.verify.balance import check_states, default_states
from rip_cli.verify.batches import TRAJECTORY_CHECKS, Batches, Limits
from rip_cli.verify.engine import set_up
from rip_cli.verify.montecarlo import DEFAULT_CHUNK, check_chunk_size, check_plants
from rip_cli.verify.montecarlo import run as run_monte_carlo
from rip_cli.verify.plot import plot_format
from rip_cli.verify.robustness import balance_spec

WEIGHT_NAMES = ("q1", "q2", "q3", "q4", "r")
GAIN_NAMES = ("k1", "k2", "k3", "k4")
#: Most designs one sweep runs by default (a grid grows fast); RIP_MAX_DESIGNS raises it.
MAX_DESIGNS = 10_000
DESIGNS_HINT = "raise the limit with RIP_MAX_DESIGNS=N"


def max_designs() -> int:
    """The design cap of this run: RIP_MAX_DESIGNS, else :data:`MAX_DESIGNS`."""
    return int(min(env_limit("RIP_MAX_DESIGNS", MAX_DESIGNS, "designs"), 2**62))


def _check_designs(count: int, what: str) -> None:
    """Refuse more than :func:`max_designs` designs, from the counts alone (nothing is built yet)."""
    cap = max_designs()
    if count > cap:
        raise InputError(f"{what} has {count} designs; rip sweep runs at most {cap}; {DESIGNS_HINT}")
TABLE_FORMATS = ("csv", "parquet")


# --------------------------------------------------------------------------------------
# The designs


@dataclass(frozen=True)
class DesignPoint:
    """One design of a sweep: LQR weights (``q`` diagonal, ``r``) or given gains ``K``."""

    q: tuple[float, ...] | None = None
    r: float | None = None
    K: tuple[float, ...] | None = None


def parse_range(text: str, option: str) -> np.ndarray:
    """Values of a sweep option: ``V``, ``V1,V2,…``, ``START:STOP:N`` or ``START:STOP:Nlog``.

    ``START:STOP:N`` is N evenly spaced values from START to STOP inclusive; ``Nlog``
    spaces them evenly in log (START, STOP > 0). Nothing the user typed is evaluated.
    """
    text = text.strip()
    match = re.fullmatch(r"([^:]+):([^:]+):(\d+)(log|lin)?", text)
    try:
        if match:
            start, stop, count = float(match.group(1)), float(match.group(2)), int(match.group(3))
            if count < 1:
                raise InputError(f"{option} {text}: the count after the second ':' must be at least 1")
            _check_designs(count, f"{option} {text}")  # before linspace allocates the values
            if match.group(4) == "log":
                if not (start > 0 and stop > 0):
                    raise InputError(f"{option} {text}: a log range needs START and STOP > 0")
                values = np.geomspace(start, stop, count)
            else:
                values = np.linspace(start, stop, count)
        else:
            values = np.array([float(part) for part in text.split(",") if part.strip()])
    except InputError:  # an InputError is a ValueError: the messages above are kept
        raise
    except ValueError:
        raise InputError(
            f"{option} {text!r}: expected a number, a list a,b,c, or a range START:STOP:N or START:STOP:Nlog"
        ) from None
    if values.size == 0 or not np.all(np.isfinite(values)):
        raise InputError(f"{option} {text!r}: expected finite numbers")
    return values


def grid(ranges: dict[str, np.ndarray]) -> list[DesignPoint]:
    """Every combination of the weights in ``ranges`` (``q1…q4``, ``r``; missing ones default)."""
    defaults = dict(zip(WEIGHT_NAMES, (*DEFAULT_Q, DEFAULT_R)))
    axes = [np.atleast_1d(ranges.get(name, defaults[name])) for name in WEIGHT_NAMES]
    count = math.prod(a.size for a in axes)
    _check_designs(count, "the grid")
    return [DesignPoint(q=tuple(float(v) for v in combo[:4]), r=float(combo[4])) for combo in itertools.product(*axes)]


def read_designs(data: bytes, where: str) -> list[DesignPoint]:
    """Designs from a CSV: columns ``q1,q2,q3,q4,r`` (LQR weights) or ``k1,k2,k3,k4`` (gains)."""
    frame = read_csv_bytes(data, where)
    columns = set(frame.columns)
    if set(GAIN_NAMES) <= columns:
        K = np.column_stack([numeric_column(frame, name, where) for name in GAIN_NAMES])
        points = [DesignPoint(K=tuple(map(float, row))) for row in K]
    elif set(WEIGHT_NAMES) <= columns:
        W = np.column_stack([numeric_column(frame, name, where) for name in WEIGHT_NAMES])
        points = [DesignPoint(q=tuple(map(float, row[:4])), r=float(row[4])) for row in W]
    else:
        raise InputError(
            f"{where}: expected columns q1,q2,q3,q4,r (LQR weights) or k1,k2,k3,k4 (gains); "
            f"found {', '.join(map(str, frame.columns))}"
        )
    if not points:
        raise InputError(f"{where}: no designs (the file has a header but no rows)")
    _check_designs(len(points), where)
    return points


# --------------------------------------------------------------------------------------
# The result


@dataclass
class Sweep:
    """The sweep's table, one row per design (dicts of plain numbers, strings and bools)."""

    rows: list[dict]
    monte_carlo: int
    seed: int
    settings: dict = field(default_factory=dict)

    @property
    def ranked(self) -> list[dict]:
        return sorted((row for row in self.rows if row["rank"] is not None), key=lambda row: row["rank"])

    @property
    def pareto(self) -> list[int]:
        return [row["design"] for row in self.rows if row["pareto"]]

    def frame(self):
        """The table as a pandas DataFrame."""
        import pandas as pd  # here, not at module top: only a table written needs it

        return pd.DataFrame(self.rows)

    def to_dict(self) -> dict:
        ranked = self.ranked
        return {
            "designs": len(self.rows),
            "designed": sum(row["error"] is None for row in self.rows),
            "monte_carlo": self.monte_carlo,
            "seed": self.seed,
            "best": ranked[0] if ranked else None,
            "pareto": self.pareto,
            "rows": self.rows,
            "settings": self.settings,
        }


def pareto_front(robustness: np.ndarray, response: np.ndarray) -> np.ndarray:
    """``(n,)`` bool: not dominated (another point at least as robust and as fast, better in one).

    NaN entries (designs that failed) are never on the front.
    """
    ok = np.isfinite(robustness) & ~np.isnan(response)
    front = np.zeros(robustness.size, dtype=bool)
    for i in np.flatnonzero(ok):
        better_or_equal = ok & (robustness >= robustness[i]) & (response <= response[i])
        strictly = (robustness > robustness[i]) | (response < response[i])
        front[i] = not np.any(better_or_equal & strictly)
    return front


# --------------------------------------------------------------------------------------
# The sweep


def sweep(
    points: Sequence[DesignPoint],
    rig,
    model=None,
    *,
    discrete: bool = False,
    monte_carlo: int = D.SWEEP_MONTE_CARLO,
    spread: float | None = None,
    seed: int = D.SEED,
    duration: float = D.VERIFY_DURATION_S,
    limits: Limits | None = None,
    x0=None,
    velocity_cutoff: float | None = None,
    chunk_size: int | None = None,
    executor=None,
    progress: Callable[[int, int], None] | None = None,
) -> Sweep:
    """Design each point on the linearized model and verify it under one shared Monte Carlo.

    Parameters
    ----------
    points : designs (:func:`grid`, :func:`read_designs`).
    rig : Rig with sensors and actuator; its plant is the nominal unless ``model``.
    model : IdentifiedModel, optional; Monte Carlo plants then come from its ``rho_cov``.
    discrete : DLQR on the zero-order-hold model instead of a continuous LQR.
    monte_carlo : plants per design (the same plants for every design), >= 1.
    spread, seed, duration, limits, x0, velocity_cutoff, chunk_size, executor
        As in :func:`~rip_cli.verify.balance.verify`.
    progress : ``progress(done, total)`` in completed Monte Carlo chunks.

    Returns
    -------
    Sweep
        Designs that ``design_for`` refuses (an unstable sampled loop) keep a row with
        their ``error`` and no rank.
    """
    if not points:
        raise InputError("rip sweep needs at least one design")
    # The settings are checked before any design: the loop is made with zero gains here,
    # and again for each design (Setup.loop_for).
    setup = set_up(rig, model, np.zeros((1, 4)), duration=duration, monte_carlo=monte_carlo, spread=spread,
                   seed=seed, velocity_cutoff=velocity_cutoff, monte_carlo_option=options.SWEEP_MONTE_CARLO, purpose="sweep")
    check_plants(len(points) * setup.monte_carlo, f"--monte-carlo {monte_carlo} for each of {len(points)} designs")
    chunk_size = check_chunk_size(chunk_size or DEFAULT_CHUNK)
    n, dt, rho, draws = setup.n, setup.loop.dt, setup.rho, setup.plants.draws
    # The loop's delay: an identified model's (set_up), fractional kept, else the rig's.
    delay = setup.loop.input_delay
    assert draws is not None  # SWEEP_MONTE_CARLO: one plant at least
    spread = setup.plants.spread if model is None else spread  # the table's settings say what was given
    limits = limits or Limits()
    limits.check((n - 1) * dt)
    x0 = check_states(default_states() if x0 is None else x0, limits)
    linear = linearize(rho, dt=dt, delay=delay)
    plant = SampledPlant.of_matrices(linear.A, linear.B, dt, delay, augmented=linear.augmented)
    rows, gains = _design_rows(points, linear, plant, discrete)
    designed = [row for row in rows if row["error"] is None]

    def batches(K) -> Batches:
        return Batches(setup.loop_for(K), n, limits)

    if designed:
        _nominal_columns(designed, batches(np.repeat(np.concatenate(gains), x0.shape[0], axis=0)), limits, rho, x0,
                         setup.seeds.batch)
        specs = [balance_spec(batches(K), x0, draws, setup.monte_carlo, seed) for K in gains]
        specs[0].check_draws()
        _monte_carlo_columns(designed, run_monte_carlo(specs, chunk_size, executor, progress))
    _rank(rows)
    columns = _column_order(rows)
    rows = [{key: row.get(key) for key in columns} for row in rows]
    settings = {"duration": n * dt, "sample_time": dt, "delay": delay, "discrete": discrete,
                "spread": spread, "x0": x0.tolist(), "source": draws.source, "chunk_size": chunk_size}
    return Sweep(rows=rows, monte_carlo=setup.monte_carlo, seed=seed, settings=settings)


def _design_rows(points: Sequence[DesignPoint], linear, plant: SampledPlant,
                 discrete: bool) -> tuple[list[dict], list[np.ndarray]]:
    """Design every point: a row each (its weights, K, poles and margins), a refused one with the
    reason in its ``error``; and the gains (1, 4) of the designed ones, in order."""
    rows: list[dict] = []
    gains: list[np.ndarray] = []
    for i, point in enumerate(points):
        row = {"design": i + 1, **_weights(point), "error": None}  # numbered from 1, as a person counts rows
        try:
            if point.K is not None:
                K = check_gains(point.K)
                loop = plant.analyse(K)
            else:
                design = design_for(linear, q=point.q, r=point.r, discrete=discrete)
                K, loop = design.K, design.run_loop
        except (DesignError, InputError) as exc:
            row["error"] = " ".join(str(exc).split())
            rows.append(row)
            continue
        row.update(_design_columns(K, loop, plant.poles(K)))
        rows.append(row)
        gains.append(K)
    return rows, gains


def _nominal_columns(designed: list[dict], batches: Batches, limits: Limits, rho, x0: np.ndarray, seeds) -> None:
    """Nominal runs of every design from every x0 (in place: ``nominal_passed``, ``settling_time``).

    One batch, one gain per run (``batches`` holds each design's gains repeated for every x0),
    with the set-up's nominal stream ``seeds`` as verify's nominal batch.
    """
    n_x0 = x0.shape[0]
    metrics, _ = batches.run(np.tile(rho, (len(designed) * n_x0, 1)), np.tile(x0, (len(designed), 1)), seeds)
    passed = metrics.passed(limits).all(axis=1).reshape(len(designed), n_x0)
    settling = metrics.settling_time.reshape(len(designed), n_x0)
    for j, row in enumerate(designed):
        row["nominal_passed"] = bool(passed[j].all())
        row["settling_time"] = float(settling[j].max())


def _monte_carlo_columns(designed: list[dict], results) -> None:
    """Each design's Monte Carlo (``results``, in order): success rate and interval, worst plant and values
    (in place)."""
    for row, mc in zip(designed, results):
        lo, hi = mc.interval
        worst = mc.worst()
        row.update({
            "success_rate": mc.success_rate, "success_lo": lo, "success_hi": hi,
            "passed_plants": mc.passed_plants, "plants": mc.n_plants,
            "worst_plant": worst["plant"], "worst_check": worst["check"],
            **{f"worst_{name}": finite_or_none(mc.worst_values[c]) for c, (name, *_) in enumerate(TRAJECTORY_CHECKS)},
            "settling_p95": mc.settling_quantile(0.95),
        })


def _rank(rows: list[dict]) -> None:
    """Each row's ``pareto`` and ``rank`` (in place): most robust first (lower end of the interval), then fastest;
    a design without a Monte Carlo has no rank."""
    robustness = np.array([row.get("success_lo", np.nan) for row in rows], dtype=float)
    response = np.array([row.get("settling_time", np.nan) for row in rows], dtype=float)
    front = pareto_front(robustness, response)
    order = sorted((i for i in range(len(rows)) if np.isfinite(robustness[i])),
                   key=lambda i: (-robustness[i], response[i], i))
    ranks = {i: r + 1 for r, i in enumerate(order)}
    for i, row in enumerate(rows):
        row["pareto"] = bool(front[i])
        row["rank"] = ranks.get(i)


def _weights(point: DesignPoint) -> dict:
    if point.K is not None:
        return {name: None for name in WEIGHT_NAMES}
    return {**dict(zip(WEIGHT_NAMES[:4], cast(tuple, point.q))), "r": point.r}  # weights, as K is None


def _design_columns(K, loop, sampled_poles) -> dict:
    """K, poles of the loop as designed (complex as text), margins at the plant input."""
    out: dict[str, Any] = {name: float(v) for name, v in zip(GAIN_NAMES, np.ravel(K))}
    poles = np.asarray(loop.poles)
    out["poles"] = " ".join(f"{p.real:.6g}{p.imag:+.6g}j" for p in poles)
    out["spectral_radius"] = float(np.abs(sampled_poles).max())
    m = loop.margins
    out.update({
        "gain_margin_lower": None if m is None else finite_or_none(m.gain_lower),
        "gain_margin_upper": None if m is None else finite_or_none(m.gain_upper),
        "phase_margin_deg": None if m is None else finite_or_none(m.phase),
        "delay_margin_s": None if m is None else finite_or_none(m.delay),
        "disk_margin": None if m is None else finite_or_none(m.disk),
    })
    return out


def _column_order(rows: list[dict]) -> list[str]:
    first = ["design", "rank", "pareto", *WEIGHT_NAMES, *GAIN_NAMES, "success_rate", "success_lo", "success_hi",
             "settling_time", "nominal_passed"]
    seen = list(first)
    for row in rows:
        seen.extend(key for key in row if key not in seen)
    return seen


# --------------------------------------------------------------------------------------
# Outputs


def table_format(path: str | Path) -> str:
    """``csv`` or ``parquet`` from the file name; Parquet needs pyarrow."""
    if str(path) == "-":
        return "csv"
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in TABLE_FORMATS:
        raise InputError(f"-o {path}: expected a .csv or .parquet file name")
    if suffix == "parquet":
        try:
            import pyarrow  # noqa: F401  (an optional extra: only Parquet needs it)
        except ImportError:
            raise InputError(f"-o {path}: writing Parquet needs pyarrow: pip install pyarrow") from None
    return suffix


def write_table(result: Sweep, path: str | Path) -> None:
    """Write the table as CSV or Parquet (by suffix), atomically."""
    fmt = table_format(path)
    frame = result.frame()
    if fmt == "parquet":
        atomic_write(path, lambda handle: frame.to_parquet(handle, index=False))
    else:
        atomic_write(path, frame.to_csv(index=False))


def pareto_figure(result: Sweep):
    """A matplotlib Figure: success rate (with its interval) against response time, front marked."""
    from matplotlib.figure import Figure  # here: only --plot pays matplotlib's import

    rows = [row for row in result.rows if row["error"] is None]
    fig = Figure(figsize=(7.5, 5.0), layout="constrained")
    ax = fig.subplots()
    t = np.array([row["settling_time"] for row in rows], dtype=float)
    s = np.array([row["success_rate"] for row in rows], dtype=float)
    err = np.array([[row["success_rate"] - row["success_lo"], row["success_hi"] - row["success_rate"]] for row in rows]).T
    on = np.array([row["pareto"] for row in rows], dtype=bool)
    ax.errorbar(t[~on], s[~on], yerr=err[:, ~on], fmt="o", ms=4, color="tab:gray", alpha=0.6, label="designs")
    order = np.argsort(t[on])
    ax.errorbar(t[on][order], s[on][order], yerr=err[:, on][:, order], fmt="o-", ms=6, color="tab:red",
                label="Pareto front")
    for row in rows:
        if row["pareto"]:
            ax.annotate(f"#{row['design']}", (row["settling_time"], row["success_rate"]), fontsize=7,
                        xytext=(4, 4), textcoords="offset points")
    ax.set_xlabel("response time: nominal settling time [s] (lower is better)")
    ax.set_ylabel(f"Monte Carlo success rate ({result.monte_carlo} plants, 95 % interval)")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.suptitle(f"rip sweep: {len(rows)} designs, robustness against response time", fontsize=10)
    return fig


def plot_pareto(result: Sweep, path: str | Path) -> None:
    fmt = plot_format(path)
    fig = pareto_figure(result)
    atomic_write(path, lambda handle: fig.savefig(handle, format=fmt, dpi=110))
