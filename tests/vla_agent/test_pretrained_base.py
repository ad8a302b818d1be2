"""Fine-tuning a pretrained SmolVLA whose cameras, state and action are not ours (``--base DIR``).

The base is built from configuration in ``lerobot/smolvla_base``'s layout (cameras
``observation.images.camera1``-``camera3``, a 6-value state and action) and saved locally as
the Hub holds it, so the test runs offline.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("lerobot")
pytest.importorskip("peft")

from conftest import TINY_POLICY_OPTS

HUB_CAMERAS = ("observation.images.camera1", "observation.images.camera2", "observation.images.camera3")


@pytest.fixture(scope="module")
def hub_layout_base(tmp_path_factory):
    """A SmolVLA saved as ``lerobot/smolvla_base`` is (its features; a tiny VLM)."""
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.factory import (
        get_policy_class,
        make_policy_config,
        make_pre_post_processors,
    )

    root = tmp_path_factory.mktemp("hub")
    vlm = root / "tiny-vlm"
    subprocess.run([sys.executable, "-m", "vla_agent.cli", "backbone", str(vlm)], check=True, capture_output=True)
    inputs = {"observation.state": PolicyFeature(FeatureType.STATE, (6,)),
              **{k: PolicyFeature(FeatureType.VISUAL, (3, 256, 256)) for k in HUB_CAMERAS}}
    options = dict(o.split("=", 1) for o in TINY_POLICY_OPTS)
    config = make_policy_config("smolvla", device="cpu", push_to_hub=False, vlm_model_name=str(vlm),
                                load_vlm_weights=False, input_features=inputs,
                                output_features={"action": PolicyFeature(FeatureType.ACTION, (6,))},
                                chunk_size=10, n_action_steps=10, num_vlm_layers=2,
                                resize_imgs_with_padding=json.loads(options["resize_imgs_with_padding"]),
                                num_steps=int(options["num_steps"]))
    base = root / "smolvla_base"
    get_policy_class("smolvla")(config).save_pretrained(base)
    pre, post = make_pre_post_processors(config, dataset_stats=None)
    pre.save_pretrained(base)
    post.save_pretrained(base)
    return base, vlm


@pytest.fixture(scope="module")
def finetuned(hub_layout_base, tiny_dataset, tmp_path_factory):
    base, _ = hub_layout_base
    out = tmp_path_factory.mktemp("ft-base") / "run"
    cmd = [sys.executable, "-m", "vla_agent.cli", "finetune", "--dataset", str(tiny_dataset), "--policy", "smolvla",
           "--mode", "pg", "--base", str(base), "--out", str(out), "--lora-r", "4", "--steps", "2", "--batch-size", "2",
           "--save-freq", "2", "--log-freq", "1", "--action-horizon", "10", "--warmup-steps", "1", "--no-energy",
           "--image-convention", "upright", "--command-style", "paper"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return out, proc


def test_the_base_is_fitted_to_our_features_and_cameras_renamed(finetuned, hub_layout_base):
    out, proc = finetuned
    assert "cameras renamed for the base" in proc.stderr
    config = json.loads((out / "base" / "config.json").read_text())
    assert config["input_features"] == {
        "observation.state": {"type": "STATE", "shape": [8]},
        "observation.images.camera1": {"type": "VISUAL", "shape": [3, 64, 64]},
        "observation.images.camera2": {"type": "VISUAL", "shape": [3, 64, 64]}}
    assert config["output_features"] == {"action": {"type": "ACTION", "shape": [7]}}
    assert (out / "base" / "model.safetensors").is_symlink()  # the pretrained weights, linked
    log = (out / "train.log").read_text()
    assert '--rename_map={"observation.images.image": "observation.images.camera1", ' \
           '"observation.images.wrist_image": "observation.images.camera2"}' in log


def test_the_fine_tuned_policy_renames_at_run_time_and_acts_in_7_dimensions(finetuned, tiny_dataset):
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from vla_agent.adapter import make_request
    from vla_agent.backends.lerobot import LeRobotBackend
    from vla_agent.checkpoint import inspect_checkpoint

    out, _ = finetuned
    info = inspect_checkpoint(out / "policy")
    assert info.camera_map == {"observation.images.image": "observation.images.camera1",
                               "observation.images.wrist_image": "observation.images.camera2"}
    backend = LeRobotBackend(out / "policy")
    item = LeRobotDataset("tiny", root=tiny_dataset, video_backend="pyav")[5]
    keys = {"agentview_image": "observation.images.image", "wrist_image": "observation.images.wrist_image"}
    obs = {k: (item[v].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8) for k, v in keys.items()}
    obs["state"] = item["observation.state"].numpy()
    request = make_request(obs, backend.conventions, "Pick the blue block.")
    seen = backend.loaded.preprocessor(backend._batch(request))
    # the agentview frame reaches the policy as camera1 and the wrist frame as camera2, unchanged
    assert torch.equal(seen["observation.images.camera1"][0], item["observation.images.image"])
    assert torch.equal(seen["observation.images.camera2"][0], item["observation.images.wrist_image"])
    assert "observation.images.image" not in seen
    backend.reset(seed=0)
    chunk = backend.infer(request)
    assert chunk.shape == (10, 7) and np.all(np.isfinite(chunk))  # the gripper is not cut off


@pytest.mark.parametrize("mapping, match", [
    ('{"observation.images.image": "observation.images.camera9", "observation.images.wrist_image": '
     '"observation.images.camera2"}', r"\['observation.images.camera9'\] are not camera features of the base"),
    ('{"observation.images.image": "observation.images.camera1"}', "must map both cameras"),
    ('{"observation.images.front": "observation.images.camera1", "observation.images.wrist_image": '
     '"observation.images.camera2"}', "are not this project's cameras"),
])
def test_a_bad_rename_map_is_named(hub_layout_base, tiny_dataset, tmp_path, mapping, match):
    from vla_agent.finetune import FinetuneConfig, FinetuneError, finetune

    base, _ = hub_layout_base
    with pytest.raises(FinetuneError, match=match):
        finetune(FinetuneConfig(dataset=tiny_dataset, out=tmp_path / "x", policy="smolvla", mode="pg",
                                base=str(base), rename_map=json.loads(mapping), image_convention="upright",
                                command_style="paper"))


def test_a_base_that_is_neither_a_directory_nor_reachable_is_named(tiny_dataset, tmp_path):
    from vla_agent.finetune import FinetuneConfig, FinetuneError, finetune

    with pytest.raises(FinetuneError, match="neither a policy directory nor a Hub id"):
        finetune(FinetuneConfig(dataset=tiny_dataset, out=tmp_path / "x", policy="smolvla", mode="pg",
                                base=str(tmp_path / "nowhere" / "deeper"), image_convention="upright",
                                command_style="paper"))


def test_rename_map_without_a_base_is_refused(tiny_dataset, tmp_path):
    from vla_agent.finetune import FinetuneConfig, FinetuneError

    with pytest.raises(FinetuneError, match="there is no --base"):
        FinetuneConfig(dataset=tiny_dataset, out=tmp_path / "x", rename_map={"a": "b"})
