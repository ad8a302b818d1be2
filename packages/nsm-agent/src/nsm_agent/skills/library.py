"""The trained skills of a model directory, and their execution one control step at a time.

Files (in ``MODEL_DIR/skills/``)::

    skills.json                 format, version, torch/sklearn versions, feature names,
                                per sub-step: its input columns, diffusion config, training summary
    <substep>.safetensors       the diffusion policy's weights (normalisation included)
    terminations.joblib         the termination classifiers (scikit-learn; loaded only
                                by the scikit-learn version that wrote them)

:class:`SkillExecutor` runs one sub-step: every ``n_action_steps`` steps it samples an
action chunk (DDIM) from the last ``n_obs_steps`` feature frames; before each action its
termination classifier decides whether the sub-step is over (``confirm`` consecutive
frames above ``threshold``).
"""

from __future__ import annotations

import json
import os
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nsm_agent.forest import CompiledForest
from nsm_agent.skills.demonstrations import SUBSTEPS
from nsm_agent.skills.features import (
    CLEARANCE_FLOOR_M,
    FEATURE_NAMES,
    HORIZONTAL_RANGE_M,
    SUBSTEP_FEATURES,
    feature_columns,
)

__all__ = ["FORMAT", "VERSION", "SkillExecutor", "SkillFileError", "SkillLibrary"]

FORMAT = "nsm-skills"
VERSION = 4  # 2: per-sub-step input columns, fine-resolution position inputs; 3: saturated horizontal offsets;
# 4: no absolute-height feature (eef_height dropped), clearance floored
META = "skills.json"
TERMINATIONS = "terminations.joblib"


class SkillFileError(ValueError):
    """A skills directory with missing files, or written by another version."""


@dataclass
class SkillLibrary:
    """One diffusion policy and one termination classifier per sub-step."""

    policies: dict[str, Any] = field(default_factory=dict)
    terminations: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    _compiled: dict[str, CompiledForest] = field(default_factory=dict, init=False, repr=False, compare=False)

    def compiled_termination(self, substep: str) -> CompiledForest:
        """``substep``'s termination classifier for one frame at a time: the same probabilities
        as its ``predict_proba``, a tenth of the time (:mod:`nsm_agent.forest`)."""
        if substep not in self._compiled:
            self._compiled[substep] = CompiledForest(self.terminations[substep])
        return self._compiled[substep]

    def save(self, directory: str | Path) -> None:
        import joblib
        import sklearn
        import torch
        from safetensors.torch import save_file

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        for name, policy in self.policies.items():
            save_file({k: v.contiguous() for k, v in policy.state_dict().items()}, d / f"{name}.safetensors")
            os.chmod(d / f"{name}.safetensors", 0o644)  # safetensors writes owner-only files
        joblib.dump(self.terminations, d / TERMINATIONS)
        meta = {
            "format": FORMAT, "version": VERSION, "torch": torch.__version__.split("+")[0],
            "sklearn": sklearn.__version__, "features": list(FEATURE_NAMES), "substeps": list(self.policies),
            "horizontal_range_m": HORIZONTAL_RANGE_M, "clearance_floor_m": CLEARANCE_FLOOR_M,
            "inputs": {n: list(SUBSTEP_FEATURES[n]) for n in self.policies},
            "configs": {n: p.cfg.to_dict() for n, p in self.policies.items()}, "summary": self.summary,
        }
        (d / META).write_text(json.dumps(meta, indent=1))

    @classmethod
    def load(cls, directory: str | Path) -> SkillLibrary:
        import joblib
        import sklearn
        from safetensors.torch import load_file

        from nsm_agent.skills.diffusion import DiffusionConfig, DiffusionPolicy

        d = Path(directory)
        needed = [META, TERMINATIONS, *(f"{s}.safetensors" for s in SUBSTEPS)]
        missing = [f for f in needed if not (d / f).is_file()]
        if missing:
            raise SkillFileError(f"{d}: missing skill file(s) {missing}; train them with `nsm-agent train`")
        from nsm_agent.model_files import read_json, read_model_file

        meta = read_json(d / META, "the skills' description")
        if not isinstance(meta, dict) or meta.get("format") != FORMAT or meta.get("version") != VERSION:
            raise SkillFileError(f"{d / META}: not an {FORMAT} version {VERSION} file "
                                 f"(found {meta.get('format')!r} version {meta.get('version')!r})")
        if meta.get("features") != list(FEATURE_NAMES) or \
                meta.get("inputs") != {n: list(SUBSTEP_FEATURES[n]) for n in SUBSTEPS} or \
                meta.get("horizontal_range_m") != HORIZONTAL_RANGE_M or \
                meta.get("clearance_floor_m") != CLEARANCE_FLOOR_M:
            raise SkillFileError(f"{d}: trained on other features than this nsm-agent computes; retrain the skills")
        if meta.get("sklearn") != sklearn.__version__:
            raise SkillFileError(f"{d}: termination classifiers written with scikit-learn {meta.get('sklearn')}, "
                                 f"this is {sklearn.__version__}; retrain the skills")
        policies = {}
        for name in SUBSTEPS:
            def policy_of(path: Path, name: str = name) -> DiffusionPolicy:
                policy = DiffusionPolicy(DiffusionConfig(**meta["configs"][name]))
                policy.load_state_dict(load_file(path))
                return policy.eval()

            policies[name] = read_model_file(d / f"{name}.safetensors", policy_of, f"the {name} policy (safetensors)")
        terminations = read_model_file(d / TERMINATIONS, joblib.load, "the termination classifiers (joblib)")
        if not isinstance(terminations, dict) or sorted(terminations) != sorted(SUBSTEPS):
            raise SkillFileError(
                f"{d / TERMINATIONS}: classifiers for {sorted(terminations)}, expected {list(SUBSTEPS)}"
            )
        return cls(policies, terminations, meta.get("summary", {}))


class SkillExecutor:
    """Runs one sub-step of one operator at a time (see the module docstring)."""

    def __init__(self, library: SkillLibrary, seed: int = 0, threshold: float = 0.5, confirm: int = 2,
                 n_action_steps: int | None = None):
        import torch

        self.library = library
        self.threshold, self.confirm = threshold, confirm
        self.n_action_steps = n_action_steps
        self._generator = torch.Generator().manual_seed(seed)
        self.substep: str | None = None
        self.steps = 0
        self._history: deque[np.ndarray] = deque()
        self._queue: deque[np.ndarray] = deque()
        self._votes = 0
        self._columns: list[int] = []

    def reseed(self, seed: int) -> None:
        self._generator.manual_seed(seed)

    def start(self, substep: str) -> None:
        if substep not in self.library.policies:
            raise ValueError(f"unknown sub-step {substep!r}; valid sub-steps are {list(self.library.policies)}")
        self.substep, self.steps, self._votes = substep, 0, 0
        self._columns = feature_columns(substep)
        self._history = deque(maxlen=self.library.policies[substep].cfg.n_obs_steps)
        self._queue.clear()

    def done_probability(self, features: np.ndarray) -> float:
        """The termination classifier's probability that the sub-step is over (all features in)."""
        x = np.asarray(features, dtype=np.float64)[self._columns]
        return float(self.library.compiled_termination(self.substep).predict_proba(x[None])[0, 1])

    def step(self, features: np.ndarray) -> np.ndarray | None:
        """The next action (7,), or None when the sub-step's termination fires."""
        import torch

        if self.substep is None:
            raise RuntimeError("SkillExecutor.step() before start()")
        done = self.done_probability(features) > self.threshold
        features = np.asarray(features, dtype=np.float64)[self._columns]
        if not self._history:
            self._history.extend([features] * self._history.maxlen)
        else:
            self._history.append(features)
        self._votes = self._votes + 1 if done else 0
        if self._votes >= self.confirm:
            return None
        if not self._queue:
            policy = self.library.policies[self.substep]
            obs = torch.as_tensor(np.array(self._history), dtype=torch.float32)[None]
            chunk = policy.sample(obs, generator=self._generator)[0].numpy().astype(np.float64)
            self._queue.extend(chunk[: self.n_action_steps or policy.cfg.n_action_steps])
        self.steps += 1
        action = np.clip(self._queue.popleft(), -1.0, 1.0)
        action[6] = 1.0 if action[6] > 0 else -1.0
        return action.astype(np.float32)
