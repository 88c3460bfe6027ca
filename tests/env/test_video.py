"""Gymnasium's RecordVideo records EDTDoublePendulum-v0 episodes to mp4 (needs the ``[video]`` extra: moviepy)."""

import gymnasium as gym
import numpy as np
import pytest

import edt_gym  # noqa: F401  (registers the environment)

moviepy = pytest.importorskip("moviepy", reason="the [video] extra (moviepy) is not installed")


def test_record_video_writes_an_mp4_of_an_episode(tmp_path):
    steps = 12
    folder = tmp_path / "videos"
    env = gym.make("EDTDoublePendulum-v0", render_mode="rgb_array", max_episode_steps=steps)
    fps = env.metadata["render_fps"]
    env = gym.wrappers.RecordVideo(env, video_folder=str(folder), name_prefix="edt", episode_trigger=lambda e: True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.array([0.5, -0.5], dtype=np.float32))
        done = terminated or truncated
    env.close()  # writes the video of the episode
    videos = sorted(folder.glob("*.mp4"))
    assert [v.name for v in videos] == ["edt-episode-0.mp4"]
    data = videos[0].read_bytes()
    assert len(data) > 1000 and data[4:8] == b"ftyp"  # an MP4 container
    clip = moviepy.VideoFileClip(str(videos[0]))
    try:  # the frames of the reset and of every step, at the environment's frame rate and frame size
        assert tuple(clip.size) == (720, 420)
        assert clip.duration == pytest.approx((steps + 1) / fps, abs=1.5 / fps)
        assert clip.get_frame(0).std() > 10  # a picture, not a blank frame
    finally:
        clip.close()
