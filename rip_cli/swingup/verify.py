"""``rip verify --x0 hanging``: the swing-up and catch from the hanging rest, checked on the realistic loop.

:func:`verify_swingup` runs the nominal plant from the hanging rest and a Monte Carlo of
plants near it, each from its own state near hanging, through the swing-up controller
(:mod:`rip_cli.loop.swingup_law`) on :class:`~rip_cli.loop.closed_loop.ClosedLoop`, and checks every run
(:mod:`rip_cli.swingup.checks`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from html import escape
from typing import cast

import numpy as np

from rip_cli.artefacts.gains import GainsArtefact
from rip_cli.core import defaults as D
from rip_cli.core import options
from rip_cli.core.bundles import Checked, checked
from rip_cli.core.checks import check_gains
from rip_cli.core.errors import InputError
from rip_cli.core.frame import wrap
from rip_cli.core.transaction import atomic_write
from rip_cli.loop.registry import load_controller_source, swingup_controller
from rip_cli.loop.swingup_law import MODE_NAMES, SwingUpController, SwingUpParams, catch_timing, load_swingup
from rip_cli.plant.rig import Rig, load_rig
from rip_cli.swingup.checks import BALANCE_TIME, HANGING, SwingPeaks, SwingUpLimits, SwingUpMetrics, hold_region
from rip_cli.swingup.montecarlo import SwingUpMonteCarlo, SwingUpRuns
from rip_cli.verify.balance import lineage_warning
from rip_cli.verify.engine import Check, Progress, Verdict, make_check, set_up, stability_check, success_check, table_checks
from rip_cli.verify.montecarlo import DEFAULT_CHUNK, MonteCarloSpec, check_chunk_size
from rip_cli.verify.montecarlo import run as run_monte_carlo
from rip_cli.verify.plants import IdentifiedModel
from rip_cli.verify.plot import plain_text, plot_format
from rip_cli.verify.runs import LoopOptions


@dataclass
class SwingUpVerification(Verdict):
    """A verification from the hanging rest; :meth:`to_dict` is the ``--json`` output."""

    checks: list
    K: np.ndarray
    params: SwingUpParams
    rho: np.ndarray
    plant: dict
    x0: np.ndarray
    limits: SwingUpLimits
    loop: dict
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    mode: np.ndarray
    nominal_metrics: SwingUpMetrics
    region: dict
    monte_carlo: SwingUpMonteCarlo | None = None
    envelope: dict | None = None
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        passed_runs = cast(np.ndarray, self.nominal_metrics.passed(self.limits).all(axis=1))
        return {
            **self.verdict_dict(),
            "mode": "swing-up",
            "swingup": self.params.to_dict(),
            "loop": self.loop,
            "limits": dataclasses.asdict(self.limits),
            "nominal": [
                {"x0": self.x0[j].tolist(), "passed": bool(passed_runs[j]), **self.nominal_metrics.run(j)}
                for j in range(self.x0.shape[0])
            ],
            "catch_region": self.region,
            "monte_carlo": None if self.monte_carlo is None else self.monte_carlo.to_dict(),
            "warnings": list(self.warnings),
        }


def verify_swingup(
    K,
    params: SwingUpParams,
    design_rho,
    rig,
    model=None,
    *,
    x0=None,
    duration: float | None = None,
    velocity_cutoff: float | None = None,
    limits: SwingUpLimits | None = None,
    monte_carlo: int = D.MONTE_CARLO,
    spread: float | None = None,
    seed: int = D.SEED,
    gains_dt: float | None = None,
    gains_delay: int | float | None = None,
    substeps: int | None = None,
    quantized: bool = True,
    noise_std: float = D.NOISE_STD,
    progress=None,
    chunk_size: int = DEFAULT_CHUNK,
    executor=None,
) -> SwingUpVerification:
    """Swing up from the hanging rest on the realistic loop, and check the whole experiment.

    Parameters
    ----------
    K : (1, 4) balance gain.
    params : SwingUpParams
    design_rho : (7,) the model the controller was designed from (and inverts).
    rig : Rig with sensors and actuator; its plant is the nominal one unless ``model``.
    model : plants.IdentifiedModel, optional; Monte Carlo then draws from its ``rho_cov``.
    x0 : (n, 4), optional; default the exact hanging rest.
    duration : s; default ``limits.catch_time + BALANCE_TIME``.
    limits : SwingUpLimits
    monte_carlo : plants drawn around the nominal, each from its own state near hanging.
    spread : ±fraction of each physical parameter (default :data:`~rip_cli.core.defaults.SPREAD`; ignored with ``model``).
    seed : seeds the draws, the initial states and any noise.
    gains_dt, gains_delay : what the gains were designed for (:func:`rip_cli.loop.closed_loop.gains_timing`).
    substeps, quantized, noise_std, velocity_cutoff, progress : as in :class:`~rip_cli.loop.closed_loop.ClosedLoop`.
    chunk_size : Monte Carlo plants per chunk, a multiple of :data:`~rip_cli.verify.montecarlo.BLOCK`.
        Plant ``i``, its state near hanging and its noise come from block ``i // BLOCK``'s own
        stream (:mod:`rip_cli.verify.montecarlo`): any chunk size, here or on Dask, gives the
        same answer, with encoder noise too; the plot's envelope is over block 0's plants.
    executor : runs the chunks (:func:`rip_cli.verify.montecarlo.run`'s executors: in this
        process by default, or :class:`rip_cli.verify.distributed.DaskExecutor`).

    Returns
    -------
    SwingUpVerification
        Checks (SWINGUP_CHECKS on the nominal runs, ``catch_region``,
        ``discrete_stability``, ``monte_carlo_success``), the nominal traces with their
        mode, and the Monte Carlo envelope.
    """
    K = check_gains(K)
    limits = (limits or SwingUpLimits()).resolved(params)
    duration = limits.catch_time + BALANCE_TIME if duration is None else duration
    # The controller as exported for this rig: its catch test predicts the balance loop
    # sampled at the rig's sample time with the rig's delay, whatever delay the plant runs with.
    timing = catch_timing(rig, "verify")
    controller = swingup_controller(K, params, design_rho, dt=timing[0], delay=timing[1]).controller
    setup = set_up(rig, model, controller, duration=duration,
                   monte_carlo=monte_carlo, spread=spread, seed=seed, velocity_cutoff=velocity_cutoff,
                   gains_dt=gains_dt, gains_delay=gains_delay, substeps=substeps, quantized=quantized,
                   noise_std=noise_std)
    loop, n, rho, warnings = setup.loop, setup.n, setup.rho, setup.warnings
    dt, actuator = loop.dt, loop.actuator
    limits.check((n - 1) * dt)
    x0 = np.atleast_2d(np.asarray(HANGING if x0 is None else x0, dtype=float))
    if x0.shape[1] != 4 or not np.all(np.isfinite(x0)):
        raise InputError(f"--x0: expected states of 4 finite numbers, got shape {x0.shape}")
    if not math.isfinite(actuator.v_max):
        warnings.append("the rig's actuator has no v_max: the swing-up runs without a voltage limit")

    # The nominal plant from every x0, kept whole; the Monte Carlo plants, each from its own
    # state near hanging, in block-seeded chunks (rip_cli.swingup.montecarlo.SwingUpRuns).
    n_x0 = x0.shape[0]
    settle = int(math.ceil(limits.settle_time / dt - 1e-9))
    work = Progress(progress, n_x0 + setup.monte_carlo, n)
    peaks = SwingPeaks(rho, n_x0, n, settle, keep=n_x0)
    ran = loop.run(np.tile(rho, (n_x0, 1)), x0, n, seed=setup.seeds.batch, record=False, monitor=peaks,
                   progress=work.phase(n_x0))
    nominal = peaks.metrics(n, dt, ran.diverged)
    draws, mc = setup.plants.draws, None
    if draws is not None:
        spec = MonteCarloSpec(use=SwingUpRuns(loop, n, settle, np.asarray(design_rho, dtype=float), limits),
                              draws=draws, n_plants=setup.monte_carlo, seed=setup.seed)
        spec.check_draws()
        mc = run_monte_carlo([spec], check_chunk_size(chunk_size), executor, work.phase(setup.monte_carlo))[0]
    work.finish()

    def explain(name: str, worst: int) -> dict:
        if name == "caught" and not np.isfinite(nominal.catch_time[worst]):
            return {"why": _why_not_caught(nominal, worst, params, design_rho, actuator.v_max)}
        return {}

    checks = table_checks(nominal, x0, limits, explain=explain, describe={
        "settled": f"max |beta| from {limits.settle_time:g} s after the last catch on"})
    region_check, region_info = catch_region_check(K, params, design_rho, rho, loop, limits, timing)
    checks.append(region_check)
    checks.append(stability_check(loop, rho, K, 1.0, "linear balance loop")[0])
    if mc is not None and draws is not None:
        low, high = mc.interval
        worst = mc.worst(1)[0]
        checks.append(success_check(mc.success_rate, limits.min_success, setup.monte_carlo, draws.label,
                                    "swung up and balanced from near hanging", ci95=[low, high],
                                    worst_plant=worst["plant"], worst_check=worst["check"]))
    return SwingUpVerification(
        checks=checks, K=K, params=params, rho=rho, plant=setup.plants.info, x0=x0, limits=limits,
        # The catch test predicts the rig's loop, which the firmware runs, whatever delay the
        # plant runs with (an identified model's): said, so a reader can tell the two apart.
        loop=setup.settings(catch_timing={"sample_time": timing[0], "delay": timing[1]}),
        t=np.arange(n) * dt, x=peaks.x, v=peaks.v, mode=peaks.mode, nominal_metrics=nominal,
        region=region_info, monte_carlo=mc, envelope=None if mc is None else mc.envelope, warnings=warnings,
    )


def catch_region_check(K, params: SwingUpParams, design_rho, rho, loop, limits: SwingUpLimits,
                       timing: tuple[float, float]) -> tuple[Check, dict]:
    """The ``catch_region`` check (the balance loop alone, on ``rho``, holds the catch region's
    edge, :func:`rip_cli.swingup.checks.hold_region`, with the controller's catch ``timing``)
    and the JSON's ``catch_region``."""
    hold = hold_region(K, [params], design_rho, rho, loop, limits.settle_band, limits.arm_limit, timing=timing)[0]
    info = {**hold.to_dict(), "catch_angle": params.catch_angle, "catch_energy": params.catch_energy,
            "catch_energy_below": params.catch_energy_below, "catch_rate": params.catch_rate,
            "catch_arm": params.catch_arm, "catch_horizon": params.catch_horizon}
    why = hold.why(params, cast(float, limits.arm_limit))  # resolved: the design's when not given
    check = make_check(
        "catch_region", hold.held.mean(), 1.0, ">=", "fraction",
        f"share of {hold.states.shape[0]} states on the catch region's edge the balance loop alone holds",
        **({"why": why} if why else {}),
    )
    return check, info


def _why_not_caught(metrics: SwingUpMetrics, i: int, params: SwingUpParams, rho, v_max: float) -> str:
    """One sentence on why run ``i`` was never caught."""
    gap = 2.0 * float(rho[6])
    reached = float(metrics.peak_energy[i]) + gap
    share = reached / gap
    if share < 0.9:
        return (f"the swing reached only {share:.0%} of the energy of the upright; the pump is too weak: "
                f"v_max {v_max:g} V or the arm limit {params.arm_limit:g} rad leaves too little arm acceleration")
    return ("the swing reached the upright's energy but never entered the catch region "
            f"(|beta| < {params.catch_angle:g} rad, |E| < {params.catch_energy:.3g}, |alpha_dot| < "
            f"{params.catch_rate:g} rad/s, the arm predicted within {params.catch_arm:.3g} rad)")


# --------------------------------------------------------------------------------------
# The plot


def plot_swingup(result: SwingUpVerification, path) -> None:
    """Write :func:`swingup_figure` to ``path`` (.png, .pdf or .svg), atomically."""
    fmt = plot_format(path)
    fig = swingup_figure(result)
    atomic_write(path, lambda handle: fig.savefig(handle, format=fmt, dpi=110))


def swingup_figure(result: SwingUpVerification):
    """A matplotlib Figure (no pyplot state): |beta|, alpha, v, energy and mode against time.

    The nominal runs are lines; with a Monte Carlo the 5–95 % band over its plants is
    shaded behind them (and the share of plants balancing is drawn with the mode).
    """
    from matplotlib.figure import Figure  # here: only a figure drawn pays matplotlib's import

    t = result.t
    p = result.params
    env = result.envelope
    fig = Figure(figsize=(9.0, 10.0), layout="constrained")
    ax_beta, ax_alpha, ax_v, ax_e, ax_mode = fig.subplots(5, 1, sharex=True)
    r7 = float(result.rho[6])
    if env is not None:
        # The envelope is the first chunk's (verify_swingup): say so when that is not every plant.
        some = result.monte_carlo is not None and env["plants"] < result.monte_carlo.rho.shape[0]
        band = "Monte Carlo 5–95 %" + (f" (first {env['plants']} plants)" if some else "")
        for ax, key in ((ax_beta, "abs_beta"), (ax_alpha, "alpha"), (ax_v, "v"), (ax_e, "energy")):
            ax.fill_between(t, env[key][:, 0], env[key][:, 2], color="tab:gray", alpha=0.3, lw=0, label=band)
        ax_mode.plot(t, env["balancing"], color="tab:gray", lw=1.0, label="share of MC plants balancing")
    for j, state in enumerate(result.x0):
        x = result.x[:, j]
        beta = np.abs(wrap(x[:, 1]))
        label = "nominal from " + ",".join(f"{v:.3g}" for v in state)
        ax_beta.plot(t, beta, lw=1.0, label=label)
        ax_alpha.plot(t, x[:, 0], lw=1.0)
        ax_v.step(t, result.v[:, j], where="post", lw=0.6)
        ax_e.plot(t, 0.5 * x[:, 3] ** 2 + r7 * (np.cos(x[:, 1]) - 1.0), lw=1.0)
        ax_mode.step(t, result.mode[:, j], where="post", lw=1.2, label=f"mode ({', '.join(MODE_NAMES)})")
    ax_beta.axhline(p.catch_angle, color="tab:green", ls="--", lw=1.0, label=f"catch angle {p.catch_angle:.3g} rad")
    ax_beta.axhline(p.fall_angle, color="tab:red", ls=":", lw=1.0, label=f"fall angle {p.fall_angle:.3g} rad")
    limit = cast(float, result.limits.arm_limit)  # resolved
    for sign in (1, -1):
        ax_alpha.axhline(sign * limit, color="tab:red", ls="--", lw=1.0, label="arm limit" if sign > 0 else None)
    v_max = result.loop.get("v_max")
    if v_max is not None:
        for sign in (1, -1):
            ax_v.axhline(sign * v_max, color="tab:red", ls="--", lw=1.0, label="±v_max" if sign > 0 else None)
    ax_e.axhline(0.0, color="tab:green", ls="--", lw=1.0, label="upright (E = 0)")
    ax_e.axhline(p.energy_target, color="tab:olive", ls=":", lw=1.0, label="pump target")
    ax_beta.set_ylabel("|beta| [rad] (0 = upright)")
    ax_alpha.set_ylabel("alpha (arm) [rad]")
    ax_v.set_ylabel("v [V]")
    ax_e.set_ylabel("E [rad²/s²] (9-7)")
    ax_mode.set_ylabel("mode")
    ax_mode.set_yticks(range(len(MODE_NAMES)), MODE_NAMES)
    ax_mode.set_xlabel("time [s]")
    catch = result.limits.catch_time
    for ax in (ax_beta, ax_alpha, ax_v, ax_e, ax_mode):
        ax.axvline(catch, color="tab:purple", ls=":", lw=0.8)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    verdict = "PASSED" if result.passed else "FAILED: " + ", ".join(result.failed)
    name = result.plant.get("model") or result.plant.get("rig")
    mc = result.monte_carlo
    extra = f", Monte Carlo {mc.success_rate:.1%} of {mc.rho.shape[0]} plants" if mc is not None else ""
    fig.suptitle(f"rip verify --x0 hanging, {plain_text(name)}: {verdict}{extra}\n"
                 f"catch by {catch:g} s (dotted), dt = {result.loop['sample_time']:g} s, "
                 f"delay {result.loop['delay']}", fontsize=10)
    return fig



@dataclass(frozen=True, kw_only=True)
class HangingOptions(Checked):
    """``rip verify --x0 hanging``: the swing-up and catch from the hanging rest.

    Attributes
    ----------
    loop : LoopOptions
    duration : float, optional
        Length of each run [s]; ``None``: the catch time and
        :data:`rip_cli.core.defaults.SWINGUP_BALANCE_S` of balance.
    limits : SwingUpLimits
    """

    loop: LoopOptions = field(default_factory=LoopOptions)
    duration: float | None = checked(options.VERIFY_DURATION, default=None)
    limits: SwingUpLimits = field(default_factory=SwingUpLimits)


def verify_hanging_files(gains, rig, model=None, run: HangingOptions | None = None, progress=None,
                         executor=None) -> SwingUpVerification:
    """Load the gains (with their swing-up, :func:`rip_cli.loop.registry.load_controller_source`;
    a path, or the file as read), the rig (unless given loaded) and the model; :func:`verify_swingup`
    with ``run`` (default: its own), ``progress`` and ``executor``.

    Raises
    ------
    InputError
        Gains without a swing-up (``design --swing-up`` makes one), or bad files.
    """
    run = HangingOptions() if run is None else run
    rig = rig if isinstance(rig, Rig) else load_rig(rig)
    source = load_controller_source(gains, rig=rig)
    if source.kind != "swing-up":
        raise InputError(
            f"gains {source.source} have no swing-up (no 'swingup_params'): design them with "
            "rip design linear.npz --swing-up --rig RIG.yaml"
        )
    swing = cast(SwingUpController, source.controller)  # a swing-up kind
    identified = IdentifiedModel.from_artefact(model) if model is not None else None
    loop = run.loop
    result = verify_swingup(source.K, swing.params, swing.rho, rig, identified, gains_dt=source.gains_dt,
                            gains_delay=source.gains_delay, duration=run.duration,
                            velocity_cutoff=loop.velocity_cutoff, limits=run.limits, monte_carlo=loop.monte_carlo,
                            spread=loop.spread, seed=loop.seed, substeps=loop.substeps, quantized=loop.quantized,
                            noise_std=loop.noise_std, progress=progress, chunk_size=loop.chunk_size,
                            executor=executor)
    mismatch = lineage_warning(cast(GainsArtefact, source.artefact), rig, identified)  # a swing-up's gains
    if mismatch:
        result.warnings.append(mismatch)
    return result

# --------------------------------------------------------------------------------------
# The report's section (rip report)


@dataclass
class ReportSection:
    """What ``rip report`` shows of a swing-up: an HTML table and the figure."""

    html: str
    figure: object
    result: SwingUpVerification


def report_section(K, gains_artefact, rig, model=None, *, monte_carlo: int = D.REPORT_MONTE_CARLO,
                   seed: int = D.SEED) -> ReportSection | None:
    """The swing-up verified from hanging for the report, or None for gains without one.

    Runs :func:`verify_swingup` (the nominal plant from the exact hanging rest and
    ``monte_carlo`` plants near it) and returns its checks as an HTML table and
    :func:`swingup_figure` (nominal and the Monte Carlo envelope).
    """
    found = load_swingup(gains_artefact)
    if found is None:
        return None
    params, design_rho = found
    result = verify_swingup(K, params, design_rho, rig, model, monte_carlo=monte_carlo, seed=seed)
    rows = "".join(
        f"<tr><td>{escape(c.name)}</td><td>{'' if not math.isfinite(c.value) else f'{c.value:.4g}'}</td>"
        f"<td>{c.comparison} {c.limit:.4g}</td><td class='{'pass' if c.passed else 'fail'}'>"
        f"{'pass' if c.passed else 'FAIL'}</td><td>{escape(c.detail.get('why', c.description))}</td></tr>"
        for c in result.checks
    )
    mc = result.monte_carlo
    extra = ""
    if mc is not None:
        low, high = mc.interval
        extra = (f"<p>Monte Carlo: {mc.success_rate:.1%} of {mc.rho.shape[0]} plants swung up and balanced from near "
                 f"the hanging rest (95 % interval {low:.1%} … {high:.1%}).</p>")
    html = (f"<p>The whole controller from the hanging rest: swing-up, catch inside the catch region "
            f"(|beta| &lt; {params.catch_angle:.3g} rad), then u = -K x; verdict "
            f"<b>{'PASSED' if result.passed else 'FAILED'}</b>.</p>{extra}"
            "<table><tr><th>check</th><th>value</th><th>limit</th><th>result</th><th>what / why</th></tr>"
            f"{rows}</table>")
    return ReportSection(html=html, figure=swingup_figure(result), result=result)
