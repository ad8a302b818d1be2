"""A trained NSM model directory: learned domain, perception, skills, areas, manifest.

Layout (written by ``nsm-agent train``)::

    MODEL_DIR/
      manifest.json          format "nsm-model", version, nsm-agent/torch/scikit-learn versions,
                             dataset path and hash, seed, per-stage timings and status,
                             energy (the energy-meter window of the whole training, if measured)
      domain/                the learned PDDL domain and grounding (LearnedDomain.save)
      perception/            block perception (BlockPerception.save)
      skills/                sub-policies and terminations (SkillLibrary.save)
      areas.json             the scene's area boxes (from the collection's node-transition file)
      perception_crossfit.npz  (skill_inputs="crossfit") cross-fitted perceived positions of the training frames
      training_energy.json   energy-meter run document (``hanoi-bench report --training``)

The default model is the one shipped inside the package (``nsm_agent/models/default``);
``NSM_AGENT_MODEL`` or an explicit directory overrides it.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

__all__ = ["MODEL_FORMAT", "MODEL_VERSION", "ModelError", "NSMModel", "default_model_dir", "resolve_model_dir"]

MODEL_FORMAT = "nsm-model"
MODEL_VERSION = 1
MANIFEST = "manifest.json"
STAGES = ("domain", "perception", "skills")


class ModelError(ValueError):
    """A model directory that is missing, incomplete, or from another version."""


def default_model_dir() -> Path:
    """The model shipped with the package (it may be absent in a source checkout before `make train`)."""
    return Path(str(resources.files("nsm_agent"))) / "models" / "default"


def resolve_model_dir(model: str | Path | None = None) -> Path:
    """``model``, else ``$NSM_AGENT_MODEL``, else the shipped default."""
    if model:
        return Path(model)
    env = os.environ.get("NSM_AGENT_MODEL")
    return Path(env) if env else default_model_dir()


def read_manifest(directory: Path) -> dict[str, Any]:
    """The manifest of a complete model directory (raises :class:`ModelError` otherwise)."""
    from nsm_agent import __version__

    path = directory / MANIFEST
    if not directory.is_dir():
        raise ModelError(f"no NSM model at {directory}: train one with"
                         f" `nsm-agent train --dataset DIR --out {directory}` (or `make train`)")
    if not path.is_file():
        raise ModelError(f"{directory} is not an NSM model directory (no {MANIFEST}); train it with `nsm-agent train`")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ModelError(f"{path}: not JSON ({err})") from err
    if manifest.get("format") != MODEL_FORMAT or manifest.get("version") != MODEL_VERSION:
        raise ModelError(f"{path}: format {manifest.get('format')!r} version {manifest.get('version')!r}; "
                         f"this nsm-agent {__version__} reads {MODEL_FORMAT!r} version {MODEL_VERSION}: retrain")
    if not isinstance(manifest, dict):
        raise ModelError(f"{path}: expected a JSON object, got {type(manifest).__name__}")
    from nsm_agent.model_files import ModelFileReadError, check_versions

    try:
        check_versions(manifest.get("versions") or {}, path)
    except ModelFileReadError as err:
        raise ModelError(str(err)) from err
    unfinished = [s for s in STAGES if manifest.get("stages", {}).get(s, {}).get("status") != "done"]
    if unfinished:
        raise ModelError(f"{directory}: training did not finish stage(s) {unfinished}; "
                         "resume it with `nsm-agent train --resume`")
    missing = [f for f in ("areas.json", "domain", "perception", "skills") if not (directory / f).exists()]
    if missing:
        raise ModelError(f"{directory}: missing {missing}")
    return manifest


@dataclass
class NSMModel:
    """Everything the agent needs at run time."""

    directory: Path
    manifest: dict[str, Any]
    domain: Any  # LearnedDomain
    perception: Any  # BlockPerception
    skills: Any  # SkillLibrary
    areas: dict[str, dict[str, Any]]

    @classmethod
    def load(cls, model: str | Path | None = None) -> NSMModel:
        from nsm_agent.perception.model import BlockPerception, ModelFileError
        from nsm_agent.skills.library import SkillFileError, SkillLibrary
        from nsm_agent.symbolic.learned_domain import LearnedDomain

        d = resolve_model_dir(model)
        from nsm_agent.model_files import ModelFileReadError, read_json

        manifest = read_manifest(d)
        try:
            domain = LearnedDomain.load(d / "domain")
            perception = BlockPerception.load(d / "perception")
            skills = SkillLibrary.load(d / "skills")
            areas = read_json(d / "areas.json", "the scene's areas")
        except (ModelFileError, SkillFileError, ModelFileReadError, FileNotFoundError) as err:
            raise ModelError(str(err)) from err
        return cls(d, manifest, domain, perception, skills, areas)
