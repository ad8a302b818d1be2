import numpy as np
import pytest

from vla_agent.preprocess import resize_with_pad, to_lerobot_frame


def test_square_image_fills_the_frame():
    img = np.full((256, 256, 3), 200, np.uint8)
    out = resize_with_pad(img)
    assert out.shape == (224, 224, 3) and out.dtype == np.uint8
    assert out.min() == 200


def test_wide_image_is_padded_top_and_bottom():
    img = np.full((100, 200, 3), 255, np.uint8)
    out = resize_with_pad(img, 224, 224)
    assert out[:50].max() == 0 and out[-50:].max() == 0  # bars
    assert out[112, :].min() == 255  # content spans the width


def test_bad_image_is_rejected():
    with pytest.raises(ValueError, match="uint8 HxWx3"):
        resize_with_pad(np.zeros((10, 10), np.uint8))


def test_lerobot_frame_keys():
    obs = {
        "agentview_image": np.zeros((256, 256, 3), np.uint8),
        "wrist_image": np.zeros((256, 256, 3), np.uint8),
        "state": np.arange(8, dtype=np.float64),
    }
    frame = to_lerobot_frame(obs, "Pick the blue block.")
    assert frame["observation.images.image"].shape == (224, 224, 3)
    assert frame["observation.state"].dtype == np.float32
    assert frame["task"] == "Pick the blue block."
    with pytest.raises(KeyError, match="wrist_image"):
        to_lerobot_frame({"agentview_image": obs["agentview_image"], "state": obs["state"]}, "x")
