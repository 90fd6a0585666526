"""SUCCEEDED means the object is seen in the container: the place camera's depth (real PyBullet
renders, sensor noise on) over an empty container, one with an object, and one that already held
an object before the pick."""
import numpy as np
import pybullet as p
import pytest

from crog_ros.robot.pick_place import PickPlaceConfig
from crog_ros.robot.place_check import ContainerView, seen_in_container
from crog_ros.sim.world import World


def _view(world, rng):
    return ContainerView(world.render_place(rng), world.place_camera, world.T_world_place)


def _box(world, xyz, size=(0.05, 0.04, 0.03)):
    half = [s / 2 for s in size]
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=world.client)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.8, 0.2, 0.2, 1],
                              physicsClientId=world.client)
    return p.createMultiBody(0.1, col, vis, basePosition=list(xyz), physicsClientId=world.client)


@pytest.fixture(scope="module")
def cell():
    world = World()
    yield world, PickPlaceConfig()
    world.close()


def _check(world, cfg, arm, rng, reference=None):
    c = cfg.containers[arm]
    return seen_in_container(_view(world, rng), c, cfg.container_inner, c[2] + cfg.container_wall,
                             reference)


def test_the_place_camera_sees_both_containers_and_an_object_put_in_one(cell):
    world, cfg = cell
    rng = np.random.default_rng(0)
    for arm in ("left", "right"):
        empty = _check(world, cfg, arm, rng)
        assert not empty.seen and empty.seen_share > 0.9, empty
        assert "0 cm^2" in empty.reason
    c = cfg.containers["left"]
    body = _box(world, (c[0] + 0.03, c[1] - 0.02, 0.03))
    world.step(120)
    got = _check(world, cfg, "left", rng)
    assert got.seen, got
    assert 0.03 - 0.008 < got.top < 0.03 + 0.008  # its height above the floor
    assert 0.002 * 0.5 < got.area < 0.002 * 2.0  # its 5 x 4 cm footprint
    assert not _check(world, cfg, "right", rng).seen
    # an object that was there before the pick does not count; a second one does
    before = _view(world, rng)
    assert not _check(world, cfg, "left", rng, reference=before).seen
    second = _box(world, (c[0] - 0.05, c[1] + 0.03, 0.03), size=(0.04, 0.04, 0.06))
    world.step(120)
    assert _check(world, cfg, "left", rng, reference=before).seen
    for b in (body, second):
        p.removeBody(b, physicsClientId=world.client)


def test_a_view_that_misses_the_container_cannot_confirm(cell):
    world, cfg = cell
    blind = ContainerView(np.zeros((world.place_camera.height, world.place_camera.width),
                                   np.float32), world.place_camera, world.T_world_place)
    c = cfg.containers["left"]
    got = seen_in_container(blind, c, cfg.container_inner, c[2] + cfg.container_wall)
    assert not got.seen and got.reason.startswith("the view shows only 0% of the container")
