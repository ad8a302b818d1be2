"""3-D block positions from the two cameras and proprioception (the paper's perception).

:class:`BlockPerception` segments each block by colour in both images
(:mod:`~nsm_agent.perception.segmentation`) and maps the blob features plus the
end-effector state to the block centre with one scikit-learn
``HistGradientBoostingRegressor`` per axis (the paper's choice and hyperparameters: 500
iterations, depth 8, learning rate 0.05), trained on the ``label.block_pos`` columns of an
NSM collection, with a learned camera model's estimate as three more inputs
(:mod:`~nsm_agent.perception.geometry`). A block that neither camera shows is reported missing, never guessed.

Saved as ``perception.joblib`` plus ``perception.json`` (scikit-learn version, features,
training summary); loading refuses another scikit-learn version, since pickled estimators
are only guaranteed to load in the version that wrote them.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nsm_agent.forest import CompiledForest
from nsm_agent.perception.dataset import EpisodeFrames, NSMDataset
from nsm_agent.perception.features import FEATURE_NAMES, block_features, column_context
from nsm_agent.perception.geometry import GeometricPrior
from nsm_agent.perception.segmentation import find_blob, hsv

__all__ = ["BlockPerception", "ModelFileError", "PerceivedBlock", "dataset_samples", "episode_samples",
           "frame_features"]

HGB_PARAMS = {"max_iter": 500, "max_depth": 8, "learning_rate": 0.05}
SMALL_BATCH = 64  # rows up to which prediction walks all trees at once (nsm_agent.forest)
MODEL_FILE = "perception.joblib"
META_FILE = "perception.json"


class ModelFileError(ValueError):
    """A perception model directory that is missing files or was written by another version."""


@dataclass(frozen=True)
class PerceivedBlock:
    """One block as perceived: position (world frame, metres) and which cameras saw it."""

    id: int
    position: np.ndarray | None
    seen_by: tuple[str, ...]

    @property
    def found(self) -> bool:
        return self.position is not None


def _frame_blobs(agent_rgb: np.ndarray, wrist_rgb: np.ndarray, colours: Iterable[str]):
    ha, hw = hsv(agent_rgb), hsv(wrist_rgb)
    return {c: (find_blob(ha, c), find_blob(hw, c)) for c in colours}


def episode_samples(ep: EpisodeFrames, blocks: Mapping[int, Mapping[str, Any]], size: int = 256):
    """Features, targets and (block id, grasped, frame) of every present block in every frame."""
    X, Y, meta = [], [], []
    ids = [b for b in range(1, ep.present.shape[1] + 1) if ep.present[0, b - 1]]
    colours = [blocks[b]["colour"] for b in ids]
    halves = {b: float(blocks[b]["half_size"]) for b in ids}
    for t in range(len(ep.state)):
        blobs = _frame_blobs(ep.agentview[t], ep.wrist[t], colours)
        columns = column_context({b: blobs[c][0] for b, c in zip(ids, colours, strict=True)}, halves)
        for b, c in zip(ids, colours, strict=True):
            agent, wrist = blobs[c]
            if agent is None and wrist is None:
                continue
            X.append(block_features(agent, wrist, ep.state[t], halves[b], size, columns[b]))
            Y.append(ep.block_pos[t, b - 1])
            meta.append((b, bool(ep.grasped[t, b - 1]), t))
    return np.array(X), np.array(Y), meta


def dataset_samples(dataset: NSMDataset, episodes: Iterable[int] | None = None):
    """:func:`episode_samples` of several episodes of ``dataset`` (all by default), concatenated."""
    Xs, Ys, meta = [], [], []
    for i in range(len(dataset)) if episodes is None else episodes:
        X, Y, m = episode_samples(dataset.episode(i), dataset.blocks)
        Xs.append(X), Ys.append(Y), meta.extend(m)
    return np.concatenate(Xs), np.concatenate(Ys), meta



def frame_features(agent_rgb: np.ndarray, wrist_rgb: np.ndarray, state: np.ndarray,
                   blocks: Iterable[Mapping[str, Any]]) -> tuple[list[tuple[int, tuple[str, ...]]], np.ndarray]:
    """One frame's regressor inputs: ``(id, cameras that see it)`` per block, in ``blocks``' order,
    and the feature rows of the blocks some camera sees (in the same order)."""
    blocks = list(blocks)
    blobs = _frame_blobs(agent_rgb, wrist_rgb, [b["colour"] for b in blocks])
    columns = column_context({int(b["id"]): blobs[b["colour"]][0] for b in blocks},
                             {int(b["id"]): float(b["half_size"]) for b in blocks})
    ids, rows = [], []
    for b in blocks:
        agent, wrist = blobs[b["colour"]]
        seen = tuple(n for n, blob in (("agentview", agent), ("wrist", wrist)) if blob is not None)
        ids.append((int(b["id"]), seen))
        if seen:
            rows.append(block_features(agent, wrist, state, float(b["half_size"]), agent_rgb.shape[0],
                                       columns[int(b["id"])]))
    return ids, np.array(rows)


@dataclass
class BlockPerception:
    """Per-axis gradient-boosted regressors from blob features to block centres."""

    regressors: list = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    prior: GeometricPrior | None = None
    _compiled: list[CompiledForest] | None = field(default=None, init=False, repr=False, compare=False)

    def _inputs(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Regressor inputs (features plus the camera prior's position) and the base estimate.

        The base is the prior where agentview sees the block, the end effector otherwise
        (:mod:`~nsm_agent.perception.geometry`); the prior is computed once for both.
        """
        assert self.prior is not None
        prior = self.prior.transform(X)
        eef = X[:, [FEATURE_NAMES.index(k) for k in ("eef_x", "eef_y", "eef_z")]]
        return np.hstack([X, prior]), np.where(np.isnan(prior), eef, prior)

    def fit(self, X: np.ndarray, Y: np.ndarray, seed: int = 0, **hgb_params: Any) -> BlockPerception:
        """Fit the three regressors (``hgb_params`` override :data:`HGB_PARAMS`)."""
        from sklearn.ensemble import HistGradientBoostingRegressor

        params = {**HGB_PARAMS, **hgb_params}
        self.prior = GeometricPrior.fit(X, Y)
        Z, base = self._inputs(X)
        # regress the correction to the base estimate: trees then interpolate a small
        # correction instead of a position they could only have seen nearby in training
        target = Y - base
        self.regressors = [
            HistGradientBoostingRegressor(**params, random_state=seed).fit(Z, target[:, axis]) for axis in range(3)
        ]
        self.summary = {"samples": len(X), "seed": seed, **params}
        self._compiled = None
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        if not self.regressors:
            raise RuntimeError("BlockPerception.predict() before fit() or load()")
        Z, base = self._inputs(X)
        if len(Z) <= SMALL_BATCH:
            # a frame's few blocks: scikit-learn's tree-by-tree loop costs ten times the trees
            # themselves here; the compiled forest gives the same numbers (nsm_agent.forest)
            if self._compiled is None:
                self._compiled = [CompiledForest(r) for r in self.regressors]
            return base + np.stack([c.predict(Z) for c in self._compiled], axis=1)
        return base + np.stack([r.predict(Z) for r in self.regressors], axis=1)

    def perceive(self, agent_rgb: np.ndarray, wrist_rgb: np.ndarray, state: np.ndarray,
                 blocks: Iterable[Mapping[str, Any]]) -> dict[int, PerceivedBlock]:
        """Positions of ``blocks`` (the reset info's entries: id, colour, half_size) in one frame."""
        ids, X = frame_features(agent_rgb, wrist_rgb, state, blocks)
        positions = iter(self.predict(X)) if len(X) else iter(())
        return {bid: PerceivedBlock(bid, next(positions) if seen else None, seen) for bid, seen in ids}

    # -- files -------------------------------------------------------------------------------
    def save(self, directory: str | Path) -> None:
        import joblib
        import sklearn

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        joblib.dump(self.regressors, d / MODEL_FILE)
        meta = {"format": "nsm-perception", "version": 1, "sklearn": sklearn.__version__,
                "features": FEATURE_NAMES, "summary": self.summary,
                "prior": self.prior.to_json() if self.prior is not None else None}
        (d / META_FILE).write_text(json.dumps(meta, indent=1))

    @classmethod
    def load(cls, directory: str | Path) -> BlockPerception:
        import joblib
        import sklearn

        d = Path(directory)
        missing = [f for f in (MODEL_FILE, META_FILE) if not (d / f).exists()]
        if missing:
            raise ModelFileError(f"{d}: missing perception file(s) {missing}; train it with nsm-agent")
        from nsm_agent.model_files import read_json, read_model_file

        meta = read_json(d / META_FILE, "the perception's description")
        if not isinstance(meta, dict) or meta.get("format") != "nsm-perception" or meta.get("version") != 1:
            raise ModelFileError(f"{d / META_FILE}: not an nsm-perception version 1 file")
        if meta.get("sklearn") != sklearn.__version__:
            raise ModelFileError(
                f"{d}: written with scikit-learn {meta.get('sklearn')}, this is {sklearn.__version__}; "
                "retrain the perception (pickled estimators load only in the version that wrote them)"
            )
        if meta.get("features") != FEATURE_NAMES:
            raise ModelFileError(f"{d}: trained on other features than this nsm-agent computes; retrain it")
        if not meta.get("prior"):
            raise ModelFileError(f"{d / META_FILE}: no geometric prior; retrain it")
        regressors = read_model_file(d / MODEL_FILE, joblib.load, "the perception's regressors (joblib)")
        if not isinstance(regressors, list) or len(regressors) != 3:
            raise ModelFileError(f"{d / MODEL_FILE}: expected 3 regressors (x, y, z), got {type(regressors).__name__}")
        try:
            prior = GeometricPrior.from_json(meta["prior"])
        except (KeyError, TypeError, ValueError) as err:
            raise ModelFileError(f"{d / META_FILE}: its geometric prior cannot be read ({err!r}); retrain it") from err
        return cls(regressors, meta.get("summary", {}), prior)
