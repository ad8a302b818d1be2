"""A vla-agent policy directory: what must be in it, checked without loading torch.

Layout (``vla-agent finetune`` writes ``OUT/policy``; any LeRobot ``pretrained_model``
directory plus a ``vla_conventions.json`` is one too):

| file | |
|---|---|
| ``config.json`` | LeRobot's policy config (``type``, ``input_features``, ``output_features``, ``use_peft``) |
| ``model.safetensors`` | the weights (with ``use_peft``: the LoRA adapter instead, next row) |
| ``adapter_model.safetensors`` + ``adapter_config.json`` | with ``use_peft``: the LoRA adapter |
| ``policy_preprocessor.json`` (+ its ``*.safetensors``) | LeRobot's input pipeline (normalisation stats, tokenizer) |
| ``policy_postprocessor.json`` (+ its ``*.safetensors``) | LeRobot's output pipeline (action unnormalisation) |
| ``vla_conventions.json`` | the conventions it was trained with (:mod:`vla_agent.conventions`) |
| ``base/`` | with ``use_peft``: the base policy (else ``adapter_config.json``'s ``base_model_name_or_path`` names it) |
| ``vlm/`` | SmolVLA with a local vision-language backbone: its config and processor (tokenizer), so the folder moves |

:func:`inspect_checkpoint` raises :class:`CheckpointError` naming the first problem: a
missing or unreadable file, an unsupported policy type, an action or state dimension that
is not the env's (7, 8), camera features other than the env's two (under the names of the
pre-processor's ``rename_map`` for a fine-tuned pretrained base, :mod:`vla_agent.base_policy`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vla_agent.conventions import ConventionError, Conventions

__all__ = [
    "IMAGE_FEATURES",
    "LANGUAGE_FREE",
    "PI0_FAMILY",
    "SUPPORTED_TYPES",
    "CheckpointError",
    "CheckpointInfo",
    "inspect_checkpoint",
    "policy_digest",
]

PI0_FAMILY = ("pi0", "pi05", "pi0_fast")
LANGUAGE_FREE = ("act", "diffusion")
SUPPORTED_TYPES = ("smolvla", *PI0_FAMILY, *LANGUAGE_FREE)
# Request image key -> LeRobot feature of this project's datasets.
IMAGE_FEATURES = {
    "observation/image": "observation.images.image", "observation/wrist_image": "observation.images.wrist_image"
}
STATE_FEATURE, ACTION_FEATURE = "observation.state", "action"
WEIGHTS, ADAPTER_WEIGHTS, ADAPTER_CONFIG = "model.safetensors", "adapter_model.safetensors", "adapter_config.json"
PROCESSORS = ("policy_preprocessor.json", "policy_postprocessor.json")


class CheckpointError(ValueError):
    """A policy directory is missing files, has mismatched files, or does not fit the env."""


@dataclass(frozen=True)
class CheckpointInfo:
    """What :func:`inspect_checkpoint` found."""

    directory: Path
    policy_type: str
    config: dict[str, Any]
    conventions: Conventions
    peft: bool
    base: Path | None  # the base policy directory (PEFT only)
    vlm: Path | None  # the local VLM backbone shipped with it (SmolVLA only)
    weights: Path  # model.safetensors, or the adapter's
    camera_map: dict[str, str] = field(default_factory=dict)  # our camera feature -> the policy's (a renamed base)

    def policy_feature(self, feature: str) -> str:
        """The policy's name for our dataset feature ``feature`` (its pre-processor renames it)."""
        return self.camera_map.get(feature, feature)

    @property
    def chunk_size(self) -> int | None:
        """Actions per chunk the policy returns (``n_action_steps``), when the config says."""
        value = self.config.get("n_action_steps", self.config.get("chunk_size"))
        return int(value) if value is not None else None


def _read_json(path: Path, what: str) -> dict[str, Any]:
    if not path.is_file():
        raise CheckpointError(f"{path} is missing ({what})")
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{path} cannot be read ({what}): {err}") from err
    if not isinstance(data, dict):
        raise CheckpointError(f"{path} must hold a JSON object ({what})")
    return data


def _shape(features: dict[str, Any], key: str) -> tuple[int, ...] | None:
    feat = features.get(key)
    if not isinstance(feat, dict) or "shape" not in feat:
        return None
    return tuple(int(s) for s in feat["shape"])


def camera_map_of(directory: Path) -> dict[str, str]:
    """The camera renames of the checkpoint's pre-processor (``lerobot-train --rename_map``):
    our dataset's feature -> the policy's; empty when it uses our names."""
    steps = _read_json(directory / PROCESSORS[0], "LeRobot's processor pipeline").get("steps", [])
    for step in steps:
        if isinstance(step, dict) and step.get("registry_name") == "rename_observations_processor":
            mapping = (step.get("config") or {}).get("rename_map") or {}
            return {str(k): str(v) for k, v in mapping.items() if k in IMAGE_FEATURES.values()}
    return {}


def check_features(config: dict[str, Any], where: Path, camera_map: dict[str, str] | None = None) -> None:
    """The policy's features must be the env's: 7-d action, 8-d state, the two cameras (or none),
    under the names ``camera_map`` gives them (a pretrained base's)."""
    outputs, inputs = config.get("output_features") or {}, config.get("input_features") or {}
    action = _shape(outputs, ACTION_FEATURE)
    if action is None:
        raise CheckpointError(f"{where}: config.json declares no '{ACTION_FEATURE}' output feature")
    if action != (7,):
        raise CheckpointError(
            f"{where}: the policy's action dimension is {action}, the env's is (7,) "
            "(3 position deltas, 3 rotation deltas, gripper); train it on this project's datasets"
        )
    state = _shape(inputs, STATE_FEATURE)
    if state is not None and state != (8,):
        raise CheckpointError(f"{where}: the policy's state dimension is {state}, the env's state is (8,)")
    visual = sorted(k for k, v in inputs.items() if isinstance(v, dict) and v.get("type") == "VISUAL")
    expected = sorted((camera_map or {}).get(k, k) for k in IMAGE_FEATURES.values())
    unknown = [k for k in visual if k not in expected]
    if unknown:
        raise CheckpointError(
            f"{where}: camera feature(s) {unknown} are not the env's; expected {expected}"
            + ("" if camera_map else " (or a rename_map in its pre-processor naming them)")
        )


def inspect_checkpoint(directory: str | Path) -> CheckpointInfo:
    """Check a policy directory's files (module docstring); raises :class:`CheckpointError`."""
    root = Path(directory).expanduser()
    if not root.is_dir():
        raise CheckpointError(
            f"policy directory {root} does not exist (a `vla-agent finetune --out OUT` writes OUT/policy)"
        )
    config = _read_json(root / "config.json", "LeRobot's policy config")
    ptype = config.get("type")
    if ptype not in SUPPORTED_TYPES:
        raise CheckpointError(f"{root}: policy type {ptype!r} is not supported; supported: {list(SUPPORTED_TYPES)}")
    for name in PROCESSORS:
        _read_json(root / name, "LeRobot's processor pipeline")
    camera_map = camera_map_of(root)
    check_features(config, root, camera_map)
    try:
        conventions = Conventions.load(root)
    except ConventionError as err:
        raise CheckpointError(str(err)) from err
    peft = bool(config.get("use_peft"))
    base: Path | None = None
    if peft:
        adapter = _read_json(root / ADAPTER_CONFIG, "the LoRA adapter's config")
        weights = root / ADAPTER_WEIGHTS
        base = root / "base" if (root / "base").is_dir() else None
        if base is None:
            named = adapter.get("base_model_name_or_path")
            if not named or not Path(named).is_dir():
                raise CheckpointError(
                    f"{root}: the LoRA adapter's base policy {named!r} is not a directory here and "
                    f"{root / 'base'} is missing"
                )
            base = Path(named)
        base_config = _read_json(base / "config.json", "the base policy's config")
        if base_config.get("type") != ptype:
            raise CheckpointError(
                f"{root}: the adapter is for a {ptype!r} policy but its base {base} is {base_config.get('type')!r}"
            )
        if not (base / WEIGHTS).is_file():
            raise CheckpointError(f"{base / WEIGHTS} is missing (the base policy's weights)")
    else:
        weights = root / WEIGHTS
    if not weights.is_file() or weights.stat().st_size == 0:
        raise CheckpointError(f"{weights} is missing or empty (the policy's weights)")
    vlm = root / "vlm" if (root / "vlm" / "config.json").is_file() else None
    chunk = config.get("n_action_steps", config.get("chunk_size"))
    if chunk is not None and int(chunk) < conventions.replan_interval:
        raise CheckpointError(
            f"{root}: vla_conventions.json's replan_interval {conventions.replan_interval} exceeds the "
            f"policy's {int(chunk)} actions per chunk"
        )
    return CheckpointInfo(root, ptype, config, conventions, peft, base, vlm, weights, camera_map)


def policy_digest(directory: str | Path) -> str:
    """``sha256:<hex>`` over every file of a policy directory (relative paths and contents, in
    order): what results headers record as ``model_digest``, so runs of two checkpoints of one
    training are told apart. The scheme of nsm-agent's ``model_digest``, written here because
    vla-agent depends on neither nsm-agent nor hanoi-env (they compose through file formats)."""
    root = Path(directory)
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        with open(path, "rb") as fh:  # streamed: a pi0 checkpoint's weights are gigabytes
            digest.update(hashlib.file_digest(fh, "sha256").digest())
    return f"sha256:{digest.hexdigest()}"
