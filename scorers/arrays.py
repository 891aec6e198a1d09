"""Checking array inputs: numeric rows of a fixed width, every value finite.

Every scorer takes its inputs as rows (one per object or scan); these checks turn a
wrong shape or a NaN into an InputError naming the input instead of a wrong score.
"""

from __future__ import annotations

import numpy as np

from scorers.errors import InputError


def numeric_rows(values, width: int, *, what: str, expected: str) -> np.ndarray:
    """``values`` as float64 (n, width); a single row may come as (width,).

    ``what`` names the input, ``expected`` says what a row holds (for the message).
    """
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what}: not a numeric array ({exc})") from None
    if array.ndim == 1:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != width:
        raise InputError(f"{what}: expected {expected}, got shape {np.shape(values)}")
    return array


def finite_rows(array: np.ndarray, *, what: str) -> np.ndarray:
    """``array`` itself, or InputError naming the first row with a NaN or infinity."""
    bad = ~np.isfinite(array).all(axis=1)
    if bad.any():
        raise InputError(
            f"{what}: row {int(np.flatnonzero(bad)[0])} has NaN or infinite values "
            f"({int(bad.sum())} of {len(array)} rows)"
        )
    return array
