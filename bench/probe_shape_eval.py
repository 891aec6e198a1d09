"""Validation of the shipped shape models on the held-out ToolWeb tools.

Prints:

1. joint phi'_shape per action on the held-out tools (listed in the model card, never
   trained on): AUC, accuracy at 0.5, mean score of positives / negatives; on our ESF
   and, as a check of robustness to the descriptor's implementation, on PCL 1.13's
   reference ESF of the same clouds (``toolweb/esf_pcl113.csv``);
2. part classifiers on the held-out tools' parts: AUC and accuracy per part type;
3. compose(): held-out tools cut at their split and re-assembled (and with the
   parts swapped), scored by the joint model;
4. joint phi'_shape on the 30 real substitution objects (RGB-D clouds, never used in
   training): per-action AUC against the people's labels;
5. part-label quality: confident splits and agreement of the two split methods on all
   564 clouds, accuracy on procedural tools with known parts, and spot checks of a
   seeded sample of clouds described in numbers (width profile along the principal
   axis, 0-9 of the widest slice, with ``|`` at the split).

6. with ``--loo``: leave-one-cloud-out AUC for screw and squeegee (2 held-out tools
   each is too few), retraining those two actions' models per fold (a few minutes).

Run: ``python bench/probe_shape_eval.py [--data DIR] [--models DIR] [--loo]``.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

from scorers.actions import ACTIONS
from scorers.esf import esf
from scorers.io.datadir import require_data
from scorers.io.ply import read_points
from scorers.io.scio import read_scio_csv
from scorers.metrics import auc
from scorers.parts import (
    PROCEDURAL_KINDS,
    method_agreement,
    principal_frame,
    procedural_tool,
    split_tool,
)
from scorers.shape import PART_TYPES, JointShapeModel, PartShapeModel, compose
from scorers.training.shape import small_action_cross_validation

SPOT_CHECKS = 12


def _read_reference(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as handle:
        reader = csv.reader(handle)
        next(reader)
        return {row[0]: np.array(row[1:], dtype=np.float64) for row in reader}


def _joint_table(model: JointShapeModel, x: np.ndarray, actions: list, title: str) -> None:
    print(f"\n{title}")
    print(
        f"{'action':9s} {'pos':>4s} {'neg':>4s} {'AUC':>6s} {'acc':>6s} {'mean+':>6s} {'mean-':>6s}"
    )
    aucs, accuracies = [], []
    for action in ACTIONS:
        scores = model.phi_shape(x, action)
        positive = np.array([action in labels for labels in actions])
        aucs.append(auc(scores, positive))
        accuracies.append(float(((scores >= 0.5) == positive).mean()))
        print(
            f"{action:9s} {positive.sum():4d} {(~positive).sum():4d} {aucs[-1]:6.3f} "
            f"{accuracies[-1]:6.3f} {scores[positive].mean():6.3f} {scores[~positive].mean():6.3f}"
        )
    print(f"{'mean':9s} {'':4s} {'':4s} {np.mean(aucs):6.3f} {np.mean(accuracies):6.3f}")
    top = np.argmax(np.stack([model.phi_shape(x, a) for a in ACTIONS]), axis=0)
    right = np.mean([ACTIONS[t] in labels for t, labels in zip(top, actions, strict=True)])
    print(f"best-scoring action is one the tool affords: {right:.3f}")


def _parts_table(model: PartShapeModel, clouds, actions) -> None:
    rows, labels = [], []
    for cloud, action in zip(clouds, actions, strict=True):
        split = split_tool(cloud, action)
        if not split.confident:
            continue
        rows += [esf(split.head_points(cloud), seed=0), esf(split.handle_points(cloud), seed=1)]
        labels += [action, "handle"]
    x, labels_arr = np.stack(rows), np.array(labels)
    print(f"\npart classifiers on {len(x)} held-out parts (confident splits only)")
    print(f"{'part':9s} {'pos':>4s} {'neg':>4s} {'AUC':>6s} {'acc':>6s}")
    for part in PART_TYPES:
        scores = model.p_handle(x) if part == "handle" else model.p_part(x, part)
        positive = labels_arr == part
        accuracy = float(((scores >= 0.5) == positive).mean())
        print(
            f"{part:9s} {positive.sum():4d} {(~positive).sum():4d} {auc(scores, positive):6.3f} {accuracy:6.3f}"
        )


def _compose_check(model: JointShapeModel, clouds, actions) -> None:
    """Held-out tools taken apart at the split and put back together with compose()."""
    rows = []
    for cloud, action in zip(clouds, actions, strict=True):
        split = split_tool(cloud, action)
        if not split.confident:
            continue
        head, handle = split.head_points(cloud), split.handle_points(cloud)
        clouds_here = (cloud, compose(head, handle, action), compose(handle, head, action))
        rows.append([model.phi_shape(esf(c, seed=0), action)[0] for c in clouds_here])
    scores = np.array(rows)
    print(f"\ncompose(): {len(scores)} held-out tools re-assembled from their own parts")
    print(f"phi'_shape of its action, mean: original {scores[:, 0].mean():.3f}, "
          f"composite {scores[:, 1].mean():.3f}, parts swapped {scores[:, 2].mean():.3f}")  # fmt: skip
    kept = scores[:, 0] >= 0.5
    print(f"of the {kept.sum()} scoring >= 0.5 whole: composite >= 0.5 for "
          f"{(scores[kept, 1] >= 0.5).mean():.3f}, swapped >= 0.5 for "
          f"{(scores[kept, 2] >= 0.5).mean():.3f}")  # fmt: skip


SUBSTITUTION_ACTIONS = ("cut", "flip", "hit", "poke", "rake", "scoop")


def _substitution(model: JointShapeModel, data: Path) -> None:
    """phi'_shape on the 30 real substitution objects (never trained on), per action."""
    export = read_scio_csv(data / "substitution" / "objects_scio.csv")
    names, affords = [], []
    for scan in export.scans:
        names.append(scan.object_name)
        text = scan.attributes.get("Action", "").strip('[]" ')
        affords.append({a.strip() for a in text.split(",") if a.strip()})
    x = np.stack(
        [esf(read_points(data / "substitution" / "clouds" / f"{n}.ply"), seed=0) for n in names]
    )
    print(f"\njoint phi'_shape on the {len(names)} substitution objects (real RGB-D, unseen)")
    print(f"{'action':9s} {'pos':>4s} {'AUC':>6s} {'mean+':>6s} {'mean-':>6s}  best-scoring object")
    for action in SUBSTITUTION_ACTIONS:
        scores = model.phi_shape(x, action)
        positive = np.array([action in labels for labels in affords])
        best = names[int(np.argmax(scores))]
        print(
            f"{action:9s} {positive.sum():4d} {auc(scores, positive):6.3f} "
            f"{scores[positive].mean():6.3f} {scores[~positive].mean():6.3f}  {best}"
        )


def _label_quality(data: Path) -> None:
    print("\npart labels on all ToolWeb clouds (split: two-level step fit of the width profile)")
    print(f"{'action':9s} {'tools':>5s} {'confident':>9s} {'agreement':>9s} {'head share':>10s}")
    for action in ACTIONS:
        files = sorted((data / "toolweb" / action).glob("*.ply"))
        contrast, agreement, share = [], [], []
        for file in files:
            points = read_points(file)
            split = split_tool(points, action)
            contrast.append(split.contrast)
            agreement.append(method_agreement(points, action))
            share.append(split.head.mean())
        print(
            f"{action:9s} {len(files):5d} {np.mean(np.array(contrast) >= 1.3):9.2f} "
            f"{np.mean(agreement):9.3f} {np.mean(share):10.2f}"
        )
    print("\nprocedural tools with known parts (20 each): share of points labelled right")
    rng = np.random.default_rng(0)
    for kind, action in PROCEDURAL_KINDS.items():
        right = []
        for _ in range(20):
            points, truth = procedural_tool(kind, rng)
            right.append(float((split_tool(points, action).head == truth).mean()))
        print(f"{kind:12s} ({action:5s}) mean {np.mean(right):.3f} min {np.min(right):.3f}")


def _spot_checks(data: Path) -> None:
    files = sorted((data / "toolweb").glob("*/*.ply"))
    picks = np.random.default_rng(2026).choice(len(files), SPOT_CHECKS, replace=False)
    print(f"\nspot checks ({SPOT_CHECKS} seeded clouds): width profile 0-9, '|' = split, "
          "H = head side")  # fmt: skip
    for index in sorted(picks):
        file = files[index]
        action = file.parent.name
        points = read_points(file)
        split = split_tool(points, action)
        digits = [str(min(9, int(10 * w / max(split.widths.max(), 1e-12)))) for w in split.widths]
        profile = "".join(digits[: split.split_bin]) + "|" + "".join(digits[split.split_bin :])
        # The profile runs along the skew-signed principal axis; say which side is head.
        side = "H right" if split.axis @ principal_frame(points)[1][0] > 0 else "H left "
        print(
            f"{action}/{file.name:18s} {len(points):5d} pts  {profile}  {side}"
            f"  head {split.head.mean():.2f} contrast {split.contrast:.2f}"
        )


def _cross_validation(data: Path, seed: int) -> None:
    print(f"\nleave-one-cloud-out for the small actions (seed {seed}; retrains per fold)")
    results = small_action_cross_validation(data, seed)
    for action, result in results.items():
        folds = result["folds"]
        print(f"{action}: {len(folds)} folds, {result['negatives']} held-out negative tools, "
              f"{result['part_negatives']} negative parts")  # fmt: skip
        for fold in folds:
            part = (
                f"part {fold['part']:.3f} (beats {fold['part_auc']:.3f})"
                if "part" in fold
                else "part -"
            )
            print(
                f"  {fold['cloud']:26s} joint {fold['joint']:.3f} (beats {fold['joint_auc']:.3f})  {part}"
            )
        joint_auc = np.mean([f["joint_auc"] for f in folds])
        part_aucs = [f["part_auc"] for f in folds if "part_auc" in f]
        print(f"  mean AUC: joint {joint_auc:.3f}, part {np.mean(part_aucs):.3f}; "
              f"joint >= 0.5 in {np.mean([f['joint'] >= 0.5 for f in folds]):.2f} of folds")  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", help="data folder (default: MACGYVER_DATA or ../shared/data)")
    parser.add_argument("--models", help="folder with shape_*.pt (default: shipped)")
    parser.add_argument(
        "--loo", action="store_true", help="also leave-one-out for screw and squeegee (slow)"
    )
    args = parser.parse_args()
    data = require_data("toolweb", args.data).parent
    joint = JointShapeModel.load(args.models)
    parts = PartShapeModel.load(args.models)
    affords = joint.card["split"]["held_out_clouds"]
    held_out = list(affords)
    actions = [frozenset(affords[f]) for f in held_out]
    started = time.perf_counter()
    clouds = [read_points(data / "toolweb" / f) for f in held_out]
    ours = np.stack([esf(cloud, seed=0) for cloud in clouds])
    seconds = time.perf_counter() - started
    print(f"{len(held_out)} held-out tools (seed {joint.card['seed']}); ESF {seconds:.1f} s")
    _joint_table(joint, ours, actions, "joint phi'_shape on held-out tools, our ESF")
    reference = _read_reference(data / "toolweb" / "esf_pcl113.csv")
    pcl = np.stack([reference[f] for f in held_out])
    _joint_table(joint, pcl, actions, "joint phi'_shape on held-out tools, PCL 1.13 ESF")
    _parts_table(parts, clouds, [f.split("/")[0] for f in held_out])
    _compose_check(joint, clouds, [f.split("/")[0] for f in held_out])
    _substitution(joint, data)
    _label_quality(data)
    _spot_checks(data)
    if args.loo:
        _cross_validation(data, joint.card["seed"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
