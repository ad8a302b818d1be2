import json

import numpy as np
import pytest

from vla_agent.conventions import (
    CONVENTIONS_FILE,
    ConventionError,
    Conventions,
    infer_gripper_convention,
    orient_image,
    restyle_command,
)


def test_defaults_are_the_papers():
    c = Conventions()
    assert (c.image_size, c.replan_interval, c.zero_rotation, c.gripper) == (224, 50, True, "close_positive")
    assert c.prompt == "Play Towers of Hanoi"


@pytest.mark.parametrize("field, value, match", [
    ("image", "flipped", r"image must be one of \['upright', 'openpi'\]"),
    ("command_style", "short", r"command_style must be one of \['paper', 'released'\]"),
    ("mode", "both", r"mode must be one of \['e2e', 'pg'\]"),
    ("replan_interval", 0, "replan_interval must be a positive integer"),
    ("action_dim", 6, "action_dim must be 7"),
])
def test_bad_values_are_named(field, value, match):
    with pytest.raises(ConventionError, match=match):
        Conventions(**{field: value})


def test_round_trip_and_file_errors(tmp_path):
    c = Conventions(mode="pg", image="openpi", command_style="released", replan_interval=10)
    c.save(tmp_path)
    assert Conventions.load(tmp_path) == c
    data = json.loads((tmp_path / CONVENTIONS_FILE).read_text())
    data["colour"] = "x"
    (tmp_path / CONVENTIONS_FILE).write_text(json.dumps(data))
    with pytest.raises(ConventionError, match=r"unknown convention field\(s\) \['colour'\]"):
        Conventions.load(tmp_path)
    with pytest.raises(ConventionError, match=r"vla_conventions\.json is missing"):
        Conventions.load(tmp_path / "nowhere")


def test_request_must_match_what_the_checkpoint_was_trained_with():
    trained = Conventions(mode="e2e", image="upright")
    with pytest.raises(ConventionError, match="trained with image convention 'upright', but 'openpi' was requested"):
        trained.check_request(image="openpi")
    with pytest.raises(ConventionError, match="trained with mode 'e2e', but 'pg'"):
        trained.check_request(mode="pg")
    assert trained.check_request(image="upright", replan_interval=5, zero_rotation=False).replan_interval == 5
    with pytest.raises(ConventionError, match="cannot be requested"):
        trained.check_request(gripper="close_negative")


def test_openpi_orientation_is_the_raw_frame_flipped_on_both_axes():
    raw = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)  # what OpenGL renders
    upright = raw[::-1]  # what the env returns
    assert np.array_equal(orient_image(upright, "openpi"), raw[::-1, ::-1])  # what the paper's runner sent
    assert np.array_equal(orient_image(upright, "upright"), upright)
    with pytest.raises(ConventionError, match="must be one of"):
        orient_image(upright, "mirror")


def test_command_styles():
    paper = "Place the red block on the green block."
    released = "Place the red block on top of the green block."
    assert restyle_command(paper, "released") == released
    assert restyle_command(released, "paper") == paper
    assert restyle_command(paper, "paper") == paper
    for same in ("Pick the red block.", "Place the red block in the left area."):
        assert restyle_command(same, "released") == same


def test_gripper_sign_is_read_from_the_data():
    n = 40
    close = np.r_[np.zeros(n // 2), np.ones(n // 2)].astype(bool)
    fingers = np.where(close, 0.01, 0.04)
    states = np.zeros((n, 8))
    states[:, 6], states[:, 7] = fingers, -fingers
    actions = np.zeros((n, 7))
    actions[:, 6] = np.where(close, 1.0, -1.0)
    assert infer_gripper_convention(actions, states) == "close_positive"
    actions[:, 6] *= -1
    assert infer_gripper_convention(actions, states) == "close_negative"
    actions[:, 6] = 1.0
    with pytest.raises(ConventionError, match="cannot tell the gripper convention"):
        infer_gripper_convention(actions, states)
