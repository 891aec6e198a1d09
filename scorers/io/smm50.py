"""SMM50 spectra in their published pickle layout ``[X, y, objects, wavelengths]``.

SMM50 (the 50-material spectral dataset the paper trained on) is not shipped here;
a user who has it can train on it. The pickles were written by Python 2, so they
are read with ``encoding="latin1"``.
"""

from __future__ import annotations

import os
import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scorers.errors import InputError


@dataclass(frozen=True)
class Smm50:
    """Spectra ``X`` (n, w), labels ``y`` (n,), object names (n,), wavelengths (w,)."""

    path: Path
    X: np.ndarray
    y: np.ndarray
    objects: np.ndarray
    wavelengths: np.ndarray


def read_smm50_pickle(path: str | os.PathLike[str]) -> Smm50:
    """Read an SMM50 pickle; raise InputError if the layout or values are wrong.

    Only open pickles you trust: unpickling can run code.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        with open(path, "rb") as handle:
            payload = pickle.load(handle, encoding="latin1")
    except (pickle.UnpicklingError, EOFError, AttributeError, ValueError) as exc:
        raise InputError(f"{path}: not a readable pickle ({exc})") from None
    if not isinstance(payload, (list, tuple)) or len(payload) != 4:
        raise InputError(f"{path}: expected a list [X, y, objects, wavelengths]")
    X, y, objects, wavelengths = (np.asarray(part) for part in payload)
    try:
        X = X.astype(np.float64)
        wavelengths = wavelengths.astype(np.float64)
    except ValueError as exc:
        raise InputError(f"{path}: X and wavelengths must be numeric ({exc})") from None
    if X.ndim != 2 or X.shape[1] != wavelengths.shape[0]:
        raise InputError(
            f"{path}: X has shape {X.shape} but there are {wavelengths.shape[0]} wavelengths"
        )
    if y.shape[0] != X.shape[0] or objects.shape[0] != X.shape[0]:
        raise InputError(f"{path}: X, y and objects must have the same number of rows")
    bad = np.argwhere(~np.isfinite(X))
    if bad.size:
        row, column = bad[0]
        raise InputError(f"{path}: X[{row}, {column}] is not finite")
    return Smm50(path, X, y, objects, wavelengths)
