"""No reward pays for quitting: on real episodes, failing at once scores below holding still.

For every env id, from the same seeded start: episode A ends on a failure as fast as the
action allows (full speed sideways and turning: the target leaves the image); episode B holds still
(a zero action, or the base controller for the residual env) to the horizon. A's return
must be below B's, whatever B's outcome.
"""

import gymnasium as gym
import numpy as np
import pytest

import vsgym.envs  # noqa: F401
from vsgym.envs import (
    ENV_IDS,
    RESIDUAL_ENV_ID,
    TRUE_SYSTEM_ENV_IDS,
    ZOOM_ENV_IDS,
    ZOOM_RESIDUAL_ENV_IDS,
)
from vsgym.envs.task import SUCCESS_REWARD, failure_cost, progress_potential, servo_reward

ZOOM_IDS = ZOOM_ENV_IDS + ZOOM_RESIDUAL_ENV_IDS

QUIT_KWARGS = {
    env_id: {"base": "none", "residual_scale": 1.0}
    for env_id in (RESIDUAL_ENV_ID, *TRUE_SYSTEM_ENV_IDS)
}


def _episode(env, seed, action):
    env.reset(seed=seed)
    total, done, info, steps = 0.0, False, {}, 0
    while not done:
        _, reward, term, trunc, info = env.step(action)
        total += reward
        steps += 1
        done = term or trunc
    return total, info, steps


@pytest.mark.parametrize("env_id", [e for e in ENV_IDS if e not in ZOOM_IDS])
@pytest.mark.parametrize("seed", [0, 3])
def test_quitting_scores_below_holding_still(env_id, seed):
    env = gym.make(env_id, control="kinematic", **QUIT_KWARGS.get(env_id, {}))
    n = env.action_space.shape[0]
    sideways = np.zeros(n)
    sideways[[0, 4]] = 1.0  # translate and turn: even the fisheye loses the target
    quit_return, quit_info, quit_steps = _episode(env, seed, sideways)
    assert quit_info["end_reason"] in ("lost_features", "joint_limit")
    assert quit_steps < 100  # it did quit early
    hold_return, hold_info, hold_steps = _episode(env, seed, np.zeros(n))
    assert hold_steps > quit_steps
    assert quit_return < hold_return, (quit_return, hold_return, hold_info["end_reason"])
    env.close()


@pytest.mark.parametrize("env_id", ZOOM_IDS)
def test_a_zoom_control_joint_limit_scores_below_holding_the_zoom(env_id):
    # the agent only zooms, so a failure (a joint limit) is forced on a real state
    env = gym.make(env_id, detection="fast")
    hold_return, _, steps = _episode(env, 4, np.zeros(1))
    assert steps == env.unwrapped.horizon
    env.reset(seed=4)
    _, first_reward, *_ = env.step(np.zeros(1))
    u = env.unwrapped
    state = u._state(u.last_measurement, joint_limit=True)
    quit_reward = sum(u.task.evaluate(state).terms.values())
    assert quit_reward < first_reward and quit_reward < hold_return
    env.close()


def test_servo_reward_bound_holds_for_every_carry_on():
    # the bound in numbers: the best failure vs the worst carrying-on without failing
    rng = np.random.default_rng(0)
    horizon = 300
    for _ in range(200):
        t = int(rng.integers(1, horizon))
        e_prev = rng.uniform(0, 2)
        quit_ = servo_reward(e_prev, 0.0, False, True, horizon - t)  # best case of a failure
        worst = progress_potential(2.0) - progress_potential(e_prev) - 0.01 * (horizon - t + 1)
        assert sum(quit_.values()) < worst
    e_prev, e = np.array([0.3, 0.3]), np.array([0.1, 0.5])
    terms = servo_reward(e_prev, e, [True, False], [False, True], 5)
    expected = 3.0 * np.log((e_prev + 1e-3) / (e + 1e-3))
    np.testing.assert_allclose(terms["progress"], expected)
    np.testing.assert_allclose(terms["failure"], [0.0, -failure_cost(5)])
    np.testing.assert_allclose(terms["success"], [SUCCESS_REWARD, 0.0])
    assert failure_cost(0, 0.0) == pytest.approx(3.0 * np.log(2.001 / 0.001))


def test_a_zoom_cannot_stand_in_for_the_approach():
    """Backed off k times along the axis and zoomed in k times, the image equals the
    reference: the feature error of the reward, taken at the reference focal, does not."""
    from vsgym.cameras import PinholeCamera, ZoomLens
    from vsgym.envs.task import feature_error

    lens = ZoomLens(100.0, 1000.0)
    cam0 = PinholeCamera(200.0, 64.0, 64.0, 128, 128, zoom=lens)
    X = np.array([[-0.05, -0.05, 0.3], [0.05, -0.05, 0.3], [0.05, 0.05, 0.3], [-0.05, 0.05, 0.3]])
    uv_star, _ = cam0.project(X)
    k, seen = 2.0, np.ones(4, bool)
    zoomed = cam0.with_focal(k * cam0.f)
    uv, _ = zoomed.project(X * [1, 1, k])
    np.testing.assert_allclose(uv, uv_star, atol=1e-9)  # the image cannot tell
    assert feature_error(uv, seen, uv_star, zoomed) == pytest.approx(0.0, abs=1e-12)
    assert feature_error(uv, seen, uv_star, zoomed, cam0.f) > 0.1
    # at the goal pose the zoom alone changes nothing once rescaled
    uv_goal, _ = zoomed.project(X)
    assert feature_error(uv_goal, seen, uv_star, zoomed, cam0.f) == pytest.approx(0, abs=1e-12)
