"""Leave-one-object-out accuracy of the material scorers on the real SCiO scans.

For every object (66: 36 everyday objects x 10 scans, 30 substitution objects x 1
scan), train the material model (phi_mat networks + 5-class classifier) and the
pierceability classifier on all the other objects with the shipped recipe and seed,
then score the held-out object from all its scans (mean of probabilities):

- 5-class material accuracy over the 54 objects of the five materials (ceramic and
  skin are not classes).  paper has one object: held out, nothing paper is left to
  learn from, so it cannot be right;
- pierceability accuracy (threshold 0.5) over all 66 objects;
- phi_mat accuracy per action (suits / does not suit, threshold 0.5) over all 66.

Run: ``python bench/material_loo.py [--workers 2] [--seed 0] [--folds K] [--json]``.
Cost: 66 trainings of the material model (4 dual networks x 150 steps + classifier)
and of the pierceability classifier.  Measured on the shared 2-core machine under a
load of ~9: 50 min wall, 29.5 CPU-min; ``--folds 5`` trains 5 instead of 66.
"""

from __future__ import annotations

import argparse
import json
import time

from scorers.actions import ACTIONS, MATERIALS, load_action_materials
from scorers.io.datadir import require_data
from scorers.training import load_scans
from scorers.training import material as material_training
from scorers.training import pierce as pierce_training


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--data", default=None, help="data folder (default: data_root())")
    parser.add_argument(
        "--folds", type=int, default=None,
        help="K folds grouped by object instead of leave-one-object-out (quicker)",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print all results as JSON")
    args = parser.parse_args()

    scans = load_scans(require_data("", args.data))
    table = load_action_materials()
    folds = material_training.object_folds(scans, args.folds, args.seed)
    started = time.monotonic()
    material = material_training.evaluate_held_out(
        scans, table, args.seed, folds, workers=args.workers
    )
    pierce = pierce_training.evaluate_held_out(scans, args.seed, folds, workers=args.workers)
    seconds = time.monotonic() - started
    if args.json:
        print(json.dumps({"material": material, "pierce": pierce, "seconds": seconds}, indent=2))
        return
    scheme = "leave-one-object-out" if args.folds is None else f"{len(folds)}-fold by object"
    report(material, pierce, scheme, seconds)


def report(material: dict, pierce: dict, scheme: str, seconds: float) -> None:
    """Print the figures as plain tables."""
    print(f"{scheme}, {pierce['objects']} objects ({seconds:.0f} s)\n")
    print(
        f"5-class material: {material['material_accuracy']:.1%} of "
        f"{material['material_objects']} objects (per scan {material['material_scan_accuracy']:.1%})"
    )
    for name, entry in material["material_per_class"].items():
        print(f"  {name:8s} {entry['correct']:2d}/{entry['objects']:2d}")
    print("  confusion (rows true, columns predicted):", " ".join(f"{m:>7s}" for m in MATERIALS))
    for name, row in zip(MATERIALS, material["material_confusion"]["counts"], strict=True):
        print(f"  {name:>41s}", " ".join(f"{count:7d}" for count in row))
    print(
        f"\npierceability: {pierce['accuracy']:.1%} of {pierce['objects']} objects "
        f"(TP {pierce['true_positive']} TN {pierce['true_negative']} "
        f"FP {pierce['false_positive']} FN {pierce['false_negative']})"
    )
    for name, entry in sorted(pierce["per_material"].items()):
        print(f"  {name:8s} {entry['correct']:2d}/{entry['objects']:2d}")
    print(f"\nphi_mat (threshold 0.5), mean over actions {material['phi_mat_accuracy']:.1%}:")
    print(f"  {'action':9s} {'accuracy':>8s} {'TP':>4s} {'TN':>4s} {'FP':>4s} {'FN':>4s}")
    for action in ACTIONS:
        entry = material["phi_mat"][action]
        print(
            f"  {action:9s} {entry['accuracy']:8.1%} {entry['true_positive']:4d} "
            f"{entry['true_negative']:4d} {entry['false_positive']:4d} {entry['false_negative']:4d}"
        )
    wrong = [
        f"{name.split('/')[-1]} ({entry['material']} -> {entry['predicted']})"
        for name, entry in material["objects"].items()
        if entry["material"] in MATERIALS and entry["material"] != entry["predicted"]
    ]
    print("\nmisclassified materials:", ", ".join(wrong) or "none")


if __name__ == "__main__":
    main()
