"""nsm_agent.perception: segmentation, regression, model files, dataset checks."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from nsm_agent.perception import (
    BlockPerception,
    DatasetError,
    ModelFileError,
    NSMDataset,
    UnknownColourError,
    find_blob,
)
from nsm_agent.perception.features import FEATURE_NAMES, block_features
from nsm_agent.perception.segmentation import hsv

# rendered disc colours of hanoi-env's blocks (textures: a coloured disc on a black face)
DISCS = {"blue": (26, 64, 230), "red": (230, 26, 26), "green": (26, 191, 38), "yellow": (242, 217, 26),
         "purple": (140, 38, 191), "orange": (242, 109, 12), "cyan": (12, 194, 206)}


def _scene(discs: dict[str, tuple[int, int, int]]) -> np.ndarray:
    """A light table with a wood-coloured strip, black block faces and coloured discs."""
    img = np.full((256, 256, 3), 235, np.uint8)
    img[:40] = (150, 125, 105)  # floor: wood brown, low saturation (rendered floors stay under 50)
    for colour, (x, y, r) in discs.items():
        cv2.rectangle(img, (x - r - 3, y - r - 3), (x + r + 3, y + r + 3), (5, 5, 5), -1)
        cv2.circle(img, (x, y), r, DISCS[colour], -1)
    return img


def test_each_colour_is_found_at_its_disc():
    spots = {"blue": (40, 200, 6), "red": (90, 150, 5), "green": (140, 100, 7), "yellow": (190, 150, 6),
             "purple": (220, 210, 5), "orange": (60, 90, 6), "cyan": (200, 70, 6)}
    h = hsv(_scene(spots))
    for colour, (x, y, _) in spots.items():
        blob = find_blob(h, colour)
        assert blob is not None, colour
        assert abs(blob.cx - x) < 0.6 and abs(blob.cy - y) < 0.6, (colour, blob)


def test_absent_colours_and_the_background_give_nothing():
    h = hsv(_scene({"red": (90, 150, 5)}))
    for colour in ("blue", "green", "yellow", "purple", "orange", "cyan"):
        assert find_blob(h, colour) is None, colour
    with pytest.raises(UnknownColourError, match="known"):
        find_blob(h, "magenta")


def test_the_seven_blocks_are_seven_hues_in_a_rendered_frame():
    """hanoi-env's blocks 1-7 spread over the areas: each colour's blob is its own block's."""
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("hanoi_env")
    env = gym.make("HanoiRobosuite-v0", n_blocks=7, obs_mode="rgb+state", max_episode_steps=-1)
    try:
        initial = {"left": [7, 4, 1], "middle": [6, 3], "right": [5, 2]}
        obs, info = env.reset(seed=0, options={"initial": initial, "goal": {"right": [7, 6, 5, 4, 3, 2, 1]}})
        h = hsv(obs["agentview_image"])
        found = {b["id"]: find_blob(h, b["colour"]) for b in info["blocks"]}
        assert all(blob is not None and blob.area >= 30 for blob in found.values()), found
        # image columns follow the areas (left area on the image's left), rows the stack heights
        xs = {area: [found[b].cx for b in stack] for area, stack in initial.items()}
        assert max(xs["left"]) < min(xs["middle"]) and max(xs["middle"]) < min(xs["right"])
        for stack in initial.values():
            rows = [found[b].cy for b in stack]
            assert rows == sorted(rows, reverse=True)  # higher in the stack, higher in the image
    finally:
        env.close()


def _pinhole_samples(n: int, seed: int):
    """Blocks resting on a table seen by a known pinhole camera: features and true centres."""
    from nsm_agent.perception.segmentation import Blob

    rng = np.random.default_rng(seed)
    K = np.array([[300.0, 0, 128], [0, 300.0, 128], [0, 0, 1]])
    R = np.array([[0.0, 1, 0], [-0.6, 0, -0.8], [-0.8, 0, 0.6]])  # looking down at the table
    t = -R @ np.array([0.9, 0.0, 1.5])
    P = K @ np.c_[R, t]
    half = rng.choice([0.02, 0.0225, 0.025, 0.0275], size=n)
    Y = np.c_[rng.uniform(-0.1, 0.1, n), rng.uniform(-0.25, 0.25, n), 0.8 + half]
    uvw = (P @ np.c_[Y, np.ones(n)].T).T
    u, v = uvw[:, 0] / uvw[:, 2], uvw[:, 1] / uvw[:, 2]
    X = np.array([block_features(Blob(u[i], v[i], 10, 10, 60), None, np.r_[rng.uniform(-0.2, 0.2, 3), 3.1, 0, 0.2,
                                 0.04, -0.04], half[i]) for i in range(n)])
    return X, Y


def test_camera_prior_and_regressors_recover_positions_and_round_trip(tmp_path):
    X, Y = _pinhole_samples(1500, 0)
    model = BlockPerception().fit(X[:1200], Y[:1200], seed=0, max_iter=100)
    prior_err = np.linalg.norm(model.prior.transform(X[1200:]) - Y[1200:], axis=1)
    assert np.max(prior_err) < 1e-6  # the fitted camera model is the true one
    assert abs(model.prior.z0 - 0.8) < 1e-9
    err = np.linalg.norm(model.predict(X[1200:]) - Y[1200:], axis=1)
    assert np.median(err) < 0.002
    model.save(tmp_path / "m")
    again = BlockPerception.load(tmp_path / "m")
    np.testing.assert_array_equal(again.predict(X[1200:]), model.predict(X[1200:]))
    assert again.summary["samples"] == 1200


def test_model_files_are_checked_on_load(tmp_path):
    with pytest.raises(ModelFileError, match="missing"):
        BlockPerception.load(tmp_path)
    X, Y = _pinhole_samples(200, 1)
    BlockPerception().fit(X, Y, max_iter=5).save(tmp_path)
    meta = json.loads((tmp_path / "perception.json").read_text())
    meta["sklearn"] = "0.0.1"
    (tmp_path / "perception.json").write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match=r"scikit-learn 0\.0\.1"):
        BlockPerception.load(tmp_path)


def test_perceive_reports_unseen_blocks_missing():
    X, Y = _pinhole_samples(300, 2)
    model = BlockPerception().fit(X, Y, max_iter=5)
    img = _scene({"red": (90, 150, 5)})
    state = np.array([0.0, 0.0, 1.0, 3.14, 0.0, 0.2, 0.04, -0.04])
    blocks = [{"id": 2, "colour": "red", "half_size": 0.0225}, {"id": 3, "colour": "green", "half_size": 0.025}]
    out = model.perceive(img, img, state, blocks)
    assert out[2].found and out[2].seen_by == ("agentview", "wrist") and out[2].position.shape == (3,)
    assert not out[3].found and out[3].position is None


def test_features_have_the_documented_length():
    f = block_features(None, None, np.zeros(8), 0.02)
    assert len(f) == len(FEATURE_NAMES) and f[0] == 0.0


def test_a_dataset_without_labels_is_refused(tmp_path):
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "info.json").write_text(json.dumps({"features": {"observation.state": {}}}))
    with pytest.raises(DatasetError, match="nsm-50"):
        NSMDataset(tmp_path)
    with pytest.raises(DatasetError, match="not a LeRobot dataset"):
        NSMDataset(tmp_path / "nothing")


NSM_DATA = Path(os.environ.get("NSM_DATASET", "data/nsm-50"))


@pytest.mark.slow
@pytest.mark.skipif(not (NSM_DATA / "meta" / "info.json").exists(), reason="needs an nsm-50 collection (NSM_DATASET)")
def test_held_out_error_on_the_real_collection():
    """Trained on 40 episodes of nsm-50, tested on the other 10: at rest median <= 5 mm, p95 <= 10 mm."""
    from nsm_agent.perception import dataset_samples

    ds = NSMDataset(NSM_DATA)
    n = len(ds)
    X, Y, _ = dataset_samples(ds, range(n - 10))
    Xt, Yt, meta = dataset_samples(ds, range(n - 10, n))
    model = BlockPerception().fit(X, Y)
    err = np.linalg.norm(model.predict(Xt) - Yt, axis=1)
    rest = ~np.array([m[1] for m in meta])
    assert np.median(err[rest]) <= 0.005
    assert np.percentile(err[rest], 95) <= 0.010
