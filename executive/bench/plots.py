"""PNG plots of a benchmark's summary: bars per action and overall, one per condition.

The paper's overall figures, where it gives them, are drawn as black marks on the
"overall" bars. Matplotlib runs headless (Agg backend).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402 - after choosing the backend
import numpy as np  # noqa: E402

# (metric key, axis label) of the panels of each bench.
PANELS = {
    "construction": (("hit5", "hits@5 (%)"), ("rank_percent", "rank % (lower is better)")),
    "substitution": (("hit1", "hit@1 (%)"), ("hit5", "hit@5 (%)")),
    "arbitration": (("correct", "% correct"), ("hit5", "hits@5 of the preferred (%)")),
}


def plot_summary(
    bench: str,
    summary: Mapping[str, Any],
    conditions: Sequence[str],
    paper: Mapping[str, Mapping[str, float]],
    path: Path,
) -> Path:
    """Write the bench's bar chart to ``path`` (PNG) and return it."""
    groups = [*summary["per_action"], "overall"]
    panels = PANELS[bench]
    figure, axes = plt.subplots(
        len(panels), 1, figsize=(max(6.0, 1.3 * len(groups) + 2), 3.2 * len(panels))
    )
    width = 0.8 / len(conditions)
    x = np.arange(len(groups))
    for axis, (key, label) in zip(np.atleast_1d(axes), panels, strict=True):
        for k, condition in enumerate(conditions):
            values = [_metric(summary, group, condition, key) for group in groups]
            offset = (k - (len(conditions) - 1) / 2) * width
            axis.bar(x + offset, values, width, label=condition)
            reference = paper.get(condition, {}).get(key)
            if reference is not None:
                overall = x[-1] + offset
                axis.hlines(reference, overall - width / 2, overall + width / 2, colors="black")
        axis.set_xticks(x, groups)
        axis.set_ylabel(label)
        axis.set_ylim(0, 105 if key != "rank_percent" else None)
        axis.grid(axis="y", alpha=0.3)
    handles, labels = np.atleast_1d(axes)[0].get_legend_handles_labels()
    figure.suptitle(f"{bench} benchmark ({summary['sets']} sets; black marks: the paper)")
    figure.legend(handles, labels, loc="lower center", ncol=len(conditions), fontsize="small")
    figure.tight_layout(rect=(0, 0.06, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, format="png", dpi=100)
    plt.close(figure)
    return path


def _metric(summary: Mapping[str, Any], group: str, condition: str, key: str) -> float:
    metrics = summary["overall"] if group == "overall" else summary["per_action"][group]
    value = metrics[condition].get(key)
    return 0.0 if value is None else float(value)
