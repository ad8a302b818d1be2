"""In-process backend: a LeRobot policy directory (SmolVLA; ACT, Diffusion; pi0/pi05 where supported).

:func:`load_policy` builds the policy and its saved processor pipelines from a directory
checked by :func:`vla_agent.checkpoint.inspect_checkpoint`, then verifies that every tensor
in the weight file (the base policy's, and the LoRA adapter's) is the one in the model:
LeRobot loads weights non-strictly and otherwise leaves a tensor it could not match at its
random initialisation without failing. :class:`LeRobotBackend` answers the openpi-keyed
requests of :mod:`vla_agent.adapter` with an action chunk in the env's action space.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vla_agent.adapter import PROMPT_KEY, STATE_KEY
from vla_agent.checkpoint import (
    IMAGE_FEATURES,
    PI0_FAMILY,
    CheckpointError,
    CheckpointInfo,
    inspect_checkpoint,
)
from vla_agent.command_input import COMMAND_FEATURE, command_vector
from vla_agent.conventions import CONVENTIONS_FILE, Conventions
from vla_agent.preprocess import resize_with_pad

__all__ = ["DEVICES", "LeRobotBackend", "LoadedPolicy", "UnsupportedPolicyError", "load_policy", "verify_weights"]

DEVICES = ("cpu", "cuda")


class UnsupportedPolicyError(CheckpointError):
    """The installed LeRobot/transformers cannot run this policy type in-process."""


@dataclass
class LoadedPolicy:
    """A policy ready for inference, with its processors and what the checkpoint records."""

    info: CheckpointInfo
    policy: Any  # a LeRobot PreTrainedPolicy (PeftModel-wrapped for LoRA checkpoints)
    preprocessor: Any
    postprocessor: Any
    device: str

    @property
    def conventions(self) -> Conventions:
        return self.info.conventions

    def parameter_count(self) -> int:
        return int(sum(p.numel() for p in self.policy.parameters()))


def check_pi0_support(policy_type: str) -> None:
    """pi0/pi05/pi0-FAST need LeRobot's patched transformers; say so before building one."""
    if policy_type not in PI0_FAMILY:
        return
    try:
        from transformers.models.siglip import check  # only LeRobot's patched transformers has it

        ok = check.check_whether_transformers_replace_is_installed_correctly()
    except ImportError:
        ok = False
    if not ok:
        raise UnsupportedPolicyError(
            f"LeRobot's {policy_type} needs its patched transformers build (not on PyPI), which is not "
            "installed here; run the policy with openpi instead: serve it on a GPU machine with openpi's "
            "`scripts/serve_policy.py` and use backend=openpi (--agent-opt server=HOST:PORT)"
        )


def _tensors_equal(expected: dict[str, Any], actual: dict[str, Any], what: str, where: Path) -> None:
    import torch

    missing = sorted(set(expected) - set(actual))
    if missing:
        raise CheckpointError(
            f"{where}: {len(missing)} tensor(s) of {what} are not in the loaded model (e.g. {missing[:3]}); "
            "the file does not belong to this policy configuration"
        )
    for name, tensor in expected.items():
        got = actual[name].detach().to("cpu")
        if got.shape != tensor.shape or not torch.equal(got.to(tensor.dtype), tensor):
            raise CheckpointError(
                f"{where}: tensor {name!r} of {what} did not load"
                f" (shape {tuple(got.shape)} vs {tuple(tensor.shape)})"
            )


def verify_weights(loaded: LoadedPolicy) -> dict[str, int]:
    """Every tensor of the weight files is in the model, equal (raises :class:`CheckpointError`).

    Returns the number of tensors checked per file. The model's own parameters must all come
    from a file too, so none is left at its random initialisation.
    """
    from safetensors.torch import load_file

    info = loaded.info
    counted: dict[str, int] = {}
    if info.peft:
        from peft import get_peft_model_state_dict

        base_file = info.base / "model.safetensors"  # type: ignore[operator]
        base_expected = load_file(str(base_file))
        base_model = loaded.policy.get_base_model()
        base_actual = {k: v for k, v in base_model.state_dict().items() if "lora_" not in k}
        base_actual = {k.replace(".base_layer.", "."): v for k, v in base_actual.items()}
        _tensors_equal(base_expected, base_actual, "the base policy", base_file)
        counted[str(base_file)] = len(base_expected)
        adapter_expected = load_file(str(info.weights))
        adapter_actual = get_peft_model_state_dict(loaded.policy)
        _tensors_equal(adapter_expected, adapter_actual, "the LoRA adapter", info.weights)
        unloaded = sorted(set(adapter_actual) - set(adapter_expected))
        if unloaded:
            raise CheckpointError(f"{info.weights}: adapter tensors {unloaded[:3]} are missing from the file")
        counted[str(info.weights)] = len(adapter_expected)
        model_keys = set(base_actual)
        file_keys = set(base_expected)
    else:
        expected = load_file(str(info.weights))
        actual = loaded.policy.state_dict()
        _tensors_equal(expected, actual, "the policy", info.weights)
        counted[str(info.weights)] = len(expected)
        model_keys, file_keys = set(actual), set(expected)
    left_random = sorted(model_keys - file_keys)
    if left_random:
        raise CheckpointError(
            f"{info.weights}: {len(left_random)} model tensor(s) are not in the weight file and would stay "
            f"randomly initialised (e.g. {left_random[:3]})"
        )
    return counted


def load_policy(directory: str | Path, device: str = "cpu") -> LoadedPolicy:
    """Build the policy in ``directory`` (see :mod:`vla_agent.checkpoint`) on ``device``, weights verified."""
    if device not in DEVICES:
        raise ValueError(f"device must be one of {list(DEVICES)}, got {device!r}")
    info = inspect_checkpoint(directory)
    check_pi0_support(info.policy_type)
    if info.policy_type == "diffusion" and int(info.config.get("n_obs_steps", 1)) != 1:
        raise CheckpointError(
            f"{info.directory}: this Diffusion policy uses a history of {info.config['n_obs_steps']} observations; "
            "vla-agent sends one observation per request (train it with n_obs_steps=1, as `vla-agent finetune` does)"
        )
    import torch

    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' was requested but torch sees no CUDA device here; use device=cpu")
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    weights_dir = info.base if info.peft else info.directory
    config = PreTrainedConfig.from_pretrained(str(weights_dir))
    config.device = device
    overrides: dict[str, dict[str, Any]] = {"device_processor": {"device": device}}
    if info.vlm is not None:
        config.vlm_model_name = str(info.vlm)
        overrides["tokenizer_processor"] = {"tokenizer_name": str(info.vlm)}
    policy_cls = get_policy_class(info.policy_type)
    try:
        policy = policy_cls.from_pretrained(str(weights_dir), config=config)
    except (OSError, ValueError, RuntimeError) as err:
        raise CheckpointError(
            f"{weights_dir}: cannot build the {info.policy_type} policy: {type(err).__name__}: {err}"
        ) from err
    if info.peft:
        from peft import PeftConfig, PeftModel

        peft_config = PeftConfig.from_pretrained(str(info.directory))
        policy = PeftModel.from_pretrained(policy, str(info.directory), config=peft_config)
    policy.to(device)
    policy.eval()
    post_device = _has_step(info.directory, "policy_postprocessor.json", "device_processor")
    pre, post = make_pre_post_processors(
        config, pretrained_path=str(info.directory), preprocessor_overrides=overrides,
        postprocessor_overrides={"device_processor": {"device": "cpu"}} if post_device else {},
    )
    loaded = LoadedPolicy(info, policy, pre, post, device)
    verify_weights(loaded)
    return loaded


def _has_step(directory: Path, filename: str, registry_name: str) -> bool:
    import json

    steps = json.loads((directory / filename).read_text()).get("steps", [])
    return any(s.get("registry_name") == registry_name for s in steps)


class LeRobotBackend:
    """A LeRobot policy in this process answering openpi-keyed requests (module docstring)."""

    name = "lerobot"

    def __init__(self, policy: str | Path, device: str = "cpu"):
        self.loaded = load_policy(policy, device)
        self.conventions = self.loaded.conventions
        cfg = self.loaded.policy.config
        info = self.loaded.info  # a renamed base: the batch keeps our names, its pre-processor renames them
        self._image_shapes = {
            req: tuple(cfg.input_features[info.policy_feature(feat)].shape)
            for req, feat in IMAGE_FEATURES.items() if info.policy_feature(feat) in cfg.input_features
        }
        self._language = self.loaded.info.policy_type not in ("act", "diffusion")
        # a planner-guided ACT/Diffusion policy reads its command as a vector (vla_agent.command_input)
        self._command_vector = COMMAND_FEATURE in cfg.input_features
        if self._command_vector != (self.conventions.command_input == "vector"):
            raise CheckpointError(
                f"{self.loaded.info.directory}: the policy {'reads' if self._command_vector else 'does not read'} "
                f"{COMMAND_FEATURE!r}, but its {CONVENTIONS_FILE} says command_input="
                f"{self.conventions.command_input!r}; the files do not belong together")
        self.last_infer_seconds = 0.0
        self._seed, self._calls = 0, 0

    @property
    def metadata(self) -> dict[str, Any]:
        info = self.loaded.info
        return {
            "backend": "lerobot",
            "policy_type": info.policy_type,
            "peft": info.peft,
            "directory": str(info.directory),
            "parameters": self.loaded.parameter_count(),
            "chunk_size": info.chunk_size,
            "device": self.loaded.device,
            "vla_conventions": self.conventions.to_dict(),
        }

    def reset(self, seed: int | None = None) -> None:
        """Start an episode: clear the policy's queues; seed its sampling noise (flow matching, diffusion).

        Request i after ``reset(seed)`` draws its noise from ``torch.manual_seed(seed * 100_003 + i)``
        inside ``torch.random.fork_rng``: the same answers for the same seed, whatever else
        uses torch's global generator in between.
        """
        self._seed = 0 if seed is None else int(seed)
        self._calls = 0
        self._base().reset()

    def _base(self) -> Any:
        policy = self.loaded.policy
        return policy.get_base_model() if hasattr(policy, "get_base_model") else policy

    def _batch(self, request: dict[str, Any]) -> dict[str, Any]:
        import torch

        batch: dict[str, Any] = {}
        for key, (_, h, w) in self._image_shapes.items():
            if key not in request:
                raise KeyError(f"request lacks {key!r}; it has {sorted(request)}")
            image = np.array(request[key], dtype=np.uint8)
            if image.shape[:2] != (h, w):
                image = resize_with_pad(image, h, w)
            batch[IMAGE_FEATURES[key]] = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float() / 255.0
        batch["observation.state"] = torch.from_numpy(np.array(request[STATE_KEY], dtype=np.float32))
        if self._language or self._command_vector:
            prompt = request.get(PROMPT_KEY)
            if not isinstance(prompt, str) or not prompt:
                raise ValueError(
                    f"request needs a non-empty {PROMPT_KEY!r} string for a {self.loaded.info.policy_type} policy"
                )
            if self._language:
                batch["task"] = prompt
            else:
                batch[COMMAND_FEATURE] = torch.from_numpy(command_vector(prompt))
        return batch

    def infer(self, request: dict[str, Any]) -> np.ndarray:
        """The action chunk (H, 7) for one request, in the env's action space."""
        import torch

        t0 = time.perf_counter()
        base = self._base()
        batch = self.loaded.preprocessor(self._batch(request))
        devices = [torch.cuda.current_device()] if self.loaded.device == "cuda" else []
        with torch.random.fork_rng(devices=devices), torch.inference_mode():
            torch.manual_seed(self._seed * 100_003 + self._calls)
            self._calls += 1
            if self.loaded.info.policy_type == "diffusion":
                from lerobot.policies.utils import populate_queues

                base.reset()
                stacked = {k: v for k, v in batch.items() if v is not None and k != "action"}
                stacked["observation.images"] = torch.stack([batch[k] for k in base.config.image_features], dim=-4)
                base._queues = populate_queues(base._queues, stacked)
                chunk = base.predict_action_chunk(stacked)
            else:
                chunk = base.predict_action_chunk(batch)
        chunk = self.loaded.postprocessor(chunk)
        out = chunk.detach().to("cpu").float().numpy()
        self.last_infer_seconds = time.perf_counter() - t0
        return out[0] if out.ndim == 3 else out

    def close(self) -> None:
        pass
