"""The construction benchmark: where the known-good (action part, handle) lands.

Every construction set is ranked in construction mode (Phi_cons = phi_shape +
phi_mat + phi_att, independent shape scoring, through ``rank_candidates``). The
ablations re-sort the same candidates by a subset of their terms:

- shape only, shape + material: attachment ignored, so every configuration is
  ranked, infeasible ones included;
- shape + attachment, shape + material + attachment (the full objective): candidates
  with no possible attachment (phi_att = -inf) are out, so a truth that cannot be
  attached is not completed;
- random: the truth's rank under 200 seeded random orders of all configurations.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from executive.bench.metrics import summarize_ranks
from executive.bench.parallel import WorkerState
from executive.bench.ranked import mean_seconds, ranked_set_record
from executive.bench.recorded import CONSTRUCTION, BenchSet
from scorers.candidate import Candidate

KIND = CONSTRUCTION
FULL = "shape + material + attachment"
CONDITIONS = ("shape only", "shape + attachment", "shape + material", FULL, "random")
# The paper's figures for the full objective.
PAPER = {FULL: {"completion": 96.67, "average_rank": 5.84, "hit5": 67.0, "rank_percent": 5.72}}


def condition_scores(ranking: list[Candidate]) -> dict[str, np.ndarray]:
    """Each deterministic condition's score of every candidate (-inf: left out)."""
    shape = np.array([c.terms["shape"] for c in ranking], dtype=np.float64)
    material = np.array([c.terms["material"] for c in ranking], dtype=np.float64)
    attachment = np.array(
        [-np.inf if c.terms["attachment"] is None else c.terms["attachment"] for c in ranking],
        dtype=np.float64,
    )
    return {
        "shape only": shape,
        "shape + attachment": shape + attachment,
        "shape + material": shape + material,
        FULL: np.array([c.score for c in ranking], dtype=np.float64),
    }


def evaluate(state: WorkerState, bench_set: BenchSet) -> dict[str, Any]:
    """Rank one set and the truth's rank under every condition."""
    ranking, record = ranked_set_record(
        state, bench_set, mode="construction", conditions=condition_scores, m=len(bench_set.truth)
    )
    return {**record, "n_feasible": sum(c.feasible for c in ranking)}


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Metrics per condition and per action, plus the mean seconds per set."""
    summary = summarize_ranks(records, CONDITIONS)
    summary["sets"] = len(records)
    summary["mean_seconds"] = mean_seconds(records)
    summary["mean_seconds_per_action"] = {
        action: mean_seconds([r for r in records if r["action"] == action])
        for action in summary["per_action"]
    }
    return summary
