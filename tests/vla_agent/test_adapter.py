import numpy as np
import pytest

from vla_agent.adapter import (
    IMAGE_KEY,
    PROMPT_KEY,
    STATE_KEY,
    WRIST_KEY,
    ActionChunker,
    ActionDimensionError,
    make_request,
    to_env_action,
)
from vla_agent.conventions import Conventions


def _obs():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (256, 256, 3), dtype=np.uint8)
    img[:, :128] = 0  # a dark left half, to see mirroring
    return {"agentview_image": img, "wrist_image": img.copy(), "state": np.arange(8, dtype=np.float64)}


def test_request_keys_sizes_and_prompt():
    req = make_request(_obs(), Conventions(mode="e2e"))
    assert set(req) == {IMAGE_KEY, WRIST_KEY, STATE_KEY, PROMPT_KEY}
    assert req[IMAGE_KEY].shape == (224, 224, 3) and req[IMAGE_KEY].dtype == np.uint8
    assert req[STATE_KEY].dtype == np.float32 and req[PROMPT_KEY] == "Play Towers of Hanoi"
    assert req[IMAGE_KEY][:, :100].max() == 0 and req[IMAGE_KEY][:, 124:].max() > 0  # upright: dark on the left


def test_openpi_convention_mirrors_both_images():
    req = make_request(_obs(), Conventions(image="openpi"))
    for key in (IMAGE_KEY, WRIST_KEY):
        assert req[key][:, 124:].max() == 0 and req[key][:, :100].max() > 0  # dark half now on the right


def test_resize_with_pad_keeps_aspect_ratio():
    obs = _obs()
    obs["agentview_image"] = np.full((128, 256, 3), 255, np.uint8)
    req = make_request(obs, Conventions(image_size=224))
    img = req[IMAGE_KEY]
    assert img.shape == (224, 224, 3)
    assert img[:50].max() == 0 and img[-50:].max() == 0 and img[112].min() == 255


def test_planner_guided_prompt_is_the_command_in_the_checkpoints_style():
    cmd = "Place the blue block on the red block."
    assert make_request(_obs(), Conventions(mode="pg"), cmd)[PROMPT_KEY] == cmd
    released = make_request(_obs(), Conventions(mode="pg", command_style="released"), cmd)[PROMPT_KEY]
    assert released == "Place the blue block on top of the red block."
    with pytest.raises(ValueError, match="needs the current sub-task command"):
        make_request(_obs(), Conventions(mode="pg"))


def test_bad_observations_are_named():
    obs = _obs()
    del obs["wrist_image"]
    with pytest.raises(KeyError, match="wrist_image"):
        make_request(obs, Conventions())
    obs = _obs()
    obs["state"] = np.zeros(7)
    with pytest.raises(ValueError, match=r"state must have shape \(8,\)"):
        make_request(obs, Conventions())


def test_rotation_zeroing_gripper_sign_and_clipping():
    a = np.array([0.1, -0.2, 2.0, 0.3, 0.4, 0.5, 0.9])
    out = to_env_action(a, Conventions())
    assert np.allclose(out, [0.1, -0.2, 1.0, 0, 0, 0, 0.9])
    keep = to_env_action(a, Conventions(zero_rotation=False, gripper="close_negative"))
    assert np.allclose(keep, [0.1, -0.2, 1.0, 0.3, 0.4, 0.5, -0.9])


def test_action_dimension_mismatch_is_an_error():
    with pytest.raises(ActionDimensionError, match=r"expected \(H, 7\)"):
        to_env_action(np.zeros(6), Conventions())
    with pytest.raises(ActionDimensionError, match=r"shape \(4, 14\)"):
        ActionChunker(2).push(np.zeros((4, 14)))


def test_chunker_executes_replan_interval_actions_then_asks_again():
    chunker = ActionChunker(3)
    chunk = np.arange(5 * 7, dtype=float).reshape(5, 7)
    asked, executed = 0, []
    for _ in range(7):
        if chunker.needs_chunk():
            chunker.push(chunk + 100 * asked)
            asked += 1
        executed.append(chunker.pop()[0])
    assert asked == 3  # steps 0, 3, 6
    assert executed == [0, 7, 14, 100, 107, 114, 200]


def test_chunker_starts_over_when_the_command_changes():
    chunker = ActionChunker(4)
    assert chunker.needs_chunk("Pick the blue block.")
    chunker.push(np.zeros((4, 7)))
    chunker.pop()
    assert not chunker.needs_chunk("Pick the blue block.")
    assert chunker.needs_chunk("Place the blue block in the left area.")  # new sub-task: new chunk


def test_chunk_shorter_than_replan_interval_is_an_error():
    with pytest.raises(ActionDimensionError, match="fewer than replan_interval=50"):
        ActionChunker(50).push(np.zeros((10, 7)))
