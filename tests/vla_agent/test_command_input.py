"""Planner-guided ACT: the command as a vector, the same in the training data and at run time."""

import subprocess
import sys

import numpy as np
import pytest

from vla_agent.command_input import (
    COMMAND_FEATURE,
    COMMAND_VECTOR_NAMES,
    CommandError,
    command_vector,
)


def _names(vec: np.ndarray) -> list[str]:
    return [COMMAND_VECTOR_NAMES[i] for i in np.flatnonzero(vec)]


@pytest.mark.parametrize("command, names", [
    ("Pick the red block.", ["pick", "block=red"]),
    ("Place the green block in the middle area.", ["place", "block=green", "onto_area=middle"]),
    ("Place the blue block on the yellow block.", ["place", "block=blue", "onto_block=yellow"]),
    ("Place the blue block on top of the yellow block.", ["place", "block=blue", "onto_block=yellow"]),  # released
    ("Pick the purple block.", ["pick", "block=purple"]),
])
def test_commands_of_both_styles_become_their_one_hot_vector(command, names):
    vec = command_vector(command)
    assert vec.dtype == np.float32 and vec.shape == (len(COMMAND_VECTOR_NAMES),) == (15,)
    assert _names(vec) == names


@pytest.mark.parametrize("command, match", [
    ("Play Towers of Hanoi", "not a sub-task command; valid forms"),
    ("Pick the pink block.", r"unknown block colour 'pink'; valid: \['blue', 'red'"),
    ("Place the red block in the top area.", r"unknown area 'top'; valid: \['left', 'middle', 'right'\]"),
    ("", "not a sub-task command"),
    (3, "must be a string"),
])
def test_anything_else_is_named(command, match):
    with pytest.raises(CommandError, match=match):
        command_vector(command)


SMALL_ACT = ("dim_model=32", "n_heads=2", "dim_feedforward=64", "n_encoder_layers=1", "n_decoder_layers=1",
             "n_vae_encoder_layers=1")


@pytest.fixture(scope="module")
def act_pg(tiny_dataset, tmp_path_factory):
    pytest.importorskip("lerobot")
    out = tmp_path_factory.mktemp("act-pg") / "run"
    cmd = [sys.executable, "-m", "vla_agent.cli", "finetune", "--dataset", str(tiny_dataset), "--policy", "act",
           "--mode", "pg", "--full", "--out", str(out), "--steps", "2", "--batch-size", "2", "--save-freq", "2",
           "--log-freq", "1", "--action-horizon", "8", "--warmup-steps", "1", "--no-energy",
           "--image-convention", "upright", "--command-style", "paper",
           *(a for o in SMALL_ACT for a in ("--policy-opt", o))]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def test_the_view_holds_each_frames_command_vector(act_pg, tiny_dataset):
    import json

    import pandas as pd

    view = act_pg / "dataset_view"
    assert not (view / "data").is_symlink()  # rewritten with the column; the source is untouched
    tasks = pd.read_parquet(view / "meta" / "tasks.parquet")
    by_index = {int(i): t for t, i in zip(tasks.index, tasks["task_index"], strict=True)}
    for src in sorted((tiny_dataset / "data").rglob("*.parquet")):
        frames = pd.read_parquet(view / "data" / src.relative_to(tiny_dataset / "data"))
        assert COMMAND_FEATURE not in pd.read_parquet(src).columns
        for task_index, vec in zip(frames["task_index"], frames[COMMAND_FEATURE], strict=True):
            assert np.array_equal(np.asarray(vec, np.float32), command_vector(by_index[int(task_index)]))
    info = json.loads((view / "meta" / "info.json").read_text())
    assert info["features"][COMMAND_FEATURE] == {"dtype": "float32", "shape": [15], "names": list(COMMAND_VECTOR_NAMES)}
    stats = json.loads((view / "meta" / "stats.json").read_text())[COMMAND_FEATURE]
    assert len(stats["mean"]) == 15 and stats["max"][0] == 1.0  # some frame is a pick


def test_planner_guided_act_reads_the_command_it_is_given(act_pg):
    import torch

    from vla_agent.backends.lerobot import LeRobotBackend

    backend = LeRobotBackend(act_pg / "policy")
    assert backend.conventions.mode == "pg" and backend.conventions.command_input == "vector"
    assert COMMAND_FEATURE in backend.loaded.policy.config.input_features
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
    request = {"observation/image": img, "observation/wrist_image": img, "observation/state": np.zeros(8, np.float32)}
    pick = backend._batch({**request, "prompt": "Pick the blue block."})
    assert torch.equal(pick[COMMAND_FEATURE], torch.from_numpy(command_vector("Pick the blue block.")))
    chunks = {}
    for command in ("Pick the blue block.", "Place the blue block on the red block."):
        backend.reset(seed=0)
        chunks[command] = backend.infer({**request, "prompt": command})
        assert chunks[command].shape == (8, 7) and np.all(np.isfinite(chunks[command]))
    assert not np.allclose(*chunks.values())  # the command reaches the policy
    with pytest.raises(ValueError, match="needs a non-empty 'prompt'"):
        backend.infer(request)


def test_the_training_batch_and_the_run_time_request_agree(act_pg):
    """The vector a training frame carries is the one the backend builds from its command."""
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from vla_agent.adapter import make_request
    from vla_agent.backends.lerobot import LeRobotBackend

    backend = LeRobotBackend(act_pg / "policy")
    view = LeRobotDataset("view", root=act_pg / "dataset_view", video_backend="pyav")
    for i in (0, len(view) - 1):
        item = view[i]
        keys = {"agentview_image": "observation.images.image", "wrist_image": "observation.images.wrist_image"}
        obs = {k: (item[v].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8) for k, v in keys.items()}
        obs["state"] = item["observation.state"].numpy()
        batch = backend._batch(make_request(obs, backend.conventions, item["task"]))
        assert torch.equal(batch[COMMAND_FEATURE], item[COMMAND_FEATURE])
        for key in keys.values():
            assert torch.equal(batch[key], item[key])


def test_a_checkpoint_whose_files_disagree_is_refused(act_pg, tmp_path):
    import json
    import shutil

    from vla_agent.backends.lerobot import LeRobotBackend
    from vla_agent.checkpoint import CheckpointError

    policy = tmp_path / "policy"
    shutil.copytree(act_pg / "policy", policy)
    conv = json.loads((policy / "vla_conventions.json").read_text())
    conv["command_input"] = "text"
    (policy / "vla_conventions.json").write_text(json.dumps(conv))
    with pytest.raises(CheckpointError, match=r"reads .observation.environment_state., but its vla_conventions\.json"):
        LeRobotBackend(policy)


def test_export_writes_a_policy_directory_of_any_checkpoint(act_pg, tmp_path):
    from vla_agent.backends.lerobot import LeRobotBackend
    from vla_agent.cli import main
    from vla_agent.finetune import checkpoint_steps

    assert checkpoint_steps(act_pg) == [2]
    assert main(["export", str(act_pg), "--step", "2", "--out", str(tmp_path / "step-2")]) == 0
    exported = LeRobotBackend(tmp_path / "step-2")
    assert exported.conventions == LeRobotBackend(act_pg / "policy").conventions
    assert main(["export", str(act_pg), "--step", "3", "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()
    assert main(["export", str(tmp_path), "--out", str(tmp_path / "y")]) == 2
