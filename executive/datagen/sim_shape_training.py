"""``executive train sim-shape``: simulator trials in, the sim-domain shape model out.

1. Run (or complete) the training scenes of :mod:`executive.datagen.training_trials`.
2. Turn every observed object into a descriptor (ESF + extents) and every usable trial
   into a labelled example.
3. Validate with whole objects held out (the model of each fold never saw a trial that
   used one of its objects) and score the same trials with the shipped ToolWeb shape
   networks, for comparison.
4. Fit on everything and write ``sim_shape.pt`` + ``sim_shape.json`` (the card keeps the
   trials file's sha256, the scenes, the seed, the hyper-parameters and the figures).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from executive.datagen import training_trials
from scorers import modelio
from scorers.sim_shape import MODEL_NAME, payload
from scorers.training import sha256_file
from scorers.training import sim_shape as trainer

#: Whether constructions the arm could not attach count as not working (see
#: training_trials.usable).
ATTACH_FAILURES = False
#: Training scenes per action.
SCENES_PER_ACTION = 20


def labelled_trials(trials_dir: Path, records, *, track=None) -> trainer.TrialSet:
    """The training set of recorded scenes, as the shipped model is trained on it."""
    return training_trials.trial_set(
        trials_dir, records, attach_failures=ATTACH_FAILURES, track=track
    )


def toolweb_scores(trials: trainer.TrialSet) -> trainer.TrialScores:
    """The shipped ToolWeb networks' shape terms for the same trials (ESF part only)."""
    from scorers.shape import ESF_SIZE, JointShapeModel, PartShapeModel

    esf = trials.descriptors[:, :ESF_SIZE]
    joint, parts = JointShapeModel.load(), PartShapeModel.load()
    actions = sorted(
        {a for _, a, _ in trials.substitutes} | {a for _, _, a, _ in trials.constructions}
    )
    phi = {a: joint.phi_shape(esf, a) for a in actions}
    p_part = {a: parts.p_part(esf, a) for a in actions}
    p_handle = parts.p_handle(esf)
    return trainer.TrialScores(
        np.array([phi[a][r] for r, a, _ in trials.substitutes]),
        np.array([p_part[a][p] * p_handle[h] for p, h, a, _ in trials.constructions]),
    )


def validation(trials: trainer.TrialSet, seed: int, progress) -> dict[str, Any]:
    """Held-out AUC of the sim model beside the ToolWeb networks' on the same trials."""
    held = trainer.cross_validate(trials, seed=seed, progress=progress)
    return {
        "scheme": f"{trainer.VALIDATION_FOLDS}-fold, whole objects held out",
        "held_out_auc": trainer.auc_by_action(trials, held),
        "toolweb_auc": trainer.auc_by_action(trials, toolweb_scores(trials)),
    }


def train_sim_shape(
    trials_dir: Path,
    out_dir: Path,
    seed: int,
    progress,
    *,
    scenes: int = SCENES_PER_ACTION,
    workers: int = 2,
    validate: bool = True,
) -> dict[str, Any]:
    """Run the trials still missing, validate, fit and write the model; return its card."""
    specs = training_trials.training_scenes(scenes)
    records = training_trials.generate(trials_dir, specs, workers=workers, track=progress)
    failed = [record["id"] for record in records if "error" in record]
    trials = labelled_trials(trials_dir, records, track=progress)
    model = trainer.fit(trials, seed=seed, progress=progress)
    card = {
        "kind": "sim-domain shape (substitute, part, handle per action)",
        "data": {
            "trials": str(trials_dir / training_trials.TRIALS_FILE),
            "sha256": sha256_file(trials_dir / training_trials.TRIALS_FILE),
            "scenes": {record["id"]: training_trials.scene_digest(record) for record in records},
            "failed_scenes": failed,
            **trials.summary(),
        },
        "seed": seed,
        "hyper": trainer.SIM_SHAPE_HYPER,
        "support": model.card["support"],
        "attach_failures_count": ATTACH_FAILURES,
        "validation": validation(trials, seed, progress) if validate else None,
    }
    return modelio.save_model(MODEL_NAME, payload(model.network, model.scaler), card, out_dir)
