"""Arbitration between substitution and construction: one score per candidate.

Three strategies (the paper's):

- ``direct`` (Psi_obj, the default and the paper's best): substitutes score
  Phi_subs, constructions Phi_cons (independent shape scoring);
- ``rule`` (Psi_rule): substitutes whose objective exceeds 1 score 10, constructions
  whose objective exceeds 1 score 0, everything else -inf: substitution is always
  preferred when it looks good enough;
- ``substitution`` (Psi_subs): constructions are scored like substitutes, by the joint
  shape score of their composite cloud: Phi_subs(T) + phi_att(T).

The candidates' objectives are computed in :mod:`scorers.ranking`; this module only
says which objective each strategy uses and how it becomes the ranking score.
"""

from __future__ import annotations

import numpy as np

from scorers.choices import Choice

RULE_THRESHOLD = 1.0
RULE_SUBSTITUTE_SCORE = 10.0
RULE_CONSTRUCTION_SCORE = 0.0


class Strategy(Choice):
    """Arbitration strategy, by its CLI name."""

    DIRECT = "direct"
    RULE = "rule"
    SUBSTITUTION = "substitution"

    @property
    def joint_constructions(self) -> bool:
        """Whether constructions are scored on the joint shape of their composite."""
        return self is Strategy.SUBSTITUTION


def psi_obj(objective: np.ndarray) -> np.ndarray:
    """Direct comparison: the objective itself (Phi_subs or Phi_cons)."""
    return np.asarray(objective, dtype=np.float64).copy()


def psi_subs(objective: np.ndarray) -> np.ndarray:
    """Substitution-based: the objective, with constructions' objective the joint one."""
    return np.asarray(objective, dtype=np.float64).copy()


def psi_rule(objective: np.ndarray, is_substitute: np.ndarray) -> np.ndarray:
    """Rule-based: 10 for substitutes with objective > 1, 0 for such constructions, else -inf."""
    objective = np.asarray(objective, dtype=np.float64)
    is_substitute = np.asarray(is_substitute, dtype=bool)
    passes = objective > RULE_THRESHOLD
    scores = np.full(objective.shape, -np.inf)
    scores[passes & is_substitute] = RULE_SUBSTITUTE_SCORE
    scores[passes & ~is_substitute] = RULE_CONSTRUCTION_SCORE
    return scores


def arbitrate(strategy: Strategy, objective: np.ndarray, is_substitute: np.ndarray) -> np.ndarray:
    """Ranking scores of candidates under ``strategy`` (their objectives already chosen)."""
    if strategy is Strategy.RULE:
        return psi_rule(objective, is_substitute)
    if strategy is Strategy.SUBSTITUTION:
        return psi_subs(objective)
    return psi_obj(objective)
