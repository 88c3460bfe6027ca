"""edt_gym.rendering: the frames carry a key to the satellites, tethers and current bars, at an unchanged size."""

import gymnasium as gym
import numpy as np
import pytest

import edt_gym  # noqa: F401  (registers the environment)
from edt_gym import rendering


def _frame(task: str) -> np.ndarray:
    env = gym.make("EDTDoublePendulum-v0", task=task, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.array([0.7, -0.4], dtype=np.float32))  # one positive and one negative current bar
    frame = env.render()
    env.close()
    return frame


def _has_colour(region: np.ndarray, colour: tuple[int, int, int]) -> bool:
    return bool(np.all(region == np.array(colour, dtype=np.uint8), axis=-1).any())


@pytest.mark.parametrize("task", ["stabilize", "track"])
def test_the_frame_has_a_key_and_keeps_its_size(task):
    frame = _frame(task)
    assert frame.shape == (rendering.HEIGHT, rendering.WIDTH, 3) == (420, 720, 3) and frame.dtype == np.uint8
    left, top, width, height = rendering.KEY_RECT
    assert 0 <= left and left + width <= rendering.WIDTH and 0 <= top and top + height <= rendering.HEIGHT
    key = frame[top : top + height, left : left + width]
    # a swatch of every marker, line and bar colour of the picture, and the key's own text
    swatches = {
        "mother satellite": rendering._SATS[0],
        "subsatellite 1": rendering._SATS[1],
        "subsatellite 2": rendering._SATS[2],
        "tethers": rendering._TETHER,
        "centre of mass": rendering._CENTRE,
        "positive current": rendering._POSITIVE,
        "negative current": rendering._NEGATIVE,
    }
    if task == "track":
        swatches["reference tethers"] = rendering._REF
    missing = [name for name, colour in swatches.items() if not _has_colour(key, colour)]
    assert not missing, f"no key entry for {missing}"
    assert (key.max(axis=-1) < 60).sum() > 500  # dark text: the labels
    assert _has_colour(key, rendering._REF) == (task == "track")  # the reference only where it is drawn


def test_the_key_leaves_the_rest_of_the_frame_to_the_picture():
    frame = _frame("track")
    left, top, width, height = rendering.KEY_RECT
    outside = frame.copy()
    outside[top : top + height, left : left + width] = 255
    # the orbit view, the close-up and the bars are still drawn around the key
    assert _has_colour(outside, rendering._EARTH) and _has_colour(outside, rendering._SATS[0])
    assert _has_colour(outside, rendering._POSITIVE) and _has_colour(outside, rendering._NEGATIVE)
