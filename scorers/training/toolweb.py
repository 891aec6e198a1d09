"""The ToolWeb dataset (``toolweb/<action>/<name>.ply``): its clouds and the held-out split.

Per action a seeded 20 % of its distinct clouds (at least 2) is the test set, listed in
the model cards. ToolWeb files 14 clouds twice (6 of them under both poke and rake):
identical clouds go to the same side, and a cloud filed under two actions is a positive
for both. Nothing held out (nor any augmentation of it) is trained on.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scorers.actions import ACTIONS
from scorers.errors import InputError
from scorers.training import sha256_file

TEST_FRACTION = 0.2
MIN_TEST_TOOLS = 2


@dataclass(frozen=True)
class Tool:
    """One ToolWeb cloud: its file relative to ``toolweb/`` and the action it is filed under.

    ``content`` is the file's sha256 and ``affords`` every action under which the same
    cloud is filed: ToolWeb holds 14 clouds twice, 6 of them under two actions (poke
    and rake), so such a cloud is a positive for both and never a negative for either.
    """

    file: str
    action: str
    path: Path
    content: str
    affords: frozenset[str]


def list_tools(data_root: Path) -> list[Tool]:
    """Every ``toolweb/<action>/*.ply`` for the known actions, sorted by action and file."""
    root = Path(data_root) / "toolweb"
    if not root.is_dir():
        raise InputError(f"{root}: ToolWeb folder not found (is --data the data folder?)")
    found = []
    for action in ACTIONS:
        paths = sorted((root / action).glob("*.ply"))
        if not paths:
            raise InputError(f"{root / action}: no .ply clouds for action {action!r}")
        found += [(action, path, sha256_file(path)) for path in paths]
    affords: dict[str, set[str]] = {}
    for action, _, content in found:
        affords.setdefault(content, set()).add(action)
    return [
        Tool(f"{action}/{path.name}", action, path, content, frozenset(affords[content]))
        for action, path, content in found
    ]


def primary_action(tool: Tool) -> str:
    """The first of ACTIONS the cloud affords (groups duplicates for the split)."""
    return next(action for action in ACTIONS if action in tool.affords)


def holdout_split(tools: list[Tool], seed: int) -> tuple[list[Tool], list[Tool]]:
    """Hold out a seeded TEST_FRACTION (at least MIN_TEST_TOOLS) of each action's clouds.

    Identical clouds are held out together (by content), so no test cloud is trained on.
    """
    rng = np.random.default_rng([seed, 7])
    held: set[str] = set()
    for action in ACTIONS:
        contents = list(dict.fromkeys(t.content for t in tools if primary_action(t) == action))
        count = max(MIN_TEST_TOOLS, int(round(TEST_FRACTION * len(contents))))
        held |= {contents[i] for i in rng.choice(len(contents), size=count, replace=False)}
    train = [t for t in tools if t.content not in held]
    test = [t for t in tools if t.content in held]
    return train, test


def unique_clouds(tools: list[Tool]) -> list[Tool]:
    """One tool per distinct cloud (the first filed), for whole-cloud features."""
    seen: dict[str, Tool] = {}
    for tool in tools:
        seen.setdefault(tool.content, tool)
    return list(seen.values())


def unique_parts(tools: list[Tool]) -> list[Tool]:
    """One tool per distinct (cloud, action): parts depend on the action (head side)."""
    seen: dict[tuple[str, str], Tool] = {}
    for tool in tools:
        seen.setdefault((tool.content, tool.action), tool)
    return list(seen.values())
