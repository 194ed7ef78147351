"""The refinement's robustness to windows a model cannot fit: the soft-L1 loss's knee and the
windows trimmed (a dropped sample, a bump; :class:`rip_cli.identify.refine.OutputErrorRefiner`)."""

from __future__ import annotations

import numpy as np

#: Knee of the soft-L1 loss in normal-consistent MADs of the residuals.
ROBUST_SCALE = 5.0
#: A window is trimmed when its RMS error exceeds TRIM_RATIO times the median window's
#: and the median by TRIM_Z robust standard deviations.
TRIM_RATIO = 4.0
TRIM_Z = 8.0


def robust_scale(residual: np.ndarray) -> float:
    """``ROBUST_SCALE`` normal-consistent MADs of the residuals [rad]: the soft-L1 knee."""
    r = np.abs(np.asarray(residual, float).ravel())
    r = r[np.isfinite(r)]
    mad = 1.4826 * float(np.median(r)) if r.size else 0.0
    return max(ROBUST_SCALE * mad, 1e-9)


def outlying_windows(r: np.ndarray) -> np.ndarray:
    """(W,) bool: windows whose RMS error is far beyond the others' (a dropped sample, a bump)."""
    rmse = np.sqrt(np.mean(r * r, axis=1))
    median = float(np.median(rmse))
    spread = 1.4826 * float(np.median(np.abs(rmse - median)))
    return rmse > max(TRIM_RATIO * median, median + TRIM_Z * spread)
