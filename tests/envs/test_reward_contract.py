"""The reward contract, on real episodes of every registered id.

From the same seeded start, every episode that ends in success returns more than every
episode that fails, whatever the policy: extreme ones (hold still, full speed along each
axis of the action, full zoom in or out) and the analytic law (or the zoom rules), which
succeed. A test runs both kinds on each id, so that the comparison cannot be empty.
"""

import gymnasium as gym
import numpy as np
import pytest

import vsgym.envs  # noqa: F401
from vsgym.envs import ENV_IDS, MODEL_ENV_IDS
from vsgym.envs.policies import AnalyticPolicy, make_policy
from vsgym.envs.task import (
    PROGRESS_RANGE,
    SUCCESS_MARGIN,
    SUCCESS_REWARD,
    TIME_COST,
    failure_cost,
    progress_potential,
    servo_reward,
)
from vsgym.envs.zoom_residual import best_tuned_rule

ALL_IDS = ENV_IDS + MODEL_ENV_IDS
ZOOM_FAMILY = "vsgym.envs.zoom_control:ZoomControlEnv"
ZOOM_RESIDUAL_FAMILY = "vsgym.envs.zoom_residual:ZoomResidualEnv"


def _entry(env_id):
    return gym.spec(env_id).entry_point


class _MeasuredLaw:
    """IBVS on points from the env's last measurement (so that it runs on the pixel id too),
    as the action of the env: a twist, or a correction of a residual env's base."""

    def __init__(self, env):
        self.env, self.law = env, AnalyticPolicy("points", gain=2.0)
        self.residual = env
        while self.residual is not None and not hasattr(self.residual, "residual_scale"):
            self.residual = getattr(self.residual, "env", None)

    def reset(self, env):
        self.law.reset(env)

    def __call__(self, obs):
        servo = self.env.unwrapped
        m = servo.last_measurement
        if not m.visible.all():
            return np.zeros(self.env.action_space.shape, np.float32)
        action = np.zeros(self.env.action_space.shape)  # a zoom id's focal rate: held
        action[:6] = np.clip(self.law.twist(m.uv) / servo.nominal_model.max_twist, -1, 1)
        if self.residual is not None:  # the law minus the base, in correction units
            base = self.residual.layout.unpack(obs)["base_action"]
            action = (action - base) / self.residual.residual_scale
        return np.clip(action, -1, 1).astype(np.float32)


def _constant(action):
    return lambda obs: action


def _policies(env, env_id):
    """Named policies from extreme to analytic for ``env_id``."""
    shape = env.action_space.shape
    out = {"hold": _constant(np.zeros(shape, np.float32))}
    for axis in range(shape[0]):
        for sign in (1.0, -1.0):
            a = np.zeros(shape, np.float32)
            a[axis] = sign
            out[f"{'+' if sign > 0 else '-'}{axis}"] = _constant(a)
    if _entry(env_id) == ZOOM_FAMILY:
        rule, params = best_tuned_rule()
        out["tuned rule"] = make_policy(rule, env_id, policy_kwargs=params)
        out["margin rule"] = make_policy("margin-zoom", env_id)
    elif _entry(env_id) != ZOOM_RESIDUAL_FAMILY:  # the residual zoom's zero is its rule
        out["law"] = _MeasuredLaw(env)
    return out


def _episode(env, seed, policy):
    obs, _ = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset(env)
    total, done, steps = 0.0, False, 0
    while not done:
        obs, reward, term, trunc, info = env.step(policy(obs))
        total, steps, done = total + reward, steps + 1, term or trunc
    return total, info.get("is_success", info.get("end_reason") == "success"), steps


def _kwargs(env_id):
    # the rendered zoom id on the fast path: the same reward code, without rendering
    fast = {"detection": "fast"} if _entry(env_id) == ZOOM_FAMILY else {}
    return {"control": "kinematic", **fast} if _entry(env_id) != ZOOM_RESIDUAL_FAMILY else {}


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_every_success_outreturns_every_failure_from_the_same_start(env_id):
    env = gym.make(env_id, **_kwargs(env_id))
    both = 0
    for seed in range(6):  # until two starts gave both (the hard id's law fails on some)
        if both == 2:
            break
        results = {name: _episode(env, seed, p) for name, p in _policies(env, env_id).items()}
        wins = {n: r for n, (r, ok, _) in results.items() if ok}
        losses = {n: r for n, (r, ok, _) in results.items() if not ok}
        if wins and losses:
            both += 1
            worst_win, best_loss = min(wins, key=wins.get), max(losses, key=losses.get)
            assert wins[worst_win] > losses[best_loss], (seed, worst_win, best_loss, results)
    env.close()
    assert both, f"no seed of {env_id} gave both a success and a failure"


def test_the_servo_reward_bounds_hold_for_any_errors():
    # the contract's arithmetic on random final errors and ending steps (horizon 300)
    rng = np.random.default_rng(0)
    horizon, e0 = 300, 0.4
    for _ in range(500):
        e_win, e_loss = rng.uniform(0, 2, 2)
        t_win, t_loss = rng.integers(1, horizon + 1, 2)
        win = progress_potential(e_win) - progress_potential(e0) + SUCCESS_REWARD
        win -= TIME_COST * t_win
        cut = progress_potential(e_loss) - progress_potential(e0) - TIME_COST * horizon
        lost = sum(servo_reward(e0, e_loss, False, True, horizon - t_loss).values())
        lost += progress_potential(e0) - progress_potential(e0) - TIME_COST * (t_loss - 1)
        assert win > cut + SUCCESS_MARGIN - 1e-9 and win > lost + SUCCESS_MARGIN
    assert SUCCESS_REWARD == pytest.approx(SUCCESS_MARGIN + PROGRESS_RANGE)
    assert failure_cost(0) > PROGRESS_RANGE


def test_the_zoom_reward_bounds_hold_on_real_states():
    # the step costs over a whole episode, at their caps, stay below the success margin
    env = gym.make("vsgym/ZoomTrack-v0")
    env.reset(seed=2)
    u = env.unwrapped
    task = u.task
    state = u._state(u.last_measurement, joint_limit=False)
    state.steps = 1
    terms = task.evaluate(state).terms
    step_cost = -(terms["precision"] + terms["lost"] + terms["time"])
    assert 0 <= step_cost <= 1.11 / task.horizon + 1e-12
    quit_ = task.evaluate(u._state(u.last_measurement, joint_limit=True)).terms
    assert sum(quit_.values()) < -1.11 - 2.0  # below carrying on to the worst horizon
    env.close()
