"""Loop decorators: run one subtree once per item of a blackboard sequence.

:class:`ItemLoop` writes the current item to a blackboard key and re-runs its child
for it; after the child ends, :meth:`ItemLoop.after_item` decides: go on with the next
item (RUNNING; py_trees re-initialises the child on the next tick because its status
is no longer RUNNING), or end the loop with a status. Unlike py_trees' ``ForEach``, the
child is never ticked when there is no item (an empty sequence, or one exhausted).

:class:`ForEachItem` goes on while the child succeeds (the scan loop: every object).
The ranking loop, which goes on while the child fails, is
:class:`executive.behaviours.try_in_order.TryInOrder`.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import py_trees
from py_trees.common import Status

from executive import blackboard as bb


class ItemLoop(py_trees.decorators.Decorator):
    """Base of the loops: item bookkeeping and a tick that skips the child when idle.

    - ``initialise()``: when ticked while not RUNNING: read the items, select the first.
    - ``update()``: after the child ticked: RUNNING while it runs; when it ended, ask
      :meth:`after_item`.
    - ``terminate(new_status)``: when the loop ends or is preempted: :meth:`interrupted`
      on INVALID with an item in progress.
    """

    def __init__(
        self, *, name: str, child: py_trees.behaviour.Behaviour, source: str, target: str
    ) -> None:
        super().__init__(name=name, child=child)
        self.source = source
        self.target = target
        self.board = bb.client(self, read=(source,), write=(target,))
        self.items: tuple[Any, ...] = ()
        self.index = -1

    @property
    def current(self) -> Any:
        """The item being worked on, or None."""
        return self.items[self.index] if 0 <= self.index < len(self.items) else None

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        """Like ``Decorator.tick``, but the child is ticked only when there is an item."""
        if self.status != Status.RUNNING:
            self.initialise()
        if self.current is not None:
            yield from self.decorated.tick()
        new_status = self.update()
        if new_status != Status.RUNNING:
            self.stop(new_status)
        self.status = new_status
        yield self

    def initialise(self) -> None:
        """Read the items and select the first."""
        items: Sequence[Any] = bb.get(self.board, self.source, ())
        self.items = tuple(items)
        self.index = -1
        self.next_item()

    def next_item(self) -> bool:
        """Select the next item and write it to ``target``; False when there is none."""
        self.index += 1
        item = self.current
        if item is None:
            return False
        self.board.set(self.target, item)
        self.started_item(item)
        return True

    def update(self) -> Status:
        """Poll the child for the current item; decide when it ends."""
        if self.current is None:
            return self.exhausted()
        child = self.decorated.status
        if child == Status.RUNNING:
            self.feedback_message = (
                f"{self.index + 1} of {len(self.items)}: {self.describe(self.current)}"
            )
            return Status.RUNNING
        return self.after_item(self.current, child)

    def terminate(self, new_status: Status) -> None:
        """On preemption (INVALID) with an item in progress, let the subclass record it."""
        if (
            new_status == Status.INVALID
            and self.current is not None
            and self.decorated.status == Status.RUNNING
        ):
            self.interrupted(self.current)

    # -- what subclasses provide ---------------------------------------------------------

    def describe(self, item: Any) -> str:
        """A short name of an item for feedback."""
        return str(getattr(item, "name", item))

    def started_item(self, item: Any) -> None:
        """Called when an item is selected (before the child runs for it)."""

    def after_item(self, item: Any, child: Status) -> Status:
        """The child ended with ``child`` for ``item``: RUNNING (next item) or the loop's end."""
        raise NotImplementedError

    def exhausted(self) -> Status:
        """No item left (or none at all): the loop's final status."""
        raise NotImplementedError

    def interrupted(self, item: Any) -> None:
        """The loop was preempted while its child worked on ``item``."""


class ForEachItem(ItemLoop):
    """Run the child for every item; FAILURE as soon as it fails, SUCCESS after the last."""

    def after_item(self, item: Any, child: Status) -> Status:
        """Success: go on with the next item (or succeed after the last); failure: fail."""
        if child == Status.FAILURE:
            self.feedback_message = f"failed on {self.describe(item)}"
            return Status.FAILURE
        if self.next_item():
            self.feedback_message = (
                f"{self.index + 1} of {len(self.items)}: {self.describe(self.current)}"
            )
            return Status.RUNNING
        return self.exhausted()

    def exhausted(self) -> Status:
        """Every item done."""
        self.feedback_message = f"done: {len(self.items)} items"
        return Status.SUCCESS
