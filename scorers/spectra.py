"""SCiO spectra: validation, preprocessing for the networks, and scan-level augmentation.

Preprocessing (``SpectrumPreprocessor``), in order:

1. optional SNV (standard normal variate: each scan minus its mean, over its std),
   which removes a scan's overall brightness and offset;
2. Savitzky-Golay smoothing, or its first derivative along wavelength
   (``derivative=1``), which removes a constant baseline and keeps the shape of the
   absorption bands;
3. per-wavelength standardisation with the training set's mean and std.

The defaults were chosen by leave-one-object-out accuracy on the real scans (see
``bench/probe_material_loo.py`` and the model cards).  Augmentation (``augment_spectra``)
imitates what changes between two scans of one object: sensor noise, a baseline
offset and slope (distance, ambient light), and a multiplicative gain (angle,
white-reference drift).  It works on raw reflectance, before preprocessing.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from functools import lru_cache

import numpy as np
from scipy.signal import savgol_filter

from scorers.arrays import numeric_rows
from scorers.errors import InputError
from scorers.io.scio import N_WAVELENGTHS, WAVELENGTH_START_NM


def validate_spectra(spectra: np.ndarray, *, what: str = "spectra") -> np.ndarray:
    """Return ``spectra`` as a float64 (n, 331) array, or raise InputError naming the flaw.

    A single (331,) spectrum is accepted and returned as (1, 331).  ``what`` names the
    input in messages (e.g. an object's name).
    """
    expected = f"spectra of {N_WAVELENGTHS} values (740-1070 nm)"
    array = numeric_rows(spectra, N_WAVELENGTHS, what=what, expected=expected)
    if array.shape[0] == 0:
        raise InputError(f"{what}: no spectra given")
    bad = np.argwhere(~np.isfinite(array))
    if bad.size:
        row, column = bad[0]
        raise InputError(
            f"{what}: spectrum {row}, value {column} ({WAVELENGTH_START_NM + column:.0f} nm) "
            f"is {array[row, column]} ({len(bad)} non-finite value(s) in all)"
        )
    return array


def snv(spectra: np.ndarray) -> np.ndarray:
    """Standard normal variate: centre and scale each scan by its own mean and std."""
    mean = spectra.mean(axis=1, keepdims=True)
    std = spectra.std(axis=1, keepdims=True)
    return (spectra - mean) / np.maximum(std, 1e-12)


@lru_cache(maxsize=8)
def savgol_operator(window: int, polyorder: int, derivative: int) -> np.ndarray:
    """The Savitzky-Golay filter as a (331, 331) matrix A: ``filtered = spectra @ A``.

    The filter (edges included, scipy's "interp" mode) is linear, so applying it as
    one matrix product is exact and much faster than filtering batch by batch.
    """
    identity = np.eye(N_WAVELENGTHS)
    operator = savgol_filter(identity, window, polyorder, deriv=derivative, axis=1)
    operator.setflags(write=False)
    return operator


@dataclass
class SpectrumPreprocessor:
    """Turns raw reflectance (n, 331) into standardised network inputs (n, 331).

    ``fit`` learns the per-wavelength mean and std; ``to_dict``/``from_dict`` store the
    whole state (settings and statistics) with a model's weights.
    """

    snv: bool = False
    derivative: int = 1
    window: int = 15
    polyorder: int = 2
    mean: list[float] = field(default_factory=list)
    std: list[float] = field(default_factory=list)

    def filtered(self, spectra: np.ndarray) -> np.ndarray:
        """Steps 1-2 (SNV, Savitzky-Golay) without the standardisation."""
        values = snv(spectra) if self.snv else spectra
        if self.window > 1 or self.derivative > 0:
            values = values @ savgol_operator(self.window, self.polyorder, self.derivative)
        return values

    def fit(self, spectra: np.ndarray) -> SpectrumPreprocessor:
        """Learn the per-wavelength statistics from training spectra; return self."""
        values = self.filtered(validate_spectra(spectra, what="training spectra"))
        self.mean = values.mean(axis=0).tolist()
        self.std = np.maximum(values.std(axis=0), 1e-8).tolist()
        return self

    def transform(self, spectra: np.ndarray) -> np.ndarray:
        """Preprocess raw spectra (already validated) into float32 network inputs."""
        if not self.mean:
            raise RuntimeError("SpectrumPreprocessor.transform called before fit")
        values = self.filtered(np.asarray(spectra, dtype=np.float64))
        return ((values - np.asarray(self.mean)) / np.asarray(self.std)).astype(np.float32)

    def to_dict(self) -> dict:
        """Settings and statistics as plain JSON-able values."""
        return asdict(self)

    @classmethod
    def from_dict(cls, state: dict) -> SpectrumPreprocessor:
        """Rebuild a fitted preprocessor from ``to_dict`` output."""
        return cls(**state)

    def settings(self) -> dict:
        """The settings without the statistics (for model cards)."""
        return {key: value for key, value in asdict(self).items() if key not in ("mean", "std")}


@dataclass(frozen=True)
class Augmentation:
    """Scan-level perturbations of raw reflectance; magnitudes are 1-sigma or half-ranges.

    Between the 10 scans of one object in ``scio/everyday_objects.csv`` the mean
    level varies with a std of 31 % (ratio to the object's mean) or 0.11 (shift), the
    end-to-end tilt by ~0.04, and the high-frequency noise is ~1e-4.  Much of the
    level spread is the object itself (spots of another colour), so the defaults stay
    below it: an augmented scan must still be a plausible scan of the same material.
    """

    noise: float = 0.002  # white noise, reflectance units
    offset: float = 0.03  # constant baseline shift
    slope: float = 0.03  # baseline tilt across 740-1070 nm (end-to-end)
    gain: float = 0.15  # multiplicative scaling, +- fraction
    # Another device or session: the two SCiOs of the shared data (one per export)
    # have white references whose ratio is a smooth curve from 0.974 to 1.019 across
    # 740-1070 nm, so a new device multiplies a scan by such a curve (three low-order
    # cosines, this 1-sigma peak amplitude), and its wavelength grid may sit a little
    # off (a shift up to this many nm, either way).
    response: float = 0.05
    shift_nm: float = 2.0

    def to_dict(self) -> dict:
        """The magnitudes, for model cards."""
        return asdict(self)


def augment_spectra(
    spectra: np.ndarray, rng: np.random.Generator, augmentation: Augmentation = Augmentation()
) -> np.ndarray:
    """Return a perturbed copy of raw spectra (n, 331): gain, offset, tilt and noise."""
    n, width = spectra.shape
    ramp = np.linspace(-0.5, 0.5, width)[None, :]
    gain = 1.0 + rng.uniform(-augmentation.gain, augmentation.gain, size=(n, 1))
    offset = rng.normal(0.0, augmentation.offset, size=(n, 1))
    slope = rng.normal(0.0, augmentation.slope, size=(n, 1))
    noise = rng.normal(0.0, augmentation.noise, size=(n, width))
    out = spectra * gain + offset + slope * ramp + noise
    if augmentation.response > 0:
        out = out * device_response(n, width, rng, augmentation.response)
    if augmentation.shift_nm > 0:
        out = shift_wavelengths(out, rng.uniform(-augmentation.shift_nm, augmentation.shift_nm, n))
    return out


def device_response(n: int, width: int, rng: np.random.Generator, amplitude: float) -> np.ndarray:
    """(n, width) smooth multiplicative responses: 1 + three low-order cosines."""
    grid = np.linspace(0.0, np.pi, width)[None, None, :]
    orders = np.arange(1, 4)[None, :, None]
    weights = rng.normal(0.0, amplitude / 2.0, size=(n, 3, 1))
    return 1.0 + (weights * np.cos(orders * grid)).sum(axis=1)


def shift_wavelengths(spectra: np.ndarray, shifts_nm: np.ndarray) -> np.ndarray:
    """Each row resampled as if its wavelength grid sat ``shift`` nm off (1 nm steps)."""
    grid = np.arange(spectra.shape[1], dtype=np.float64)
    return np.stack(
        [np.interp(grid + shift, grid, row) for shift, row in zip(shifts_nm, spectra, strict=True)]
    )
