"""LoRA fine-tuning of a tiny SmolVLA, its policy directory, reload with verified weights, bad checkpoints."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("lerobot")
pytest.importorskip("peft")

from vla_agent.backends.lerobot import LeRobotBackend, load_policy, verify_weights
from vla_agent.checkpoint import CheckpointError, inspect_checkpoint
from vla_agent.conventions import ConventionError, Conventions


def _request(prompt="Pick the blue block."):
    rng = np.random.default_rng(1)
    img = rng.integers(0, 255, (224, 224, 3), dtype=np.uint8)
    return {"observation/image": img, "observation/wrist_image": img, "observation/state": np.zeros(8, np.float32),
            "prompt": prompt}


def test_finetune_writes_a_self_contained_lora_policy(tiny_policy):
    names = {p.name for p in tiny_policy.iterdir()}
    assert {"adapter_model.safetensors", "adapter_config.json", "config.json", "vla_conventions.json", "base",
            "vlm"} <= names
    info = inspect_checkpoint(tiny_policy)
    assert info.peft and info.policy_type == "smolvla" and info.chunk_size == 10
    conv = info.conventions
    assert ((conv.mode, conv.image, conv.command_style, conv.gripper, conv.replan_interval)
            == ("pg", "upright", "paper", "close_positive", 10))
    adapter = json.loads((tiny_policy / "adapter_config.json").read_text())
    assert adapter["r"] == 4 and adapter["peft_type"] == "LORA"
    log = (tiny_policy.parent / "train.log").read_text()
    assert "Using PEFT! Wrapping model." in log and "step:3" in log and "loss:" in log
    view_tasks = __import__("pandas").read_parquet(tiny_policy.parent / "dataset_view" / "meta" / "tasks.parquet")
    assert sorted(view_tasks.index) == ["Pick the blue block.", "Place the blue block on the red block."]
    assert (tiny_policy.parent / "dataset_view" / "data").is_symlink()  # a view, not a copy


def test_reload_gives_the_trained_weights_not_random_ones(tiny_policy):
    import torch
    from safetensors.torch import load_file

    loaded = load_policy(tiny_policy)
    counts = verify_weights(loaded)
    assert set(counts) == {str(tiny_policy / "base" / "model.safetensors"),
                           str(tiny_policy / "adapter_model.safetensors")}
    saved = load_file(str(tiny_policy / "adapter_model.safetensors"))
    lora_b = [k for k in saved if "lora_B" in k]
    assert lora_b and any(saved[k].abs().max() > 0 for k in lora_b)  # trained: LoRA B starts at zero
    from peft import get_peft_model_state_dict

    state = get_peft_model_state_dict(loaded.policy)
    assert all(torch.equal(state[k], saved[k]) for k in saved)
    # the same checkpoint loads to the same weights twice, and answers the same request the same way
    again = LeRobotBackend(tiny_policy)
    first = LeRobotBackend(tiny_policy)
    first.reset(seed=5)
    again.reset(seed=5)
    a = first.infer(_request())
    assert np.array_equal(a, again.infer(_request()))
    assert not np.array_equal(a, first.infer(_request()))  # the next request draws new noise


def test_backend_returns_chunks_of_env_actions(tiny_policy):
    backend = LeRobotBackend(tiny_policy)
    backend.reset(seed=0)
    chunk = backend.infer(_request())
    assert chunk.shape == (10, 7) and np.all(np.isfinite(chunk))
    assert backend.metadata["vla_conventions"]["mode"] == "pg" and backend.metadata["parameters"] > 0


def test_weights_left_at_random_initialisation_are_caught(tiny_policy, tmp_path):
    from safetensors.torch import load_file, save_file

    broken = tmp_path / "policy"
    shutil.copytree(tiny_policy, broken)
    base = broken / "base" / "model.safetensors"
    tensors = load_file(str(base))
    name = next(k for k in tensors if "state_proj" in k)
    tensors["renamed." + name] = tensors.pop(name)  # LeRobot loads non-strictly: state_proj stays random
    save_file(tensors, str(base))
    with pytest.raises(CheckpointError, match="not in the loaded model"):
        load_policy(broken)


@pytest.mark.parametrize("damage, match", [
    (lambda d: (d / "config.json").unlink(), "config.json is missing"),
    (lambda d: (d / "adapter_model.safetensors").unlink(), "adapter_model.safetensors is missing"),
    (lambda d: (d / "vla_conventions.json").unlink(), "vla_conventions.json is missing"),
    (lambda d: (d / "policy_preprocessor.json").write_text("{not json"), "policy_preprocessor.json cannot be read"),
    (lambda d: _drop_base(d), "base policy '/nonexistent/base' is not a directory"),
    (lambda d: _edit_config(d, lambda c: c["output_features"]["action"].update(shape=[14])),
     r"action dimension is \(14,\)"),
    (lambda d: _edit_config(d, lambda c: c.update(type="vqbet")), "policy type 'vqbet' is not supported"),
    (lambda d: _edit_config(d, lambda c: c["input_features"].update(
        {"observation.images.top": {"type": "VISUAL", "shape": [3, 8, 8]}})),
     "camera feature"),
])
def test_bad_checkpoint_directories_are_named(tiny_policy, tmp_path, damage, match):
    broken = tmp_path / "policy"
    shutil.copytree(tiny_policy, broken)
    damage(broken)
    with pytest.raises(CheckpointError, match=match):
        inspect_checkpoint(broken)


def _drop_base(directory):
    shutil.rmtree(directory / "base")
    adapter = json.loads((directory / "adapter_config.json").read_text())
    adapter["base_model_name_or_path"] = "/nonexistent/base"
    (directory / "adapter_config.json").write_text(json.dumps(adapter))


def _edit_config(directory, edit):
    cfg = json.loads((directory / "config.json").read_text())
    edit(cfg)
    (directory / "config.json").write_text(json.dumps(cfg))


def test_agent_refuses_another_image_convention_than_trained(tiny_policy):
    from vla_agent.agent import VLAEndToEnd, VLAPlannerGuided

    with pytest.raises(ConventionError, match="trained with image convention 'upright', but 'openpi' was requested"):
        VLAPlannerGuided(policy=str(tiny_policy), image="openpi")
    with pytest.raises(ConventionError, match="trained with mode 'pg', but 'e2e'"):
        VLAEndToEnd(policy=str(tiny_policy))


def test_agent_plays_chunks_and_records_them(tiny_policy):
    from vla_agent.agent import VLAPlannerGuided

    agent = VLAPlannerGuided(policy=str(tiny_policy), replan_interval=4)
    rng = np.random.default_rng(0)
    obs = {"agentview_image": rng.integers(0, 255, (256, 256, 3), dtype=np.uint8),
           "wrist_image": rng.integers(0, 255, (256, 256, 3), dtype=np.uint8), "state": np.zeros(8)}
    agent.reset(obs, {"episode_seed": 0})
    actions = [agent.act(obs, "Pick the blue block.") for _ in range(6)]
    actions += [agent.act(obs, "Place the blue block on the red block.") for _ in range(2)]
    assert all(a.shape == (7,) and np.all(a[3:6] == 0) and np.all(np.abs(a) <= 1) for a in actions)
    record = agent.episode_record()
    assert record["inferences"] == 3  # steps 0 and 4 of the pick, step 0 of the place
    assert record["prompts"] == ["Pick the blue block.", "Place the blue block on the red block."]


def test_finetune_rejects_bad_input(tiny_dataset, tmp_path):
    from vla_agent.finetune import FinetuneConfig, FinetuneError, finetune

    with pytest.raises(FinetuneError, match="not a hanoi-env collection"):
        finetune(FinetuneConfig(dataset=tiny_dataset, out=tmp_path / "a", vlm="x"))
    with pytest.raises(FinetuneError, match="LoRA applies to"):
        FinetuneConfig(dataset=tiny_dataset, out=tmp_path / "c", policy="act", lora_r=8)
    with pytest.raises(FinetuneError, match="is not a LeRobot dataset"):
        finetune(FinetuneConfig(dataset=tmp_path, out=tmp_path / "d"))


def test_conventions_file_written_by_annotate(tiny_policy, tmp_path):
    from vla_agent.cli import main

    target = tmp_path / "p"
    shutil.copytree(tiny_policy, target)
    (target / "vla_conventions.json").unlink()
    assert main(["annotate", str(target), "--mode", "e2e", "--image", "openpi", "--command-style", "released",
                 "--replan-interval", "5"]) == 0
    assert Conventions.load(target).image == "openpi"


def test_e2e_view_gives_every_frame_the_constant_prompt(tiny_dataset, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from vla_agent.finetune import make_view

    view = make_view(tiny_dataset, tmp_path / "view", lambda _task: "Play Towers of Hanoi")
    ds = LeRobotDataset("local/view", root=view)
    assert {ds[i]["task"] for i in (0, len(ds) // 2 + 1, len(ds) - 1)} == {"Play Towers of Hanoi"}
    original = LeRobotDataset("local/orig", root=tiny_dataset)
    assert original[len(ds) - 1]["task"] == "Place the blue block on the red block."  # the dataset is untouched


def test_pi0_family_without_patched_transformers_names_the_openpi_route(tiny_policy, tmp_path):
    from vla_agent.backends.lerobot import UnsupportedPolicyError, check_pi0_support
    from vla_agent.finetune import FinetuneConfig, FinetuneError, finetune

    try:
        check_pi0_support("pi0")
    except UnsupportedPolicyError:
        pass
    else:
        pytest.skip("this transformers supports LeRobot's pi0")
    broken = tmp_path / "policy"
    shutil.copytree(tiny_policy, broken)
    _edit_config(broken, lambda c: c.update(type="pi0"))
    for d in (broken, broken / "base"):
        _edit_config(d, lambda c: c.update(type="pi0"))
    with pytest.raises(UnsupportedPolicyError, match="run the policy with openpi instead"):
        load_policy(broken)
    with pytest.raises(FinetuneError, match=r"openpi's own `scripts/train\.py`"):
        finetune(FinetuneConfig(dataset=Path(tiny_dataset_dir(tiny_policy)), out=tmp_path / "ft", policy="pi0",
                                image_convention="upright", command_style="paper"))


def tiny_dataset_dir(policy):
    return json.loads((policy.parent / "finetune.json").read_text())["config"]["dataset"]


def test_cuda_without_a_gpu_is_a_clear_error(tiny_policy):
    import torch

    if torch.cuda.is_available():
        pytest.skip("a CUDA device is present")
    with pytest.raises(ValueError, match="torch sees no CUDA device here"):
        load_policy(tiny_policy, device="cuda")
    with pytest.raises(ValueError, match=r"device must be one of \['cpu', 'cuda'\]"):
        load_policy(tiny_policy, device="tpu")


SMALL = {
    "act": ("dim_model=32", "n_heads=2", "dim_feedforward=64", "n_encoder_layers=1", "n_decoder_layers=1",
            "n_vae_encoder_layers=1"),
    "diffusion": ("down_dims=[16,32]", "num_inference_steps=2", "diffusion_step_embed_dim=16",
                  "spatial_softmax_num_keypoints=8", "crop_shape=[56,56]"),
}


@pytest.mark.slow
@pytest.mark.parametrize("policy", ["act", "diffusion"])
def test_language_free_baselines_train_load_and_act(tiny_dataset, tmp_path, policy):
    import subprocess
    import sys

    out = tmp_path / policy
    cmd = [sys.executable, "-m", "vla_agent.cli", "finetune", "--dataset", str(tiny_dataset), "--policy", policy,
           "--mode", "e2e", "--out", str(out), "--steps", "2", "--batch-size", "2", "--save-freq", "2",
           "--log-freq", "1", "--action-horizon", "8", "--no-energy", "--image-convention", "upright",
           "--command-style", "paper", *(a for o in SMALL[policy] for a in ("--policy-opt", o))]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    backend = LeRobotBackend(out / "policy")
    assert set(backend.loaded.policy.config.input_features) == {
        "observation.state", "observation.images.image", "observation.images.wrist_image"}
    backend.reset(seed=0)
    chunk = backend.infer(_request())
    assert chunk.shape == (8, 7) and np.all(np.isfinite(chunk))
    assert inspect_checkpoint(out / "policy").conventions.replan_interval == 8


def test_agent_checks_replan_interval_against_the_chunk_when_built(tiny_policy):
    from vla_agent.agent import VLAPlannerGuided

    with pytest.raises(ConventionError, match=r"replan_interval 11 is longer than the policy's action chunk \(10"):
        VLAPlannerGuided(policy=str(tiny_policy), replan_interval=11, warmup=False)


def test_agent_pins_threads_and_warms_up_outside_the_first_episode(tiny_policy):
    import torch

    from vla_agent.agent import VLAPlannerGuided

    before = torch.get_num_threads()
    try:
        agent = VLAPlannerGuided(policy=str(tiny_policy), threads=1)
        assert torch.get_num_threads() == 1
        obs = {"agentview_image": np.zeros((256, 256, 3), np.uint8), "wrist_image": np.zeros((256, 256, 3), np.uint8),
               "state": np.zeros(8)}
        agent.reset(obs, {"episode_seed": 0})
        first = agent.episode_record()
        assert first["warmup_seconds"] > 0 and first["inferences"] == 0  # the warm-up is not an episode request
        agent.reset(obs, {"episode_seed": 1})
        assert "warmup_seconds" not in agent.episode_record()
        with pytest.raises(ValueError, match="threads must be an integer >= 1"):
            VLAPlannerGuided(policy=str(tiny_policy), threads=0)
    finally:
        torch.set_num_threads(before)


def test_warm_up_leaves_the_episodes_actions_unchanged(tiny_policy):
    from vla_agent.agent import VLAPlannerGuided

    rng = np.random.default_rng(3)
    obs = {"agentview_image": rng.integers(0, 255, (256, 256, 3), dtype=np.uint8),
           "wrist_image": rng.integers(0, 255, (256, 256, 3), dtype=np.uint8), "state": np.zeros(8)}
    runs = []
    for warmup in (False, True):
        agent = VLAPlannerGuided(policy=str(tiny_policy), replan_interval=4, warmup=warmup)
        agent.reset(obs, {"episode_seed": 5})
        runs.append(np.stack([agent.act(obs, "Pick the blue block.") for _ in range(6)]))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_harness_names_a_mistyped_option_and_a_checkpoint_of_the_other_mode(tiny_policy):
    from hanoi_env.benchmark.agents import resolve_agent

    reason = resolve_agent("vla-pg", {"polcy": str(tiny_policy)}).availability()
    assert reason.startswith("unknown option 'polcy'; valid options: ") and "policy" in reason
    assert resolve_agent("vla-pg", {"policy": str(tiny_policy)}).availability() is None
    reason = resolve_agent("vla-e2e", {"policy": str(tiny_policy)}).availability()
    assert "was trained pg" in reason and "run it as vla-pg" in reason


def test_a_failed_start_is_started_again_and_a_short_warm_up_is_named(tiny_dataset, tmp_path, run_finetune):
    out = tmp_path / "ft"
    opts = ("--image-convention", "upright", "--command-style", "paper")
    bad = run_finetune(tiny_dataset, out, "pg", extra=("--policy-opt", "no_such_field=1", *opts))
    assert bad.returncode == 2 and "no_such_field" in bad.stderr
    assert (out / "finetune.json").is_file() and not (out / "policy").exists()
    good = run_finetune(tiny_dataset, out, "pg", extra=opts)  # neither --resume nor a new --out needed
    assert good.returncode == 0, good.stderr[-3000:]
    assert "stopped before its first checkpoint; starting it again" in good.stderr
    assert "--warmup-steps 1000 is not less than --steps 3" in good.stderr
    assert (out / "policy" / "vla_conventions.json").is_file()


def test_inference_shows_the_policy_the_training_frame(tiny_policy, tiny_dataset):
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from vla_agent.adapter import make_request
    from vla_agent.backends.lerobot import LeRobotBackend

    backend = LeRobotBackend(tiny_policy)
    assert backend.conventions.image_size == 64  # the dataset's frames, not openpi's 224
    item = LeRobotDataset("tiny", root=tiny_dataset, video_backend="pyav")[3]
    keys = {"agentview_image": "observation.images.image", "wrist_image": "observation.images.wrist_image"}
    obs = {env_key: (item[key].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
           for env_key, key in keys.items()}
    obs["state"] = item["observation.state"].numpy()
    batch = backend._batch(make_request(obs, backend.conventions, "Pick the blue block."))
    for key in keys.values():
        assert batch[key].shape == item[key].shape and torch.equal(batch[key], item[key]), key


def test_frames_of_another_size_than_trained_are_named_once(tiny_policy):
    import warnings

    from vla_agent.agent import FrameSizeWarning, VLAPlannerGuided

    agent = VLAPlannerGuided(policy=str(tiny_policy), replan_interval=4, warmup=False)
    rng = np.random.default_rng(0)

    def obs(size):
        return {"agentview_image": rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
                "wrist_image": rng.integers(0, 255, (size, size, 3), dtype=np.uint8), "state": np.zeros(8)}

    with warnings.catch_warnings():
        warnings.simplefilter("error", FrameSizeWarning)
        agent.reset(obs(64), {"episode_seed": 0})
        agent.act(obs(64), "Pick the blue block.")  # the training frames' size: nothing to say
    with pytest.warns(FrameSizeWarning, match=r"trained on 64x64 frames but the env renders 256x256.*--camera-size 64"):
        for episode in range(2):
            agent.reset(obs(256), {"episode_seed": episode})
            agent.act(obs(256), "Pick the blue block.")
    with warnings.catch_warnings():
        warnings.simplefilter("error", FrameSizeWarning)  # once per agent
        agent.reset(obs(256), {"episode_seed": 3})
        agent.act(obs(256), "Pick the blue block.")


def test_agent_names_its_weights_and_configuration_for_results_headers(tiny_policy, tmp_path):
    """``model_digest`` tells two checkpoints apart; ``agent_config`` holds what the agent runs with."""
    import shutil

    from vla_agent.agent import VLAPlannerGuided
    from vla_agent.checkpoint import policy_digest

    agent = VLAPlannerGuided(policy=str(tiny_policy), replan_interval=4, warmup=False)
    try:
        assert agent.model_digest == policy_digest(tiny_policy) and agent.model_digest.startswith("sha256:")
        assert agent.agent_config["replan_interval"] == 4 and agent.agent_config["mode"] == "pg"
        assert agent.agent_config["threads"] == 1 and agent.agent_config["served"] is False
        json.dumps(agent.agent_config)  # it goes into a JSON header
    finally:
        agent.close()
    other = tmp_path / "other"
    shutil.copytree(tiny_policy, other)
    weights = sorted(other.glob("*.safetensors"))[0]  # the weights, or a LoRA adapter's
    weights.write_bytes(weights.read_bytes() + b"\0")
    assert policy_digest(other) != policy_digest(tiny_policy)
