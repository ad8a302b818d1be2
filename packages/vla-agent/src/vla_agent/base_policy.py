"""A pretrained LeRobot policy (``--base``) made to fit this project's data before fine-tuning.

A pretrained policy names its cameras and sizes its state and action for the robots it was
trained on: ``lerobot/smolvla_base`` takes ``observation.images.camera1`` to ``camera3``, a
6-value state and a 6-value action; our datasets have ``observation.images.image`` (the
agentview camera), ``observation.images.wrist_image``, an 8-value state and a 7-value
action. LeRobot's answer for the cameras is ``lerobot-train --rename_map`` (a processor
step that renames the batch's keys before the policy sees them, saved in the checkpoint's
pre-processor, so inference renames the same way). For the state and action it has none:
SmolVLA pads both to 32 values inside the model, but cuts its output to the config's
action size, so a 6-value config would drop the gripper. :func:`adapt_base` therefore
writes ``OUT/base``: the pretrained directory's files (weights linked, not copied) with a
``config.json`` whose features are ours under the base's camera names (cameras the map
does not use are dropped; the weights do not depend on them), and returns the camera map
for ``--rename_map``.

The camera map (our feature -> the base's) is ``--rename-map`` when given, else the
identity if the base already uses our names, else ours in order (agentview, wrist) onto
the base's visual features in its config's order (``camera1``, ``camera2`` for
smolvla_base: the front and wrist views of its pretraining data).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

__all__ = ["OUR_CAMERAS", "BaseAdaptError", "adapt_base", "camera_map_of", "resolve_base"]

from vla_agent.checkpoint import IMAGE_FEATURES

OUR_CAMERAS = tuple(IMAGE_FEATURES.values())  # agentview, wrist: this project's camera features


class BaseAdaptError(ValueError):
    """The pretrained base cannot be found or does not fit (the message says why)."""


def resolve_base(base: str) -> Path:
    """The local directory of ``base``: a directory, or a Hub id downloaded by huggingface_hub."""
    path = Path(base).expanduser()
    if path.is_dir():
        if not (path / "config.json").is_file():
            raise BaseAdaptError(f"--base {base}: {path / 'config.json'} is missing (not a LeRobot policy directory)")
        return path
    if path.exists() or base.count("/") != 1:
        raise BaseAdaptError(f"--base {base!r} is neither a policy directory nor a Hub id (owner/name)")
    try:
        from huggingface_hub import snapshot_download

        return Path(snapshot_download(base))
    except Exception as err:  # offline, unknown repo, no access: all mean the same to the user
        raise BaseAdaptError(f"--base {base}: cannot download it from the Hub ({type(err).__name__}: {err}); "
                             "download it where the Hub is reachable and pass its directory") from err


def camera_map_of(base_visual: list[str], requested: dict[str, str] | None) -> dict[str, str]:
    """Our camera feature -> the base's (module docstring); checked against both sides."""
    if requested is not None:
        unknown = sorted(set(requested) - set(OUR_CAMERAS))
        if unknown:
            raise BaseAdaptError(f"--rename-map: {unknown} are not this project's cameras; valid: {list(OUR_CAMERAS)}")
        missing = sorted(set(OUR_CAMERAS) - set(requested))
        if missing:
            raise BaseAdaptError(f"--rename-map must map both cameras; {missing} is not mapped")
        targets = list(requested.values())
        bad = sorted(set(targets) - set(base_visual))
        if bad:
            raise BaseAdaptError(f"--rename-map: {bad} are not camera features of the base; it has {base_visual}")
        if len(set(targets)) != len(targets):
            raise BaseAdaptError(f"--rename-map maps two cameras onto one: {requested}")
        return {k: v for k, v in requested.items() if k != v}
    if set(OUR_CAMERAS) <= set(base_visual):
        return {}
    if len(base_visual) < len(OUR_CAMERAS):
        raise BaseAdaptError(f"the base has {len(base_visual)} camera feature(s) {base_visual}; this project's "
                             f"datasets have two, {list(OUR_CAMERAS)}")
    return dict(zip(OUR_CAMERAS, base_visual, strict=False))


def adapt_base(base: str, out: Path, frame_shape: tuple[int, int, int], state_dim: int, action_dim: int,
               rename_map: dict[str, str] | None = None) -> tuple[Path, dict[str, str]]:
    """Write ``out`` (the base fitted to our features, module docstring); returns it and the camera map.

    ``frame_shape``: our frames' (C, H, W). Our features under the base's camera names:
    ``frame_shape`` for the mapped cameras, ``(state_dim,)`` and ``(action_dim,)``.
    """
    src = resolve_base(base)
    config = json.loads((src / "config.json").read_text())
    inputs: dict[str, Any] = config.get("input_features") or {}
    visual = [k for k, v in inputs.items() if isinstance(v, dict) and v.get("type") == "VISUAL"]
    cameras = camera_map_of(visual, rename_map)
    used = {cameras.get(k, k) for k in OUR_CAMERAS}
    new_inputs: dict[str, Any] = {}
    for key, feat in inputs.items():
        if feat.get("type") == "VISUAL":
            if key in used:
                new_inputs[key] = {"type": "VISUAL", "shape": list(frame_shape)}
        elif feat.get("type") == "STATE":
            new_inputs[key] = {"type": "STATE", "shape": [state_dim]}
        # other inputs (environment state, language) are the base's business: not ours to feed
    if not any(f["type"] == "STATE" for f in new_inputs.values()):
        new_inputs["observation.state"] = {"type": "STATE", "shape": [state_dim]}
    config["input_features"] = new_inputs
    config["output_features"] = {"action": {"type": "ACTION", "shape": [action_dim]}}
    out = Path(out)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for item in src.iterdir():
        if item.name == "config.json":
            continue
        target = out / item.name
        if item.is_file() and item.suffix == ".safetensors":
            os.symlink(item.resolve(), target)  # gigabytes for a real VLA: linked, not copied
        elif item.is_dir():
            shutil.copytree(item, target)
        else:
            shutil.copy2(item, target)
    (out / "config.json").write_text(json.dumps(config, indent=4) + "\n")
    return out, cameras
