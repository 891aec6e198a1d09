"""How far a spectrum lies from everything the material model was trained on.

A classifier gives a confident class to any input, also to a material or a device it
has never seen.  ``Familiarity`` measures the distance of a preprocessed scan to its
nearest training scan in a small PCA space of the training inputs, and turns it into
a weight on the prior: 0 for a scan as close to the training data as training
objects are to each other, rising to 1 (all prior) at ``far`` times that distance.

The typical distance is measured leave-one-object-out: for each training object, the
distance of its scans to the nearest scan of any *other* object (an object is always
close to its own scans, and a new object never is).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

COMPONENTS = 16
#: The distance (x the 90th percentile of training objects' nearest-other-object
#: distances) at which a scan is scored by the prior alone.
FAR = 2.5


@dataclass
class Familiarity:
    """PCA basis and projected training scans; ``prior_weight`` per scan."""

    mean: np.ndarray  # (d,)
    basis: np.ndarray  # (d, k)
    points: np.ndarray  # (n, k) training scans projected
    typical: float  # 90th percentile of the nearest-other-object distance
    far: float = FAR

    @classmethod
    def fit(cls, inputs: np.ndarray, objects: np.ndarray) -> Familiarity:
        """Fit on preprocessed training inputs (n, d) with each row's object id."""
        x = np.asarray(inputs, dtype=np.float64)
        mean = x.mean(axis=0)
        _, _, vt = np.linalg.svd(x - mean, full_matrices=False)
        basis = vt[: min(COMPONENTS, len(vt))].T
        points = (x - mean) @ basis
        nearest = []
        for name in np.unique(objects):
            own = objects == name
            if own.all():
                continue
            nearest.append(_nearest(points[own], points[~own]).min())
        typical = float(np.percentile(nearest, 90)) if nearest else 1.0
        return cls(mean, basis, points.astype(np.float32), max(typical, 1e-6))

    def distance(self, inputs: np.ndarray) -> np.ndarray:
        """Each scan's distance to its nearest training scan, in units of ``typical``."""
        z = (np.asarray(inputs, dtype=np.float64) - self.mean) @ self.basis
        return _nearest(z, self.points.astype(np.float64)) / self.typical

    def prior_weight(self, inputs: np.ndarray) -> np.ndarray:
        """0 within the typical distance, 1 at ``far`` times it, linear between."""
        return np.clip((self.distance(inputs) - 1.0) / (self.far - 1.0), 0.0, 1.0)

    def to_dict(self) -> dict:
        """Plain lists, for the model payload."""
        return {
            "mean": self.mean.astype(np.float32).tolist(),
            "basis": self.basis.astype(np.float32).tolist(),
            "points": self.points.tolist(),
            "typical": self.typical,
            "far": self.far,
        }

    @classmethod
    def from_dict(cls, state: dict) -> Familiarity:
        """Rebuild from ``to_dict`` output."""
        return cls(
            np.asarray(state["mean"], dtype=np.float64),
            np.asarray(state["basis"], dtype=np.float64),
            np.asarray(state["points"], dtype=np.float32),
            float(state["typical"]),
            float(state.get("far", FAR)),
        )


def _nearest(queries: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance of each query row to its nearest row of ``points``."""
    squared = (
        (queries**2).sum(axis=1)[:, None] - 2.0 * queries @ points.T + (points**2).sum(axis=1)[None]
    )
    return np.sqrt(np.maximum(squared.min(axis=1), 0.0))
