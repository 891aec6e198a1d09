"""Panda arm primitives: reach a pose, pick, lift, place and release, all simulated."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from sim.arm import DOWN, ArmError, PandaArm
from sim.world import World


def arm_in(world: World) -> PandaArm:
    return PandaArm(world.client, world.panda, time_step=world.time_step, step=world.step)


def body_position(world: World, body: int) -> np.ndarray:
    return np.asarray(p.getBasePositionAndOrientation(body, physicsClientId=world.client)[0])


def test_reaches_a_pose_within_tolerance() -> None:
    with World() as world:
        arm = arm_in(world)
        goal = np.array([0.45, 0.12, world.table_height + 0.25])
        started = world.sim_time
        result = arm.move_to(goal, DOWN)
        position, orientation = arm.ee_pose()
        print(result, position)
        assert result.reached
        assert np.linalg.norm(position - goal) < 0.005
        assert result.orientation_error < 0.05
        assert world.sim_time - started == pytest.approx(result.sim_seconds, abs=1e-6)


def test_motion_is_simulated_not_teleported() -> None:
    with World() as world:
        arm = arm_in(world)
        path: list[np.ndarray] = []
        stepper = arm._step

        def recording_step() -> None:
            stepper()
            path.append(arm.ee_pose()[0])

        arm._step = recording_step
        arm.move_to([0.5, -0.15, world.table_height + 0.2])
        jumps = np.linalg.norm(np.diff(np.array(path), axis=0), axis=1)
        print(f"{len(path)} steps, largest step {jumps.max() * 1000:.1f} mm")
        assert len(path) > 50
        assert jumps.max() < 0.02  # no step moves the hand more than 2 cm


def test_out_of_reach_raises_with_the_distance() -> None:
    with World() as world:
        arm = arm_in(world)
        with pytest.raises(ArmError, match="out of the Panda's reach"):
            arm.move_to([1.3, 0.0, world.table_height + 0.1], settle_steps=40)


def test_travel_height_clears_objects_on_the_way() -> None:
    with World() as world:
        arm = arm_in(world)
        cube = world.add_object("toy_cube", (0.45, 0.0))
        world.step(30)
        arm.move_to([0.3, 0.0, world.table_height + 0.1])
        height = arm.travel_height([0.6, 0.0, world.table_height + 0.05], clearance=0.05)
        cube_top = p.getAABB(cube.body, physicsClientId=world.client)[1][2]
        assert cube_top > world.table_height + 0.05
        print(f"travel height {height - world.table_height:.3f} m above the table")
        assert height >= cube_top + 0.05 - 1e-6


def test_pick_lift_place_release() -> None:
    with World() as world:
        arm = arm_in(world)
        block = world.add_object("steel_block", (0.5, 0.1))
        world.step(60)
        start = body_position(world, block.body)
        grasp = arm.pick(block.body)
        assert grasp.finger_gap > 0.015  # the fingers closed on the 25 mm block
        arm.lift(0.15)
        lifted = body_position(world, block.body)
        print("lifted by", lifted[2] - start[2])
        assert lifted[2] - start[2] > 0.12
        # Carry it and put it down elsewhere.
        arm.place([0.4, -0.15, world.table_height])
        assert arm.grasp is None
        world.step(120)
        placed = body_position(world, block.body)
        print("placed at", placed)
        assert np.linalg.norm(placed[:2] - [0.4, -0.15]) < 0.02
        assert placed[2] == pytest.approx(start[2], abs=0.005)  # resting on the table again


def test_release_lets_the_object_fall() -> None:
    with World() as world:
        arm = arm_in(world)
        block = world.add_object("wooden_block", (0.45, -0.1))
        world.step(60)
        rest = body_position(world, block.body)[2]
        arm.pick(block.body)
        arm.lift(0.12)
        assert arm.release() == block.body
        world.step(240)
        assert body_position(world, block.body)[2] == pytest.approx(rest, abs=0.01)


def test_pick_of_something_too_wide_fails_with_a_reason() -> None:
    with World() as world:
        arm = arm_in(world)
        board = world.add_object("cardboard_sheet", (0.45, 0.0))  # 20 x 15 cm, 3 mm thick
        world.step(30)
        with pytest.raises(ArmError, match="grasp on body"):
            # Grasping across the sheet's 15 cm: the fingers close on nothing.
            arm.pick(board.body, grasp_point=[0.45, 0.2, world.table_height + 0.02])


def test_reset_home_is_the_one_teleport() -> None:
    with World() as world:
        arm = arm_in(world)
        arm.move_to([0.5, 0.2, world.table_height + 0.2])
        arm.reset_home()
        assert arm.grasp is None
        assert arm.finger_gap() == pytest.approx(0.08, abs=1e-6)


def test_the_arm_picks_a_tool_and_hands_it_over_for_the_action() -> None:
    """With a held tool: the Panda picks the screwdriver by its handle, lifts it, and the
    validation takes it from the hand and turns the screw."""
    from sim.held_tool import HeldTool
    from sim.validate import validate_in_world

    with World() as world:
        arm = arm_in(world)
        driver = world.add_object("screwdriver_long", (0.35, -0.3))
        world.step(60)
        handle = driver.to_world(np.array([[0.04, 0.0, 0.015]]))[0]
        arm.pick(driver.body, grasp_point=handle)
        arm.lift(0.15)
        tip = driver.to_world(driver.point("tip")[None, :])[0]
        tool = HeldTool.from_bodies(world.client, [driver.body], working_end=tip)
        outcome = validate_in_world(world, tool, "screw", arm=arm)
        print(outcome)
        assert arm.grasp is None  # handed over
        assert outcome.success, outcome.reason
