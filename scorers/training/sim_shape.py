"""Training the sim-domain shape model on physics-labelled simulator trials.

The examples are the trials of :mod:`executive.datagen.training_trials`: an object tried
alone as a substitute for an action (label: it worked), or a construction of an action
part and a handle (label: it worked). One network gives every object 18 logits, one per
(role, action) (:mod:`scorers.sim_shape`); the loss is the binary cross-entropy of

- a substitute trial: sigmoid(substitute logit of the object);
- a construction trial: sigmoid(part logit of the part) * sigmoid(handle logit of the
  handle), the paper's independent shape term, so part and handle are learned from the
  constructions' outcomes alone,

plus L2 on the weights, full batch, seeded. Validation holds whole objects out: the
catalogue's objects are split into folds; each fold's model never saw a trial that used
one of them, and is scored on every trial that did.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.special import expit

from scorers.errors import InputError
from scorers.metrics import auc as roc_auc
from scorers.nets import MLPClassifier, ProgressFn, seed_everything
from scorers.sim_shape import (
    ROLES,
    SIM_ACTIONS,
    DescriptorScaler,
    SimShapeModel,
    output_index,
    validate_descriptors,
)

SIM_SHAPE_HYPER = {
    "esf_components": 8,
    "hidden": [16],
    "activation": "tanh",
    "dropout": 0.2,
    "epochs": 400,
    "lr": 3e-3,
    "weight_decay": 1e-3,
}
VALIDATION_FOLDS = 8
N_OUTPUTS = len(ROLES) * len(SIM_ACTIONS)


@dataclass
class TrialSet:
    """Descriptors of observed objects and the trials that used them.

    ``rows`` name the catalogue object of each descriptor row (one row per object per
    scene it was seen in); ``substitutes`` hold (row, action, worked), ``constructions``
    (part row, handle row, action, worked).
    """

    descriptors: np.ndarray
    rows: list[str]
    substitutes: list[tuple[int, str, bool]] = field(default_factory=list)
    constructions: list[tuple[int, int, str, bool]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.descriptors = validate_descriptors(self.descriptors, what="training descriptors")
        if len(self.rows) != len(self.descriptors):
            raise InputError(f"{len(self.rows)} row names for {len(self.descriptors)} rows")

    def uses(self, names: set[str]) -> tuple[np.ndarray, np.ndarray]:
        """Masks of the substitute and construction trials that use any of ``names``."""
        rows = np.array([name in names for name in self.rows], dtype=bool)
        subs = np.array([rows[r] for r, _, _ in self.substitutes], dtype=bool)
        cons = np.array([rows[p] or rows[h] for p, h, _, _ in self.constructions], dtype=bool)
        return subs, cons

    def subset(self, keep_subs: np.ndarray, keep_cons: np.ndarray) -> TrialSet:
        """The same descriptors with only the chosen trials."""
        return TrialSet(
            self.descriptors,
            self.rows,
            [t for t, keep in zip(self.substitutes, keep_subs, strict=True) if keep],
            [t for t, keep in zip(self.constructions, keep_cons, strict=True) if keep],
        )

    def support(self) -> dict[str, dict[str, int]]:
        """Per role and action, how many distinct objects worked in that role: what the
        model's outputs for (role, action) have learned from (see SimShapeModel.trusted_role)."""
        worked: dict[str, dict[str, set[str]]] = {role: {} for role in ROLES}
        for row, action, ok in self.substitutes:
            if ok:
                worked["substitute"].setdefault(action, set()).add(self.rows[row])
        for part, handle, action, ok in self.constructions:
            if ok:
                worked["part"].setdefault(action, set()).add(self.rows[part])
                worked["handle"].setdefault(action, set()).add(self.rows[handle])
        return {
            role: {action: len(worked[role].get(action, ())) for action in SIM_ACTIONS}
            for role in ROLES
        }

    def summary(self) -> dict:
        return {
            "objects": len(set(self.rows)),
            "descriptor_rows": len(self.rows),
            "substitute_trials": len(self.substitutes),
            "substitute_worked": int(sum(t[2] for t in self.substitutes)),
            "construction_trials": len(self.constructions),
            "construction_worked": int(sum(t[3] for t in self.constructions)),
        }


def _indices(trials: TrialSet) -> dict[str, torch.Tensor]:
    subs, cons = trials.substitutes, trials.constructions
    return {
        "sub_row": torch.tensor([r for r, _, _ in subs], dtype=torch.long),
        "sub_col": torch.tensor([output_index("substitute", a) for _, a, _ in subs]),
        "sub_y": torch.tensor([float(y) for _, _, y in subs]),
        "part_row": torch.tensor([p for p, _, _, _ in cons], dtype=torch.long),
        "part_col": torch.tensor([output_index("part", a) for _, _, a, _ in cons]),
        "handle_row": torch.tensor([h for _, h, _, _ in cons], dtype=torch.long),
        "handle_col": torch.tensor([output_index("handle", a) for _, _, a, _ in cons]),
        "cons_y": torch.tensor([float(y) for _, _, _, y in cons]),
    }


def _loss(logits: torch.Tensor, index: dict[str, torch.Tensor]) -> torch.Tensor:
    terms = []
    if len(index["sub_y"]):
        sub = logits[index["sub_row"], index["sub_col"]]
        terms.append(torch.nn.functional.binary_cross_entropy_with_logits(sub, index["sub_y"]))
    if len(index["cons_y"]):
        # log p(works) = log sigmoid(part) + log sigmoid(handle); log(1 - p) computed stably.
        log_p = torch.nn.functional.logsigmoid(
            logits[index["part_row"], index["part_col"]]
        ) + torch.nn.functional.logsigmoid(logits[index["handle_row"], index["handle_col"]])
        log_not = torch.log(-torch.expm1(log_p.clamp(max=-1e-6)))
        y = index["cons_y"]
        terms.append(-(y * log_p + (1 - y) * log_not).mean())
    if not terms:
        raise InputError("no trials to train the sim shape model on")
    return sum(terms)


def fit(
    trials: TrialSet,
    *,
    seed: int = 0,
    hyper: dict | None = None,
    progress: ProgressFn | None = None,
    label: str = "sim shape",
) -> SimShapeModel:
    """Train one model on every trial of ``trials``."""
    hyper = {**SIM_SHAPE_HYPER, **(hyper or {})}
    seed_everything(seed)
    scaler = DescriptorScaler.fit(trials.descriptors, hyper["esf_components"])
    x = torch.from_numpy(scaler.transform(trials.descriptors))
    network = MLPClassifier(
        scaler.width,
        hyper["hidden"],
        N_OUTPUTS,
        activation=hyper["activation"],
        dropout=hyper["dropout"],
    )
    optimiser = torch.optim.Adam(
        network.parameters(), lr=hyper["lr"], weight_decay=hyper["weight_decay"]
    )
    index = _indices(trials)
    epochs = range(hyper["epochs"])
    if progress is not None:
        epochs = progress(epochs, total=hyper["epochs"], label=label)
    network.train()
    for _ in epochs:
        optimiser.zero_grad()
        loss = _loss(network(x), index)
        loss.backward()
        optimiser.step()
    card = {"hyper": hyper, "seed": seed, "support": trials.support()}
    return SimShapeModel(network.eval(), scaler, card)


def object_folds(names: Sequence[str], folds: int, seed: int) -> list[set[str]]:
    """The distinct object names shuffled (seeded) and dealt into ``folds`` groups."""
    distinct = sorted(set(names))
    order = np.random.default_rng(seed).permutation(len(distinct))
    return [{distinct[i] for i in order[k::folds]} for k in range(folds)]


@dataclass
class TrialScores:
    """A success probability per substitute and per construction trial (NaN: not scored)."""

    substitute: np.ndarray
    construction: np.ndarray


def predict(model: SimShapeModel, trials: TrialSet) -> TrialScores:
    """The model's success probability for every trial of ``trials``."""
    prob = expit(model.logits(trials.descriptors))
    subs = np.array([prob[r, output_index("substitute", a)] for r, a, _ in trials.substitutes])
    cons = np.array(
        [
            prob[p, output_index("part", a)] * prob[h, output_index("handle", a)]
            for p, h, a, _ in trials.constructions
        ]
    )
    return TrialScores(subs, cons)


def cross_validate(
    trials: TrialSet,
    *,
    seed: int = 0,
    folds: int = VALIDATION_FOLDS,
    hyper: dict | None = None,
    progress: ProgressFn | None = None,
) -> TrialScores:
    """Object-held-out scores of every trial (trials whose objects span folds are scored
    by the model of the fold of their first held-out object)."""
    held = TrialScores(
        np.full(len(trials.substitutes), np.nan), np.full(len(trials.constructions), np.nan)
    )
    groups = object_folds(trials.rows, folds, seed)
    iterator = (
        range(folds)
        if progress is None
        else progress(range(folds), total=folds, label="held-out folds")
    )
    for k in iterator:
        used_subs, used_cons = trials.uses(groups[k])
        model = fit(trials.subset(~used_subs, ~used_cons), seed=seed + k + 1, hyper=hyper)
        scores = predict(model, trials)
        fresh_subs = used_subs & np.isnan(held.substitute)
        fresh_cons = used_cons & np.isnan(held.construction)
        held.substitute[fresh_subs] = scores.substitute[fresh_subs]
        held.construction[fresh_cons] = scores.construction[fresh_cons]
    return held


def auc(scores: np.ndarray, labels: np.ndarray) -> float | None:
    """Area under the ROC curve (ties count half); None without both classes."""
    value = roc_auc(np.asarray(scores, dtype=np.float64), labels)
    return value if np.isfinite(value) else None


def auc_by_action(trials: TrialSet, scores: TrialScores) -> dict[str, dict[str, float | None]]:
    """AUC of substitute and construction scores, per action and over all."""
    sub_actions = np.array([a for _, a, _ in trials.substitutes])
    sub_y = np.array([y for _, _, y in trials.substitutes], dtype=bool)
    cons_actions = np.array([a for _, _, a, _ in trials.constructions])
    cons_y = np.array([y for _, _, _, y in trials.constructions], dtype=bool)
    result = {}
    for action in [*sorted(set(sub_actions) | set(cons_actions)), "all"]:
        s_mask = np.ones(len(sub_y), bool) if action == "all" else sub_actions == action
        c_mask = np.ones(len(cons_y), bool) if action == "all" else cons_actions == action
        result[action] = {
            "substitute": auc(scores.substitute[s_mask], sub_y[s_mask]),
            "construction": auc(scores.construction[c_mask], cons_y[c_mask]),
        }
    return result
