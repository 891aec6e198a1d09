"""Scene generation: no overlap, within reach, a known-good construction, deterministic."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pybullet as p
import pytest

from scorers.errors import ConfigError, InputError
from sim.catalogue import default_catalogue
from sim.scenes import (
    ACTIONS,
    Construction,
    Scene,
    attachment_problem,
    check_rules,
    demo_names,
    demo_scene,
    make_scene,
    scene_rules,
)
from sim.world import TABLE_EXTENT, World

RULES = scene_rules()


def _distance_to_segment(points: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Distance of each (x, y) from the segment between the Panda's base axis and ``end``."""
    along = np.clip(points @ end / (end @ end), 0.0, 1.0)
    return np.linalg.norm(points - along[:, None] * end, axis=1)


def _check_built(scene: Scene) -> None:
    """Build ``scene`` and check the real bodies: apart, on the table, in reach, zone free."""
    layout = RULES.layout
    with World(camera_size=(32, 24)) as world:
        objects = scene.build(world)
        assert set(objects) == set(scene.object_names)
        for a, b in itertools.combinations(objects.values(), 2):
            contacts = p.getClosestPoints(
                a.body, b.body, layout.clearance / 2, physicsClientId=world.client
            )
            assert not contacts, f"{scene.name}: {a.name} and {b.name} closer than clearance/2"
        x0, x1, y0, y1 = scene.fixture_zone
        for obj in objects.values():
            points = obj.points_world(400)[:, :2]
            radius = np.linalg.norm(points, axis=1)
            assert radius.min() >= layout.reach_min - 0.005, obj.name
            assert radius.max() <= layout.reach_outer + 0.005, obj.name
            assert np.linalg.norm(obj.pose()[0][:2]) <= layout.reach_max + 0.005, obj.name
            assert points[:, 0].min() >= TABLE_EXTENT[0] and points[:, 0].max() <= TABLE_EXTENT[1]
            assert np.abs(points[:, 1]).max() <= TABLE_EXTENT[3]
            inside = (
                (points[:, 0] > x0)
                & (points[:, 0] < x1)
                & (points[:, 1] > y0)
                & (points[:, 1] < y1)
            )
            assert not inside.any(), f"{obj.name} is in the {scene.action} fixture zone"
            if scene.action in RULES.corridors:
                gap = _distance_to_segment(points, np.array([(x0 + x1) / 2, (y0 + y1) / 2]))
                assert gap.min() >= RULES.corridors[scene.action], (
                    f"{obj.name} stands in the {scene.action} approach corridor"
                )
            assert obj.pose()[0][2] == pytest.approx(world.table_height, abs=0.01), obj.name


def _check_constructions(scene: Scene) -> None:
    catalogue = default_catalogue()
    assert scene.constructions, f"{scene.name}: no known-good construction"
    for construction in scene.constructions:
        assert construction.action == scene.action
        assert {construction.part, construction.handle} <= set(scene.object_names)
        assert construction in RULES.constructions
        problem = attachment_problem(
            construction, catalogue[construction.part], catalogue[construction.handle]
        )
        assert problem is None


@pytest.mark.parametrize("action", ACTIONS)
def test_generated_scene_is_sound(action):
    scene = make_scene(action, n_objects=10, seed=1)
    print(f"\n{scene.name}: {', '.join(scene.object_names)}")
    print(f"  constructions: {[(c.part, c.handle, c.attachment) for c in scene.constructions]}")
    assert len(scene.object_names) == 10 and len(set(scene.object_names)) == 10
    _check_constructions(scene)
    _check_built(scene)


def test_layouts_never_overlap_over_many_seeds():
    """Footprint geometry checked without pybullet over many seeds (fast)."""
    from sim.geometry import build_geometry
    from sim.scenes import Footprints, approach_corridor, footprints_allowed

    for action in ACTIONS:
        for seed in range(6):
            scene = make_scene(action, 10, seed, substitute=seed % 2 == 0)
            _check_constructions(scene)
            prints = [
                Footprints.of(
                    build_geometry(default_catalogue()[pl.name]),
                    np.array([pl.x]),
                    np.array([pl.y]),
                    np.array([pl.yaw]),
                )
                for pl in scene.placements
            ]
            corridor = (
                approach_corridor(scene.fixture_zone, RULES.corridors[action])
                if action in RULES.corridors
                else None
            )
            for fp in prints:
                assert footprints_allowed(fp, RULES.layout, scene.fixture_zone, corridor)[0]
            for a, b in itertools.combinations(prints, 2):
                assert not a.overlaps(b, RULES.layout.clearance)[0, 0]


def test_scenes_are_deterministic_per_seed():
    assert make_scene("rake", 10, 7) == make_scene("rake", 10, 7)
    assert make_scene("rake", 10, 7) != make_scene("rake", 10, 8)
    assert make_scene("rake", 10, 7) != make_scene("hit", 10, 7)
    data = make_scene("rake", 10, 7).as_dict()
    assert json.loads(json.dumps(data)) == data and len(data["objects"]) == 10


def test_substitutes_only_when_asked():
    for action in ACTIONS:
        for seed in range(4):
            without = make_scene(action, 10, seed)
            assert not without.substitutes
            assert not any(
                f"substitute-{action}" in default_catalogue()[n].roles for n in without.object_names
            )
            with_one = make_scene(action, 10, seed, substitute=True)
            assert with_one.substitutes
            assert set(with_one.substitutes) <= set(RULES.substitutes[action])


def test_demo_scenes_exist_for_every_action():
    assert set(demo_names()) == {f"{action}-demo" for action in ACTIONS}
    for name in demo_names():
        scene = demo_scene(name)
        assert scene.name == name and f"{scene.action}-demo" == name
        _check_constructions(scene)
        assert demo_scene(name) == scene
    _check_built(demo_scene("squeegee-demo"))


def test_rules_agree_with_the_catalogue():
    assert check_rules(RULES, default_catalogue()) == []
    catalogue = default_catalogue()
    bad = [
        Construction("hit", "steel_block", "screwdriver_long", "pierce"),  # steel is not pierceable
        Construction("hit", "toy_cube", "pliers", "grasp"),  # too big for the jaws
        Construction("scoop", "plastic_cup", "wooden_dowel_long", "magnetic"),  # no magnets
        Construction("flip", "steel_plate", "wooden_dowel_long", "grasp"),  # a dowel cannot grasp
        Construction("flip", "steel_plate", "pliers", "glue"),
    ]
    for construction in bad:
        assert (
            attachment_problem(
                construction, catalogue[construction.part], catalogue[construction.handle]
            )
            is not None
        ), construction
    for action in ACTIONS:
        assert any(c.action == action for c in RULES.constructions)
        assert scene_rules().fixture_zones[action]


def test_corridors_keep_the_sliding_actions_path_free():
    """The actions that slide or drag a tool along the table keep its line to the Panda free;
    a corridor naming an unknown action or no width is refused with the file named."""
    assert {"flip", "scoop", "rake", "squeegee"} <= set(RULES.corridors)
    for action in RULES.corridors:
        _check_built(make_scene(action, 10, 8))


def test_bad_corridors_are_refused(tmp_path):
    from sim.scenes import SCENES_TOML, load_scene_rules

    text = SCENES_TOML.read_text()
    for bad, message in (
        ("juggle = 0.06", "approach_corridor.juggle: unknown action"),
        ('flip = "wide"', "approach_corridor.flip must be a half width"),
        ("flip = 0.0", "approach_corridor.flip must be a half width"),
    ):
        path = tmp_path / "scenes.toml"
        path.write_text(text.replace("flip = 0.06", bad, 1))
        with pytest.raises(ConfigError, match=message) as caught:
            load_scene_rules(path)
        assert str(path) in str(caught.value)


def test_bad_requests_are_refused():
    with pytest.raises(InputError, match="unknown action"):
        make_scene("juggle")
    with pytest.raises(InputError, match="at least 3"):
        make_scene("hit", 2, substitute=True)
    with pytest.raises(InputError, match="seed must be a non-negative integer, got -1"):
        make_scene("hit", 10, -1)
    with pytest.raises(InputError, match="unknown demo"):
        demo_scene("nope-demo")
