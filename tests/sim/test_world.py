"""The simulated workspace: own physics client, Panda and table, determinism, reset."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from scorers.errors import ConfigError
from sim.world import (
    PANDA_ARM_JOINTS,
    PANDA_READY,
    TABLE_EXTENT,
    TABLE_HEIGHT,
    World,
    yaw_quaternion,
)


@pytest.fixture
def world():
    with World(camera_size=(64, 48)) as w:
        yield w


def _poses(world: World) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    return {name: obj.pose() for name, obj in world.objects.items()}


def test_world_has_table_panda_camera_and_probe(world):
    assert p.getNumJoints(world.panda, physicsClientId=world.client) == 12
    base_low, _ = p.getAABB(world.panda, -1, physicsClientId=world.client)
    assert base_low[2] == pytest.approx(TABLE_HEIGHT, abs=0.005)  # base link on the pedestal
    low, high = p.getAABB(world.table, physicsClientId=world.client)
    assert high[2] == pytest.approx(TABLE_HEIGHT, abs=1e-3)
    assert (low[0], high[0], low[1], high[1]) == pytest.approx(TABLE_EXTENT, abs=1e-3)
    joints = world.panda_joint_positions()
    assert joints[:7] == pytest.approx(PANDA_READY, abs=1e-6)
    world.step(240)  # the arm holds its posture under gravity
    assert world.panda_joint_positions()[:7] == pytest.approx(PANDA_READY, abs=0.01)
    probe = world.probe_position()
    assert TABLE_EXTENT[0] < probe[0] < TABLE_EXTENT[1] and probe[2] > TABLE_HEIGHT + 0.2
    assert world.camera.pose.shape == (4, 4)


def test_worlds_are_independent():
    with World(camera_size=(64, 48)) as first, World(camera_size=(64, 48)) as second:
        assert first.client != second.client
        ball = first.add_object("plastic_ball", (0.5, 0.0, TABLE_HEIGHT + 0.3))
        second.add_object("toy_cube", (0.5, 0.0))
        start = ball.pose()[0]
        second.step(120)  # stepping one world must not move the other
        assert np.array_equal(ball.pose()[0], start)
        first.step(120)
        assert ball.pose()[0][2] < start[2] - 0.1
        assert p.getNumBodies(physicsClientId=first.client) == p.getNumBodies(
            physicsClientId=second.client
        )


def _run(seed: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    with World(seed=seed, camera_size=(64, 48)) as world:
        world.add_object("wooden_ball", (0.45, 0.1, TABLE_HEIGHT + 0.15))
        world.add_object("plastic_cup", (0.45, 0.1))
        world.add_object("steel_block", (0.5, -0.2, TABLE_HEIGHT + 0.2), yaw_quaternion(0.7))
        world.step(360)
        return _poses(world)


def test_same_seed_same_physics():
    first, second = _run(3), _run(3)
    for name in first:
        assert np.array_equal(first[name][0], second[name][0]), name
        assert np.array_equal(first[name][1], second[name][1]), name


def test_reset_restores_workspace_without_rebuilding(world):
    block = world.add_object("steel_block", (0.5, 0.0))
    world.add_object("plastic_bowl", (0.4, -0.2))
    world.settle()
    world.save()
    saved = _poses(world)
    saved_joints = world.panda_joint_positions()
    bodies = p.getNumBodies(physicsClientId=world.client)

    # An attempt: push the block, add an object, attach with a constraint, move the arm.
    p.resetBaseVelocity(block.body, [0.5, 0.2, 0.0], [0, 0, 3.0], physicsClientId=world.client)
    extra = world.add_object("foam_ball", (0.6, 0.2))
    p.createConstraint(
        block.body,
        -1,
        extra.body,
        -1,
        p.JOINT_FIXED,
        [0, 0, 0],
        [0, 0, 0.05],
        [0, 0, 0],
        physicsClientId=world.client,
    )
    world.hold_panda(joints=(*np.add(PANDA_READY, 0.3), 0.0, 0.0))
    world.step(240)
    assert np.linalg.norm(block.pose()[0] - saved["steel_block"][0]) > 0.05

    world.reset()
    assert set(world.objects) == {"steel_block", "plastic_bowl"}
    assert p.getNumBodies(physicsClientId=world.client) == bodies
    assert p.getNumConstraints(physicsClientId=world.client) == 0
    for name, (position, quat) in _poses(world).items():
        assert position == pytest.approx(saved[name][0], abs=1e-9)
        assert quat == pytest.approx(saved[name][1], abs=1e-9)
    assert world.panda_joint_positions() == pytest.approx(saved_joints, abs=1e-9)
    world.step(120)  # and the arm is commanded to hold the saved posture again
    assert world.panda_joint_positions()[:7] == pytest.approx(saved_joints[:7], abs=0.01)
    world.reset()  # resetting twice is fine
    assert block.pose()[0] == pytest.approx(saved["steel_block"][0], abs=1e-9)


def test_reset_cannot_bring_back_removed_bodies(world):
    world.add_object("toy_cube", (0.5, 0.0))
    world.save()
    world.remove_object("toy_cube")
    with pytest.raises(ConfigError, match="removed since the save"):
        world.reset()


def test_objects_rest_on_the_table(world):
    cup = world.add_object("plastic_mug", (0.5, 0.1), yaw_quaternion(1.0))
    low, _ = p.getAABB(cup.body, physicsClientId=world.client)
    assert low[2] == pytest.approx(TABLE_HEIGHT, abs=1.5e-3)
    with pytest.raises(ConfigError, match="already in the world"):
        world.add_object("plastic_mug", (0.3, 0.1))
    assert world.object_by_body(cup.body) is cup
    assert world.object_by_body(world.table) is None


def test_arm_joint_indices_are_revolute(world):
    for joint in PANDA_ARM_JOINTS:
        info = p.getJointInfo(world.panda, joint, physicsClientId=world.client)
        assert info[2] == p.JOINT_REVOLUTE


@pytest.mark.parametrize(
    ("action", "seed", "creeper"),
    [("scoop", 4, "steel_bowl_small"), ("flip", 8, "steel_spoon"), ("squeegee", 6, "soda_can")],
)
def test_a_built_scene_stays_at_rest(action, seed, creeper):
    """On their 1 mm floor discs these objects crept 14-20 mm in 2.5 s on the table and never
    settled (the dock planned for one then missed it); now nothing moves 0.5 mm."""
    from sim.scenes import make_scene

    with World(camera_size=(64, 48)) as world:
        make_scene(action, 10, seed).build(world)
        assert creeper in world.objects
        before = {name: obj.pose()[0] for name, obj in world.objects.items()}
        world.step(round(2.5 / world.time_step))
        moved = {
            n: float(np.linalg.norm(o.pose()[0] - before[n])) for n, o in world.objects.items()
        }
        print({n: f"{d * 1000:.2f} mm" for n, d in moved.items()})
        assert max(moved.values()) < 5e-4
