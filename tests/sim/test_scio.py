"""The simulated SCiO: real spectra of the probed material, realistic variation, errors on nothing."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from scorers.errors import MacgyverError
from scorers.io.scio import read_scio_csv
from sim.scio import PROBE_RANGE, ScanError, SimScio, material_library
from sim.world import PANDA_ARM_JOINTS, TABLE_HEIGHT, World

pytestmark = pytest.mark.data


@pytest.fixture
def world(data_dir):
    with World(camera_size=(32, 24)) as w:
        w.add_object("foam_block", (0.45, -0.2))
        w.add_object("sponge", (0.45, 0.2))
        w.add_object("steel_plate", (0.6, 0.0))
        w.add_object("screwdriver_long", (0.35, 0.0))
        yield w


def test_scan_returns_331_finite_values(world):
    scio = SimScio(world, seed=0)
    spectrum = scio.scan_object("foam_block")
    assert spectrum.shape == (331,) and spectrum.dtype == np.float64
    assert np.all(np.isfinite(spectrum)) and np.all(spectrum > 0)
    assert scio.wavelengths[0] == 740 and scio.wavelengths[-1] == 1070


def test_scans_vary_from_scan_to_scan_like_real_repeats(world, data_dir):
    scio = SimScio(world, seed=1)
    scans = np.stack([scio.scan_object("steel_plate") for _ in range(30)])
    assert len({scan.tobytes() for scan in scans}) == 30
    variation = material_library(data_dir).variation
    print(
        f"\nmeasured variation: log-gain std {variation.log_gain_std:.4f}, tilt std "
        f"{variation.tilt_std:.4f}, white std {variation.white_std:.2e}"
    )
    assert 0.0 < variation.log_gain_std < 1.0 and 0.0 < variation.white_std < 0.01
    # Real repeated scans of one object: their relative spread of brightness is of the same
    # size as the simulated scans' spread around their base scans.
    real = read_scio_csv(data_dir / "scio/everyday_objects.csv").by_object()
    real_spread = np.median(
        [np.std(np.log([s.spectrum.mean() for s in group])) for group in real.values()]
    )
    paper = SimScio(world, seed=2)  # one real paper scan: all variation is simulated
    simulated = np.std(np.log([paper.spectrum_of("paper").mean() for _ in range(200)]))
    assert 0.5 * real_spread < simulated < 2.0 * real_spread


def test_spectra_depend_on_material_only(world):
    # Same seed, two different foam objects: the same spectra.
    foam_block = SimScio(world, seed=5)
    sponge = SimScio(world, seed=5)
    for _ in range(5):
        assert np.array_equal(foam_block.scan_object("foam_block"), sponge.scan_object("sponge"))
    # Same seed, different material: different spectra.
    assert not np.array_equal(
        SimScio(world, seed=5).scan_object("steel_plate"),
        SimScio(world, seed=5).scan_object("foam_block"),
    )


def test_spectra_come_from_real_scans_of_the_material(world, data_dir):
    """The average simulated scan of a material is nearest the average real scan of it."""
    library = material_library(data_dir)
    real_means = {
        material: np.mean(
            [np.mean([s.spectrum for s in scans], axis=0) for scans in objects], axis=0
        )
        for material, objects in library.scans.items()
    }
    scio = SimScio(world, seed=9)
    for material in library.scans:
        simulated = np.mean([scio.spectrum_of(material) for _ in range(300)], axis=0)
        distances = {m: float(np.abs(simulated - mean).mean()) for m, mean in real_means.items()}
        print(
            f"\n{material}: mean |sim - real| per material "
            + ", ".join(f"{m} {d:.3f}" for m, d in distances.items())
        )
        assert min(distances, key=distances.get) == material


def test_scan_reads_the_probed_piece(world):
    scio = SimScio(world, seed=0)
    screwdriver = world.objects["screwdriver_long"]
    assert scio.material_at(screwdriver.to_world(screwdriver.point("tip")[None])[0]) == "metal"
    assert (
        scio.material_at(screwdriver.to_world(screwdriver.point("handle_end")[None])[0])
        == "plastic"
    )
    top = world.objects["steel_plate"].to_world(np.array([[0.0, 0.0, 0.003 + PROBE_RANGE / 2]]))[0]
    assert scio.material_at(top) == "metal"  # near enough


def test_scan_of_nothing_is_an_error(world):
    scio = SimScio(world, seed=0)
    assert issubclass(ScanError, MacgyverError)
    with pytest.raises(ScanError, match="no object within"):
        scio.scan()  # the probe on the hand in its ready pose: in the air
    with pytest.raises(ScanError):
        scio.scan_at((0.9, 0.5, TABLE_HEIGHT))  # bare table
    plate = world.objects["steel_plate"]
    above = plate.to_world(np.array([[0.0, 0.0, 0.003 + 2 * PROBE_RANGE]]))[0]
    with pytest.raises(ScanError):
        scio.scan_at(above)  # too far above the plate
    with pytest.raises(ScanError, match="no object 'teapot'"):
        scio.scan_object("teapot")


def test_scan_at_the_probe_on_the_hand(world):
    """Bring the hand's probe onto the plate (joint reset: IK only) and scan it there."""
    scio = SimScio(world, seed=0)
    plate = world.objects["steel_plate"]
    target = plate.to_world(np.array([[0.0, 0.0, 0.003]]))[0]
    for _ in range(20):
        hand = p.getLinkState(
            world.panda,
            world.probe_link,
            computeForwardKinematics=True,
            physicsClientId=world.client,
        )
        offset = np.asarray(p.getMatrixFromQuaternion(hand[5])).reshape(3, 3) @ world.probe_offset
        joints = p.calculateInverseKinematics(
            world.panda,
            world.probe_link,
            list(target - offset),
            hand[5],
            physicsClientId=world.client,
        )
        for joint, angle in zip(PANDA_ARM_JOINTS, joints[:7], strict=True):
            p.resetJointState(world.panda, joint, angle, physicsClientId=world.client)
    assert np.linalg.norm(world.probe_position() - target) < PROBE_RANGE
    assert scio.scan().shape == (331,)


def test_same_seed_same_scans(world):
    first = [SimScio(world, seed=3).scan_object("sponge") for _ in range(2)]
    assert np.array_equal(first[0], first[1])
    assert not np.array_equal(SimScio(world, seed=4).scan_object("sponge"), first[0])
