"""The hidden controller as globals of the refinement: its gains, offset and rates' filter.

Under a controller that acted on its readings with only the excitation logged, the
windows' input is ``v - K (x_hat - x_ref) - v0`` clamped to ``v_max``, ``x_hat`` the readings
with their rates filtered by the controller (docs/contract.md, "closed-loop logs"). The least
squares sees that controller only through the arm equation, where the alpha-rate gain
``k3`` acts as arm damping (``rho4_eff = rho4 + rho6 k3``) and the filter's pole is searched
apart. In the simulated windows the filter's lag tells ``rho6 k3`` on the filtered rate
from ``rho4`` on the true one, so the refinement estimates them together, with the delay
that mixes with the lag (:class:`HiddenGlobals`).

The globals are ``[k1, k2, k3, k4, v0, ln f_c]``, ``f_c`` the cut-off [Hz] of rip's matched
filter standing for the pole ``p = exp(-2 pi f_c T)`` (a backward-Euler filter of corner
``w`` is the same recursion with ``p = 1 / (1 + w T)``): the logarithm keeps the pole inside
(0, 1) at every iterate.
"""

from __future__ import annotations

import math

import numpy as np

from rip_cli.core.checks import finite_or_none
from rip_cli.core.errors import InputError
from rip_cli.core.velocity_filter import VelocityFilter
from rip_cli.loop.law import LinearLaw

#: Names of the hidden controller's globals, in order.
NAMES = ("k1", "k2", "k3", "k4", "v0", "ln_cutoff")
COUNT = len(NAMES)
#: The cut-off's search range [Hz]: below, a filter that forgets nothing within a window;
#: above, a fraction of the Nyquist frequency (CUTOFF_NYQUIST) where the filter is no lag.
CUTOFF_FLOOR_HZ = 0.25
CUTOFF_NYQUIST = 0.4
#: The filter is given this fraction of its starting cut-off to settle before the windows:
#: the estimate may end below where it started.
SETTLE_FRACTION = 0.5
#: A cut-off's logarithm this close to a bound of its range is at the bound.
BOUND_MARGIN = 0.02


class HiddenGlobals:
    """The hidden controller's six globals of the refinement, from index ``first`` of ``q``.

    Parameters
    ----------
    feedback : LinearLaw
        The start: the least squares' estimate (its ``k3`` 0, folded into ``rho4``).
    cutoff : Hz
        The start of the rates' cut-off.
    dt : s
        Sample time.
    first : int
        Index of ``k1`` in the refinement's globals.
    """

    def __init__(self, feedback: LinearLaw, cutoff: float, dt: float, first: int):
        if not (math.isfinite(cutoff) and cutoff > 0):
            raise InputError(f"estimating the hidden controller in the refinement needs a finite rates' cut-off, "
                             f"got {cutoff!r} Hz")
        self.about = feedback.about
        self.dt = float(dt)
        self.first = int(first)
        self.start = np.concatenate([feedback.K, [feedback.v0, math.log(cutoff)]])
        self.low = math.log(CUTOFF_FLOOR_HZ)
        self.high = math.log(CUTOFF_NYQUIST * 0.5 / dt)
        self._cache: tuple | None = None

    @property
    def span(self) -> slice:
        return slice(self.first, self.first + COUNT)

    def clip(self, q: np.ndarray) -> np.ndarray:
        """``q`` with the cut-off's logarithm inside its range (in place)."""
        i = self.first + 5
        q[i] = min(max(q[i], self.low), self.high)
        return q

    def problem(self, q, converged: bool, held: bool) -> str | None:
        """Why the estimate of ``q`` is not one of the controller (None when it is): the fit did not
        converge, the pole had nothing to act on, or its cut-off ran to a bound of its range
        (a filter no lag distinguishes: the alpha-rate gain and rho4 then trade freely)."""
        cutoff = float(q[self.first + 5])
        if not converged:
            return "the joint fit did not converge"
        if held:
            return "its rate gains act on nothing, so its filter is not determined"
        if cutoff <= self.low + BOUND_MARGIN or cutoff >= self.high - BOUND_MARGIN:
            return (f"its filter's cut-off ran to {math.exp(cutoff):.4g} Hz, a bound of its range "
                    f"({CUTOFF_FLOOR_HZ:g} Hz to {CUTOFF_NYQUIST:g} of the Nyquist frequency)")
        return None

    def inputs(self, q, logged) -> tuple[np.ndarray, np.ndarray]:
        """The windows' ``(v, history)`` under the controller of ``q`` (:meth:`LoggedInputs.inputs`)."""
        g = tuple(float(x) for x in q[self.span])
        if self._cache is not None and self._cache[0] == g:
            return self._cache[1]
        out = logged.inputs(g[:4], g[4], math.exp(g[5]))
        self._cache = (g, out)
        return out

    def result(self, q, cov_q: np.ndarray, delay_index: int | None) -> dict:
        """The estimate with its covariance: ``feedback`` (a :class:`LinearLaw` whose ``cov`` (5, 5) is
        that of ``[k1, k2, k3, k4, v0]``), ``cutoff_hz``, ``pole`` and the JSON-ready ``dict``.

        ``cov`` of the dict is the joint covariance of ``[k1, k2, k3, k4, v0, pole]`` (and the
        delay [samples] when ``delay_index`` is given), the pole's rows by the delta method
        from its cut-off's logarithm.
        """
        g = np.asarray(q[self.span], float)
        cutoff = math.exp(g[5])
        pole = VelocityFilter.from_cutoff(cutoff, self.dt).pole
        index = list(range(self.first, self.first + COUNT)) + ([] if delay_index is None else [delay_index])
        sub = cov_q[np.ix_(index, index)]
        # d pole / d ln f_c = -2 pi T f_c p; d f_c / d ln f_c = f_c.
        D = np.eye(len(index))
        D_cut = D.copy()
        D[5, 5] = -2.0 * math.pi * self.dt * cutoff * pole
        D_cut[5, 5] = cutoff
        cov = D @ sub @ D.T
        cov = 0.5 * (cov + cov.T)
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        cutoff_std = math.sqrt(max(float((D_cut @ sub @ D_cut.T)[5, 5]), 0.0))
        names = ["k1", "k2", "k3", "k4", "v0", "pole"] + ([] if delay_index is None else ["delay"])
        feedback = LinearLaw.from_feedback(g[:4], about=self.about, v0=float(g[4]), cov=cov[:5, :5].copy())
        record = {
            "K": [float(k) for k in g[:4]], "about": self.about, "v0": float(g[4]), "estimated": True,
            "pole": pole, "velocity_cutoff_hz": cutoff,
            "std": {**{name: finite_or_none(s) for name, s in zip(names[:6], std)},
                    "velocity_cutoff_hz": finite_or_none(cutoff_std)},
            "cov_names": names, "cov": [[finite_or_none(x) for x in row] for row in cov],
        }
        return {"feedback": feedback, "cutoff_hz": cutoff, "cutoff_std_hz": cutoff_std, "pole": pole,
                "pole_std": float(std[5]), "dict": record}
