"""The simulator's action registry (sim.tasks) is the one list of simulated actions."""

from __future__ import annotations

import subprocess
import sys

import pytest

from executive.assembly import RUN_ACTIONS
from scorers.actions import ACTIONS as SCORER_ACTIONS
from scorers.actions import CONSTRUCTION_ACTIONS
from scorers.errors import InputError
from sim import scenes
from sim.tasks import ACTIONS, task_for


def test_the_simulator_judges_the_scorers_construction_actions_in_their_order() -> None:
    print(ACTIONS)
    assert set(ACTIONS) <= set(SCORER_ACTIONS)
    assert ACTIONS == CONSTRUCTION_ACTIONS  # scorers cannot import sim: the two must agree
    assert [SCORER_ACTIONS.index(a) for a in ACTIONS] == sorted(
        SCORER_ACTIONS.index(a) for a in ACTIONS
    )


def test_scenes_and_runs_take_their_actions_from_the_registry() -> None:
    assert scenes.ACTIONS is ACTIONS
    assert RUN_ACTIONS is ACTIONS


def test_each_task_names_its_fixture_plan_and_hold() -> None:
    tasks = {action: task_for(action) for action in ACTIONS}
    for action, entry in tasks.items():
        print(action, entry)
        assert entry.action == action == entry.fixture.action
        assert entry.plan.__name__ == f"plan_{action}"
    assert {a for a, t in tasks.items() if t.head_across_handle} == {"hit", "rake", "squeegee"}
    assert {a for a, t in tasks.items() if t.joined_under_rim} == {"scoop"}


def test_naming_the_actions_loads_no_pybullet() -> None:
    """The command line's choices come from the registry: pybullet would print to stderr."""
    code = "import sys, executive.assembly; print('pybullet' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.stdout.strip() == "False", result.stderr


def test_an_action_without_a_fixture_is_an_input_error() -> None:
    with pytest.raises(InputError, match="cut"):
        task_for("cut")
