"""``rip verify``: the closed loop as it will run on the rig, checked against limits.

A gain that balances the linear model can still drop the pendulum on the bench. This
module is the balancing use of the verification engine (:mod:`rip_cli.verify.engine`): it
runs ``u = -K x_hat`` (or a lab's law, or the gains over an identified inner loop)
through :class:`~rip_cli.loop.closed_loop.ClosedLoop` — the nonlinear model (9-6)/(9-7), quantized
encoders, filtered-difference velocities, a sample-and-hold controller, saturation at
``v_max`` and the input delay — from small tilts at rest, and checks:

* ``upright``        max |beta| over the run stays below a bound;
* ``settled``        |beta| stays inside a band after a settling time;
* ``arm_excursion``  max |alpha| stays below a bound;
* ``saturation``     the share of samples with the command clamped stays below a fraction;
* ``discrete_stability``  the sampled linear loop (9-18), zero-order hold at the rig's
  sample time with its delay states, closed by ``[K, 0…0]``, has spectral radius < 1;
* ``monte_carlo_success`` (with ``monte_carlo > 0``) the share of plants drawn around
  the nominal that pass every trajectory check from every initial state;
* ``region`` (with ``limits.min_region``) the largest initial tilt caught (:mod:`rip_cli.verify.region`).

The nominal plant from every initial state and the region search's coarse grid of tilts
are one batch, one :meth:`ClosedLoop.run <rip_cli.loop.closed_loop.ClosedLoop.run>`: the checks'
peaks are reduced on the fly (its ``monitor``), and only the nominal runs keep their
traces. The Monte Carlo plants run in chunks (:mod:`rip_cli.verify.montecarlo`), so thousands
of long runs need memory for one chunk's states only. The region's fine grid is a
second, small batch.

The core never prints: :func:`verify` returns a :class:`Verification` whose
:meth:`~Verification.to_dict` is the ``--json`` output.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, cast

import numpy as np

from rip_cli.artefacts.gains import GainsArtefact
from rip_cli.core import options
from rip_cli.core.checks import check_gains
from rip_cli.core.defaults import MONTE_CARLO, NOISE_STD, REGION_MAX_RAD, SEED, VELOCITY_CUTOFF_HZ, VERIFY_DURATION_S
from rip_cli.core.errors import InputError
from rip_cli.loop.controllers import Controller
from rip_cli.loop.law import LinearLaw
from rip_cli.loop.registry import LoopController, from_gains, load_controller_source
from rip_cli.plant.rig import Rig, load_rig
from rip_cli.verify.batches import DEFAULT_TILTS, Batches, Limits, RunMetrics, Traces
from rip_cli.verify.engine import (
    Check,
    Progress,
    Verdict,
    make_check,
    set_up,
    stability_check,
    success_check,
    table_checks,
)
from rip_cli.verify.montecarlo import DEFAULT_CHUNK
from rip_cli.verify.montecarlo import run as run_monte_carlo
from rip_cli.verify.plants import IdentifiedModel
from rip_cli.verify.region import REGION_FINE, Region, coarse_tilts, region_states, search_region
from rip_cli.verify.robustness import MonteCarlo, balance_spec
from rip_cli.verify.runs import BalanceOptions


@dataclass
class Verification(Verdict):
    """A verification: the checks, the runs behind them, and how they were set up.

    ``nominal`` holds the traces of the nominal runs (one per row of ``x0``);
    :meth:`to_dict` is the ``--json`` output.
    """

    checks: list[Check]
    K: np.ndarray
    rho: np.ndarray
    plant: dict
    x0: np.ndarray
    limits: Limits
    loop: dict
    nominal: Traces
    nominal_metrics: RunMetrics
    poles: np.ndarray
    monte_carlo: MonteCarlo | None = None
    region: Region | None = None
    warnings: list[str] = field(default_factory=list)
    #: The warnings that say the gains were made for another loop or model (also in ``warnings``).
    mismatches: list[str] = field(default_factory=list)
    #: The controller file's law when a lab controller was verified (``rip verify CTRL.yaml``).
    controller: dict | None = None

    def add_mismatch(self, message: str | None) -> None:
        """Record a mismatch found outside the run (e.g. :func:`lineage_warning`)."""
        if message:
            self.warnings.append(message)
            self.mismatches.append(message)

    def to_dict(self) -> dict:
        passed_runs = cast(np.ndarray, self.nominal_metrics.passed(self.limits).all(axis=1))
        return {
            **self.verdict_dict(),
            "loop": self.loop,
            "limits": dataclasses.asdict(self.limits),
            "nominal": [
                {"x0": self.x0[j].tolist(), "passed": bool(passed_runs[j]), **self.nominal_metrics.run(j)}
                for j in range(self.x0.shape[0])
            ],
            "discrete_loop": {
                "spectral_radius": float(np.abs(self.poles).max()),
                "poles": [[float(p.real), float(p.imag)] for p in self.poles],
                "dt": self.loop["sample_time"],
                "delay": self.loop["delay"],
            },
            "monte_carlo": None if self.monte_carlo is None else self.monte_carlo.to_dict(),
            "region": None if self.region is None else self.region.to_dict(),
            "warnings": list(self.warnings),
            "mismatches": list(self.mismatches),
            "controller": self.controller,
        }


def lineage_warning(gains: GainsArtefact, rig: Rig, model: IdentifiedModel | None = None) -> str | None:
    """The warning ``verify`` gives when the gains were designed from another model than
    the one checked (another rig's gains, another identification), or ``None``.

    Parameters
    ----------
    gains : GainsArtefact
        The loaded ``rip.gains/1`` (its lineage names the model it was designed from).
    rig : Rig
        The rig checked against (when ``model`` is None), as loaded: its file's sha256.
    model : IdentifiedModel, optional
        The identified model checked against instead.
    """
    if model is not None:
        return gains.mismatch(model.sha256, model.source)
    # A rig made in memory has no file to compare.
    return gains.mismatch(rig.sha256, rig.source) if rig.sha256 else None


def check_states(x0, limits: Limits) -> np.ndarray:
    """Initial states as (n, 4), each inside the bounds the checks hold it to."""
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    if x0.ndim != 2 or x0.shape[1] != 4 or x0.shape[0] == 0:
        raise InputError(f"--x0: expected states of 4 numbers alpha,beta,alpha_dot,beta_dot, got shape {x0.shape}")
    if not np.all(np.isfinite(x0)):
        raise InputError("--x0: values must be finite")
    for row in x0:
        if abs(row[1]) >= limits.max_beta:
            raise InputError(
                f"--x0 {state_text(row)}: |beta| = {abs(row[1]):g} rad starts outside --max-beta "
                f"{limits.max_beta:g}; raise --max-beta or use a smaller tilt"
            )
        if abs(row[0]) >= limits.max_alpha:
            raise InputError(
                f"--x0 {state_text(row)}: |alpha| = {abs(row[0]):g} rad starts outside --max-alpha "
                f"{limits.max_alpha:g}"
            )
    return x0


def state_text(row) -> str:
    return ",".join(f"{v:g}" for v in row)


def default_states() -> np.ndarray:
    """At rest, the pendulum tilted by each of :data:`DEFAULT_TILTS`."""
    x0 = np.zeros((len(DEFAULT_TILTS), 4))
    x0[:, 1] = DEFAULT_TILTS
    return x0


def verify(
    K,
    rig: Rig,
    model: IdentifiedModel | None = None,
    *,
    x0=None,
    duration: float = VERIFY_DURATION_S,
    velocity_cutoff: float = VELOCITY_CUTOFF_HZ,
    limits: Limits | None = None,
    monte_carlo: int = MONTE_CARLO,
    spread: float | None = None,
    seed: int = SEED,
    region: bool = False,
    region_max: float = REGION_MAX_RAD,
    gains_dt: float = 0.0,
    gains_delay: int | float | None = None,
    substeps: int | None = None,
    quantized: bool = True,
    noise_std: float = NOISE_STD,
    progress: Callable[[int, int], None] | None = None,
    controller: Controller | None = None,
    input_delay: float | None = None,
    chunk_size: int | None = None,
    executor=None,
    keep_plants: bool = False,
) -> Verification:
    """Run the closed loop on the rig (or the identified model) and check it.

    Parameters
    ----------
    K : array_like, shape (1, 4)
        Gains for ``u = -K x``.
    rig : Rig
        Its ``sensors`` and ``actuator`` sections are required; its plant is the nominal
        plant unless ``model`` is given.
    model : IdentifiedModel, optional
        Identified ``rho`` to test against instead of the rig's plant; Monte Carlo
        plants are then drawn from its ``rho_cov``.
    x0 : array_like, shape (n_x0, 4), optional
        Initial states; default :func:`default_states`.
    duration : s
    velocity_cutoff : Hz
        Cutoff of the controller's velocity filter.
    limits : Limits
    monte_carlo : int
        Plants drawn around the nominal (0: none); each runs from every ``x0``.
    spread : fraction in [0, 1)
        Physical draws scale each parameter within ``±spread`` (default 0.1);
        ignored, with a warning, for a ``model``.
    seed : int
        Seeds the draws and any encoder noise. Monte Carlo plant ``i``, and its noise,
        come from block ``i // BLOCK``'s own stream (:mod:`rip_cli.verify.montecarlo`), so they
        do not depend on chunking or on where the chunks run. The nominal runs' noise
        depends on their batch (nominal states and region grid).
    region : bool
        Estimate the largest initial tilt caught (also done when
        ``limits.min_region`` is set).
    region_max : rad
        Largest tilt the region search tries.
    gains_dt : s
        Sample time the gains were designed for (0: continuous design).
    gains_delay : int, optional
        Input delay the gains were designed for [samples], when the artefact says.
    substeps, quantized, noise_std
        As in :class:`~rip_cli.loop.closed_loop.ClosedLoop`.
    progress : callable, optional
        ``progress(done, total)`` while the batches run (the Monte Carlo advances it by
        completed chunks).
    controller : Controller, optional
        The controller the loop runs (default: :class:`~rip_cli.loop.controllers.StateFeedback`
        of ``K``); ``K`` is still the balance gain the linear check looks at.
    input_delay : float, optional
        Input delay [samples, fractional] replacing the rig's ``actuator.delay`` (an identified one).
    chunk_size : int, optional
        Monte Carlo plants per chunk, a multiple of :data:`~rip_cli.verify.montecarlo.BLOCK`
        (default :data:`~rip_cli.verify.montecarlo.DEFAULT_CHUNK`). The answer does not depend on it.
    executor : optional
        Where the chunks run (:class:`~rip_cli.verify.montecarlo.InProcess` by default, or a
        :class:`~rip_cli.verify.distributed.DaskExecutor`). The answer does not depend on it.
    keep_plants : bool
        Keep every Monte Carlo plant's arrays (``MonteCarlo.rho``, ``.metrics``); memory
        then grows with ``monte_carlo``.

    Returns
    -------
    Verification

    Raises
    ------
    InputError
        Bad gains, a rig without sensors or actuator, options out of range.
    EstimationError
        A covariance too wide to draw physical plants from;
        :class:`~rip_cli.verify.montecarlo.IncompleteMonteCarlo` when chunks never came back.
    """
    K = check_gains(K)
    setup = set_up(rig, model, K if controller is None else controller, duration=duration, monte_carlo=monte_carlo,
                   spread=spread, seed=seed, velocity_cutoff=velocity_cutoff, gains_dt=gains_dt,
                   gains_delay=gains_delay, substeps=substeps, quantized=quantized, noise_std=noise_std,
                   input_delay=input_delay)
    closed, n, rho, warnings = setup.loop, setup.n, setup.rho, setup.warnings
    limits = limits or Limits()
    limits.check((n - 1) * closed.dt)  # the time of the last sample: the band must see one
    region_max = options.REGION_MAX.check(region_max)
    x0 = check_states(default_states() if x0 is None else x0, limits)

    loop = Batches(closed, n, limits)
    n_x0 = x0.shape[0]
    do_region = region or limits.min_region is not None
    draws = setup.plants.draws
    mc_spec = None
    if draws is not None:
        mc_spec = balance_spec(loop, x0, draws, setup.monte_carlo, seed, keep=keep_plants)
        mc_spec.check_draws()

    # One batch: the nominal plant from every x0 (kept whole) and the region's coarse grid
    # of tilts on the nominal plant; the Monte Carlo plants run in chunks (montecarlo.run).
    region_x0 = region_states(coarse_tilts(region_max)) if do_region else np.zeros((0, 4))
    batch_x0 = np.concatenate([x0, region_x0])
    n_mc = setup.monte_carlo * n_x0
    work = Progress(progress, batch_x0.shape[0] + n_mc + (2 * REGION_FINE if do_region else 0), n)
    everything, nominal = loop.run(np.tile(rho, (batch_x0.shape[0], 1)), batch_x0, setup.seeds.batch, keep=n_x0,
                                   progress=work.phase(batch_x0.shape[0]))
    metrics = everything.take(slice(0, n_x0))

    checks = table_checks(metrics, x0, limits, describe={"settled": f"max |beta| from t = {limits.settle_time:g} s on"})
    stability, poles = stability_check(closed, rho, K, limits.max_spectral_radius)
    checks.append(stability)

    mc = None
    if mc_spec is not None and draws is not None:
        mc = run_monte_carlo([mc_spec], chunk_size or DEFAULT_CHUNK, executor, work.phase(n_mc))[0]
        worst = mc.worst()
        checks.append(success_check(mc.success_rate, limits.min_success, setup.monte_carlo, draws.label, "passing",
                                    worst_plant=worst["plant"], worst_check=worst["check"],
                                    interval=list(mc.interval)))

    found = None
    if do_region:
        coarse = everything.take(slice(n_x0, None))
        found = search_region(loop, rho, region_max, coarse, setup.seeds.aux, work.phase(2 * REGION_FINE))
        if not found.bounded:
            warnings.append(
                f"every tilt up to --region-max {region_max:g} rad was caught; the region is at least that"
            )
        if limits.min_region is not None:
            checks.append(make_check(
                "region", found.max_tilt, limits.min_region, ">=", "rad",
                "largest tilt caught, from rest, either side",
            ))
    work.finish()
    return Verification(
        checks=checks, K=K, rho=rho, plant=setup.plants.info, x0=x0, limits=limits,
        loop=setup.settings(gains_dt=float(gains_dt)), nominal=nominal, nominal_metrics=metrics, poles=poles,
        monte_carlo=mc, region=found, warnings=warnings, mismatches=setup.mismatches,
    )


def verify_files(gains, rig, model=None, run: BalanceOptions | None = None, progress: Callable[[int, int], None] | None = None,
                 executor=None) -> Verification:
    """Load the controller and the model, and verify as ``rip verify`` does: its one core call.

    Parameters
    ----------
    gains : ControllerInput or path
        A ``rip.gains/1`` artefact (the sample time and delay it was designed for are
        checked against the rig, :meth:`ClosedLoop.from_rig`), or a controller file
        (the lab's own, docs/contract.md "Controller file"): whichever it holds
        (:func:`rip_cli.loop.registry.load_controller_source`); read once, here or by the
        caller that needed its kind first (:func:`rip_cli.loop.registry.read_controller_input`).
    rig : Rig or path
        The rig (loaded here from a path; a caller that loaded it already passes it, so
        the file is read once): sensors and actuator, and the nominal plant unless
        ``model`` is given.
    model : path, optional
        ``rip.rho/1`` artefact to check against instead of the rig's plant.
    run : BalanceOptions, optional
        The runs, limits, region search and Monte Carlo, checked when made (default: verify's own).
        With ``run.inner_loop`` the model's identified inner loop runs under the gains
        (:class:`~rip_cli.loop.feedback.InnerLoop`): the gains were designed on
        ``A - B K_inner`` (``linearize --inner-loop``); the linear checks see
        ``K + K_inner``.
    progress, executor
        As in :func:`verify`.

    Returns
    -------
    Verification
        Its warnings include gains designed from another model than the one checked.
    """
    run = BalanceOptions() if run is None else run
    rig = rig if isinstance(rig, Rig) else load_rig(rig)
    identified = IdentifiedModel.from_artefact(model) if model is not None else None
    source = load_controller_source(gains, feedback=inner_feedback(identified) if run.inner_loop else None, rig=rig)
    return verify_source(source, rig, identified, run, progress, executor)


def verify_gains(gains: GainsArtefact, rig: Rig, model: IdentifiedModel | None = None, run: BalanceOptions | None = None,
                 progress: Callable[[int, int], None] | None = None, executor=None) -> Verification:
    """Verify loaded gains on ``rig`` (their balance gains: a swing-up is not run);
    ``run`` as in :func:`verify_files`."""
    run = BalanceOptions() if run is None else run
    source = from_gains(gains, feedback=inner_feedback(model) if run.inner_loop else None)
    return verify_source(source, rig, model, run, progress, executor)


def inner_feedback(model: IdentifiedModel | None):
    """The inner loop ``--inner-loop`` runs the gains on: the model's identified feedback."""
    if model is None or model.feedback is None:
        raise InputError("--inner-loop needs --model rho.npz holding an identified inner loop (identify with "
                         "--feedback or --estimate-feedback)")
    return model.feedback


def verify_source(source: LoopController, rig: Rig, model: IdentifiedModel | None = None,
                  run: BalanceOptions | None = None, progress: Callable[[int, int], None] | None = None,
                  executor=None) -> Verification:
    """Verify the controller of the registry, ``source``, balancing on ``rig`` (or ``model``).

    A swing-up's balance gains are what balance (:meth:`LoopController.balancing`). A
    controller file runs with its own rates' filter: the loop's velocity filter is set
    to the law's pole (``run.loop.velocity_cutoff`` gives way to its equivalent matched cut-off), so
    the loop's figures describe the controller, and the result carries the law. The
    timing the controller was designed for is compared with the rig's, and gains' lineage
    with the model (both warnings and ``mismatches``); an identified input delay runs in
    the loop (:func:`rip_cli.verify.engine.set_up`).
    """
    run = BalanceOptions() if run is None else run
    loop = run.loop
    source = source.balancing()
    velocity_cutoff = loop.velocity_cutoff
    if source.own_filter:
        # The law's own filter: the default is never used.
        velocity_cutoff = source.velocity_cutoff(rig.require("sensors", "verify").sample_time, VELOCITY_CUTOFF_HZ)
    result = verify(source.K, rig, model, gains_dt=source.gains_dt or 0.0, gains_delay=source.gains_delay,
                    controller=source.controller, x0=run.x0, duration=run.duration, velocity_cutoff=velocity_cutoff,
                    limits=run.limits, monte_carlo=loop.monte_carlo, spread=loop.spread, seed=loop.seed,
                    region=run.region, region_max=run.region_max, substeps=loop.substeps, quantized=loop.quantized,
                    noise_std=loop.noise_std, progress=progress, chunk_size=loop.chunk_size, executor=executor)
    result.warnings.extend(source.notes)
    if source.own_filter:
        result.controller = cast(LinearLaw, source.law).to_dict()
    if source.artefact is not None:
        result.add_mismatch(lineage_warning(source.artefact, rig, model))
    return result
