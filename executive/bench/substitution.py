"""The substitution benchmark: where the object known to work as a substitute lands.

Every substitution set is ranked in substitution mode (Phi_subs = phi'_shape +
phi_mat, through ``rank_candidates``); the ablations re-sort the same candidates by
their shape term alone or their material term alone; random is the truth's rank
under 200 seeded random orders (its expectation with 10 objects: hit@1 10 %, hit@5
50 %, average rank 5.5).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from executive.bench.metrics import summarize_ranks
from executive.bench.parallel import WorkerState
from executive.bench.ranked import mean_seconds, ranked_set_record
from executive.bench.recorded import SUBSTITUTION, BenchSet
from scorers.candidate import Candidate

KIND = SUBSTITUTION
COMBINED = "shape + material"
CONDITIONS = ("shape only", "material only", COMBINED, "random")
# The paper's figures: hit@1 %, hit@5 %, average rank.
PAPER = {
    COMBINED: {"hit1": 53.0, "hit5": 86.0, "average_rank": 2.0},
    "shape only": {"hit1": 28.0, "hit5": 67.0},
    "material only": {"hit1": 22.0, "hit5": 58.0},
    "random": {"hit1": 5.0, "hit5": 14.0},
}


def condition_scores(ranking: list[Candidate]) -> dict[str, np.ndarray]:
    """Each deterministic condition's score of every substitute."""
    return {
        "shape only": np.array([c.terms["shape"] for c in ranking], dtype=np.float64),
        "material only": np.array([c.terms["material"] for c in ranking], dtype=np.float64),
        COMBINED: np.array([c.score for c in ranking], dtype=np.float64),
    }


def evaluate(state: WorkerState, bench_set: BenchSet) -> dict[str, Any]:
    """Rank one set's objects as substitutes and the truth's rank under every condition."""
    _, record = ranked_set_record(
        state, bench_set, mode="substitution", conditions=condition_scores
    )
    return record


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """hit@1, hit@5 and average rank per condition and per action."""
    summary = summarize_ranks(records, CONDITIONS)
    summary["sets"] = len(records)
    summary["mean_seconds"] = mean_seconds(records)
    return summary
