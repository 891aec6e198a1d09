"""Sim-domain shape scorers: what works in the simulator, learned from its own physics.

The ToolWeb-trained networks (:mod:`scorers.shape`) judge a shape by its likeness to
real tools; the simulator's procedural objects resemble none of them. This model is
trained instead on objects the simulator rendered and segmented, labelled by whether
they physically worked when the simulated arm tried them (see
:mod:`scorers.training.sim_shape`). It plays both shape roles of the ranking:

- ``phi_shape(x, action)``: the probability that the object works as a substitute;
- ``p_part(x, action)`` and ``p_handle(x, action)``: the two factors of a
  construction's independent shape term, p(part works) * p(handle works).

Its input is a *descriptor*: the object's 640 ESF values, which carry shape but not
size (ESF is scale-free), followed by its metric extents (length, width, height in
metres; clouds in a frame whose z axis is the table's normal, as the executive's are),
since size decides much of what works (a coin is not a plate).

One network serves every role and action: a shared hidden layer, then one logit per
(role, action): 3 x 6 outputs, each read through its own sigmoid.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.special import expit

from scorers import modelio
from scorers.actions import CONSTRUCTION_ACTIONS
from scorers.arrays import finite_rows, numeric_rows
from scorers.errors import InputError
from scorers.graspability import with_footprint
from scorers.nets import MLPClassifier
from scorers.shape import ESF_SIZE

MODEL_NAME = "sim_shape"
ROLES = ("substitute", "part", "handle")
#: The actions the simulator has fixtures for; cut and poke have none, so there are no
#: trials to learn them from.
SIM_ACTIONS = CONSTRUCTION_ACTIONS
EXTENT_SIZE = 3
DESCRIPTOR_SIZE = ESF_SIZE + EXTENT_SIZE
#: The table's normal in the executive's (world) frame.
UP = np.array([0.0, 0.0, 1.0])
#: Extents are taken between these percentiles (a few stray points do not stretch them).
EXTENT_PERCENTILES = (1.0, 99.0)
#: Principal components of the ESF the network sees (beside the 3 extents).
ESF_COMPONENTS = 8
#: A (role, action) output is trusted once at least this many distinct objects worked in
#: that role in the model's training trials (the ToolWeb part classifiers' rule: at least
#: 5 positive tools); below it the ranking asks the ToolWeb networks instead.
MIN_SUPPORT = 5


def output_index(role: str, action: str) -> int:
    """Which of the network's outputs is (role, action)."""
    if role not in ROLES:
        raise InputError(f"unknown shape role {role!r} (one of {', '.join(ROLES)})")
    if action not in SIM_ACTIONS:
        raise InputError(
            f"the sim shape model knows no action {action!r} (one of {', '.join(SIM_ACTIONS)})"
        )
    return ROLES.index(role) * len(SIM_ACTIONS) + SIM_ACTIONS.index(action)


def extents(points: np.ndarray) -> np.ndarray:
    """(length, width, height) in metres of a cloud seen on a table (z up).

    The cloud is closed by its footprint (the unseen underside); length and width are
    its spans along the principal axes of that footprint, height its span along z.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 3:
        raise InputError(f"extents: need at least 3 points (N, 3), got shape {points.shape}")
    closed = with_footprint(points, UP)
    flat = closed[:, :2] - closed[:, :2].mean(axis=0)
    _, vectors = np.linalg.eigh(flat.T @ flat)
    low, high = EXTENT_PERCENTILES
    spans = [np.ptp(np.percentile(flat @ vectors[:, i], [low, high])) for i in (1, 0)]
    height = np.ptp(np.percentile(closed[:, 2], [0.0, high]))
    return np.array([spans[0], spans[1], height])


def descriptor(points: np.ndarray, *, esf_seed: int = 0) -> np.ndarray:
    """The model's input for one cloud: ESF (640) then extents (3)."""
    from scorers.esf import esf

    return np.concatenate([esf(points, seed=esf_seed), extents(points)])


def validate_descriptors(values: np.ndarray, *, what: str = "sim shape descriptors") -> np.ndarray:
    """``values`` as float64 (n, 643), or InputError naming the flaw."""
    expected = f"{DESCRIPTOR_SIZE} values per row (640 ESF + 3 extents)"
    return finite_rows(
        numeric_rows(values, DESCRIPTOR_SIZE, what=what, expected=expected), what=what
    )


@dataclass(frozen=True)
class DescriptorScaler:
    """A descriptor as the network takes it: log extents (cm) and the ESF's first
    principal components (of sqrt'ed bins), standardised.

    With a few dozen objects to learn from, 640 ESF bins would drown the three sizes
    (a synthetic rule on size alone is not learned through them), so the shape is
    summarised by :data:`ESF_COMPONENTS` principal components of the training ESFs.
    """

    esf_mean: np.ndarray
    components: np.ndarray
    mean: np.ndarray
    scale: np.ndarray

    @staticmethod
    def _parts(descriptors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        roots = np.sqrt(np.clip(descriptors[:, :ESF_SIZE], 0.0, None))
        sizes = np.log(np.clip(descriptors[:, ESF_SIZE:] * 100.0, 0.1, None))
        return roots, sizes

    @classmethod
    def fit(cls, descriptors: np.ndarray, components: int | None = None) -> DescriptorScaler:
        components = ESF_COMPONENTS if components is None else components
        roots, sizes = cls._parts(descriptors)
        esf_mean = roots.mean(axis=0)
        _, _, vt = np.linalg.svd(roots - esf_mean, full_matrices=False)
        basis = vt[: min(components, len(vt))]
        # A component's sign is arbitrary: fix it so the same data gives the same basis.
        basis = (
            basis
            * np.where(basis[np.arange(len(basis)), np.abs(basis).argmax(1)] < 0, -1, 1)[:, None]
        )
        raw = np.hstack([sizes, (roots - esf_mean) @ basis.T])
        return cls(esf_mean, basis, raw.mean(axis=0), np.maximum(raw.std(axis=0), 1e-6))

    @property
    def width(self) -> int:
        """How many values the network gets."""
        return len(self.mean)

    def transform(self, descriptors: np.ndarray) -> np.ndarray:
        roots, sizes = self._parts(descriptors)
        raw = np.hstack([sizes, (roots - self.esf_mean) @ self.components.T])
        return ((raw - self.mean) / self.scale).astype(np.float32)


class SimShapeModel:
    """Substitute, part and handle probabilities per action from descriptors."""

    def __init__(
        self, network: MLPClassifier, scaler: DescriptorScaler, card: dict | None = None
    ) -> None:
        if network.n_classes != len(ROLES) * len(SIM_ACTIONS):
            raise InputError(
                f"sim shape network has {network.n_classes} outputs, "
                f"expected {len(ROLES) * len(SIM_ACTIONS)}"
            )
        self.network = network.eval()
        self.scaler = scaler
        self.card = card or {}

    @classmethod
    def load(cls, path: str | Path | None = None) -> SimShapeModel:
        """The model in ``path`` (a folder or a ``.pt`` file), by default the shipped one."""
        return _load(str(Path(path).resolve()) if path is not None else None)

    @torch.no_grad()
    def logits(self, descriptors: np.ndarray) -> np.ndarray:
        """All (n, 18) logits; columns follow :func:`output_index`."""
        features = self.scaler.transform(validate_descriptors(descriptors))
        return self.network(torch.from_numpy(features)).double().numpy()

    def probability(self, descriptors: np.ndarray, role: str, action: str) -> np.ndarray:
        return expit(self.logits(descriptors)[:, output_index(role, action)])

    def support(self, role: str, action: str) -> int | None:
        """How many distinct objects worked as ``role`` for ``action`` in the training
        trials (None: the card does not say, as in models trained before it did)."""
        output_index(role, action)
        count = self.card.get("support", {}).get(role, {}).get(action)
        return None if count is None else int(count)

    def trusted_role(self, role: str, action: str) -> bool:
        """Whether (role, action) learned from at least MIN_SUPPORT working objects."""
        count = self.support(role, action)
        return count is None or count >= MIN_SUPPORT

    def phi_shape(self, descriptors: np.ndarray, action: str) -> np.ndarray:
        """p(the object works as a substitute for ``action``)."""
        return self.probability(descriptors, "substitute", action)

    def p_part(self, descriptors: np.ndarray, action: str) -> np.ndarray:
        """p(the object works as the action part of a construction for ``action``)."""
        return self.probability(descriptors, "part", action)

    def p_handle(self, descriptors: np.ndarray, action: str | None = None) -> np.ndarray:
        """p(the object works as the handle of a construction for ``action``)."""
        if action is None:
            raise InputError("the sim shape model's handle score depends on the action")
        return self.probability(descriptors, "handle", action)


class WithToolwebFallback:
    """The sim model where it learned from enough working objects, else the ToolWeb
    networks (trained on real tools, never on a simulated object).

    A sim model trained on few working objects of an action (scoop: one bowl did nearly
    all the scooping in the training trials) has seen no other shape work, and a model
    held out from that object has seen none at all. Where fewer than MIN_SUPPORT
    distinct objects worked as substitutes for an action, its substitute scores give way
    to the ToolWeb joint networks; where fewer worked as its action part, its part and
    handle scores give way to the ToolWeb part classifiers (when those are trusted; else
    ``scorers.ranking.parts_trusted`` says no and the ranking scores the aligned
    composite with the joint networks). The ToolWeb
    networks read the ESF, the first 640 values of a sim descriptor.
    """

    def __init__(self, sim: SimShapeModel, joint, parts) -> None:
        self.sim, self.joint, self.parts = sim, joint, parts

    @property
    def card(self) -> dict:
        """The sim model's card."""
        return self.sim.card

    def _substitutes_from_sim(self, action: str) -> bool:
        return self.sim.trusted_role("substitute", action)

    def _parts_from_sim(self, action: str) -> bool:
        # The action part is what makes a construction work for one action; handles are
        # the same few graspable or magnetic sticks for every action, so their support
        # says little about the action.
        return self.sim.trusted_role("part", action)

    def source(self, role: str, action: str) -> str:
        """ "sim" or "toolweb": which model scores ``role`` ("substitute" or "construction")."""
        from_sim = self._substitutes_from_sim if role == "substitute" else self._parts_from_sim
        return "sim" if from_sim(action) else "toolweb"

    def phi_shape(self, descriptors: np.ndarray, action: str) -> np.ndarray:
        if self._substitutes_from_sim(action):
            return self.sim.phi_shape(descriptors, action)
        return self.joint.phi_shape(np.asarray(descriptors)[:, :ESF_SIZE], action)

    def p_part(self, descriptors: np.ndarray, action: str) -> np.ndarray:
        if self._parts_from_sim(action):
            return self.sim.p_part(descriptors, action)
        return self.parts.p_part(np.asarray(descriptors)[:, :ESF_SIZE], action)

    def p_handle(self, descriptors: np.ndarray, action: str | None = None) -> np.ndarray:
        if action is not None and self._parts_from_sim(action):
            return self.sim.p_handle(descriptors, action)
        return self.parts.p_handle(np.asarray(descriptors)[:, :ESF_SIZE], action)

    def trusted(self, action: str) -> bool:
        """Whether p(part) p(handle) may score ``action``'s constructions."""
        return self._parts_from_sim(action) or bool(self.parts.trusted(action))


def payload(network: MLPClassifier, scaler: DescriptorScaler) -> dict:
    """What the weights file holds."""
    return {
        "config": network.config(),
        "state": network.state_dict(),
        **{key: torch.as_tensor(getattr(scaler, key), dtype=torch.float32) for key in SCALER_KEYS},
    }


SCALER_KEYS = ("esf_mean", "components", "mean", "scale")


@functools.lru_cache(maxsize=4)
def _load(path: str | None) -> SimShapeModel:
    stored, card = modelio.load_model(MODEL_NAME, path)
    where = path or MODEL_NAME
    try:
        network = MLPClassifier(**stored["config"])
        network.load_state_dict(stored["state"])
        arrays = {key: np.asarray(stored[key], dtype=np.float64) for key in SCALER_KEYS}
    except (KeyError, TypeError, RuntimeError) as exc:
        raise InputError(f"{where}: sim shape weights missing or malformed ({exc})") from None
    scaler = DescriptorScaler(**arrays)
    shapes_ok = (
        scaler.esf_mean.shape == (ESF_SIZE,)
        and scaler.components.shape[1:] == (ESF_SIZE,)
        and scaler.mean.shape == scaler.scale.shape == (network.config()["in_dim"],)
        and scaler.width == EXTENT_SIZE + len(scaler.components)
    )
    if not shapes_ok:
        raise InputError(f"{where}: the descriptor scaler does not fit the network")
    return SimShapeModel(network, scaler, card)


def clear_cache() -> None:
    """Forget loaded models (after retraining in-process)."""
    _load.cache_clear()
    modelio.clear_cache()
