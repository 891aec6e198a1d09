"""Material scoring from SCiO spectra: phi_mat per action and a 5-class classifier.

phi_mat (Nair et al. 2020): one dual network per action, trained on pairs of scans
labelled 1 when both materials suit the action (``scorers/data/action_materials.toml``).
The action's embedding D is the mean of f(x) over its positive training scans and

    phi_mat(c) = sigma(w^T |D - f(c)| + beta).

Actions whose suitable materials are the same set (e.g. scoop, flip and rake) get the
same training labels, so they share one network (trained once, stored once).

An object scanned several times is scored from all its scans: the mean of the
per-scan probabilities (``score_objects`` / ``phi_mat_objects``).

Usage::

    model = MaterialModel.load()               # shipped weights; lazy and cached
    model.phi_mat(spectra, "hit")              # (n,) in (0, 1)
    model.classify(spectra)                    # (n, 5), MATERIALS order
    model.score_objects({"cup": scans_k_by_331})  # {name: MaterialScores}
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from scorers import modelio
from scorers.actions import (
    ACTION_MATERIALS_PATH,
    ACTIONS,
    MATERIALS,
    check_action,
    load_action_materials,
    table_digest,
)
from scorers.errors import ConfigError, InputError
from scorers.nets import DualNetwork, MLPClassifier, predict_proba
from scorers.spectra import SpectrumPreprocessor, validate_spectra

MODEL_NAME = "material"


def label_set_key(materials: frozenset[str]) -> str:
    """The name of the network shared by the actions suiting exactly ``materials``."""
    return "+".join(sorted(materials))


@dataclass(frozen=True)
class MaterialScores:
    """One object's material scores (means over its scans)."""

    material: str
    probabilities: dict[str, float]
    phi_mat: dict[str, float]
    scans: int

    def to_json(self) -> dict:
        """The ``executive material --json`` entry of the object."""
        return {
            "material": self.material,
            "probabilities": self.probabilities,
            "phi_mat": self.phi_mat,
            "scans": self.scans,
        }


class MaterialModel:
    """The per-action dual networks with their embeddings D, and the material classifier."""

    def __init__(
        self,
        preprocessor: SpectrumPreprocessor,
        networks: Mapping[str, DualNetwork],
        anchors: Mapping[str, torch.Tensor],
        action_networks: Mapping[str, str],
        classifier: MLPClassifier,
        action_materials: Mapping[str, frozenset[str]],
        card: dict | None = None,
    ) -> None:
        missing = [action for action in ACTIONS if action not in action_networks]
        if missing:
            raise ValueError(f"no material network for action(s) {', '.join(missing)}")
        self.preprocessor = preprocessor
        self.networks = dict(networks)
        self.anchors = {key: anchor.float() for key, anchor in anchors.items()}
        self.action_networks = dict(action_networks)
        self.classifier = classifier
        self.action_materials = dict(action_materials)
        self.card = card or {}
        for network in self.networks.values():
            network.eval()
        classifier.eval()

    # ----------------------------------------------------------------- loading

    @classmethod
    def load(cls, path: str | os.PathLike[str] | None = None) -> MaterialModel:
        """Load a trained model (default: the shipped one); cached per file version.

        ``path`` is a folder holding ``material.pt``/``material.json`` or the ``.pt``
        file.  With the default table, a table edited since training is an error:
        the networks would silently score the old table.
        """
        payload, card = modelio.load_model(MODEL_NAME, path)
        key = (id(payload), path is None)
        cached = _LOADED.get(key)
        if cached is None:
            cached = cls.from_payload(payload, card, str(modelio.model_paths(MODEL_NAME, path)[0]))
            _LOADED.clear()  # one model version alive at a time is enough
            _LOADED[key] = cached
        if path is None:
            cached.check_table(load_action_materials(ACTION_MATERIALS_PATH))
        return cached

    @classmethod
    def from_payload(
        cls, payload: dict, card: dict | None = None, source: str = "material model"
    ) -> MaterialModel:
        """Rebuild the model from the dict ``to_payload`` wrote."""
        try:
            networks = {}
            for key, entry in payload["networks"].items():
                network = DualNetwork(**entry["config"])
                network.load_state_dict(entry["state"])
                networks[key] = network
            anchors = {key: entry["anchor"] for key, entry in payload["networks"].items()}
            classifier = MLPClassifier(**payload["classifier"]["config"])
            classifier.load_state_dict(payload["classifier"]["state"])
            preprocessor = SpectrumPreprocessor.from_dict(payload["preprocessor"])
            table = {a: frozenset(m) for a, m in payload["action_materials"].items()}
            action_networks = dict(payload["action_networks"])
        except (KeyError, TypeError, RuntimeError) as exc:
            raise InputError(f"{source}: weights have an unexpected layout ({exc})") from None
        return cls(preprocessor, networks, anchors, action_networks, classifier, table, card)

    def to_payload(self) -> dict:
        """Everything needed to rebuild the model, as a plain dict for ``modelio``."""
        return {
            "preprocessor": self.preprocessor.to_dict(),
            "networks": {
                key: {
                    "config": network.config(),
                    "state": network.state_dict(),
                    "anchor": self.anchors[key],
                }
                for key, network in self.networks.items()
            },
            "action_networks": dict(self.action_networks),
            "classifier": {
                "config": self.classifier.config(),
                "state": self.classifier.state_dict(),
            },
            "action_materials": {a: sorted(m) for a, m in self.action_materials.items()},
            "materials": list(MATERIALS),
        }

    def check_table(self, table: Mapping[str, frozenset[str]]) -> None:
        """Raise ConfigError if ``table`` is not the action-material table trained on."""
        if table_digest(dict(table)) != table_digest(self.action_materials):
            changed = [a for a in ACTIONS if table.get(a) != self.action_materials.get(a)]
            raise ConfigError(
                f"{ACTION_MATERIALS_PATH}: the entries for {', '.join(changed)} differ from the "
                "table the material model was trained on; retrain: `executive train material`"
            )

    # ----------------------------------------------------------------- scoring

    def _inputs(self, spectra: np.ndarray, what: str) -> torch.Tensor:
        values = validate_spectra(spectra, what=what)
        return torch.as_tensor(self.preprocessor.transform(values))

    @torch.no_grad()
    def phi_mat(self, spectra: np.ndarray, action: str, *, what: str = "spectra") -> np.ndarray:
        """phi_mat of each scan (n, 331) for ``action``: (n,) in (0, 1)."""
        key = self.action_networks[check_action(action)]
        x = self._inputs(spectra, what)
        return self.networks[key].anchor_probability(self.anchors[key], x).double().numpy()

    @torch.no_grad()
    def phi_mat_all(self, spectra: np.ndarray, *, what: str = "spectra") -> dict[str, np.ndarray]:
        """phi_mat of each scan for every action (each shared network runs once)."""
        x = self._inputs(spectra, what)
        by_key = {
            key: network.anchor_probability(self.anchors[key], x).double().numpy()
            for key, network in self.networks.items()
        }
        return {action: by_key[self.action_networks[action]] for action in ACTIONS}

    @torch.no_grad()
    def embed(self, spectra: np.ndarray, action: str, *, what: str = "spectra") -> np.ndarray:
        """f(x) of the action's network: (n, 128).  (Each action has its own embedding.)"""
        key = self.action_networks[check_action(action)]
        return self.networks[key].embed(self._inputs(spectra, what)).double().numpy()

    def embedding(self, action: str) -> np.ndarray:
        """The action's embedding D (128,)."""
        return self.anchors[self.action_networks[check_action(action)]].double().numpy()

    def classify(self, spectra: np.ndarray, *, what: str = "spectra") -> np.ndarray:
        """Material class probabilities (n, 5) in ``MATERIALS`` order."""
        return predict_proba(self.classifier, self._inputs(spectra, what).numpy())

    # ------------------------------------------------------- objects (k scans)

    def phi_mat_objects(self, scans: Sequence[np.ndarray], action: str) -> np.ndarray:
        """phi_mat of each object from all its scans: (n_objects,), mean over scans."""
        stacked, groups = _stack_objects(scans)
        return _group_mean(self.phi_mat(stacked, action), groups, len(scans))

    def score_objects(self, scans: Mapping[str, np.ndarray]) -> dict[str, MaterialScores]:
        """Material, class probabilities and phi_mat of every named object, in one pass."""
        names = list(scans)
        stacked, groups = _stack_objects([scans[name] for name in names], names)
        probabilities = _group_mean(self.classify(stacked), groups, len(names))
        phi = {a: _group_mean(v, groups, len(names)) for a, v in self.phi_mat_all(stacked).items()}
        result = {}
        for index, name in enumerate(names):
            probs = {m: float(probabilities[index, j]) for j, m in enumerate(MATERIALS)}
            result[name] = MaterialScores(
                material=MATERIALS[int(np.argmax(probabilities[index]))],
                probabilities=probs,
                phi_mat={action: float(phi[action][index]) for action in ACTIONS},
                scans=int((groups == index).sum()),
            )
        return result


_LOADED: dict[tuple, MaterialModel] = {}


def _stack_objects(
    scans: Sequence[np.ndarray], names: Sequence[str] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Validate each object's scans and stack them, with the object index of each row."""
    if len(scans) == 0:
        raise InputError("no objects to score")
    blocks = []
    for index, block in enumerate(scans):
        what = f"object {names[index]!r}" if names is not None else f"object {index}"
        blocks.append(validate_spectra(block, what=what))
    groups = np.concatenate([np.full(len(b), i) for i, b in enumerate(blocks)])
    return np.concatenate(blocks), groups


def _group_mean(values: np.ndarray, groups: np.ndarray, count: int) -> np.ndarray:
    """Mean of ``values`` rows per group index 0..count-1."""
    sums = np.zeros((count, *values.shape[1:]))
    np.add.at(sums, groups, values)
    return sums / np.bincount(groups, minlength=count).reshape(-1, *([1] * (values.ndim - 1)))


def default_model_dir() -> Path:
    """Where the shipped material weights live."""
    return modelio.MODELS_DIR
