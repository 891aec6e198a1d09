"""The simulator's actions: one module per action, its fixture, trajectory and hold together.

``sim/tasks/<action>.py`` holds everything the simulator knows of one action: the fixture that
is acted on and judges success (``sim.tasks.fixture.Fixture``), the trajectory a tool of a
measured geometry follows there, and how a constructed tool of the action holds its head; it
ends with the action's :class:`~sim.tasks.task.Task`. This registry gathers them: ``ACTIONS`` is
the list of the scorers' actions (``scorers.actions.ACTIONS``) the simulator can judge, in the
scorers' order, and every other list of simulated actions (the scenes', the run command's)
derives from it. To add an action, write its module and name its task in ``_TASKS``.
"""

from __future__ import annotations

import numpy as np

from scorers.actions import ACTIONS as SCORER_ACTIONS
from scorers.actions import check_action
from scorers.errors import InputError
from sim.tasks import flip, hit, rake, scoop, screw, squeegee
from sim.tasks.fixture import Fixture
from sim.tasks.task import Task
from sim.tool_geometry import ToolGeometry
from sim.wrist import Waypoint

_TASKS: tuple[Task, ...] = (hit.TASK, scoop.TASK, flip.TASK, screw.TASK, rake.TASK, squeegee.TASK)

_BY_ACTION: dict[str, Task] = {check_action(task.action): task for task in _TASKS}
#: The task of each action the simulator can judge, in the order of ``scorers.actions.ACTIONS``.
TASKS: dict[str, Task] = {
    action: _BY_ACTION[action] for action in SCORER_ACTIONS if action in _BY_ACTION
}
#: The actions the simulator can judge (scenes, fixtures, the run command).
ACTIONS: tuple[str, ...] = tuple(TASKS)


def task(action: str) -> Task:
    """The task of ``action``; InputError for an action the simulator cannot judge."""
    if action not in TASKS:
        raise InputError(
            f"the simulator has no task for action {action!r} (known: {', '.join(ACTIONS)})"
        )
    return TASKS[action]


def make_fixture(
    action: str,
    client: int,
    origin: np.ndarray,
    *,
    robot_base: np.ndarray,
    seed: int = 0,
) -> Fixture:
    """Build the fixture of ``action`` at ``origin``; InputError for an unknown action."""
    if action not in TASKS:
        known = ", ".join(sorted(TASKS))
        raise InputError(f"no fixture for action {action!r} (known: {known})")
    return TASKS[action].fixture(client, origin, robot_base=robot_base, seed=seed)


def plan_action(action: str, geometry: ToolGeometry, fixture: object) -> list[Waypoint]:
    """The trajectory of ``action`` for a tool of ``geometry`` at ``fixture``."""
    if action not in TASKS:
        raise InputError(f"no trajectory for action {action!r} (known: {', '.join(ACTIONS)})")
    return TASKS[action].plan(geometry, fixture)


__all__ = ["ACTIONS", "TASKS", "Fixture", "Task", "make_fixture", "plan_action", "task"]
