"""Pierceability from SCiO spectra: can a piercing handle go through this part?

A binary classifier (DESIGN.md): one hidden layer of 256 ReLU units and a sigmoid.
Foam and paper are pierceable (``scorers.actions.PIERCEABLE_MATERIALS``); every other
training material (metal, wood, plastic, ceramic, skin) is not.

Usage::

    model = PierceModel.load()              # shipped weights; lazy and cached
    model.probability(spectra)              # (n,) in (0, 1)
    model.probability_objects([scans_a, scans_b])  # (n_objects,), mean over scans
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
import torch

from scorers import modelio
from scorers.errors import InputError
from scorers.material import _group_mean, _stack_objects
from scorers.nets import MLPClassifier, predict_proba
from scorers.spectra import SpectrumPreprocessor, validate_spectra

MODEL_NAME = "pierce"


class PierceModel:
    """Spectrum -> probability that the material is pierceable."""

    def __init__(
        self,
        preprocessor: SpectrumPreprocessor,
        classifier: MLPClassifier,
        card: dict | None = None,
    ) -> None:
        self.preprocessor = preprocessor
        self.classifier = classifier.eval()
        self.card = card or {}

    @classmethod
    def load(cls, path: str | os.PathLike[str] | None = None) -> PierceModel:
        """Load a trained model (default: the shipped one); cached per file version."""
        payload, card = modelio.load_model(MODEL_NAME, path)
        cached = _LOADED.get(id(payload))
        if cached is None:
            cached = cls.from_payload(payload, card, str(modelio.model_paths(MODEL_NAME, path)[0]))
            _LOADED.clear()
            _LOADED[id(payload)] = cached
        return cached

    @classmethod
    def from_payload(
        cls, payload: dict, card: dict | None = None, source: str = "pierce model"
    ) -> PierceModel:
        """Rebuild the model from the dict ``to_payload`` wrote."""
        try:
            classifier = MLPClassifier(**payload["classifier"]["config"])
            classifier.load_state_dict(payload["classifier"]["state"])
            preprocessor = SpectrumPreprocessor.from_dict(payload["preprocessor"])
        except (KeyError, TypeError, RuntimeError) as exc:
            raise InputError(f"{source}: weights have an unexpected layout ({exc})") from None
        return cls(preprocessor, classifier, card)

    def to_payload(self) -> dict:
        """Everything needed to rebuild the model, as a plain dict for ``modelio``."""
        return {
            "preprocessor": self.preprocessor.to_dict(),
            "classifier": {
                "config": self.classifier.config(),
                "state": self.classifier.state_dict(),
            },
        }

    @torch.no_grad()
    def probability(self, spectra: np.ndarray, *, what: str = "spectra") -> np.ndarray:
        """P(pierceable) of each scan (n, 331): (n,) in (0, 1)."""
        values = validate_spectra(spectra, what=what)
        return predict_proba(self.classifier, self.preprocessor.transform(values))

    def probability_objects(
        self, scans: Sequence[np.ndarray], names: Sequence[str] | None = None
    ) -> np.ndarray:
        """P(pierceable) of each object from all its scans: (n_objects,), mean over scans."""
        stacked, groups = _stack_objects(scans, names)
        return _group_mean(self.probability(stacked), groups, len(scans))


_LOADED: dict[int, PierceModel] = {}
