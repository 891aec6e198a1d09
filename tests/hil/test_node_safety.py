"""A device node's safety and resource bounds, over real zenoh sessions on loopback.

- closing a node while queries are in flight and its state is being published (the
  ``RuntimeError: Already borrowed`` CI once hit at teardown), repeated in a loop;
- what a node answers to oversized or malformed requests (typed errors, never silence),
  and that a burst of queries is served by a bounded number of threads, the rest
  refused with ``busy``;
- the controller lease: one executive at a time; the second gets ``lease_held``;
- the dead-man stop: a killed (SIGKILL) or frozen (SIGSTOP) executive's motion is
  cancelled and the arm stopped by the node.

Every wait is on an event (a reply, a liveliness token, a line a child process printed,
a counter of the mock device), bounded by a generous limit; nothing waits a guessed time.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
import pytest
import zenoh

from drivers.arm.mock import MockArm
from drivers.arm.protocol import ObjectRef
from drivers.arm.zenoh import ZenohArm
from drivers.errors import DeviceError
from drivers.jobs import Job
from drivers.zenoh_common.codec import (
    BULK_MAGIC,
    SCHEMA,
    DeviceKeys,
    ErrorReply,
    Request,
    decode_reply,
    encode_request,
)
from drivers.zenoh_common.node import DeviceNode
from drivers.zenoh_common.session import ZenohOptions, open_session
from tests import ports

pytestmark = pytest.mark.timeout(60)

ROBOT = "safety"


def wait_until(condition: Callable[[], bool], *, within: float, what: str) -> float:
    """Seconds until ``condition()`` held (fails after ``within``: a bound, not a guess)."""
    started = time.monotonic()
    while not condition():
        assert time.monotonic() - started < within, f"{what}: not reached within {within} s"
        time.sleep(0.002)
    return time.monotonic() - started


def settle(job: Job, *, within: float) -> float:
    """Poll ``job`` like a tick does until it is done; the seconds it took."""
    return wait_until(job.done, within=within, what=job.description)


def ref(name: str, n: int = 40) -> ObjectRef:
    points = np.random.default_rng(0).normal(size=(n, 3)) * 0.02
    return ObjectRef(name=name, centroid=tuple(points.mean(axis=0)), points=points)


@dataclass
class Sessions:
    """A node session listening on a free loopback port and client sessions dialling it."""

    endpoint: str
    node: zenoh.Session
    clients: list[zenoh.Session] = field(default_factory=list)
    closers: list[Callable[[], None]] = field(default_factory=list)

    def client(self) -> zenoh.Session:
        session = open_session(ZenohOptions(connect=(self.endpoint,), robot=ROBOT))
        self.clients.append(session)
        return session

    def close(self) -> None:
        for close in reversed(self.closers):
            close()
        for session in (*self.clients, self.node):
            if not session.is_closed():
                session.close()


@pytest.fixture
def sessions() -> Iterator[Sessions]:
    endpoint = ports.endpoint()
    node = open_session(ZenohOptions(listen=(endpoint,), robot=ROBOT))
    rig = Sessions(endpoint=endpoint, node=node)
    try:
        yield rig
    finally:
        rig.close()


# -- closing a node under load (issue 15, item 8) ------------------------------------------


def test_closing_a_node_while_queries_run_and_state_is_published_is_safe() -> None:
    """Close a node while 20 commands are in flight and its state thread publishes
    continuously (heartbeat 0: every 0.1 ms sample is sent); 25 rounds.

    Before the fix this raised within a few rounds: ``RuntimeError: Already borrowed``
    (the publisher undeclared while a worker's or the state thread's put() held it)
    or ``cannot join thread before it is started``."""
    failures: list[str] = []
    for round_number in range(25):
        endpoint = ports.endpoint()
        node_session = open_session(ZenohOptions(listen=(endpoint,), robot=ROBOT))
        client_session = open_session(ZenohOptions(connect=(endpoint,), robot=ROBOT))
        node = DeviceNode(
            node_session, MockArm(), robot=ROBOT, state_period=0.0001, heartbeat=0.0
        ).start()
        arm = ZenohArm(client_session, robot=ROBOT)
        try:
            arm.connect()
            jobs = [arm.move_home() for _ in range(20)]
            # Close once the first answers came back: workers are publishing state then.
            wait_until(lambda: any(j.done() for j in jobs), within=10, what="a first answer")
            try:
                node.close()
            except Exception as error:
                failures.append(f"round {round_number}: {type(error).__name__}: {error}")
        finally:
            arm.close()
            client_session.close()
            node.close()
            node_session.close()
    print(f"{25 - len(failures)} of 25 closes under load were clean")
    assert not failures, failures
