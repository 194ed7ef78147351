"""Plants drawn from a model's ``rho_cov`` (docs/contract.md, Monte Carlo in chunks, on Dask):
the same model and seed draw the same plants whatever basis a LAPACK build picks."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from rip_cli.verify.plants import IdentifiedModel, covariance_root, draw_rho

RHO = np.array([3.05, 0.988, 0.749, 9.08, 0.376, 37.5, 114.0])


def _cov(eigenvalues, seed: int = 0) -> np.ndarray:
    Q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((7, 7)))
    return (Q * eigenvalues) @ Q.T


def test_the_root_squares_to_the_covariance_and_is_symmetric():
    cov = _cov(np.array([1e-4, 1e-4 * (1 + 1e-9), 2e-4, 1e-3, 5e-3, 1e-2, 0.0]))  # a singular one too
    S = covariance_root(cov)
    np.testing.assert_allclose(S, S.T, atol=1e-15)
    np.testing.assert_allclose(S @ S, cov, atol=1e-15)


def test_draws_move_with_the_covariance_not_with_its_eigenvector_basis():
    """Two eigenvalues 1e-9 apart: their eigenvectors are any pair in their plane, so a
    rounding-sized change of rho_cov can rotate an eigenvector basis by a right angle and
    draw other plants; the symmetric root moves by the change's size."""
    w = np.array([1e-4, 1e-4 * (1 + 1e-9), 2e-4, 1e-3, 5e-3, 1e-2, 2e-2])
    cov = _cov(w)
    nudge = np.zeros((7, 7))
    nudge[0, 1] = nudge[1, 0] = 1e-12  # below what a BLAS changes in an identified covariance
    a, _ = draw_rho(IdentifiedModel(RHO, cov), 50, np.random.default_rng(4))
    b, _ = draw_rho(IdentifiedModel(RHO, cov + _cov(np.zeros(7)) + nudge), 50, np.random.default_rng(4))
    assert np.max(np.abs(a - b)) < 1e-6


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(1e-8, 1.0), min_size=7, max_size=7), st.integers(0, 2**16))
def test_the_root_does_not_depend_on_the_eigenvectors_signs(w, seed):
    cov = _cov(np.array(w), seed)
    values, V = np.linalg.eigh(cov)
    flipped = V * np.where(np.arange(7) % 2, -1.0, 1.0)  # the same eigenbasis, other signs
    other = (flipped * np.sqrt(values.clip(0))) @ flipped.T
    np.testing.assert_allclose(covariance_root(cov), other, atol=1e-12 * max(w))
