"""The object catalogue: variety, materials, capabilities, and every object as a sound body."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from scipy.spatial.transform import Rotation

from scorers.errors import ConfigError
from sim.builders import MAX_PIECES
from sim.catalogue import default_catalogue, load_catalogue
from sim.geometry import build_geometry
from sim.materials import MATERIAL_NAMES, default_materials
from sim.world import World

CATALOGUE = default_catalogue()


def test_catalogue_is_large_and_uses_every_material():
    assert len(CATALOGUE) >= 40
    used = set().union(*(spec.materials for spec in CATALOGUE.values()))
    assert used == set(MATERIAL_NAMES)
    mains = {spec.material for spec in CATALOGUE.values()}
    assert mains == set(MATERIAL_NAMES)


def test_catalogue_has_the_variety_the_actions_need():
    kinds = {}
    for spec in CATALOGUE.values():
        kinds.setdefault(spec.kind, []).append(spec)
    stick_lengths = {round(float(s.dims["length"]), 2) for s in kinds["stick"]}
    assert len(stick_lengths) >= 4, stick_lengths  # sticks and handles of several lengths
    flat = [s for s in kinds["box"] if float(s.dims["size"][2]) <= 0.005]
    assert len(flat) >= 4  # flat plates, sheets, strips, cards
    coins = [s for s in kinds["disc"] if float(s.dims["radius"]) < 0.015]
    assert coins and len(kinds["disc"]) > len(coins)  # coins and larger discs
    assert len(kinds["bowl"]) >= 2 and len(kinds["cup"]) >= 3
    assert any(s.dims.get("closed") for s in kinds["cup"])  # cans
    assert len(kinds["toothed"]) >= 2 and kinds["rake"]  # combs and toothed pieces
    foam = [s for s in CATALOGUE.values() if s.material == "foam" and s.kind == "box"]
    assert len(foam) >= 4  # foam blocks, strips and sheets
    assert len(kinds["spatula"]) >= 3  # spatula-like blades
    distractors = [s for s in CATALOGUE.values() if "distractor" in s.roles]
    assert {s.kind for s in distractors} >= {"sphere", "box", "ring"}


def test_capabilities_where_real_objects_have_them():
    for name, spec in CATALOGUE.items():
        caps = spec.capabilities
        if spec.kind == "pliers":
            assert caps.grasp is not None and caps.grasp.opening > 0, name
        if spec.kind == "screwdriver":
            assert caps.pierce is not None, name
        if caps.pierce is None and caps.grasp is None:
            continue
        geometry = build_geometry(spec)
        # Capability points resolve to points on or near the object.
        for ref in [c.tip if hasattr(c, "tip") else c.jaw for c in (caps.pierce, caps.grasp) if c]:
            point = geometry.resolve(ref, name)
            low, high = geometry.aabb
            assert np.all(point >= low - 1e-6) and np.all(point <= high + 1e-6), name
    assert {"pliers", "tongs"} <= {n for n, s in CATALOGUE.items() if s.capabilities.grasp}
    magnets = [
        s
        for s in CATALOGUE.values()
        if isinstance(s.capabilities.magnets, tuple) and s.capabilities.magnets
    ]
    anywhere = [s for s in CATALOGUE.values() if s.capabilities.magnets == "anywhere"]
    assert len(magnets) >= 3 and len(anywhere) >= 5
    assert all(s.material == "metal" for s in anywhere)  # only steel is magnetic all over
    for spec in magnets:
        geometry = build_geometry(spec)
        for ref in spec.capabilities.magnets:
            distance, _ = geometry.signed_distance(geometry.resolve(ref, spec.name)[None])
            assert abs(distance[0]) < 0.02, spec.name


def test_every_object_builds_into_a_body_with_a_plausible_mass():
    materials = default_materials()
    print(f"\n{'object':22s} {'kind':11s} {'material':8s} {'mass g':>8s}  dimensions (m)")
    with World(camera_size=(32, 24)) as world:
        for name, spec in CATALOGUE.items():
            geometry = build_geometry(spec)
            assert 1 <= len(geometry.pieces) <= MAX_PIECES
            volume = sum(piece.volume() for piece in geometry.pieces)
            densities = [materials[m].density for m in spec.materials]
            assert min(densities) * volume <= geometry.mass * (1 + 1e-9)
            assert geometry.mass <= max(densities) * volume * (1 + 1e-9)
            assert 0.001 <= geometry.mass <= 1.5, name  # a coin to a hammer
            obj = world.add_object(spec, (0.5, 0.0))
            info = p.getDynamicsInfo(obj.body, -1, physicsClientId=world.client)
            assert info[0] == pytest.approx(geometry.mass), name
            assert np.all(np.asarray(info[2]) > 0), name
            assert info[1] == pytest.approx(materials[spec.material].lateral_friction), name
            print(
                f"{name:22s} {spec.kind:11s} {spec.material:8s} {geometry.mass * 1000:8.1f}  "
                f"{np.round(geometry.dimensions, 3)}"
            )
            world.reset()


def test_foam_is_light_and_soft_metal_heavy_and_stiff():
    materials = default_materials()
    foam, metal = materials["foam"], materials["metal"]
    assert (
        foam.density * 20 < metal.density and foam.contact_stiffness * 100 < metal.contact_stiffness
    )
    assert foam.pierceable and materials["paper"].pierceable
    assert not (metal.pierceable or materials["wood"].pierceable or materials["plastic"].pierceable)
    block = build_geometry(CATALOGUE["foam_block"])
    steel = build_geometry(CATALOGUE["steel_block"])
    per_volume = [g.mass / sum(pc.volume() for pc in g.pieces) for g in (block, steel)]
    assert per_volume[0] == pytest.approx(foam.density) and per_volume[1] == pytest.approx(
        metal.density
    )


def test_every_object_rests_stably_on_the_table():
    """Dropped at identity orientation, each object stays where it is put (object frames are
    declared so that identity is a stable resting pose)."""
    with World(camera_size=(32, 24)) as world:
        for name in CATALOGUE:
            obj = world.add_object(name, (0.5, 0.0))
            start = obj.pose()[0]
            world.step(120)
            position, quat = obj.pose()
            assert np.linalg.norm(position - start) < 0.01, name
            assert math.degrees(Rotation.from_quat(quat).magnitude()) < 5, name
            world.reset()


def test_mass_properties_match_closed_forms():
    stick = build_geometry(CATALOGUE["wooden_dowel_long"])
    r, length = float(CATALOGUE["wooden_dowel_long"].dims["radius"]), 0.40
    mass = default_materials()["wood"].density * math.pi * r * r * length
    assert stick.mass == pytest.approx(mass)
    # Axis along x: Ixx = m r^2 / 2, Iyy = Izz = m (3 r^2 + L^2) / 12.
    expected = np.diag(
        [mass * r * r / 2, mass * (3 * r * r + length**2) / 12, mass * (3 * r * r + length**2) / 12]
    )
    assert stick.inertia == pytest.approx(expected, rel=1e-6, abs=1e-12)
    hammer = build_geometry(CATALOGUE["claw_hammer"])
    head = hammer.resolve("head")
    assert hammer.com[0] > 0 and hammer.com[0] < head[0]  # between handle and head, near the head


def test_surface_points_lie_on_the_outer_surface():
    for name in ("plastic_cup", "screwdriver_long", "plastic_comb", "foam_ball", "claw_hammer"):
        geometry = build_geometry(CATALOGUE[name])
        points = geometry.surface_points(1000, seed=4)
        assert points.shape == (1000, 3)
        distance, _ = geometry.signed_distance(points)
        assert np.all(np.abs(distance) <= 1e-5), name  # on a piece, not inside another one
        assert np.array_equal(points, geometry.surface_points(1000, seed=4))
        assert not np.array_equal(points, geometry.surface_points(1000, seed=5))
        low, high = geometry.aabb
        assert low[2] == pytest.approx(0.0, abs=1e-9)  # object frame: bottom at z = 0
        assert (low[:2] + high[:2]) / 2 == pytest.approx([0.0, 0.0], abs=1e-9)


def test_bad_catalogue_entries_are_reported(tmp_path: Path):
    bad_material = tmp_path / "a.toml"
    bad_material.write_text('[[object]]\nname = "x"\nkind = "box"\nmaterial = "glass"\n')
    with pytest.raises(ConfigError, match="unknown material 'glass'"):
        load_catalogue(bad_material)
    duplicate = tmp_path / "b.toml"
    entry = '[[object]]\nname = "x"\nkind = "box"\nmaterial = "wood"\ndims = { size = [0.1, 0.1, 0.1] }\n'
    duplicate.write_text(entry + entry)
    with pytest.raises(ConfigError, match="declared twice"):
        load_catalogue(duplicate)
    missing = tmp_path / "c.toml"
    missing.write_text(
        '[[object]]\nname = "y"\nkind = "stick"\nmaterial = "wood"\ndims = { radius = 0.01 }\n'
    )
    spec = load_catalogue(missing)["y"]
    with pytest.raises(ConfigError, match=r"'y'.*dims.length missing"):
        build_geometry(spec)


def test_foam_gives_under_a_weight_and_wood_does_not():
    """Contact stiffness in action: a steel block sinks into foam, hardly into wood."""
    with World(camera_size=(32, 24)) as world:
        foam = world.add_object("foam_block", (0.4, -0.2))
        wood = world.add_object("wooden_board", (0.4, 0.2))
        on_foam = world.add_object("steel_block", (0.4, -0.2, foam.pose()[0][2] + 0.0505), name="a")
        on_wood = world.add_object("steel_block", (0.4, 0.2, wood.pose()[0][2] + 0.0125), name="b")
        world.settle(2.0)
        sink_foam = foam.pose()[0][2] + 0.05 - on_foam.pose()[0][2]
        sink_wood = wood.pose()[0][2] + 0.012 - on_wood.pose()[0][2]
        print(
            f"\nsteel block sinks {sink_foam * 1000:.2f} mm into foam, {sink_wood * 1000:.3f} mm into wood"
        )
        assert sink_foam > 0.0003 and sink_foam > 10 * abs(sink_wood)


def test_concave_objects_hold_a_bead():
    """Bowls, cups and trays are built of convex pieces yet stay hollow: a bead dropped into
    one comes to rest inside it, below its rim."""
    holders = [
        n
        for n, s in CATALOGUE.items()
        if s.kind in ("bowl", "cup", "bin") and not s.dims.get("closed")
    ]
    with World(camera_size=(32, 24)) as world:
        for name in holders:
            obj = world.add_object(name, (0.5, 0.0))
            inside = obj.to_world(obj.point("bottom")[None])[0] + [0.0, 0.0, 0.03]
            sphere = p.createCollisionShape(
                p.GEOM_SPHERE, radius=0.006, physicsClientId=world.client
            )
            bead = p.createMultiBody(0.002, sphere, -1, list(inside), physicsClientId=world.client)
            world.step(240)
            position = np.asarray(
                p.getBasePositionAndOrientation(bead, physicsClientId=world.client)[0]
            )
            local = obj.to_local(position[None])[0]
            assert np.all(np.abs(local[:2]) < obj.dimensions[:2] / 2), name
            assert 0.0 < local[2] < obj.dimensions[2], name
            world.reset()
    assert len(holders) >= 6
