"""Instruments for the least squares of logs taken in closed loop (docs/contract.md,
"Identifying under the lab's controller").

Under a controller the voltage is almost a function of the measured state, so the
regressors of (9-10)/(9-11) — estimated derivatives of noisy, quantized angles, and a
voltage computed from those same angles — are correlated with the equation errors: the
plain least squares is biased by the feedback (on the real QUBE balancing logs it is not
even a pendulum, ``rho1 < rho2^2``).

The instruments are the same regressors computed on the closed loop *replayed* on an
auxiliary model: the model, the controller as it ran, the logged references and
feedforward, restarted at the logged state every ``window`` seconds
(:meth:`rip_cli.loop.law.LinearLaw.replay`). What drives them is the external excitation (and
the logged starts), not the measurement noise of the samples they stand for, so they are
correlated with the regressors and not with the errors; an auxiliary model that is off
only weakens them, it does not bias the estimate. The estimate is refined as Young's
refined instrumental variables are: the first estimate becomes the next auxiliary model,
a few times. The seed's two-stage structure is kept: (9-10) by IV gives ``rho2, rho3,
rho5, rho7``, then (9-11) by IV ``rho1, rho4, rho6``.
"""

from __future__ import annotations

import numpy as np

from rip_cli.core.errors import EstimationError
from rip_cli.identify.logs import Segment
from rip_cli.identify.replay import replay_windows
from rip_cli.plant.physical import physical_start

#: Length of the replayed pieces [s]: long enough to carry the closed loop's response,
#: short enough that a poor auxiliary model stays near the data.
IV_WINDOW_S = 1.0
#: Refinements of the auxiliary model (the estimate of one pass is the next one's model).
IV_PASSES = 3


def replayed_twins(rho, segments, law, window: float = IV_WINDOW_S, substeps: int | None = None) -> list[Segment]:
    """Each segment's instrument twin: the closed loop of ``law`` replayed on ``rho``.

    The twin has the segment's length. From the sample where the controller's filter has
    settled, consecutive pieces of ``window`` seconds (the last one ending at the last
    sample) each start at the logged state (angles as logged, rates by Savitzky-Golay)
    with the controller's filter run over the logged past; the twin's angles are the
    simulated ones and its voltage the law's command on them (clamped). Its regressors
    are then formed exactly as the data's (the same differentiator and filter). Samples
    before the first piece, and a piece whose replay diverged, hold the pendulum at rest
    at the top with no voltage (they add nothing).
    """
    dt = segments[0].dt
    length = max(2, int(round(window / dt)))
    first = law.settle_samples()
    cuts = []
    for seg in segments:
        n = len(seg)
        starts = np.arange(first, n - length + 1, length)
        if starts.size and starts[-1] + length < n:
            starts = np.append(starts, n - length)
        cuts.append((seg, starts))
    twins = [np.zeros((len(seg), 3)) for seg in segments]  # alpha, beta, v
    live = [(seg, starts) for seg, starts in cuts if starts.size]
    if live:
        run = replay_windows(rho, live, law, length, substeps, delay=law.delay)
        x, v = run.states()[:length], run.v
        ok = np.all(np.isfinite(x), axis=(0, 2)) & np.all(np.isfinite(v), axis=0)
        j = 0
        for (_seg, starts), twin in zip(cuts, twins):
            for k in starts:
                if ok[j]:
                    twin[k:k + length] = np.concatenate([x[:, j, :2], v[:, j, None]], axis=1)
                j += 1
    return [Segment(dt, twin[:, 0], twin[:, 1], twin[:, 2], f"{seg.name} (replayed)",
                    alpha_step=seg.alpha_step, beta_step=seg.beta_step) for seg, twin in zip(segments, twins)]


def closed_loop_least_squares(make, segments, law, aux=None, window: float = IV_WINDOW_S,
                              passes: int = IV_PASSES):
    """The seed's two-stage least squares by refined instrumental variables (see the module).

    Parameters
    ----------
    make : callable
        ``make()`` returns a fresh :class:`rip_cli.identify.leastsquares.LeastSquaresIdentifier`.
    segments : list of Segment
        The logs, ``v`` the voltage the motor saw.
    law : rip_cli.loop.law.LinearLaw
    aux : ndarray (7,), optional
        The first auxiliary model (a rig's nominal rho); default: the plain least
        squares, when it is a pendulum.
    window : float
        Length of the replayed pieces [s].
    passes : int
        Instrument passes (each one's estimate is the next one's auxiliary model).

    Returns
    -------
    (LeastSquaresIdentifier, LeastSquaresIdentifier, list of str)
        The chosen estimate (the IV one, or the plain one when Hausman's test finds no
        bias), the plain least squares, and notes.

    Raises
    ------
    EstimationError
        No ``aux`` and a plain least squares that is not a pendulum (nothing to replay on).
    """
    # The controller's filter starts unknown (from rest here): its first samples' voltage
    # is not what the motor saw, so they are not fitted.
    head = law.settle_samples()
    segments = [seg.piece(head, len(seg), seg.name) for seg in segments if len(seg) > head + 2]
    cache: dict = {}
    plain = make().fit(segments, cache=cache)
    if aux is None and plain.problems_:
        raise EstimationError(
            "the plain least squares is biased by the controller and is not a pendulum ("
            + "; ".join(plain.problems_) + "), so it cannot be the model the closed loop is replayed on for the "
            "instruments: give the rig's datasheet model with --compare RIG.yaml (or --start RIG.yaml)")
    rho_aux = np.asarray(aux, dtype=float) if aux is not None else plain.rho_
    iv = plain
    for _ in range(passes):
        iv = make().fit(segments, instruments=replayed_twins(rho_aux, segments, law, window), cache=cache)
        rho_aux = physical_start(iv.rho_)[0]
    statistic = hausman(iv, plain)
    # The plain least squares is the efficient one when the controller does not bias it (a
    # weak loop under a strong excitation): kept unless the IV estimate says otherwise.
    biased = bool(plain.problems_) or not statistic < HAUSMAN_LIMIT
    chosen = iv if biased else plain
    chosen.estimator_ = {"name": "instrumental variables" if biased else "least squares",
                         "hausman": statistic, "hausman_limit": HAUSMAN_LIMIT,
                         "instruments": f"the closed loop replayed on an auxiliary model, {window:g} s pieces",
                         "iv_rho": iv.rho_.tolist(), "plain_rho": plain.rho_.tolist()}
    notes = []
    if biased:
        why = ("; ".join(plain.problems_) if plain.problems_
               else f"it differs from the instrumental-variable estimate by {statistic:.3g} (Hausman's statistic; "
                    f"limit {HAUSMAN_LIMIT:g})")
        notes.append(f"the plain least squares is biased by the controller ({why}); rho is the "
                     "instrumental-variable estimate (instruments from the closed loop replayed)")
    return chosen, plain, notes


#: Hausman's statistic beyond which the plain least squares is taken as biased: chi^2 with
#: 7 degrees of freedom at 0.999.
HAUSMAN_LIMIT = 24.32


def hausman(iv, plain) -> float:
    """``d' V_iv^-1 d``, ``d = rho_iv - rho_plain``: how far apart the two estimates are.

    The conservative form of the Durbin-Wu-Hausman test (the IV estimate's covariance
    alone, always positive definite), over the entries the IV estimate determines.
    """
    d = np.asarray(iv.rho_, float) - np.asarray(plain.rho_, float)
    V = np.asarray(iv.rho_cov_, float)
    keep = np.diag(V) > 0
    if not keep.any() or not np.all(np.isfinite(d)):
        return float("inf")
    try:
        return float(d[keep] @ np.linalg.solve(V[np.ix_(keep, keep)], d[keep]))
    except np.linalg.LinAlgError:
        return float("inf")
