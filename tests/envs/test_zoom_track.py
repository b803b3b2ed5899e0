"""vsgym/ZoomTrack-v0 and its parts: motion blur, per-episode target size and distance."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vsgym.envs  # noqa: F401
from vsgym.envs import ZOOM_CONTROL_ID, ZOOM_ENV_IDS, ZOOM_TRACK_ID
from vsgym.envs.evaluation import run_episode
from vsgym.envs.policies import make_policy
from vsgym.envs.sensor import EyeInHandCamera, SensorConfig
from vsgym.envs.servo_env import env_parts
from vsgym.envs.world import World
from vsgym.geometry import make_pose
from vsgym.targets import Target

DT = 1.0 / 30.0
F, Z, RADIUS = 600.0, 0.5, 0.005  # a disc 12 px across
DISC_PX = 2 * RADIUS * F / Z


@pytest.fixture(scope="module")
def world():
    w = World()
    # three discs facing a camera at the world origin (looking along +z), 0.5 m away
    points = np.array([[0.0, 0.0, Z], [0.1, 0.0, Z], [0.0, 0.08, Z]])
    w.set_target(Target("three", points), np.eye(4), disc_radius=RADIUS, board=False)
    yield w
    w.close()


def _sensor(world, features, exposure):
    cfg = SensorConfig(image_size=(320, 240), focal=F, features=features, exposure=exposure)
    return EyeInHandCamera(cfg, world)


def _shifted(px):
    """The camera pose that moves the image by +``px`` pixels along u (world frame)."""
    return make_pose(np.eye(3), [-px * Z / F, 0.0, 0.0])


def _extent(img, row):
    """Length (px) of the run of non-white pixels through the middle of disc 0 on ``row``."""
    tinted = np.flatnonzero(img[row, :, :].min(axis=1) < 250)
    tinted = tinted[tinted < 200]  # disc 0 only (disc 1 is 120 px to the right)
    return 0 if len(tinted) == 0 else int(tinted.max() - tinted.min() + 1)


def _blurred(sensor, v, exposure_fraction=1.0):
    """The image of a camera moving +v px along u during the control period, and its detection."""
    sensor.reset()
    sensor.open_shutter(np.eye(4), DT)
    if sensor.config.features == "raster":
        img = sensor.raster_image(_shifted(v))
        return img, sensor.measure(_shifted(v))
    m = sensor.measure(_shifted(v))
    return m.image, m


@pytest.mark.parametrize("features", ["raster", "detected"])
@pytest.mark.parametrize("v", [4.0, 8.0])
def test_a_disc_moving_v_px_in_the_exposure_leaves_a_streak_of_v_px(world, features, v):
    sensor = _sensor(world, features, DT)
    still = _sensor(world, features, 0.0)
    still_img = still.raster_image(np.eye(4)) if features == "raster" else still.measure(
        np.eye(4)
    ).image  # fmt: skip
    row = 120  # the row of disc 0's centre (v = 120 px)
    static = _extent(still_img, row)
    assert abs(static - DISC_PX) <= 1.5
    img, m = _blurred(sensor, v)
    assert abs((_extent(img, row) - static) - v) <= 1.5, (_extent(img, row), static)
    # the centroid of the streak is the disc at mid-exposure (v / 2 along u)
    u_mid = 160.0 + v / 2
    assert m.visible[0] and abs(m.uv[0, 0] - u_mid) < 0.5 and abs(m.uv[0, 1] - 120.0) < 0.5
    # half the period exposed: half the streak
    half = _sensor(world, features, DT / 2)
    img, m = _blurred(half, v)
    assert abs((_extent(img, row) - static) - v / 2) <= 1.5
    assert abs(m.uv[0, 0] - (160.0 + 0.75 * v)) < 0.5  # the exposure's middle


@pytest.mark.parametrize("features", ["raster", "detected"])
def test_a_disc_smeared_over_far_more_than_its_size_fades_out(world, features):
    _, m = _blurred(_sensor(world, features, DT), 3 * DISC_PX)
    assert not m.visible[0]


def test_a_still_exposure_is_the_unblurred_image(world):
    # no shutter opened (an episode's start, a reference image): the image at the pose
    for features in ("raster", "detected"):
        a = _sensor(world, features, DT).measure(_shifted(3.0), image=True)
        b = _sensor(world, features, 0.0).measure(_shifted(3.0), image=True)
        np.testing.assert_allclose(a.uv, b.uv, atol=1e-9)
        np.testing.assert_array_equal(a.visible, b.visible)
        np.testing.assert_array_equal(a.image, b.image)
    # exposure 0: open_shutter is a no-op, the measurement is that of the end pose
    s = _sensor(world, "raster", 0.0)
    s.open_shutter(np.eye(4), DT)
    m = s.measure(_shifted(8.0))
    assert abs(m.uv[0, 0] - 168.0) < 0.5
    with pytest.raises(ValueError, match="longer than the control period"):
        _sensor(world, "raster", 2 * DT).open_shutter(np.eye(4), DT)


# --- per-episode target size and distance ------------------------------------------------------
def test_target_size_and_distance_are_drawn_per_episode_seeded_and_reproducible():
    env = gym.make(ZOOM_TRACK_ID)
    u = env.unwrapped
    lo_s, hi_s = u.task.target_scale_range
    lo_d, hi_d = u.task.goal_distance_range
    draws = {}
    for seed in (0, 1, 2, 0):
        env.reset(seed=seed)
        geometry = (u.disc_radius, u.task.goal_distance, u.uv_star.copy())
        if seed in draws:  # the same seed, the same target and reference image
            assert geometry[:2] == draws[seed][:2]
            np.testing.assert_array_equal(geometry[2], draws[seed][2])
        draws[seed] = geometry
        assert lo_d <= u.task.goal_distance <= hi_d
        assert 0.003 * lo_s / 0.3 <= u.disc_radius <= 0.003 * hi_s / 0.3
        # the rendered world holds the episode's target
        np.testing.assert_array_equal(u.world.target.points, u.task.target.points)
        assert u.world.disc_radius == u.disc_radius
    assert len({d[1] for d in draws.values()}) == 3  # different seeds, different distances
    env.close()
    # without ranges nothing is drawn: the generator's stream is today's
    _, task = env_parts(ZOOM_CONTROL_ID)
    rng = np.random.default_rng(0)
    assert task.draw_episode(rng, None) is False
    assert rng.random() == np.random.default_rng(0).random()
    with pytest.raises(ValueError, match="target_scale_range"):
        env_parts(ZOOM_TRACK_ID, target_scale_range=(0.4, 0.2))
    with pytest.raises(TypeError, match="goal_distance_range"):
        env_parts(ZOOM_TRACK_ID, goal_distance_range=0.3)
    with pytest.raises(ValueError, match="target_turn_time"):
        env_parts(ZOOM_CONTROL_ID, target_turn_time=1.0)


def test_a_target_size_is_built_once_and_parked_out_of_the_images():
    import pybullet as p

    from vsgym.envs.task import TARGET_SCALE_LEVELS

    env = gym.make(ZOOM_TRACK_ID, detection="rendered")
    u = env.unwrapped
    env.reset(seed=0)
    first = u.sensor.render(u.camera_pose)
    scales = set()
    for seed in range(1, 40):
        env.reset(seed=seed)
        scales.add(round(u.disc_radius, 9))
    assert len(scales) == TARGET_SCALE_LEVELS  # one of the evenly spaced sizes each time
    # the arm, the episode's target and the parked ones (at most one per size)
    assert p.getNumBodies(physicsClientId=u.world.client_id) <= 2 + TARGET_SCALE_LEVELS
    env.reset(seed=0)  # its target comes back, colours and all; the others stay unseen
    np.testing.assert_array_equal(u.sensor.render(u.camera_pose), first)
    env.close()


def test_a_lazy_world_builds_and_moves_the_target_body_only_for_images():
    import pybullet as p

    points = np.array([[0.0, 0.0, Z], [0.1, 0.0, Z], [0.0, 0.08, Z]])
    eager, lazy = World(), World(lazy_target=True)
    for w in (eager, lazy):
        w.set_target(Target("three", points), np.eye(4), disc_radius=RADIUS, board=False)
        w.move_target(make_pose(np.eye(3), [0.0, 0.02, 0.0]))
        w.move_target(make_pose(np.eye(3), [0.05, 0.0, 0.0]))
        assert w.target_pose[0, 3] == 0.05  # what the features project, at once
    assert "target" in eager.bodies and "target" not in lazy.bodies
    camera_pose = make_pose(np.eye(3), [0.04, 0.0, 0.0])
    images = [_sensor(w, "detected", 0.0).render(camera_pose) for w in (eager, lazy)]
    np.testing.assert_array_equal(images[1], images[0])  # the image syncs the body first
    pos, _ = p.getBasePositionAndOrientation(lazy.bodies["target"], physicsClientId=lazy.client_id)
    np.testing.assert_allclose(pos, [0.05, 0.0, 0.0], atol=1e-12)
    assert images[0].min() < 200  # the discs are in view
    for w in (eager, lazy):
        w.close()


def test_the_moving_target_stays_reachable_and_in_the_workspace_over_long_episodes():
    env = gym.make(ZOOM_TRACK_ID)
    u = env.unwrapped
    task, robot = u.task, u.robot
    for seed in (0, 1, 2):
        env.reset(seed=seed)
        start = task.goal_pose()
        for step in range(3000):  # 100 s, 15 horizons
            task.advance(robot.dt, u.world)
            assert np.linalg.norm(task.offset) < task.radius + 0.01
            if step % 50 == 0:
                goal = task.goal_pose()
                q, err = robot.inverse_kinematics(goal, u.q_goal)
                assert err < 1e-5, (seed, step, err)
                assert np.all(q > robot.lower) and np.all(q < robot.upper)
                # the goal camera sees the whole target at the widest focal
                assert u.camera0.visible(u.sensor.points_in_camera(goal)).all()
        assert np.linalg.norm(task.goal_pose()[:3, 3] - start[:3, 3]) < task.radius + 0.01
    env.close()


# --- the id ------------------------------------------------------------------------------------
@pytest.mark.parametrize("detection", ["fast", "rendered"])
def test_zoom_track_passes_the_env_checker(detection):
    e = gym.make(ZOOM_TRACK_ID, detection=detection, horizon=20, render_mode="rgb_array")
    check_env(e.unwrapped)
    e.close()


def test_zoom_track_moves_blurs_and_reports_the_motion():
    env = gym.make(ZOOM_TRACK_ID, horizon=30)
    u = env.unwrapped
    _, info = env.reset(seed=3)
    assert info["target_speed"] == 0.0
    counts = []
    frames = u.sensor._subframes
    u.sensor._subframes = lambda T, shutter: counts.append(len(frames(T, shutter))) or frames(
        T, shutter
    )  # fmt: skip
    for _ in range(30):
        *_, term, trunc, info = env.step(np.ones(1, dtype=np.float32))  # zoom in fast
    assert term and not trunc  # the verdict at the horizon
    assert np.linalg.norm(info["target_offset_m"]) > 0 and info["target_speed"] > 0
    assert max(counts) > 1  # zooming in while tracking smears the image over sub-frames
    assert max(counts) <= u.sensor.config.max_subframes
    env.close()


@pytest.mark.parametrize(
    "name, kwargs",
    [("margin-zoom", {}), ("zoom-to", {"focal": 900.0}), ("tordoff-murray", {"alpha": 0.05})],
)
def test_rules_on_zoom_track_are_deterministic_and_read_the_observation_only(name, kwargs):
    env = gym.make(ZOOM_TRACK_ID, horizon=40)
    policy = make_policy(name, ZOOM_TRACK_ID, policy_kwargs=kwargs)
    seen = []

    def recording(obs):
        action = policy(obs)
        seen.append((obs.copy(), action.copy()))
        return action

    recording.reset = policy.reset
    first = run_episode(env, recording, 7)
    again = run_episode(env, policy, 7)
    np.testing.assert_array_equal([i["focal"] for i in first], [i["focal"] for i in again])
    # a fresh rule, reset on another episode, fed the recorded observations: same actions
    replay = make_policy(name, ZOOM_TRACK_ID, policy_kwargs=kwargs)
    env.reset(seed=99)
    replay.reset(env)
    env.close()
    for obs, action in seen:
        np.testing.assert_array_equal(replay(obs), action)


def test_every_zoom_id_is_a_zoom_env():
    from vsgym.commands.zoom_study import ZOOM_ENV_IDS as STUDY_IDS

    assert ZOOM_ENV_IDS == (ZOOM_CONTROL_ID, ZOOM_TRACK_ID) == STUDY_IDS
    for env_id in ZOOM_ENV_IDS:
        sensor, task = env_parts(env_id)
        assert sensor.zoom and task.horizon == vsgym.envs.ZOOM_CONTROL_HORIZON
    sensor, task = env_parts(ZOOM_TRACK_ID)
    assert sensor.exposure > 0 and sensor.features == "raster" and task.speed > 0
    assert env_parts(ZOOM_TRACK_ID, detection="rendered")[0].features == "detected"


def test_the_zoom_study_tunes_and_compares_rules_on_zoom_track(tmp_path):
    import json

    from vsgym.cli import main

    rules = tmp_path / "rules.json"
    argv = ["study", "zoom", "--env", ZOOM_TRACK_ID, "--policies", "zoom-to"]
    tune = ["--tune", "--candidates", "2", "--tune-episodes", "1", "--json", str(rules)]
    assert main(argv + tune) == 0
    doc = json.loads(rules.read_text())
    assert doc["env"] == ZOOM_TRACK_ID and doc["rules"]["zoom-to"]["env_id"] == ZOOM_TRACK_ID
    out = tmp_path / "study.json"
    study = ["--episodes", "1", "--zoom-to", "900", "--tuned", str(rules)]
    assert main(argv + study + ["--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["env"] == ZOOM_TRACK_ID
    assert [r["label"] for r in result["rows"]] == ["zoom-to (tuned)", "zoom to f=900"]
    with pytest.raises(SystemExit) as exc:  # rules tuned on ZoomTrack, refused on ZoomControl
        main(["study", "zoom", "--policies", "zoom-to", "--episodes", "1", "--tuned", str(rules)])
    assert exc.value.code == 2
