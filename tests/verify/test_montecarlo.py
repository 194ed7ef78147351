"""Monte Carlo in chunks (rip_cli/verify/montecarlo.py), in this process: no Dask needed.

The chunking never changes the answer; the interval is the exact Clopper-Pearson one;
chunk sizes are whole blocks. (tests/verify/test_dask.py runs the same on a cluster.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rip_cli.core.errors import InputError
from rip_cli.verify.balance import verify
from rip_cli.verify.batches import Limits
from rip_cli.verify.montecarlo import BLOCK, check_chunk_size, clopper_pearson

K = np.array([[-2.236, 49.121, -1.854, 4.294]]) * 0.6  # weak gains: a mixed sample on ±30 % plants
SHORT = dict(duration=1.0, limits=Limits(settle_time=0.5), x0=[[0, 0.1, 0, 0]], spread=0.3, seed=3)


def _without_chunking(result) -> dict:
    out = result.to_dict()["monte_carlo"]
    assert out.pop("chunk_size") in (BLOCK, 2 * BLOCK)
    out.pop("chunks")
    return out


def test_the_chunk_size_does_not_change_the_answer(qube_rig):
    one = verify(K, qube_rig, monte_carlo=BLOCK + 7, chunk_size=2 * BLOCK, **SHORT)
    two = verify(K, qube_rig, monte_carlo=BLOCK + 7, chunk_size=BLOCK, **SHORT)
    assert one.to_dict()["monte_carlo"]["chunks"] == 1 and two.to_dict()["monte_carlo"]["chunks"] == 2
    a, b = _without_chunking(one), _without_chunking(two)
    assert a == b
    # A sample that can tell a bad merge: some plants pass, some fail.
    assert 0 < a["passed_plants"] < BLOCK + 7
    assert len(a["worst_cases"]) == 5


def test_kept_plants_match_the_reduction(qube_rig):
    result = verify(K, qube_rig, monte_carlo=40, keep_plants=True, **SHORT)
    mc = result.monte_carlo
    ratios = mc.ratios()
    assert int(np.all(ratios <= 1.0, axis=(1, 2)).sum()) == mc.passed_plants  # a plant passes every run
    worst = int(np.argmax(np.nan_to_num(ratios, nan=np.inf).reshape(40, -1).max(axis=1)))
    assert mc.worst()["plant"] == worst


@pytest.mark.parametrize("size", [0, 100, BLOCK + 1, -BLOCK, 2.5, True])
def test_chunk_sizes_are_whole_blocks(size):
    with pytest.raises(InputError, match=f"--chunk-size must be a multiple of {BLOCK}"):
        check_chunk_size(size)
    assert check_chunk_size(4 * BLOCK) == 4 * BLOCK


def test_clopper_pearson_known_answers():
    # k = 0 and k = n have closed forms: (0, 1 - (a/2)^(1/n)) and ((a/2)^(1/n), 1).
    low, high = clopper_pearson(0, 10)
    assert low == 0.0 and high == pytest.approx(1 - 0.025 ** 0.1, rel=1e-12)
    low, high = clopper_pearson(10, 10)
    assert high == 1.0 and low == pytest.approx(0.025 ** 0.1, rel=1e-12)
    assert clopper_pearson(0, 0) == (0.0, 1.0)


@given(n=st.integers(1, 500), data=st.data())
def test_clopper_pearson_holds_the_rate(n, data):
    k = data.draw(st.integers(0, n))
    low, high = clopper_pearson(k, n)
    assert 0.0 <= low <= k / n <= high <= 1.0 and not math.isnan(low + high)


# --------------------------------------------------------------------------------------
# The machinery alone, with a use of its own (rip_cli/verify/montecarlo.py knows no use)


class _Values:
    """Per-run values of a toy batch (they concatenate, as every use's metrics)."""

    def __init__(self, v):
        self.v = v

    @classmethod
    def concat(cls, parts):
        return cls(np.concatenate([p.v for p in parts]))


class _ToyUse:
    """Each plant's value: its first rho, its own state and a noise drawn for its batch."""

    def __init__(self, noisy):
        self.noisy = noisy

    def states(self, n, rng):
        return rng.uniform(-1.0, 1.0, (n, 4))

    def run(self, drawn, seed, progress=None):
        noise = np.random.default_rng(seed).normal(size=drawn.plants) if self.noisy else 0.0
        return _Values(drawn.rho[:, 0] + drawn.states[:, 0] + noise)

    def summarise(self, spec, drawn, metrics):
        from rip_cli.verify.montecarlo import Summary

        summary = Summary(drawn.start, drawn.start + drawn.plants)
        summary.values = metrics.v
        return summary

    def fold(self, total, summary):
        return [*(total or []), summary.values]

    def result(self, spec, total, chunks, chunk_size):
        return np.concatenate(total)


def _toy(qube_rig, n, noisy, chunk_size, executor=None):
    from rip_cli.verify.montecarlo import MonteCarloSpec, run
    from rip_cli.verify.plants import PlantDraws

    spec = MonteCarloSpec(use=_ToyUse(noisy), draws=PlantDraws("physical", plant=qube_rig.plant, spread=0.2),
                          n_plants=n, seed=11)
    return run([spec], chunk_size, executor)[0]


class _Backwards:
    """An executor that completes the tasks last first (as a cluster may)."""

    def imap(self, fn, tasks):
        return reversed([(i, fn(*args)) for i, args in enumerate(tasks)])


@pytest.mark.parametrize("noisy", [False, True])
def test_any_use_is_chunk_invariant_with_its_own_states_and_noise(qube_rig, noisy):
    one = _toy(qube_rig, 3 * BLOCK + 5, noisy, 4 * BLOCK)
    two = _toy(qube_rig, 3 * BLOCK + 5, noisy, BLOCK, executor=_Backwards())
    np.testing.assert_array_equal(one, two)
    assert one.shape == (3 * BLOCK + 5,)


def test_a_plants_own_state_does_not_depend_on_the_run_size(qube_rig):
    """Plant i's state comes from its block's own generator of states, not after the block's draws."""
    np.testing.assert_array_equal(_toy(qube_rig, 20, False, BLOCK), _toy(qube_rig, BLOCK + 3, False, BLOCK)[:20])
