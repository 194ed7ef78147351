"""The controller that ran while a log was recorded, as it acted: a linear law on errors.

A lab's controller file (docs/contract.md, "Controller file") describes its law in the
log's own angles; here it is held in rip's frame, so that one object serves every use:

* rebuilding, from the logged readings, what the controller computed (its errors and
  filtered rates, and the voltage it commanded);
* replaying the closed loop on a model, the controller acting on the *simulated*
  readings with the logged references and feedforward (the refinement's windows and
  closed-loop validation, through :class:`rip_cli.loop.closed_loop.ClosedLoop`);
* running in rip's realistic loop for ``rip verify`` (:class:`LawController`).

In rip's frame (``x = [alpha, beta, alpha_dot, beta_dot]``), with ``r`` the references
(angles, in rip's frame) and ``w`` the voltage added outside the law (feedforward, and
the logged excitation of a log that holds only that)::

    e_k = y_k - r_k                                  (beta's error wrapped to [-pi, pi))
    d_k = p d_{k-1} + (1 - p) (e_k - e_{k-1}) / T    (the rates' filter, pole p)
    u_k = clip(-K . [e_k, d_k] + w_k, -v_max, v_max)

Backward-Euler, matched and Tustin first-order derivative filters are all of this form
(they differ in ``p`` only: :class:`rip_cli.core.velocity_filter.VelocityFilter`), and so is
rip's own loop (matched, ``p = exp(-2 pi f_c T)``), so a ``--feedback K`` is one more law.

**One type for every controller that ran** (docs/contract.md, "Words": *controller that ran*, *logged
controller*). A controller file, ``identify --feedback``, ``--estimate-feedback``,
``simulate --feedback`` and a model's inner loop (``--inner-loop``) all build a
:class:`LinearLaw`. A feedback (:meth:`LinearLaw.from_feedback`) is the law with the
references ``x_ref`` (the upright or the hanging rest), the feedforward ``-v0``, the
logged voltage its excitation and no pole of its own: it acts on the rates the loop it
runs in estimates (``pole`` None), and its voltage is :meth:`LinearLaw.applied`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rip_cli.core.errors import InputError
from rip_cli.core.frame import wrap
from rip_cli.core.velocity_filter import VelocityFilter
from rip_cli.plant.linearize import discretize, state_matrices

#: Where a feedback's reference state sits, by name.
REFERENCES = ("upright", "hanging")


@dataclass(frozen=True, eq=False)
class LinearLaw:
    """A linear law on errors and filtered rates, in rip's frame (see the module).

    Attributes
    ----------
    K : ndarray, shape (4,)
        Gains on ``[e_alpha, e_beta, d_alpha, d_beta]`` [V/rad, V s/rad], ``u = -K . [e, d] + w``.
    pole : float or None
        The rates' filter pole per sample, in (-1, 1); None for a feedback, which acts on
        the rates the loop it runs in estimates (its filter is that loop's).
    dt : float or None
        The controller's sample time [s] (None with ``pole`` None: the loop's).
    reference : tuple of 2 (str or float)
        ``alpha``'s and ``beta``'s references in rip's frame: a number [rad], or a log
        column, read as ``offset + sign * column`` with ``reference_map``.
    reference_map : ndarray, shape (2, 2)
        ``[[sign, offset] for alpha, beta]`` turning a logged reference column into
        rip's frame (the angles' own mapping).
    feedforward : str or float
        Voltage added to the law's output [V, the log's sign]: a log column or a number.
    v_sign : int
        rip's voltage = ``v_sign`` * the controller's.
    v_max : float
        The amplifier's clamp [V] (``inf``: none).
    delay : float
        Samples from reading to voltage (fractional allowed).
    voltage : str
        ``"applied"``: the log's voltage column is what the motor saw; ``"excitation"``:
        only what was added to the law's output (the law is rebuilt from the readings).
    source : str
        Where it came from, for messages.
    cov : ndarray, shape (5, 5) or None
        Covariance of ``[k1, k2, k3, k4, v0]`` of a feedback that was estimated
        (:meth:`from_feedback`); None when the controller is known.
    """

    K: np.ndarray
    pole: float | None = None
    dt: float | None = None
    reference: tuple = (0.0, 0.0)
    reference_map: np.ndarray = field(default_factory=lambda: np.array([[1.0, 0.0], [1.0, 0.0]]))
    feedforward: str | float = 0.0
    v_sign: int = 1
    v_max: float = math.inf
    delay: float = 0.0
    voltage: str = "applied"
    source: str = "the controller"
    #: The file gave no ``velocity``: the pole is rip's default until ``rip identify``
    #: estimates it from the logs (:func:`rip_cli.identify.advice.estimate_law_pole`).
    pole_estimated: bool = False
    cov: np.ndarray | None = field(default=None, compare=False)

    def __post_init__(self):
        K = np.asarray(self.K, dtype=float).reshape(-1)
        if K.shape != (4,) or not np.all(np.isfinite(K)):
            raise InputError(f"{self.source}: the law's gains must be 4 finite numbers, got {K}")
        object.__setattr__(self, "K", K)
        if (self.pole is None) != (self.dt is None):
            raise InputError(f"{self.source}: a law's pole and sample time are given together (or neither, for a "
                             "feedback on the loop's own estimate)")
        if self.pole is not None and not (-1.0 < self.pole < 1.0):
            # The controller file refuses such a velocity.tau first (controller_file.pole_refusal).
            raise InputError(f"{self.source}: the rates' filter pole must lie strictly between -1 and 1, "
                             f"got {self.pole:g}")
        if self.voltage not in ("applied", "excitation"):
            raise InputError(f"{self.source}: voltage must be 'applied' or 'excitation', got {self.voltage!r}")

    # -- building ---------------------------------------------------------------------

    @classmethod
    def from_feedback(cls, K, about: str = "upright", v0: float = 0.0, cov=None,
                      source: str = "the feedback") -> "LinearLaw":
        """A linear state feedback on the motor that adds the logged excitation::

            v_applied = v - K (x - x_ref) - v0

        ``x = [alpha, beta, alpha_dot, beta_dot]`` as the loop it runs in estimates it, ``x_ref``
        the upright (``beta = 0``) or the hanging rest (``beta = pi``), ``v0`` a constant
        offset [V] (docs/contract.md, "closed-loop logs").

        Parameters
        ----------
        K : array_like, shape (4,)
            Gains on ``alpha`` [V/rad], ``beta`` [V/rad], ``alpha_dot``, ``beta_dot`` [V s/rad].
        about : {"upright", "hanging"}
        v0 : float
            Constant voltage offset [V].
        cov : ndarray, shape (5, 5), optional
            Covariance of ``[K, v0]`` when the feedback was estimated.
        """
        K = np.asarray(K, dtype=float).reshape(-1)
        if K.shape != (4,):
            raise InputError(f"feedback gains K have {K.size} entries; expected 4 (k1,k2,k3,k4)")
        if not np.all(np.isfinite(K)) or not math.isfinite(v0):
            raise InputError("feedback gains and offset must be finite numbers")
        x_ref = reference_state(about)
        # The feedforward is -v0 (negation is exact: v0 reads back to the bit).
        return cls(K=K, reference=(float(x_ref[0]), float(x_ref[1])), feedforward=-float(v0),
                   voltage="excitation", source=source, cov=cov)

    @classmethod
    def from_spec(cls, spec) -> "LinearLaw":
        """The law of a :class:`rip_cli.loop.controller_file.ControllerSpec` (the controller file)."""
        frame = spec.frame
        reference: list[str | float] = []
        for i, key in enumerate(("alpha", "beta")):
            value = spec.reference.get(key, 0.0) if isinstance(spec.reference, dict) else 0.0
            # A number is in the log's frame, mapped as the readings are.
            reference.append(value if isinstance(value, str) else frame.angle(i, value))
        return cls(
            K=np.asarray(spec.rip_gains(), dtype=float), pole=float(spec.pole(spec.sample_time)),
            dt=float(spec.sample_time), reference=tuple(reference), reference_map=frame.reference_map,
            feedforward=spec.feedforward, v_sign=int(spec.v_sign), v_max=float(spec.v_max),
            delay=float(spec.delay), voltage=spec.voltage, source=spec.source or "the controller file",
            pole_estimated=not getattr(spec, "velocity_given", True),
        )

    @property
    def velocity_filter(self) -> VelocityFilter:
        """The law's rates' filter (its pole at its sample time)."""
        if self.pole is None or self.dt is None:
            raise InputError(f"{self.source}: a feedback has no rates' filter of its own (it acts on the loop's)")
        return VelocityFilter(self.pole, self.dt)

    @property
    def own_filter(self) -> bool:
        """Whether it runs its own rates' filter (a controller file) rather than acting on the
        rates of the loop it runs in (a feedback)."""
        return self.pole is not None

    # -- as a feedback on the loop's estimate ------------------------------------------

    @property
    def x_ref(self) -> np.ndarray:
        """The reference state (4,): the references, at rest (numeric references only)."""
        if any(isinstance(r, str) for r in self.reference):
            raise InputError(f"{self.source}: its references are log columns, not one reference state")
        return np.array([float(self.reference[0]), float(self.reference[1]), 0.0, 0.0])

    @property
    def about(self) -> str:
        """``"upright"`` or ``"hanging"``: the rest its reference state sits at (a feedback's ``x_ref``)."""
        x_ref = self.x_ref
        for name in REFERENCES:
            if np.array_equal(x_ref, reference_state(name)):
                return name
        raise InputError(f"{self.source}: its references {self.reference} are neither the upright nor the hanging rest")

    @property
    def v0(self) -> float:
        """The constant voltage offset [V] of a feedback: ``-feedforward``."""
        if isinstance(self.feedforward, str):
            raise InputError(f"{self.source}: its feedforward is the log column {self.feedforward!r}, not an offset")
        return -float(self.feedforward)

    @property
    def estimated(self) -> bool:
        """Whether it was estimated (it carries the covariance of its gains and offset)."""
        return self.cov is not None

    def error(self, x) -> np.ndarray:
        """``x - x_ref`` with the pendulum difference wrapped to [-pi, pi); shape of ``x`` (..., 4)."""
        e = np.asarray(x, dtype=float) - self.x_ref
        e[..., 1] = wrap(e[..., 1])
        return e

    def applied(self, v, x) -> np.ndarray:
        """Voltage the motor saw under a feedback: ``v - K (x - x_ref) - v0`` (no clamp).

        Parameters
        ----------
        v : array_like, shape (...)
            Logged excitation [V].
        x : array_like, shape (..., 4)
            The state the feedback read at the same samples.
        """
        return np.asarray(v, dtype=float) - self.error(x) @ self.K - self.v0

    def feedback_dict(self) -> dict:
        """A feedback as JSON (docs/contract.md, "closed-loop logs"): ``K``, ``about``, ``v0``, ``estimated``."""
        return {"K": [float(k) for k in self.K], "about": self.about, "v0": self.v0, "estimated": self.estimated}

    def settle_samples(self) -> int:
        """Samples after which the rates' filter has forgotten how it was started."""
        return self.velocity_filter.settle_samples()

    def sampled_loop(self, rho, delay: float | None = None) -> np.ndarray:
        """The closed-loop matrix of this law on the linear model (9-18) of ``rho`` about the upright.

        The model is sampled at the law's ``dt`` (zero-order hold) with ``delay`` samples of
        input delay (fractional kept; default the law's own), and the law acts on the angles
        through its rates' filter, so the loop's state is ``[X_k, y_{k-1}, d_{k-1}]``: the
        sampled model's states (4 + delay states), the previous angles and the previous
        filtered rates. With ``c = (1 - p) / T``::

            d_k     = p d_{k-1} + c (C X_k - y_{k-1})
            u_k     = -K_e C X_k - K_d d_k          (references and feedforward: inputs)
            X_{k+1} = Ad X_k + Bd u_k

        Parameters
        ----------
        rho : array_like, shape (7,)
        delay : float, optional
            Samples from reading to voltage; the law's ``delay`` when not given.

        Returns
        -------
        ndarray, shape (n + 4, n + 4)
            ``n`` = 4 + the delay states. The loop is stable when every eigenvalue lies inside
            the unit circle (:meth:`spectral_radius`). The clamp is left out: a loop unstable
            here runs away from rest until the clamp holds it.
        """
        p, T = self.velocity_filter.pole, self.velocity_filter.dt
        A, B = state_matrices(rho)
        Ad, Bd = discretize(A, B, T, delay=self.delay if delay is None else delay)
        n = Ad.shape[0]
        C = np.zeros((2, n))
        C[0, 0] = C[1, 1] = 1.0
        K_e, K_d = self.K[:2][None, :], self.K[2:][None, :]
        c = (1.0 - p) / T
        M = np.zeros((n + 4, n + 4))
        M[:n, :n] = Ad - Bd @ (K_e + c * K_d) @ C
        M[:n, n:n + 2] = c * (Bd @ K_d)
        M[:n, n + 2:] = -p * (Bd @ K_d)
        M[n:n + 2, :n] = C
        M[n + 2:, :n] = c * C
        M[n + 2:, n:n + 2] = -c * np.eye(2)
        M[n + 2:, n + 2:] = p * np.eye(2)
        return M

    def spectral_radius(self, rho, delay: float | None = None) -> float:
        """The largest eigenvalue modulus of :meth:`sampled_loop`: below 1, the loop is stable."""
        return float(np.max(np.abs(np.linalg.eigvals(self.sampled_loop(rho, delay)))))

    def columns(self) -> list[str]:
        """The log columns the law reads (references, feedforward)."""
        names = [r for r in self.reference if isinstance(r, str)]
        if isinstance(self.feedforward, str):
            names.append(self.feedforward)
        return list(dict.fromkeys(names))

    def to_dict(self) -> dict:
        """Plain values (identify's JSON ``controller``, the model's meta); :meth:`from_dict` reads them back.

        A feedback (no rates' filter of its own) is written as a feedback is everywhere,
        :meth:`feedback_dict` (``K``, ``about``, ``v0``, ``estimated``: the estimators'
        settings in the meta, docs/contract.md "closed-loop logs"); :meth:`from_dict` reads both.
        """
        if not self.own_filter:
            return self.feedback_dict()
        return {"K": [float(k) for k in self.K], "pole": self.pole, "dt": self.dt,
                "reference": list(self.reference), "reference_map": self.reference_map.tolist(),
                "feedforward": self.feedforward, "v_sign": self.v_sign,
                "v_max": self.v_max if math.isfinite(self.v_max) else None, "delay": self.delay,
                "voltage": self.voltage, "source": self.source, "pole_estimated": self.pole_estimated}

    @classmethod
    def from_dict(cls, data: dict, where: str = "the model's meta") -> "LinearLaw":
        """The law :meth:`to_dict` wrote (e.g. into a ``rip.rho/1`` artefact's meta)."""
        try:
            if "pole" not in data:  # a feedback (feedback_dict)
                return cls.from_feedback(data["K"], about=str(data.get("about", "upright")),
                                         v0=float(data.get("v0", 0.0)), source=where)
            v_max = data.get("v_max")
            return cls(K=data["K"], pole=float(data["pole"]), dt=float(data["dt"]),
                       reference=tuple(data["reference"]),
                       reference_map=np.asarray(data.get("reference_map", [[1.0, 0.0], [1.0, 0.0]]), dtype=float),
                       feedforward=data.get("feedforward", 0.0), v_sign=int(data.get("v_sign", 1)),
                       v_max=math.inf if v_max is None else float(v_max), delay=float(data.get("delay", 0.0)),
                       voltage=str(data.get("voltage", "applied")), source=str(data.get("source", where)),
                       pole_estimated=bool(data.get("pole_estimated", False)))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{where}: the controller it records is malformed ({exc})") from None

    # -- the signals of a log ---------------------------------------------------------

    def signals(self, seg) -> tuple[np.ndarray, np.ndarray]:
        """References ``r`` (n, 2) in rip's frame and the added voltage ``w`` (n,) of a segment.

        ``w`` is the feedforward (in rip's sign) plus, for an ``excitation`` log, the
        logged voltage column (already in rip's sign).
        """
        n = len(seg)
        r = np.empty((n, 2))
        for i, ref in enumerate(self.reference):
            if isinstance(ref, str):
                sign, offset = self.reference_map[i]
                r[:, i] = offset + sign * _column(seg, ref)
            else:
                r[:, i] = ref
        ff = _column(seg, self.feedforward) if isinstance(self.feedforward, str) else np.full(n, float(self.feedforward))
        w = self.v_sign * ff
        if self.voltage == "excitation":
            w = w + np.asarray(seg.v, dtype=float)
        return r, w

    def errors(self, seg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What the controller computed from the logged readings: ``(e, d, w)``.

        ``e`` (n, 2) with beta's wrapped, ``d`` (n, 2) the filtered rates (the filter
        started at sample 0 from rest), ``w`` (n,) the added voltage.
        """
        r, w = self.signals(seg)
        e = seg.angles - r
        d = self.velocity_filter.run(e)
        e[:, 1] = wrap(e[:, 1])
        return e, d, w

    def command(self, e, d, w) -> np.ndarray:
        """``clip(-K . [e, d] + w, ±v_max)``; shapes broadcast over leading axes."""
        return np.clip(_unclamped(self, e, d) + w, -self.v_max, self.v_max)

    def commanded(self, seg) -> np.ndarray:
        """The voltage (n,) the controller commanded from the logged readings."""
        return self.command(*self.errors(seg))

    def replay(self, segments_starts, length: int) -> "LawReplay":
        """The law's inputs over windows, to replay the closed loop from each start.

        Parameters
        ----------
        segments_starts : sequence of (Segment, ndarray of int)
            Each segment with the samples its windows start at.
        length : int
            Samples per window.
        """
        r_all, w_all, e_before, d_before = [], [], [], []
        for seg, starts in segments_starts:
            r, w = self.signals(seg)
            e = seg.angles - r
            d = self.velocity_filter.run(e)
            starts = np.asarray(starts, dtype=int)
            idx = np.clip(starts[:, None] + np.arange(length)[None, :], 0, len(seg) - 1)
            r_all.append(np.transpose(r[idx], (1, 0, 2)))
            w_all.append(w[idx].T)
            # The filter run over the logged past: its state just before each window.
            before = np.maximum(starts - 1, 0)
            e_before.append(e[before])
            d_before.append(np.where((starts > 0)[:, None], d[before], 0.0))
        return LawReplay(self, np.concatenate(r_all, axis=1), np.concatenate(w_all, axis=1),
                         np.concatenate(e_before), np.concatenate(d_before))


def reference_state(about: str) -> np.ndarray:
    """``x_ref`` (4,) of a feedback about ``"upright"`` (beta = 0) or ``"hanging"`` (beta = pi)."""
    if about not in REFERENCES:
        raise InputError(f"--feedback-about must be one of {', '.join(REFERENCES)}, got {about!r}")
    return np.array([0.0, 0.0 if about == "upright" else math.pi, 0.0, 0.0])


def law_or_feedback(controller: LinearLaw | None) -> tuple[LinearLaw | None, LinearLaw | None]:
    """``(law, feedback)``: a controller that ran, as the one of its two ways of acting it has.

    A controller file's law runs its own rates' filter (replayed on the readings); a feedback
    acts on the rates of the loop it runs in (:attr:`LinearLaw.own_filter`). The other is None,
    and both are None for no controller.
    """
    if controller is None:
        return None, None
    return (controller, None) if controller.own_filter else (None, controller)


def side_of(beta) -> str:
    """The rest a pendulum's angles ``beta`` (n,) [rad] sit nearer: ``"upright"`` when the mean of
    ``cos(beta)`` is not negative, else ``"hanging"``: a feedback's reference when none is given
    (docs/contract.md, rip identify, ``--feedback-about``)."""
    return "upright" if float(np.mean(np.cos(np.asarray(beta, dtype=float)))) >= 0.0 else "hanging"


def _column(seg, name: str) -> np.ndarray:
    columns = getattr(seg, "columns", None) or {}
    if name not in columns:
        raise InputError(f"{seg.name}: the controller reads column {name!r}, which was not read from the log")
    return np.asarray(columns[name], dtype=float)


@dataclass(eq=False)
class LawReplay:
    """A law replayed over a batch of windows, as a :class:`rip_cli.loop.controllers.Controller`.

    Its inputs are ``r`` (L, W, 2), ``w`` (L, W) and the filter's start; :meth:`take`
    picks (and repeats) windows for a batch of copies. In the loop it reads the true
    simulated angles (``reads = "state"``) and runs its own rates' filter on them,
    started from the logged past, with the logged references and feedforward: the
    command the controller that ran would have issued.
    """

    law: LinearLaw
    r: np.ndarray
    w: np.ndarray
    e_before: np.ndarray
    d_before: np.ndarray
    n_modes: int = field(default=1, init=False)
    reads: str = field(default="state", init=False)
    _filter: tuple | None = field(default=None, init=False, repr=False)

    @property
    def v_max(self) -> float:
        """The law's own clamp [V]: what it clamps is saturated (:meth:`ClosedLoop._clamp`)."""
        return self.law.v_max

    def take(self, idx, steps: int | None = None) -> "LawReplay":
        steps = self.r.shape[0] if steps is None else steps
        return LawReplay(self.law, self.r[:steps, idx], self.w[:steps, idx], self.e_before[idx], self.d_before[idx])

    def initial_mode(self, x_hat):
        self._filter = (self.e_before.copy(), self.d_before.copy())
        return np.zeros(x_hat.shape[0], dtype=np.int8)

    def command(self, k: int, x_hat, mode):
        u, self._filter = _law_step(self.law, x_hat[:, :2] - self.r[k], self._filter, self.w[k])
        return u, mode


@dataclass(eq=False)
class LawController:
    """A law as a :class:`rip_cli.loop.controllers.Controller` for rip's realistic loop (``rip verify``).

    The loop gives the readings (``x_hat``'s angles); the law runs its own rates'
    filter on its errors, with references and feedforward zero (a balance test), and
    returns the command before the amplifier's clamp.
    """

    law: LinearLaw
    n_modes: int = field(default=1, init=False)
    _filter: tuple | None = field(default=None, init=False, repr=False)

    @property
    def v_max(self) -> float:
        """The law's own clamp [V]: what it clamps is saturated (:meth:`ClosedLoop._clamp`)."""
        return self.law.v_max

    def initial_mode(self, x_hat):
        self._filter = None
        return np.zeros(x_hat.shape[0], dtype=np.int8)

    def command(self, k: int, x_hat, mode):
        law = self.law
        r = np.array([law.reference[i] if not isinstance(law.reference[i], str)
                      else law.reference_map[i][1] for i in range(2)])
        e = x_hat[:, :2] - r
        if self._filter is None or k == 0:
            # The controller starts at the first sample: no rate yet.
            self._filter = (e.copy(), np.zeros_like(e))
        # References and feedforward are 0; the loop's amplifier clamps at the rig's v_max.
        u, self._filter = _law_step(law, e, self._filter, 0.0)
        return u, mode


def _law_step(law: LinearLaw, e: np.ndarray, filt: tuple | None, w):
    """One sample of ``law`` on the errors ``e`` (n, 2): its command and its filter's next state.

    ``filt`` is ``(e_{k-1}, d_{k-1})``; the rates' filter runs on the unwrapped errors,
    the law on beta's error wrapped to [-pi, pi).
    """
    assert filt is not None, "initial_mode starts the filter"
    e_last, d = filt
    d = law.velocity_filter.step(d, e, e_last)
    wrapped = e.copy()
    wrapped[:, 1] = wrap(wrapped[:, 1])
    return law.command(wrapped, d, w), (e, d)


def _unclamped(law: LinearLaw, e, d) -> np.ndarray:
    K = law.K
    with np.errstate(over="ignore", invalid="ignore"):
        return -(K[0] * e[..., 0] + K[1] * e[..., 1] + K[2] * d[..., 0] + K[3] * d[..., 1])
