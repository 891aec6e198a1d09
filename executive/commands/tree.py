"""``executive tree``: print the structure of the macgyver tree (no robot needed).

Unicode art by default, ``--ascii`` for plain terminals and logs, ``--dot`` for a
Graphviz graph (pipe it to ``dot -Tsvg``), ``--json`` for the nodes as data (id,
name, behaviour class, composite type, parent, children).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import py_trees
from rich.text import Text

from executive.output import Output
from executive.records import Observation
from executive.trees.macgyver import create_macgyver_tree
from executive.trees.structure import tree_structure
from scorers.actions import ACTIONS, check_action
from scorers.candidate import Candidate
from scorers.errors import ConfigError

NAME = "tree"
HELP = "print the structure of the macgyver behaviour tree"
EXAMPLES = [
    "executive tree",
    "executive tree --ascii",
    "executive tree --dot | dot -Tsvg > tree.svg",
    "executive tree --action scoop --max-attempts 5 --json",
]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``executive tree``."""
    style = parser.add_mutually_exclusive_group()
    style.add_argument("--ascii", action="store_true", help="plain ASCII art")
    style.add_argument("--dot", action="store_true", help="a Graphviz dot graph")
    parser.add_argument(
        "--action", default="squeegee", help=f"the action the tree is for: {', '.join(ACTIONS)}"
    )
    parser.add_argument(
        "--max-attempts", type=int, default=None, help="attempts before giving up (default: all)"
    )


def _display_only_ranker(
    *, action: str, observations: Sequence[Observation], strategy: str
) -> list[Candidate]:
    raise ConfigError("this tree was built for display only; it has no ranker")


def run(args: argparse.Namespace, out: Output) -> int:
    """Build the tree (display only) and print it in the chosen style."""
    action = check_action(args.action)
    if args.max_attempts is not None and args.max_attempts < 1:
        raise ConfigError(f"--max-attempts must be at least 1, got {args.max_attempts}")
    root = create_macgyver_tree(
        action=action, ranker=_display_only_ranker, max_attempts=args.max_attempts
    )
    if out.json_mode:
        out.json({"action": action, "nodes": tree_structure(root)})
    elif args.dot:
        graph = py_trees.display.dot_tree(root)
        graph.set_name(root.name)  # py_trees names every graph "pastafarianism"
        out.print(Text(graph.to_string()))
    elif args.ascii:
        out.print(Text(py_trees.display.ascii_tree(root)))
    else:
        out.print(Text(py_trees.display.unicode_tree(root)))
    return 0
