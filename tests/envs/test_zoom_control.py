"""vsgym/ZoomControl-v0: the env, its fast detection path, the zoom policies and the agent."""

import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import vsgym.envs  # noqa: F401
from vsgym.cli import main
from vsgym.envs.detect import detect_blobs
from vsgym.envs.evaluation import border_margin, evaluate_policy, wilson_interval
from vsgym.envs.policies import (
    ZOOM_AGENT_MODEL,
    FixedZoom,
    HeuristicZoom,
    ZoomAgent,
    make_policy,
)
from vsgym.envs.raster import rasterize_discs
from vsgym.envs.world import DISC_THICKNESS
from vsgym.envs.zoom_control import OBSERVATION_NAMES
from vsgym.geometry import invert, transform_points

ID = "vsgym/ZoomControl-v0"
SHORT = {"horizon": 12}


@pytest.fixture(scope="module")
def env():
    e = gym.make(ID)
    yield e
    e.close()


@pytest.mark.parametrize("detection", ["rendered", "fast"])
def test_env_checkers(detection):
    e = gym.make(ID, detection=detection, render_mode="rgb_array")
    check_env(e.unwrapped)
    sb3_check_env(e.unwrapped, warn=True)
    e.close()


def test_observation_reward_and_info(env):
    obs, info = env.reset(seed=3)
    assert obs.shape == (len(OBSERVATION_NAMES),) and env.observation_space.contains(obs)
    assert obs[OBSERVATION_NAMES.index("visible_fraction")] == 1.0  # in view at the start
    assert obs[OBSERVATION_NAMES.index("focal")] == pytest.approx(-1.0)  # the widest focal
    obs, reward, term, trunc, info = env.step(np.array([0.5], dtype=np.float32))
    assert env.observation_space.contains(obs)
    assert set(info["reward_terms"]) == {"precision", "lost", "time", "final", "success", "failure"}
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    assert info["reward_terms"]["precision"] < 0 and info["detection_error_px"] > 0
    assert not (term or trunc)


def test_zoom_rate_follows_the_action_within_the_lens(env):
    env.reset(seed=0)
    u = env.unwrapped
    lens, dt = u.camera0.zoom, u.robot.dt
    f0 = u.camera.f
    env.step(np.zeros(1))
    assert u.camera.f == f0
    env.step(np.ones(1))
    assert u.camera.f == pytest.approx(f0 + lens.max_rate * dt)
    env.step(np.full(1, -5.0))  # clipped to -1, then to the lens' range
    assert u.camera.f == pytest.approx(lens.f_min)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_and_misshapen_actions_raise(env, bad):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN or infinite"):
        env.step(np.array([bad]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2))


def test_same_seed_same_episode():
    runs = []
    for _ in range(2):
        e = gym.make(ID, **SHORT)
        obs, _ = e.reset(seed=7)
        trace = [obs]
        for _ in range(8):
            trace.append(e.step(np.array([0.3]))[0])
        runs.append(np.array(trace))
        e.close()
    np.testing.assert_array_equal(runs[0], runs[1])


def test_episode_runs_to_the_horizon_and_scores_final_accuracy():
    e = gym.make(ID, **SHORT)
    e.reset(seed=1)
    for k in range(12):
        _, _, term, trunc, info = e.step(np.zeros(1))
        assert not trunc  # the horizon ends the task: terminated, with its final term
        assert term == (k == 11)
        if k < 11:
            assert info["reward_terms"]["final"] == 0.0
    assert info["reward_terms"]["final"] != 0.0  # far from the goal after 12 steps: negative
    assert not info["is_success"]
    e.close()


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="initial_focal"):
        gym.make(ID, initial_focal=5000.0)
    with pytest.raises(ValueError, match="detection"):
        gym.make(ID, detection="magic")
    with pytest.raises(ValueError, match="horizon"):
        gym.make(ID, horizon=0)


def test_fixed_narrow_zoom_loses_the_target_where_the_widest_does_not():
    """The starts are in view at f_min; at a long fixed focal some are not."""
    lost = {}
    for f in (300.0, 900.0):
        e = gym.make(ID, initial_focal=f)
        lost[f] = sum(e.reset(seed=s)[1]["visible_count"] < 7 for s in range(12))
        e.close()
    assert lost[300.0] == 0 and lost[900.0] >= 3


def _disc_views(env, seeds, diameter):
    """Detected-vs-true centroid errors of rendered and rasterized discs of ``diameter`` px."""
    u = env.unwrapped
    lens = u.camera0.zoom
    err = {"rendered": [], "fast": []}
    for s in seeds:
        env.reset(seed=int(s))
        T_ct = invert(u.camera_pose) @ u.T_wt
        X = transform_points(T_ct, u.target.points)
        f = float(np.clip(diameter * X[:, 2].mean() / (2 * u.disc_radius), lens.f_min, lens.f_max))
        u.sensor.camera = u.camera0.with_focal(f)
        n = T_ct[:3, 2]
        fast = rasterize_discs(u.camera, X - 0.5 * DISC_THICKNESS * n, n, u.disc_radius)
        rendered = detect_blobs(u.sensor.render(u.camera_pose), u.sensor.palette)
        true, ok = u.camera.project(X)
        inside = ok & fast.found & rendered.found[:7]  # discs cut by the border included
        for name, det in (("fast", fast), ("rendered", rendered)):
            err[name] += list(np.linalg.norm(det.uv[:7][inside] - true[inside], axis=1))
    return {k: np.array(v) for k, v in err.items()}


@pytest.mark.parametrize("diameter", [3, 6, 12, 24])
def test_fast_detection_matches_rendered_detection_statistics(env, diameter):
    """Mean, spread and 90th percentile of the centroid error agree within 10 %.

    At 24 px the target overflows the image in some views: border truncation counts.
    """
    err = _disc_views(env, np.arange(100, 120), diameter)
    assert len(err["fast"]) >= 40
    for stat in (np.mean, np.std, lambda e: np.percentile(e, 90)):
        r, f = stat(err["rendered"]), stat(err["fast"])
        assert abs(f - r) <= 0.1 * r, (diameter, r, f)


def test_fast_detection_truncates_at_the_border_like_the_image(env):
    env.reset(seed=0)
    u = env.unwrapped
    T_ct = invert(u.camera_pose) @ u.T_wt
    X = transform_points(T_ct, u.target.points)
    n = T_ct[:3, 2]
    for f in np.linspace(600.0, 2400.0, 19):  # zoom in until the target overflows the image
        u.sensor.camera = u.camera0.with_focal(f)
        fast = rasterize_discs(u.camera, X - 0.5 * DISC_THICKNESS * n, n, u.disc_radius)
        if not fast.found.all():
            break
    rendered = detect_blobs(u.sensor.render(u.camera_pose), u.sensor.palette)
    np.testing.assert_array_equal(fast.found, rendered.found[:7])
    assert 0 < fast.found.sum() < 7
    both = fast.found
    assert np.abs(fast.pixels[both] - rendered.pixels[:7][both]).max() <= 0.02 * fast.pixels.max()
    np.testing.assert_allclose(fast.uv[both], rendered.uv[:7][both], atol=0.05)


def test_heuristic_and_fixed_zoom_policies():
    e = gym.make(ID, **SHORT)
    heuristic = HeuristicZoom()
    with pytest.raises(ValueError, match="reset"):
        heuristic(np.zeros(12))
    e.reset(seed=2)
    heuristic.reset(e)
    a = heuristic(None)
    assert a.shape == (1,) and a[0] > 0  # a small target at the widest focal: zoom in
    assert FixedZoom()(None)[0] == 0.0
    e.close()


def test_make_policy_pairs_policies_and_envs():
    assert isinstance(make_policy("heuristic-zoom", ID), HeuristicZoom)
    with pytest.raises(ValueError, match="ZoomControl"):
        make_policy("zoom-agent", "vsgym/PinholeServo-v0")
    with pytest.raises(ValueError, match="zoom policy"):
        make_policy("sdelta", ID)


def test_shipped_agent_loads_and_zooms_in():
    assert ZOOM_AGENT_MODEL.is_file() and ZOOM_AGENT_MODEL.stat().st_size < 2_000_000
    agent = ZoomAgent()
    result = evaluate_policy(ID, agent, 1, seed=20_000, env_kwargs={"horizon": 40})
    focal = result.episodes[0].focal
    assert focal[-1] > focal[0]  # from the widest focal, the agent zooms in
    with pytest.raises(FileNotFoundError):
        ZoomAgent("no/such/model.zip")


def test_wilson_interval():
    lo, hi = wilson_interval(190, 200)
    assert lo < 0.95 < hi and 0.90 < lo and hi < 0.98
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0
    # the closed form (z = Phi^-1(0.975)): the README's intervals, e.g. 199 of 200
    z, p, n = 1.959963984540054, 199 / 200, 200
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    np.testing.assert_allclose(wilson_interval(199, 200), [centre - half, centre + half])
    assert [round(100 * v, 1) for v in wilson_interval(199, 200)] == [97.2, 99.9]


def test_evaluate_and_study_commands(tmp_path, capsys):
    out = tmp_path / "eval.json"
    argv = ["evaluate", "--env", ID, "--controller", "heuristic-zoom", "--episodes", "1"]
    assert main(argv + ["--env-kwargs", "horizon=10", "--json", str(out)]) == 0
    assert out.is_file()
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--env", ID, "--controller", "sdelta", "--episodes", "1"])
    assert exc.value.code == 2
    assert "zoom policy" in capsys.readouterr().err


def test_zoom_agent_trains_saves_resumes_and_evaluates(tmp_path, tiny_ppo):
    """A few hundred steps on the fast path, resumed, then evaluated on rendered images."""
    from vsgym.training.train import latest_checkpoint, train

    hp = tiny_ppo
    kwargs = {"detection": "fast", "horizon": 32, "max_episode_steps": 32}
    common = dict(log_folder=tmp_path / "logs", eval_freq=128, eval_episodes=1, save_freq=128)
    first = train(ID, "ppo", timesteps=128, env_kwargs=kwargs, hyperparams=hp, **common)
    assert latest_checkpoint(first.run_dir)[0] == 128
    resumed = train(ID, "ppo", timesteps=256, resume=True, **common)
    assert resumed.run_dir == first.run_dir and resumed.num_timesteps == 256
    agent = ZoomAgent(first.run_dir / "model.zip")
    result = evaluate_policy(ID, agent, 1, seed=20_000, env_kwargs={"horizon": 8})
    assert result.episodes[0].steps == 8


def test_zoom_policies_run_on_a_process_pool_with_identical_results():
    """The agent pickles to workers (its model loads there) and gives the same episodes."""
    kwargs = {"horizon": 15}
    for policy in (ZoomAgent(), HeuristicZoom()):
        one, two = (
            evaluate_policy(ID, policy, 4, seed=20_000, env_kwargs=kwargs, workers=w)
            for w in (1, 2)
        )
        for a, b in zip(one.episodes, two.episodes):
            np.testing.assert_array_equal(a.focal, b.focal)
            np.testing.assert_array_equal(a.pose_errors, b.pose_errors)


def test_zoom_study_writes_its_table_and_figure(tmp_path, capsys):
    out = tmp_path / "study"
    argv = ["study", "zoom", "--episodes", "1", "--focals", "300", "--policies",
            "fixed-zoom,heuristic-zoom", "--json", str(out / "zoom.json"),
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    doc = json.loads((out / "zoom.json").read_text())
    labels = [r["label"] for r in doc["rows"]]
    # the shipped tuned rules (envs/models/zoom_rules.json) add a tuned row
    tuned = "heuristic-zoom (tuned)"
    assert labels == ["fixed f=300", tuned, "heuristic-zoom", "heuristic, band 0.6-0.7"]
    assert doc["tuning_budget_episodes"] == {"heuristic-zoom": 500}
    assert doc["seeds"] == [20_000, 20_000]
    assert (out / "zoom.png").read_bytes()[:4] == b"\x89PNG"
    rows = {r["label"]: r for r in doc["rows"]}
    # the cost: the tuned JSON's budget, 0 for the rules as shipped
    assert rows[tuned]["cost"] == {"what": "tuning", "value": 500, "unit": "episodes",
                                   "source": doc["tuned_rules"]}  # fmt: skip
    assert rows["fixed f=300"]["cost"]["value"] == 0 and doc["learned_summary"] == {}
    for row in doc["rows"]:  # paired bootstrap of the errors against the best rule
        v = row["vs_reference"]
        for key in ("final_translation_error_mm_difference", "final_rotation_error_deg_difference"):
            assert v[key]["ci95"][0] <= v[key]["estimate"] <= v[key]["ci95"][1]
        margin = row["median_border_margin"]
        assert len(margin) == len(row["median_focal_px"]) and 0 <= min(margin) < 0.5
    ref = rows[doc["rows"][0]["vs_reference"]["reference"]]
    assert ref["vs_reference"]["final_translation_error_mm_difference"]["ci95"] == [0.0, 0.0]
    assert "cost 500 ep" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["study", "zoom", "--policies", "magic-zoom"])
    assert exc.value.code == 2 and "magic-zoom" in capsys.readouterr().err


def test_border_margin_is_the_smallest_margin_of_the_visible_points():
    uv = np.array([[32.0, 120.0], [160.0, 228.0], [400.0, 10.0]])
    assert border_margin(uv, [2], (320, 240)) == pytest.approx(0.05)  # 12 px of 240, bottom
    assert border_margin(uv, [0, 1, 2], (320, 240)) == 0.0  # nothing visible


def test_the_zoom_figure_has_a_margin_panel():
    from vsgym.plotting import plot_zoom_comparison

    row = {"label": "rule", "success_rate": 0.5, "success_rate_ci95": [0.2, 0.8],
           "final_translation_error_mm": {"median": 1.0, "ci95": [0.5, 2.0]},
           "detection_error_px": 0.1}  # fmt: skip
    traces = {"rule": np.array([300.0, 600.0])}
    fig = plot_zoom_comparison([row], traces, dt=0.1, tolerance=(0.002, 0.5))
    assert len(fig.axes) == 4
    margins = {"rule": np.array([0.3, 0.1])}
    fig = plot_zoom_comparison([row], traces, dt=0.1, tolerance=(0.002, 0.5), margin_traces=margins)
    assert len(fig.axes) == 5 and fig.axes[4].get_title() == "median smallest border margin"
    np.testing.assert_array_equal(fig.axes[4].lines[0].get_ydata(), [0.3, 0.1])


def test_study_zoom_groups_models_by_algorithm(tmp_path):
    from vsgym.commands.zoom_study import model_groups

    paths = []
    for i, algo in enumerate(["ppo", "sac", "ppo"]):
        path = tmp_path / f"m{i}.zip"
        path.write_bytes(b"")  # the record names the algorithm; the zip is not read
        path.with_suffix(".json").write_text(json.dumps({"algo": algo}))
        paths.append(path)
    assert model_groups("zoom-agent", paths) == [
        ("zoom-agent-ppo-1", "zoom-agent-ppo"),
        ("zoom-agent-sac", "zoom-agent-sac"),
        ("zoom-agent-ppo-2", "zoom-agent-ppo"),
    ]
    # one algorithm: the kind itself is the group (its mean ± std over training seeds)
    assert model_groups("zoom-agent", [paths[0], paths[2]]) == [
        ("zoom-agent-1", "zoom-agent"),
        ("zoom-agent-2", "zoom-agent"),
    ]


def test_study_zoom_puts_a_model_of_another_env_in_a_row_of_its_own(tmp_path):
    from vsgym.commands.zoom_study import model_groups

    paths = []
    for i, (algo, env_id) in enumerate(
        [("ppo", "vsgym/ZoomControlFast-v0"), ("ppo", "vsgym/ZoomTrack-v0"),
         ("ppo", "vsgym/ZoomTrack-v0"), ("sac", "vsgym/ZoomTrack-v0")]  # fmt: skip
    ):
        path = tmp_path / f"m{i}.zip"
        path.write_bytes(b"")
        path.with_suffix(".json").write_text(json.dumps({"algo": algo, "env_id": env_id}))
        paths.append(path)
    assert model_groups("zoom-agent", paths, "vsgym/ZoomTrack-v0") == [
        ("zoom-agent-ppo@ZoomControlFast", "zoom-agent-ppo@ZoomControlFast"),
        ("zoom-agent-ppo-1", "zoom-agent-ppo"),
        ("zoom-agent-ppo-2", "zoom-agent-ppo"),
        ("zoom-agent-sac", "zoom-agent-sac"),
    ]
    # on the static study the static agent's training variant is its own env
    assert model_groups("zoom-agent", paths[:1], "vsgym/ZoomControl-v0") == [
        ("zoom-agent", "zoom-agent")
    ]
