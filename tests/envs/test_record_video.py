"""gymnasium.wrappers.RecordVideo records a vsgym episode (moviepy from the [envs] extra)."""

import gymnasium as gym
import imageio.v3 as iio
import numpy as np
from gymnasium.wrappers import RecordVideo


def test_record_video_writes_every_frame_of_an_episode(tmp_path):
    steps = 12
    env = gym.make(
        "vsgym.envs:vsgym/PinholeServo-v0", render_mode="rgb_array", max_episode_steps=steps
    )
    env = RecordVideo(env, str(tmp_path), episode_trigger=lambda e: e == 0, disable_logger=True)
    env.reset(seed=0)
    first = env.render()
    done, n = False, 0
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(env.action_space.shape))
        done, n = terminated or truncated, n + 1
    assert len(env.recorded_frames) == steps + 1  # the reset frame and one per step
    env.close()
    assert n == steps  # standing still neither succeeds nor loses the target
    (video,) = tmp_path.glob("rl-video-episode-0.mp4")
    frames = iio.imread(video, index=None)
    # moviepy 2.2 leaves the last image out of the file (13 images gave 12 frames here);
    # each frame is the eye-in-hand image render() returns
    assert frames.shape[0] in (steps, steps + 1) and frames.shape[1:] == first.shape
    assert np.abs(frames[0].astype(int) - first.astype(int)).mean() < 8  # mp4 is lossy
