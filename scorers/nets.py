"""Shared torch building blocks: MLP trunks, the dual (Siamese) network, trainers.

API (used by the material, pierce and shape scorers)::

    configure_torch(threads=None) -> int
        Set torch's intra-op threads (default: $MACGYVER_TORCH_THREADS or 1); returns it.
    seed_everything(seed) -> np.random.Generator
        Seed torch (and return a numpy Generator) so a training run is reproducible.

    MLP(in_dim, hidden=(426, 284), out_dim=128, *, activation="tanh", dropout=0.5,
        final_activation=True)
        Linear -> activation -> dropout for each hidden layer, then Linear(out_dim),
        followed by the activation when ``final_activation`` (an embedding trunk).

    DualNetwork(in_dim, hidden=(426, 284), embed_dim=128, *, activation="tanh",
                dropout=0.5, distance="abs")          # distance: "abs" | "squared"
        One trunk f shared by both twins, head p = sigma(w^T d + beta) with
        d = |h1 - h2| ("abs", the material net) or (h1 - h2)^2 ("squared", shape).
        .embed(x)                 -> (n, embed_dim)   f(x)
        .pair_logits(x1, x2)      -> (n,)             w^T d(f(x1), f(x2)) + beta
        .forward(x1, x2)          -> (n,)             same as pair_logits
        .anchor_logits(anchor, x) -> (n,)             w^T d(anchor, f(x)) + beta
        .anchor_probability(anchor, x) -> (n,)        sigma of the above (phi(c))
        .config() -> dict         constructor kwargs (saved in model cards)

    MLPClassifier(in_dim, hidden=(256,), n_classes=1, *, activation="relu", dropout=0.0)
        Logits (n,) when n_classes == 1 (use a sigmoid), else (n, n_classes) (softmax).
        .config() -> dict

    train_dual(net, x, positive, *, epochs, pairs_per_epoch, batch_size=128, lr=1e-3,
               weight_decay=1e-4, seed=0, augment=None, progress=None, label="dual")
        -> list[float]  (mean BCE per epoch)
        x: (n, in_dim) float array; positive: (n,) bool (the example suits the action).
        Each epoch draws ``pairs_per_epoch`` pairs: half (positive, positive) labelled 1,
        half (positive, negative) labelled 0 (see _sample_pairs for why there are no
        (negative, negative) pairs).  BCE + L2 (Adam's weight_decay).
        augment(batch: np.ndarray, rng) -> np.ndarray is applied to each side of a
        batch (scan/cloud-level augmentation) when given.
    train_dual_in_batch(net, x, positive, *, steps, batch_size=64, lr=1e-3,
                        weight_decay=1e-4, seed=0, augment=None, weights=None,
                        progress=None, label="dual") -> list[float]  (loss per step)
        The same objective at a fraction of the cost: each step embeds batch_size/2
        positives and batch_size/2 negatives once and scores *every* (positive,
        positive) pair (label 1) and (positive, negative) pair (label 0) among them,
        the two groups weighted equally.  ``weights`` (n,) makes the draw non-uniform
        (e.g. one weight per object rather than per scan).
    positive_embedding(net, x_positive, batch_size=1024) -> torch.Tensor (embed_dim,)
        The action's embedding D (or E): mean of f(x) over the positive examples,
        computed in eval mode.

    train_classifier(net, x, y, *, epochs, batch_size=64, lr=1e-3, weight_decay=1e-4,
                     seed=0, augment=None, class_weight=None, progress=None,
                     label="classifier") -> list[float]
        y: (n,) int class indices (or 0/1 for a single-logit net).  Cross-entropy
        (or BCE with logits for n_classes == 1).
    predict_proba(net, x, batch_size=1024) -> np.ndarray
        (n,) sigmoid probabilities for a single-logit net, (n, k) softmax otherwise.

    ``progress`` matches executive.output.Output.track:
        progress(iterable, total=int, label=str) -> iterable
    so a command can pass ``out.track`` straight through; None means no bar.

Every function takes and returns numpy arrays at its edges except the torch modules'
methods, which take float32 tensors.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from typing import Protocol

import numpy as np
import torch
from torch import nn

ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}
DISTANCES = ("abs", "squared")

Augment = Callable[[np.ndarray, np.random.Generator], np.ndarray]


class ProgressFn(Protocol):
    """A progress wrapper with the signature of ``Output.track``."""

    def __call__(self, items: Iterable[int], *, total: int | None, label: str) -> Iterable[int]:
        """Yield ``items`` while showing progress."""


def configure_torch(threads: int | None = None) -> int:
    """Set torch's intra-op threads: ``threads``, else $MACGYVER_TORCH_THREADS, else 1.

    These networks are small: a second thread gains little, and when the other core
    is busy it costs a lot (measured here: 150 training steps of the material trunk
    took 1.0 s on 1 thread and 10.7 s on 2 while another process used a core).
    """
    if threads is None:
        threads = int(os.environ.get("MACGYVER_TORCH_THREADS", "1") or 1)
    count = max(1, threads)
    if torch.get_num_threads() != count:
        torch.set_num_threads(count)
    return count


def seed_everything(seed: int) -> np.random.Generator:
    """Seed torch's global generator; return a numpy Generator seeded the same way."""
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


def _activation(name: str) -> nn.Module:
    if name not in ACTIVATIONS:
        raise ValueError(f"unknown activation {name!r} (known: {', '.join(ACTIVATIONS)})")
    return ACTIVATIONS[name]()


class MLP(nn.Module):
    """A feed-forward trunk: (Linear, activation, dropout) per hidden layer, then Linear."""

    def __init__(
        self,
        in_dim: int,
        hidden: Sequence[int] = (426, 284),
        out_dim: int = 128,
        *,
        activation: str = "tanh",
        dropout: float = 0.5,
        final_activation: bool = True,
    ) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = in_dim
        for size in hidden:
            layers += [nn.Linear(width, size), _activation(activation)]
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
            width = size
        layers.append(nn.Linear(width, out_dim))
        if final_activation:
            layers.append(_activation(activation))
        self.layers = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(x)


def pair_distance(h1: torch.Tensor, h2: torch.Tensor, kind: str) -> torch.Tensor:
    """Element-wise distance between embeddings: |h1 - h2| or (h1 - h2)^2."""
    diff = h1 - h2
    if kind == "abs":
        return diff.abs()
    if kind == "squared":
        return diff * diff
    raise ValueError(f"unknown distance {kind!r} (known: {', '.join(DISTANCES)})")


class DualNetwork(nn.Module):
    """Twin trunks with shared weights and the head p = sigma(w^T d(h1, h2) + beta)."""

    def __init__(
        self,
        in_dim: int,
        hidden: Sequence[int] = (426, 284),
        embed_dim: int = 128,
        *,
        activation: str = "tanh",
        dropout: float = 0.5,
        distance: str = "abs",
    ) -> None:
        super().__init__()
        if distance not in DISTANCES:
            raise ValueError(f"unknown distance {distance!r} (known: {', '.join(DISTANCES)})")
        self._config = {
            "in_dim": int(in_dim),
            "hidden": [int(size) for size in hidden],
            "embed_dim": int(embed_dim),
            "activation": activation,
            "dropout": float(dropout),
            "distance": distance,
        }
        self.trunk = MLP(in_dim, hidden, embed_dim, activation=activation, dropout=dropout)
        self.head = nn.Linear(embed_dim, 1)  # w and beta
        self.distance = distance

    def config(self) -> dict:
        """Constructor keyword arguments, to rebuild the network from a model card."""
        return dict(self._config)

    def embed(self, x: torch.Tensor) -> torch.Tensor:
        """f(x): (n, in_dim) -> (n, embed_dim)."""
        return self.trunk(x)

    def logits_from_embeddings(self, h1: torch.Tensor, h2: torch.Tensor) -> torch.Tensor:
        """w^T d(h1, h2) + beta for embeddings (broadcasting allowed)."""
        return self.head(pair_distance(h1, h2, self.distance)).squeeze(-1)

    def pair_logits(self, x1: torch.Tensor, x2: torch.Tensor) -> torch.Tensor:
        """Logit that both inputs suit the action."""
        return self.logits_from_embeddings(self.embed(x1), self.embed(x2))

    def forward(self, x1: torch.Tensor, x2: torch.Tensor) -> torch.Tensor:
        return self.pair_logits(x1, x2)

    def anchor_logits(self, anchor: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """w^T d(anchor, f(x)) + beta, with anchor the action's embedding D or E."""
        return self.logits_from_embeddings(anchor.reshape(1, -1), self.embed(x))

    def anchor_probability(self, anchor: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """phi(c) = sigma(w^T d(anchor, f(c)) + beta)."""
        return torch.sigmoid(self.anchor_logits(anchor, x))


class MLPClassifier(nn.Module):
    """An MLP ending in class logits: one logit (binary, sigmoid) or k (softmax)."""

    def __init__(
        self,
        in_dim: int,
        hidden: Sequence[int] = (256,),
        n_classes: int = 1,
        *,
        activation: str = "relu",
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self._config = {
            "in_dim": int(in_dim),
            "hidden": [int(size) for size in hidden],
            "n_classes": int(n_classes),
            "activation": activation,
            "dropout": float(dropout),
        }
        self.n_classes = n_classes
        self.body = MLP(
            in_dim, hidden, n_classes, activation=activation, dropout=dropout,
            final_activation=False,
        )  # fmt: skip

    def config(self) -> dict:
        """Constructor keyword arguments, to rebuild the network from a model card."""
        return dict(self._config)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        logits = self.body(x)
        return logits.squeeze(-1) if self.n_classes == 1 else logits


def _tensor(x: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.ascontiguousarray(x, dtype=np.float32))


def _epochs(epochs: int, progress: ProgressFn | None, label: str) -> Iterable[int]:
    return progress(range(epochs), total=epochs, label=label) if progress else range(epochs)


def _sample_pairs(
    positive_idx: np.ndarray, negative_idx: np.ndarray, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Half (positive, positive) pairs labelled 1, half (positive, negative) labelled 0.

    (negative, negative) pairs are left out on purpose: two scans of the same negative
    material have d ~ 0, exactly like two scans of the same positive material, so
    labelling them 0 would contradict the 1 the head must give d ~ 0 for positives.
    """
    half = count // 2
    left = rng.choice(positive_idx, size=count)
    right_pos = rng.choice(positive_idx, size=half)
    right_neg = rng.choice(negative_idx, size=count - half)
    right = np.concatenate([right_pos, right_neg])
    labels = np.concatenate([np.ones(half), np.zeros(count - half)])
    return left, right, labels


def train_dual(
    net: DualNetwork,
    x: np.ndarray,
    positive: np.ndarray,
    *,
    epochs: int,
    pairs_per_epoch: int,
    batch_size: int = 128,
    lr: float = 1e-3,
    weight_decay: float = 1e-4,
    seed: int = 0,
    augment: Augment | None = None,
    progress: ProgressFn | None = None,
    label: str = "dual",
) -> list[float]:
    """Train a dual network on balanced pairs with BCE + L2; return the loss per epoch."""
    positive = np.asarray(positive, dtype=bool)
    positive_idx, negative_idx = np.flatnonzero(positive), np.flatnonzero(~positive)
    if positive_idx.size == 0 or negative_idx.size == 0:
        raise ValueError("train_dual needs at least one positive and one negative example")
    rng = seed_everything(seed)
    optimiser = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
    loss_fn = nn.BCEWithLogitsLoss()
    losses = []
    net.train()
    for _ in _epochs(epochs, progress, label):
        left, right, labels = _sample_pairs(positive_idx, negative_idx, pairs_per_epoch, rng)
        order = rng.permutation(pairs_per_epoch)
        total = 0.0
        for start in range(0, pairs_per_epoch, batch_size):
            batch = order[start : start + batch_size]
            x1, x2 = x[left[batch]], x[right[batch]]
            if augment is not None:
                x1, x2 = augment(x1, rng), augment(x2, rng)
            optimiser.zero_grad()
            loss = loss_fn(net(_tensor(x1), _tensor(x2)), _tensor(labels[batch]))
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(batch)
        losses.append(total / pairs_per_epoch)
    net.eval()
    return losses


def _draw(index: np.ndarray, weights: np.ndarray | None, size: int, rng) -> np.ndarray:
    if weights is None:
        return rng.choice(index, size=size)
    chance = weights[index] / weights[index].sum()
    return rng.choice(index, size=size, p=chance)


def train_dual_in_batch(
    net: DualNetwork,
    x: np.ndarray,
    positive: np.ndarray,
    *,
    steps: int,
    batch_size: int = 64,
    lr: float = 1e-3,
    weight_decay: float = 1e-4,
    seed: int = 0,
    augment: Augment | None = None,
    weights: np.ndarray | None = None,
    progress: ProgressFn | None = None,
    label: str = "dual",
) -> list[float]:
    """Train on all in-batch pairs (see the module docstring); return the loss per step."""
    positive = np.asarray(positive, dtype=bool)
    positive_idx, negative_idx = np.flatnonzero(positive), np.flatnonzero(~positive)
    if positive_idx.size < 2 or negative_idx.size == 0:
        raise ValueError("train_dual_in_batch needs two positive and one negative example")
    weights = None if weights is None else np.asarray(weights, dtype=np.float64)
    rng = seed_everything(seed)
    optimiser = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
    half = max(2, batch_size // 2)
    upper = torch.triu_indices(half, half, offset=1)  # each unordered (pos, pos) pair once
    losses = []
    net.train()
    for _ in _epochs(steps, progress, label):
        batch = np.concatenate(
            [_draw(positive_idx, weights, half, rng), _draw(negative_idx, weights, half, rng)]
        )
        xb = x[batch] if augment is None else augment(x[batch], rng)
        h = net.embed(_tensor(xb))
        h_pos, h_neg = h[:half], h[half:]
        same = net.logits_from_embeddings(h_pos[upper[0]], h_pos[upper[1]])
        mixed = net.logits_from_embeddings(h_pos[:, None, :], h_neg[None, :, :]).reshape(-1)
        bce = nn.functional.binary_cross_entropy_with_logits
        loss = 0.5 * bce(same, torch.ones_like(same)) + 0.5 * bce(mixed, torch.zeros_like(mixed))
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(float(loss.detach()))
    net.eval()
    return losses


@torch.no_grad()
def positive_embedding(net: DualNetwork, x_positive: np.ndarray, batch_size: int = 1024):
    """The action's embedding: mean of f(x) over its positive examples (eval mode)."""
    net.eval()
    parts = [
        net.embed(_tensor(x_positive[start : start + batch_size]))
        for start in range(0, len(x_positive), batch_size)
    ]
    return torch.cat(parts).mean(dim=0)


def train_classifier(
    net: MLPClassifier,
    x: np.ndarray,
    y: np.ndarray,
    *,
    epochs: int,
    batch_size: int = 64,
    lr: float = 1e-3,
    weight_decay: float = 1e-4,
    seed: int = 0,
    augment: Augment | None = None,
    class_weight: np.ndarray | None = None,
    progress: ProgressFn | None = None,
    label: str = "classifier",
) -> list[float]:
    """Train a classifier with (weighted) cross-entropy + L2; return the loss per epoch."""
    rng = seed_everything(seed)
    optimiser = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
    weight = None if class_weight is None else _tensor(class_weight)
    binary = net.n_classes == 1
    losses = []
    net.train()
    for _ in _epochs(epochs, progress, label):
        order = rng.permutation(len(x))
        total = 0.0
        for start in range(0, len(x), batch_size):
            batch = order[start : start + batch_size]
            xb = x[batch] if augment is None else augment(x[batch], rng)
            logits = net(_tensor(xb))
            if binary:
                target = _tensor(y[batch])
                sample_weight = None if weight is None else weight[target.long()]
                loss = nn.functional.binary_cross_entropy_with_logits(
                    logits, target, weight=sample_weight
                )
            else:
                target = torch.as_tensor(np.asarray(y[batch], dtype=np.int64))
                loss = nn.functional.cross_entropy(logits, target, weight=weight)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(batch)
        losses.append(total / len(x))
    net.eval()
    return losses


@torch.no_grad()
def predict_proba(net: MLPClassifier, x: np.ndarray, batch_size: int = 1024) -> np.ndarray:
    """Class probabilities in eval mode: (n,) for a binary net, (n, k) otherwise."""
    net.eval()
    parts = [net(_tensor(x[start : start + batch_size])) for start in range(0, len(x), batch_size)]
    logits = torch.cat(parts) if parts else torch.zeros((0,) if net.n_classes == 1 else (0, 1))
    probs = torch.sigmoid(logits) if net.n_classes == 1 else torch.softmax(logits, dim=-1)
    return probs.double().numpy()
