"""The shape of a tree as plain data: one entry per node, parents before children.

For ``executive tree --json`` and for monitors that draw the tree (snapshots carry the
same fields): a stable id (the node's position in a depth-first walk), its name, its
behaviour class, its composite type ("sequence", "selector", "parallel", "decorator",
or None for a leaf), its parent's id and its children's ids.
"""

from __future__ import annotations

from typing import Any

import py_trees


def _node_type(node: py_trees.behaviour.Behaviour) -> str | None:
    if isinstance(node, py_trees.composites.Sequence):
        return "sequence"
    if isinstance(node, py_trees.composites.Selector):
        return "selector"
    if isinstance(node, py_trees.composites.Parallel):
        return "parallel"
    if isinstance(node, py_trees.decorators.Decorator):
        return "decorator"
    return None


def tree_structure(root: py_trees.behaviour.Behaviour) -> list[dict[str, Any]]:
    """Every node of the tree under ``root``, depth first (see the module docstring)."""
    nodes: list[dict[str, Any]] = []

    def visit(node: py_trees.behaviour.Behaviour, parent: int | None) -> int:
        index = len(nodes)
        entry: dict[str, Any] = {
            "id": index,
            "name": node.name,
            "behaviour": type(node).__name__,
            "type": _node_type(node),
            "parent": parent,
            "children": [],
        }
        nodes.append(entry)
        entry["children"] = [visit(child, index) for child in node.children]
        return index

    visit(root, None)
    return nodes
