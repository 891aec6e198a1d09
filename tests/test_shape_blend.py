"""Sim-domain part scorers beside the ToolWeb part classifiers: constructions take the
mean of the two independent shape terms, only where the ToolWeb classifier is trusted."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from scorers.ranking import rank_candidates
from tests.test_ranking import MAGNETS, fake_models, scene

P_PART = {"block": 0.9, "stick": 0.2, "lid": 0.5}
P_HANDLE = {"block": 0.1, "stick": 0.9, "lid": 0.3}


class FakeToolwebParts:
    """p_part 0.4 and p_handle 0.5 for every object; trusted as told."""

    def __init__(self, trusted: bool) -> None:
        self._trusted = trusted
        self.calls = 0

    def trusted(self, action: str) -> bool:
        return self._trusted

    def p_part(self, esf: np.ndarray, action: str) -> np.ndarray:
        self.calls += 1
        assert esf.shape[1] == 640, "the ToolWeb classifiers see the ESF part only"
        return np.full(len(esf), 0.4)

    def p_handle(self, esf: np.ndarray, action: str | None = None) -> np.ndarray:
        self.calls += 1
        return np.full(len(esf), 0.5)


def _ranking(toolweb: FakeToolwebParts | None):
    objects, features = scene(MAGNETS)
    # A sim-style descriptor: the ESF then three extents.
    features = {name: np.concatenate([row, [0.1, 0.05, 0.02]]) for name, row in features.items()}
    models = replace(fake_models(), toolweb_parts=toolweb)
    return rank_candidates("hit", objects, mode="construction", models=models, features=features)


def test_trusted_toolweb_parts_are_averaged_in():
    toolweb = FakeToolwebParts(trusted=True)
    for candidate in _ranking(toolweb):
        part, handle = candidate.objects
        expected = 0.5 * (P_PART[part] * P_HANDLE[handle] + 0.4 * 0.5)
        assert candidate.terms["shape"] == pytest.approx(expected)
    assert toolweb.calls == 2, "one batch per classifier"


@pytest.mark.parametrize("toolweb", [None, FakeToolwebParts(trusted=False)])
def test_without_trusted_toolweb_parts_the_sim_term_stands_alone(toolweb):
    for candidate in _ranking(toolweb):
        part, handle = candidate.objects
        assert candidate.terms["shape"] == pytest.approx(P_PART[part] * P_HANDLE[handle])
