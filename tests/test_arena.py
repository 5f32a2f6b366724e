"""Tests of the simulated lab (arena): physics, drift, camera, ground truth."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pymunk
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import arena.chipmunk as chipmunk
from arena import Action
from arena.calibration import PAPER_MEAN, PAPER_STD, go_ahead_follow_steps
from arena.config import MAX_SPEED, ArenaConfig, CameraConfig, DriftConfig, RobotConfig
from arena.ground_truth import FollowTracker, ground_truth_action
from arena.layout import Box, Layout, make_layout
from arena.robot import OBSTACLE_CATEGORY
from arena.sim import Arena
from arena.world import World


def fast_count(frame: np.ndarray, region: tuple[slice, slice] | None = None) -> int:
    detector = cv2.FastFeatureDetector_create(threshold=20)
    kps = detector.detect(frame)
    if region is None:
        return len(kps)
    rows, cols = region
    return sum(rows.start <= kp.pt[1] < rows.stop and cols.start <= kp.pt[0] < cols.stop for kp in kps)


def test_frame_shape_and_dtype():
    arena = Arena()
    frame, gt = arena.reset(seed=0)
    assert frame.shape == (240, 320)
    assert frame.dtype == np.uint8
    frame, gt = arena.step(Action.AHEAD)
    assert frame.shape == (240, 320) and frame.dtype == np.uint8
    assert 20 < frame.mean() < 235  # neither black nor blown out


def test_same_seed_same_frames_and_poses():
    def run(seed):
        arena = Arena(ArenaConfig(layout=None), leader="braitenberg")
        frames, poses = [], []
        frame, _ = arena.reset(seed=seed)
        frames.append(frame)
        rng = np.random.default_rng(seed)
        for _ in range(30):
            frame, _ = arena.step(int(rng.integers(3)))
            frames.append(frame)
            poses.append(np.concatenate([arena.world.leader.pose, arena.world.follower.pose]))
        return np.stack(frames), np.stack(poses)

    f1, p1 = run(7)
    f2, p2 = run(7)
    f3, p3 = run(8)
    np.testing.assert_array_equal(f1, f2)
    np.testing.assert_array_equal(p1, p2)
    assert not np.array_equal(p1, p3)


def _empty_room_arena(**camera) -> Arena:
    arena = Arena(ArenaConfig(layout="empty", camera=CameraConfig(noise_std=0.0, **camera)))
    arena.reset(seed=0)
    return arena


@pytest.mark.parametrize("layout", ["lab", "empty"])
def test_restarted_world_steps_exactly_as_a_fresh_one(layout):
    """A named layout reuses its pymunk space from one episode to the next; every pose and
    velocity, contacts included, must be those of a world built afresh for each episode."""
    reused = Arena(ArenaConfig(layout=layout), leader="braitenberg")
    fresh = Arena(ArenaConfig(layout=layout), leader="braitenberg")
    rng = np.random.default_rng(7)
    reused.reset(seed=0)
    space = reused.world.space
    steps = steps_in_contact = 0
    for _ in range(30):
        seed, length = int(rng.integers(2**31)), int(rng.integers(1, 120))
        fresh.world = None  # forces World(...)
        reused.reset(seed=seed)
        fresh.reset(seed=seed)
        assert reused.world.space is space
        for action in rng.integers(0, 3, length):
            reused.step(int(action), render=False)
            fresh.step(int(action), render=False)
            for a, b in zip(reused.world.robots, fresh.world.robots, strict=True):
                assert (*a.body.position, a.body.angle) == (*b.body.position, b.body.angle)
                assert (*a.body.velocity, a.body.angular_velocity) == (
                    *b.body.velocity,
                    b.body.angular_velocity,
                )
            touching = []
            for robot in reused.world.robots:
                robot.body.each_arbiter(touching.append)
            steps += 1
            steps_in_contact += bool(touching)
        assert reused.rng.random() == fresh.rng.random()
    assert steps > 1000 and steps_in_contact > 100


@pytest.mark.parametrize("direct", [True, False])
def test_restarted_docking_world_steps_exactly_as_a_fresh_one(monkeypatch, direct):
    """Docking pushes the robot into the parked dock, so contacts between the two robots end
    its episodes; through Chipmunk's calls and through pymunk's API (the fallback), every
    pose and velocity after a restart must be a fresh world's."""
    from arena.docking import Parked, place_for_docking

    monkeypatch.setattr(chipmunk, "DIRECT", direct and chipmunk.DIRECT)
    reused = Arena(ArenaConfig(layout="lab"), leader=Parked())
    fresh = Arena(ArenaConfig(layout="lab"), leader=Parked())
    place_for_docking(reused, np.random.default_rng(0))
    space = reused.world.space
    steps_touching = 0
    for episode in range(8):
        fresh.world = None  # forces World(...)
        place_for_docking(reused, np.random.default_rng(episode))
        place_for_docking(fresh, np.random.default_rng(episode))
        assert reused.world.space is space
        for action in [int(Action.AHEAD)] * 50:  # into the dock, and still pushing at the end
            reused.step(action, render=False)
            fresh.step(action, render=False)
            for a, b in zip(reused.world.robots, fresh.world.robots, strict=True):
                assert (*a.body.position, a.body.angle) == (*b.body.position, b.body.angle)
                assert (*a.body.velocity, a.body.angular_velocity) == (
                    *b.body.velocity,
                    b.body.angular_velocity,
                )
            touching = []
            reused.world.follower.body.each_arbiter(touching.append)
            steps_touching += any(
                arbiter.shapes[1] is reused.world.leader.shape
                or arbiter.shapes[0] is reused.world.leader.shape
                for arbiter in touching
            )
    assert steps_touching > 50  # the robots pushed into each other


def test_collision_callbacks_always_run_under_pymunks_lock():
    """A collision handler's callback may add or remove objects, which pymunk defers only
    while its own step holds the space locked: with a handler, every substep must be
    pymunk's (Chipmunk's bare step would let the callback act inside the step)."""
    arena = Arena(ArenaConfig(layout="lab"), leader="braitenberg")
    arena.reset(seed=0)
    locked = []

    def begin(arbiter, space, data):
        locked.append(space._locked)

    arena.world.space.on_collision(begin=begin)
    for action in np.random.default_rng(11).integers(0, 3, 150):
        arena.step(int(action), render=False)
    assert len(locked) >= 5 and all(locked)


def test_an_interrupted_restart_is_followed_by_a_fresh_world(monkeypatch):
    """An error between taking the moving parts out of Chipmunk's space and putting them back
    leaves the space unsound: the next reset must build a new World, whose episode is a
    fresh one's."""
    interrupted = Arena(ArenaConfig(layout="lab"), leader="braitenberg")
    interrupted.reset(seed=0)
    old = interrupted.world
    original = type(old.follower).rejoin

    def fail_for_the_follower(robot, space):
        if robot.name == "follower":
            raise KeyboardInterrupt
        original(robot, space)

    monkeypatch.setattr(type(old.follower), "rejoin", fail_for_the_follower)
    with pytest.raises(KeyboardInterrupt):
        interrupted.reset(seed=1)
    monkeypatch.setattr(type(old.follower), "rejoin", original)
    assert not old.can_restart
    with pytest.raises(RuntimeError, match="restart"):
        old.restart(np.random.default_rng(0))
    fresh = Arena(ArenaConfig(layout="lab"), leader="braitenberg")
    interrupted.reset(seed=2)
    fresh.reset(seed=2)
    assert interrupted.world is not old
    for action in np.random.default_rng(6).integers(0, 3, 40):
        interrupted.step(int(action), render=False)
        fresh.step(int(action), render=False)
    for a, b in zip(interrupted.world.robots, fresh.world.robots, strict=True):
        assert (*a.body.position, a.body.angle) == (*b.body.position, b.body.angle)


def _chipmunk_listing(world: World) -> dict:
    """What Chipmunk's space holds, in its own order, each part named by its role: the bodies,
    the shapes with their hash ids, the joints, and the cached contacts."""
    ffi, lib = chipmunk.ffi, chipmunk.lib
    names = {}

    def name(thing, label: str) -> None:
        if isinstance(thing, pymunk.Body):
            pointer = thing._body
        else:
            pointer = thing._shape if isinstance(thing, pymunk.Shape) else thing._constraint
        names[int(ffi.cast("uintptr_t", pointer))] = label

    for k, walker in enumerate(world.walkers):
        name(walker.body, f"walker{k}")
        for j, leg in enumerate(walker.legs):
            name(leg, f"walker{k}.leg{j}")
    for robot in world.robots:
        for part, role in zip(robot.parts, ("control", "body", "shape", "pivot", "gear"), strict=True):
            name(part, f"{robot.name}.{role}")
    listing = {"bodies": [], "shapes": [], "joints": [], "contacts": []}

    def named(pointer) -> str:
        return names.get(int(ffi.cast("uintptr_t", pointer)), "static")

    each = [
        (lib.cpSpaceEachBody, "void(cpBody *, void *)", lambda b: listing["bodies"].append(named(b))),
        (
            lib.cpSpaceEachShape,
            "void(cpShape *, void *)",
            lambda s: listing["shapes"].append((named(s), lib.cpShapeGetHashID(s))),
        ),
        (
            lib.cpSpaceEachConstraint,
            "void(cpConstraint *, void *)",
            lambda c: listing["joints"].append(named(c)),
        ),
        (lib.cpSpaceEachCachedArbiter, "void(cpArbiter *, void *)", lambda a: listing["contacts"].append(1)),
    ]
    for iterate, signature, record in each:
        callback = ffi.callback(signature, lambda thing, _, record=record: record(thing))
        iterate(world.space._space, callback, ffi.NULL)
    return listing


@pytest.mark.skipif(not chipmunk.DIRECT, reason="this pymunk lacks the direct calls")
def test_restart_leaves_chipmunks_space_as_a_fresh_worlds_and_pymunks_books_alike():
    """restart takes the moving parts out of Chipmunk's space behind pymunk's back and puts
    them back: after an episode with contacts, Chipmunk must hold what a fresh world holds,
    in its order and with its shape ids, and no cached contact; pymunk must list what
    Chipmunk holds, and neither the old joints."""
    arena = Arena(ArenaConfig(layout="lab"), leader="braitenberg")
    arena.reset(seed=0)
    world, rng = arena.world, np.random.default_rng(11)
    touched = 0
    for action in rng.integers(0, 3, 150):
        arena.step(int(action), render=False)
        touched += bool(_chipmunk_listing(world)["contacts"])
    assert touched > 10  # the episode had contacts to forget
    old_joints = [joint for robot in world.robots for joint in robot.parts[3:]]
    world.restart(np.random.default_rng(3))
    fresh = World(arena.layout, arena.config, np.random.default_rng(3))
    listing = _chipmunk_listing(world)
    assert listing == _chipmunk_listing(fresh)
    assert (
        len(listing["bodies"]) == len(world.walkers) + 5 and len(listing["joints"]) == 4
    )  # + the static body
    assert listing["contacts"] == []
    space, lib = world.space, chipmunk.lib
    assert all(lib.cpSpaceContainsBody(space._space, body._body) for body in space.bodies)
    assert all(lib.cpSpaceContainsShape(space._space, shape._shape) for shape in space.shapes)
    assert len(space.bodies) == len(listing["bodies"]) - 1 and len(space.shapes) == len(listing["shapes"])
    assert set(space.constraints) == {joint for robot in world.robots for joint in robot.parts[3:]}
    assert not any(lib.cpSpaceContainsConstraint(space._space, joint._constraint) for joint in old_joints)


def test_without_chipmunk_setters_each_episode_builds_a_fresh_world(monkeypatch):
    """With a pymunk that lacks the setters restart needs, reset builds a new World, and
    episodes are the same as with restarts."""
    import arena.world

    def episode(arena: Arena, seed: int) -> list[tuple[float, ...]]:
        arena.reset(seed=seed)
        poses = []
        for action in (0, 1, 1, 2, 0, 0, 2, 1) * 5:
            arena.step(action, render=False)
            poses.append(tuple(arena.world.follower.pose) + tuple(arena.world.leader.pose))
        return poses

    restarted = Arena(ArenaConfig(layout="lab"), leader="braitenberg")
    expected = [episode(restarted, seed) for seed in (3, 4)]
    monkeypatch.setattr(arena.world, "_CLOCK_SETTERS", None)
    fresh = Arena(ArenaConfig(layout="lab"), leader="braitenberg")
    first = episode(fresh, 3)
    world = fresh.world
    assert not world.can_restart
    with pytest.raises(RuntimeError, match="restart"):
        world.restart(np.random.default_rng(0))
    second = episode(fresh, 4)
    assert fresh.world is not world
    assert [first, second] == expected


def test_walker_legs_are_where_pymunk_puts_them():
    """leg_centres writes Chipmunk's local_to_world out; it must agree to the last bit."""
    compared = 0
    for seed in range(6):
        arena = Arena(ArenaConfig(layout=None if seed else "lab"), leader="braitenberg")
        arena.reset(seed=seed)
        for _ in range(60):
            arena.step(1, render=False)
            for walker in arena.world.walkers:
                pymunk_legs = [tuple(walker.body.local_to_world(leg.offset)) for leg in walker.legs]
                assert walker.leg_centres() == pymunk_legs
                compared += 1
    assert compared > 300


@pytest.mark.parametrize("layout", ["lab", None])
@pytest.mark.parametrize(("seed", "runway"), [(0, 5.0), (1, 5.0), (2, 5.0), (3, 5.0), (4, 20.0), (5, 20.0)])
def test_start_pose_draws_match_one_scalar_draw_per_coordinate(layout, seed, runway):
    """The start search draws its candidates in one call and skips the physics queries of
    poses too close to the walls; the poses and the stream after it must be those of the
    plain loop with three scalar draws per attempt. A 20 m runway exists nowhere, so the
    search falls back to the longest free path."""
    arena = Arena(ArenaConfig(layout=layout))
    arena.reset(seed=seed)
    rng = np.random.default_rng(100 + seed)
    arena.rng = np.random.default_rng(100 + seed)
    arena._place_start(0.8, runway=runway)
    world, radius, wanted = arena.world, arena.config.robot.size * 0.75, 0.8 + runway
    best = None
    for _ in range(300):
        x = float(rng.uniform(0.4, arena.layout.width - 0.4))
        y = float(rng.uniform(0.4, arena.layout.depth - 0.4))
        heading = float(rng.uniform(-math.pi, math.pi))
        if not world.is_free(x, y, radius):
            continue
        free = world.clearance(x, y, heading, wanted, radius)
        if best is None or free > best[0]:
            best = (free, x, y, heading)
        if free >= wanted:
            break
    np.testing.assert_array_equal(arena.world.follower.pose, np.array(best[1:]))
    assert arena.rng.random() == rng.random()


def test_leader_at_one_metre_is_centred_and_rich_in_keypoints():
    arena = _empty_room_arena()
    # camera at (3, 3) looking along +x; the camera sits size/2 ahead of the body centre
    half = arena.config.robot.size / 2
    follower = np.array([3.0 - half, 3.0, 0.0])
    arena.place(follower, np.array([4.0, 3.0, 0.0]))
    with_leader = arena.render_frame(noise=False)
    gt = arena.ground_truth()
    assert gt.visible and abs(gt.bearing) < 1e-9 and gt.distance == pytest.approx(1.0)
    assert gt.gt_action == Action.AHEAD
    arena.place(follower, np.array([1.0, 1.0, 0.0]))  # leader behind the camera
    empty = arena.render_frame(noise=False)
    diff = np.abs(with_leader.astype(int) - empty.astype(int)) > 30
    cols = np.flatnonzero(diff.any(axis=0))
    centre = (cols.min() + cols.max()) / 2
    assert abs(centre - 160) < 3  # centred horizontally
    f = arena.config.camera.focal_px
    assert cols.max() - cols.min() == pytest.approx(f * arena.config.robot.size / 0.9, rel=0.2)
    region = (slice(60, 180), slice(110, 210))
    assert fast_count(with_leader, region) > 3 * max(fast_count(empty, region), 1)


def test_bearing_left_is_positive_and_appears_left():
    arena = _empty_room_arena()
    half = arena.config.robot.size / 2
    arena.place(np.array([3.0 - half, 3.0, 0.0]), np.array([4.5, 3.4, 0.0]))
    gt = arena.ground_truth()
    assert gt.bearing == pytest.approx(math.atan2(0.4, 1.5))
    assert gt.gt_action == Action.LEFT
    frame = arena.render_frame(noise=False)
    arena.place(np.array([3.0 - half, 3.0, 0.0]), np.array([1.0, 1.0, 0.0]))
    diff = np.abs(frame.astype(int) - arena.render_frame(noise=False).astype(int)) > 30
    cols = np.flatnonzero(diff.any(axis=0))
    expected = 160 - arena.config.camera.focal_px * 0.4 / 1.5
    assert abs((cols.min() + cols.max()) / 2 - expected) < 6


def test_occlusion_hides_the_leader():
    box = Box(4.0, 3.0, 0.3, 0.6, 0.0, 0.8)
    layout = Layout("occluded", (box,), (), ())
    arena = _empty_room_arena()
    # swap in the occluding layout: rebuild world and camera on it
    from arena.camera import Camera
    from arena.world import World

    arena.layout = layout
    arena.world = World(layout, arena.config, np.random.default_rng(0))
    arena.camera = Camera(layout, arena.config.camera, arena.config.robot, np.random.default_rng(0), 1)
    half = arena.config.robot.size / 2
    arena.place(np.array([3.0 - half, 3.0, 0.0]), np.array([5.0, 3.0, 0.0]))
    gt = arena.ground_truth()
    assert abs(gt.bearing) < 1e-9 and gt.distance < arena.config.camera.max_range
    assert not gt.visible  # in the field of view and in range, but hidden
    hidden = arena.render_frame(noise=False)
    arena.place(np.array([3.0 - half, 3.0, 0.0]), np.array([1.0, 1.0, 0.0]))
    no_leader = arena.render_frame(noise=False)
    np.testing.assert_array_equal(hidden, no_leader)  # the box hides every pixel of it
    # the leader beside the box is seen again
    arena.place(np.array([3.0 - half, 3.0, 0.0]), np.array([5.0, 4.0, 0.0]))
    assert arena.ground_truth().visible


def test_out_of_view_and_out_of_range():
    arena = _empty_room_arena()
    half = arena.config.robot.size / 2
    arena.place(np.array([1.0 - half, 3.0, 0.0]), np.array([1.5, 4.0, 0.0]))  # 63 degrees left
    assert not arena.ground_truth().visible
    arena.place(np.array([1.0 - half, 3.0, 0.0]), np.array([4.5, 3.0, 0.0]))  # 3.5 m ahead
    assert not arena.ground_truth().visible


@pytest.mark.parametrize(("speed", "total", "deepest"), [(None, 10_000, 0.02), (MAX_SPEED, 3_000, 0.06)])
def test_no_robot_passes_through_walls_or_obstacles(speed, total, deepest):
    """At the default speed, and at the fastest the configuration accepts (where a contact
    sinks deeper, up to 6 cm of the 20 cm body, but no body passes through)."""
    robot = RobotConfig() if speed is None else RobotConfig(speed=speed)
    arena = Arena(ArenaConfig(layout="lab", robot=robot), leader="braitenberg")
    obstacles = pymunk.ShapeFilter(mask=OBSTACLE_CATEGORY)
    rng = np.random.default_rng(123)
    steps = 0
    episode = 0
    half = arena.config.robot.size / 2
    depths = [0.0]
    while steps < total:
        arena.reset(seed=episode)
        episode += 1
        for _ in range(500):
            arena.step(int(rng.integers(3)), render=False)
            steps += 1
            space = arena.world.space
            for robot in arena.world.robots:
                x, y, _ = robot.pose
                assert half * 0.8 < x < arena.layout.width - half * 0.8, robot.name
                assert half * 0.8 < y < arena.layout.depth - half * 0.8, robot.name
                # the robot's centre never lies inside an obstacle ...
                assert not space.point_query((x, y), 0.0, obstacles), (robot.name, steps)
                # ... and its 20 cm body sinks into none by more than soft-contact depth
                for info in space.shape_query(robot.shape):
                    if info.shape.filter.categories & OBSTACLE_CATEGORY:
                        depths += [-p.distance for p in info.contact_point_set.points]
    assert max(depths) < deepest, f"a robot penetrated an obstacle by {max(depths):.3f} m"
    assert np.percentile(depths, 99) < deepest / 2


def test_drift_statistic_matches_the_paper():
    """The benchmark's own tolerances (benchmarks/drift_calibration.py): mean within 10 %,
    std within 30 % of the paper's 52.7 (20.6) steps; 80 seeded episodes."""
    steps = go_ahead_follow_steps(80, seed=0)
    assert abs(steps.mean() - PAPER_MEAN) <= 0.10 * PAPER_MEAN
    assert abs(steps.std() - PAPER_STD) <= 0.30 * PAPER_STD


def _straight_run(config: ArenaConfig, seed: int, steps: int = 90) -> int:
    """Follow steps along the empty room's long axis, both robots on GoAhead."""
    arena = Arena(config)
    arena.reset(seed=seed)
    arena.place(np.array([0.4, 3.0, 0.0]), np.array([1.2, 3.0, 0.0]))
    tracker = FollowTracker(3)
    while not tracker.lost and arena.steps < steps:
        tracker.update(arena.step(Action.AHEAD, render=False)[1].visible)
    return tracker.follow_steps


def test_drift_is_what_loses_the_leader():
    still = ArenaConfig(layout="empty", drift=DriftConfig(calibration_std=0.0, slip_std=0.0))
    assert all(_straight_run(still, seed) == 90 for seed in range(3))
    drifting = ArenaConfig(layout="empty")
    runs = [_straight_run(drifting, seed) for seed in range(12)]
    assert np.mean(runs) < 75 and min(runs) < 60


def test_stop_holds_the_follower_and_ahead_resumes():
    config = ArenaConfig(layout="empty")  # with drift: slip is relative, so a stopped wheel stays stopped
    arena = Arena(config)
    arena.reset(seed=0)
    arena.place(np.array([1.0, 3.0, 0.0]), np.array([3.0, 3.0, 0.0]))
    for _ in range(3):
        arena.step(Action.AHEAD, render=False)
    moving = arena.world.follower.pose.copy()
    arena.step(Action.STOP, render=False)  # the body's momentum carries it a little into the step
    braked = arena.world.follower.pose.copy()
    assert 0 < braked[0] - moving[0] < 0.02  # at most the first of its five substeps
    for _ in range(4):
        arena.step(Action.STOP, render=False)
    np.testing.assert_allclose(arena.world.follower.pose, braked, atol=1e-6)
    arena.step(Action.AHEAD, render=False)
    assert arena.world.follower.pose[0] - braked[0] > 0.04  # 0.06 m a step at 0.12 m/s


@pytest.mark.parametrize("factor", [0.6, 1.4])
def test_a_leader_speed_factor_makes_the_distance_drift(factor):
    from arena.leader import GoAhead

    still = ArenaConfig(layout="empty", drift=DriftConfig(0.0, 0.0))
    arena = Arena(still, leader=GoAhead(speed_factor=factor))
    arena.reset(seed=0)
    arena.place(np.array([0.5, 3.0, 0.0]), np.array([1.3, 3.0, 0.0]))
    start = arena.ground_truth().distance
    for _ in range(10):
        _, truth = arena.step(Action.AHEAD, render=False)
    # 10 steps of 0.5 s at 0.12 m/s: the gap changes by 0.6 m x (factor - 1)
    assert truth.distance - start == pytest.approx(0.6 * (factor - 1), abs=0.02)
    with pytest.raises(ValueError, match="speed_factor"):
        GoAhead(speed_factor=0.0)


def test_turn_rotates_by_the_delta_angle():
    config = ArenaConfig(layout="empty", drift=DriftConfig(0.0, 0.0))
    arena = Arena(config)
    arena.reset(seed=0)
    arena.place(np.array([4.0, 3.0, 0.0]), np.array([1.0, 1.0, 0.0]))
    # the body's inertia carries the last substep's rotation into the next step,
    # so a turn is measured once the following AHEAD step has settled
    arena.step(Action.RIGHT, render=False)
    arena.step(Action.AHEAD, render=False)
    turned = arena.world.follower.pose[2]
    assert turned == pytest.approx(-math.atan(64 / config.camera.focal_px), rel=0.02)
    for action in (Action.LEFT, Action.LEFT, Action.AHEAD):
        arena.step(action, render=False)
    assert arena.world.follower.pose[2] == pytest.approx(-turned, rel=0.02)


def test_braitenberg_turns_away_from_a_wall():
    arena = Arena(ArenaConfig(layout="empty", drift=DriftConfig(0.0, 0.0)), leader="braitenberg")
    arena.reset(seed=0)
    # leader heading at the right wall, slightly to its left: it must turn left (CCW) away
    arena.place(np.array([1.0, 1.0, 0.0]), np.array([7.3, 3.0, 0.4]))
    for _ in range(10):
        arena.step(Action.AHEAD, render=False)
    assert arena.world.leader.pose[2] > 0.8


def test_ground_truth_action_rule():
    turn = math.radians(13)
    assert ground_truth_action(0.0, turn) == Action.AHEAD
    assert ground_truth_action(turn / 2 - 1e-6, turn) == Action.AHEAD
    assert ground_truth_action(-0.2, turn) == Action.RIGHT
    assert ground_truth_action(0.2, turn) == Action.LEFT


def test_follow_tracker():
    tracker = FollowTracker(3)
    for visible in [True, True, False, True, False, False]:
        assert not tracker.update(visible)
    assert tracker.follow_steps == 3
    assert tracker.update(False)
    with pytest.raises(ValueError, match="lost_after"):
        FollowTracker(0)


def test_random_layouts_differ_by_seed_and_stay_in_the_room():
    a = make_layout(None, np.random.default_rng(1))
    b = make_layout(None, np.random.default_rng(2))
    assert a != b
    for layout in (a, b):
        for box in layout.boxes:
            corners = box.corners()
            assert (corners > 0).all() and (corners[:, 0] < layout.width).all()
            assert (corners[:, 1] < layout.depth).all()
        assert layout.posts and layout.walkers


def test_top_down_view():
    arena = Arena()
    arena.reset(seed=0)
    img = arena.top_down()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert img.shape[0] > 300 and img.shape[1] > 400
    # both robots' colours are drawn
    assert (np.abs(img.astype(int) - (40, 160, 60)).sum(axis=2) < 30).any()
    assert (np.abs(img.astype(int) - (200, 60, 50)).sum(axis=2) < 30).any()


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: CameraConfig(hfov=0.0), "hfov"),
        (lambda: CameraConfig(hfov=-1.0), "hfov"),
        (lambda: ArenaConfig(step_seconds=0), "step_seconds"),
        (lambda: ArenaConfig(layout="nowhere"), "layout"),
        (lambda: RobotConfig(speed=float("nan")), "speed"),
        (lambda: DriftConfig(slip_std=-0.1), "slip_std"),
        (lambda: ArenaConfig(substeps=0), "substeps"),
        (lambda: ArenaConfig().with_overrides({"bogus": 1}), "bogus"),
        (lambda: ArenaConfig().with_overrides({"camera": {"fov": 1}}), "fov"),
    ],
)
def test_invalid_configuration_names_the_field(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_nan_wheel_speed_is_refused():
    arena = Arena()
    arena.reset(seed=0)
    with pytest.raises(ValueError, match="wheel speeds"):
        arena.world.leader.set_wheel_speeds(float("nan"), 0.1, arena.config.drift, arena.rng)


def test_invalid_action_is_refused():
    arena = Arena()
    arena.reset(seed=0)
    for bad in (6, -1, 1.5, "2", True, np.bool_(True), None):
        with pytest.raises(ValueError, match="action"):
            arena.step(bad)
    arena.step(np.int64(3))  # STOP, as any integer type


def test_each_action_commands_its_wheels_by_hand():
    from arena.config import ArenaConfig

    arena = Arena(ArenaConfig(layout="empty"))
    cfg = arena.config
    v, turn = cfg.robot.speed, cfg.turn_rate * cfg.robot.wheel_base / 2  # m/s
    expected = {  # (left, right) wheel commands
        Action.AHEAD: (v, v),
        Action.RIGHT: (v + turn, v - turn),
        Action.LEFT: (v - turn, v + turn),
        Action.STOP: (0.0, 0.0),
        Action.SPIN_RIGHT: (turn, -turn),
        Action.SPIN_LEFT: (-turn, turn),
    }
    assert arena._wheel_speeds == {int(a): w for a, w in expected.items()}


@pytest.mark.parametrize("arc, spin", [(Action.RIGHT, Action.SPIN_RIGHT), (Action.LEFT, Action.SPIN_LEFT)])
def test_a_spin_turns_as_far_as_its_arc_without_moving(arc, spin):
    from arena.config import ArenaConfig

    turned = {}
    for action in (arc, spin):
        arena = Arena(ArenaConfig(layout="empty"))
        arena.reset(seed=0)
        arena.place(np.array([4.0, 3.0, 0.0]), np.array([6.0, 3.0, 0.0]))
        start = arena.world.follower.pose.copy()
        for _ in range(4):
            arena.step(action, render=False)
        turned[action] = arena.world.follower.pose - start
    assert np.hypot(*turned[spin][:2]) < 0.002  # in place: under 2 mm in 2 s
    assert np.hypot(*turned[arc][:2]) > 0.2  # the arc drives 0.06 m a step
    assert turned[spin][2] == pytest.approx(turned[arc][2], rel=0.05)  # the same turn, the same drift
    assert np.sign(turned[spin][2]) == (1 if spin == Action.SPIN_LEFT else -1)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    section=st.sampled_from(["camera", "robot", "drift", None]),
    name=st.sampled_from(
        [
            "width",
            "height",
            "hfov",
            "mount_height",
            "max_range",
            "noise_std",
            "blur_sigma",
            "size",
            "wheel_base",
            "body_height",
            "speed",
            "mass",
            "calibration_std",
            "slip_std",
            "step_seconds",
            "substeps",
            "delta_px",
            "start_distance",
            "colour",
        ]
    ),
    value=st.none() | st.booleans() | st.integers(-(10**12), 10**12) | st.floats() | st.text(max_size=4),
)
def test_any_configuration_value_is_accepted_in_range_or_refused_by_name(section, name, value):
    """Property: an override gives a configuration whose fields are all in their documented
    ranges, or a ValueError that names the field; never another exception."""
    overrides = {name: value} if section is None else {section: {name: value}}
    try:
        config = ArenaConfig().with_overrides(overrides)
    except ValueError as exc:
        assert name in str(exc)
        return
    read_back = getattr(config if section is None else getattr(config, section), name)
    assert read_back == value or (value != value and read_back != read_back)  # the field holds the value
    assert 16 <= config.camera.width <= 1280 and 0 < config.robot.speed <= MAX_SPEED
    assert 1 <= config.substeps <= 100 and 0 < config.step_seconds <= 5
    assert not isinstance(getattr(config if section is None else getattr(config, section), name), bool)


def test_the_camera_sees_the_leader_at_most_20_m_away():
    from arena.config import CameraConfig

    assert CameraConfig(max_range=20.0).max_range == 20.0
    for bad in (20.5, 1e9, 0.0):
        with pytest.raises(ValueError, match="max_range"):
            CameraConfig(max_range=bad)


def test_arenas_of_a_named_layout_share_one_atlas_and_render_as_alone():
    """Two arenas of the lab render from one texture atlas (kept once in the CPU's caches),
    each with buffers of its own: frames rendered in turn equal those of an arena alone."""
    first, second = Arena(ArenaConfig(layout="lab")), Arena(ArenaConfig(layout="lab"))
    first.reset(seed=1)
    second.reset(seed=2)
    a, b = first.camera, second.camera
    assert a._atlas_columns is b._atlas_columns and a._floor_t is b._floor_t
    for own in ("_columns", "_post_centres"):
        assert not np.shares_memory(getattr(a, own), getattr(b, own))
    assert not np.shares_memory(a._scene_buf.start, b._scene_buf.start)
    interleaved = []
    for t in range(6):
        interleaved.append((first.step(t % 3)[0], second.step((t + 1) % 3)[0]))
    alone = Arena(ArenaConfig(layout="lab"))
    alone.reset(seed=2)
    for t, (_, frame) in enumerate(interleaved):
        np.testing.assert_array_equal(alone.step((t + 1) % 3)[0], frame)
    other = Arena(ArenaConfig(layout="lab", camera=CameraConfig(blur_sigma=0.0)))
    other.reset(seed=1)
    assert other.camera._atlas_columns is not a._atlas_columns  # another camera: its own tables


def test_twin_cameras_render_in_threads_as_alone():
    """The frame kernel releases the GIL: two twins rendering at once in threads give the
    frames each renders alone (shared buffers would mix their scenes)."""
    import threading

    arenas = [Arena(ArenaConfig(layout="lab")) for _ in range(2)]
    for seed, arena in enumerate(arenas):
        arena.reset(seed=seed + 3)
        for t in range(4):
            arena.step((t + seed) % 3)
    assert arenas[0].camera._atlas_columns is arenas[1].camera._atlas_columns

    # what a render writes is each twin's own: whether threads overlap depends on the host
    # (a busy second core serialises them), so the buffers are checked too
    def written(camera):
        return camera._columns, camera._scene_buf.start, camera._scene_buf.extent

    for mine, other in zip(written(arenas[0].camera), written(arenas[1].camera), strict=True):
        assert not np.shares_memory(mine, other)
    alone = [arena.render_frame(noise=False) for arena in arenas]
    assert not np.array_equal(alone[0], alone[1])
    mismatches = []

    def render(arena, expected):
        for _ in range(40):
            if not np.array_equal(arena.render_frame(noise=False), expected):
                mismatches.append(arena)

    threads = [threading.Thread(target=render, args=pair) for pair in zip(arenas, alone, strict=True)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert mismatches == []
