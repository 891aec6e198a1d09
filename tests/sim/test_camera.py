"""The simulated RGB-D camera: intrinsics from the projection, metric depth, deprojection."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from sim.camera import Camera, intrinsics_from_projection, linearise_depth, look_at_pose
from sim.world import TABLE_HEIGHT, World, yaw_quaternion

WIDTH, HEIGHT = 320, 240


@pytest.fixture(scope="module")
def scene():
    """A world with a known box, captured once."""
    with World(camera_size=(WIDTH, HEIGHT)) as world:
        box = world.add_object("toy_cube", (0.55, -0.12), yaw_quaternion(0.4))
        world.settle()
        yield world, box, world.camera.capture()


def test_intrinsics_follow_from_the_projection():
    fov = 55.0
    projection = p.computeProjectionMatrixFOV(fov, WIDTH / HEIGHT, 0.05, 3.0)
    k = intrinsics_from_projection(projection, WIDTH, HEIGHT)
    focal = HEIGHT / 2 / math.tan(math.radians(fov) / 2)
    assert k.fx == pytest.approx(focal, rel=1e-5) and k.fy == pytest.approx(focal, rel=1e-5)
    assert (k.cx, k.cy) == pytest.approx(((WIDTH - 1) / 2, (HEIGHT - 1) / 2))
    assert k.matrix[0, 0] == k.fx and k.matrix[1, 2] == k.cy


def test_depth_buffer_linearises_to_metres():
    near, far = 0.1, 4.0
    z = np.array([0.1, 0.5, 1.0, 3.9])
    buffer = (far + near - 2 * near * far / z) / (far - near) * 0.5 + 0.5  # OpenGL depth
    assert linearise_depth(buffer, near, far) == pytest.approx(z, rel=1e-5)
    assert np.isnan(linearise_depth(np.array([1.0]), near, far)[0])


def test_pose_is_a_rigid_transform_looking_at_the_target():
    pose = look_at_pose((1.0, 0.0, 1.5), (0.5, 0.0, 0.6))
    rotation = pose[:3, :3]
    assert rotation.T @ rotation == pytest.approx(np.eye(3), abs=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    forward = np.array([-0.5, 0.0, -0.9]) / np.linalg.norm([-0.5, 0.0, -0.9])
    assert rotation[:, 2] == pytest.approx(forward)
    assert rotation[:, 1][2] < 0  # image down points (partly) down in the world


def test_capture_shapes_and_types(scene):
    _, _, frame = scene
    assert frame.rgb.shape == (HEIGHT, WIDTH, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.shape == (HEIGHT, WIDTH) and frame.depth.dtype == np.float32
    assert frame.segmentation.shape == (HEIGHT, WIDTH)
    assert frame.pose.shape == (4, 4)
    assert np.nanmin(frame.depth) > 0.05 and np.nanmax(frame.depth) < 3.0


def test_deprojected_box_lands_on_the_box(scene):
    world, box, frame = scene
    points = frame.points(frame.body_mask(box.body))
    assert len(points) > 100
    distance = np.array([box.distance_to(point)[0] for point in points])
    print(
        f"\nbox points: {len(points)}, distance to the true surface mean "
        f"{np.abs(distance).mean() * 1000:.2f} mm, max {np.abs(distance).max() * 1000:.2f} mm"
    )
    assert np.abs(distance).mean() < 0.003 and np.abs(distance).max() < 0.006
    top = points[points[:, 2] > points[:, 2].max() - 0.002]
    centre, _ = box.pose()
    assert top[:, 2].mean() == pytest.approx(centre[2] + box.dimensions[2], abs=0.003)
    assert top[:, :2].mean(axis=0) == pytest.approx(centre[:2], abs=0.006)
    table = frame.points(frame.body_mask(world.table))
    assert table[:, 2].mean() == pytest.approx(TABLE_HEIGHT, abs=0.003)


def test_a_known_point_projects_onto_its_pixel(scene):
    _, box, frame = scene
    centre, _ = box.pose()
    top = np.append(centre + [0, 0, box.dimensions[2]], 1.0)
    camera_point = np.linalg.inv(frame.pose) @ top
    k = frame.intrinsics
    u = k.fx * camera_point[0] / camera_point[2] + k.cx
    v = k.fy * camera_point[1] / camera_point[2] + k.cy
    assert frame.segmentation[round(v), round(u)] == box.body
    assert frame.depth[round(v), round(u)] == pytest.approx(camera_point[2], abs=0.003)


def test_camera_frame_points_match_world_points(scene):
    _, box, frame = scene
    mask = frame.body_mask(box.body)
    world_points = frame.points(mask)
    camera_points = frame.points(mask, frame="camera")
    assert camera_points @ frame.pose[:3, :3].T + frame.pose[:3, 3] == pytest.approx(world_points)


def test_bad_camera_settings_are_refused():
    from scorers.errors import ConfigError

    with World(camera_size=(32, 24)) as world, pytest.raises(ConfigError):
        Camera(world.client, eye=(0, 0, 1), target=(0, 0, 0), up=(0, 0, 1))


def test_the_camera_sees_every_object_of_a_scene():
    from sim.scenes import demo_scene

    with World(camera_size=(640, 480)) as world:
        objects = demo_scene("screw-demo").build(world)
        frame = world.camera.capture()
        pixels = {name: int(frame.body_mask(obj.body).sum()) for name, obj in objects.items()}
        print(f"\npixels per object: {pixels}")
        assert min(pixels.values()) >= 20
