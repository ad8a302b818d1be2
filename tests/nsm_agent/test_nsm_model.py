"""nsm_agent.model and the agent's availability: clear errors for unusable model directories."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from nsm_agent.model import (
    MODEL_FORMAT,
    MODEL_VERSION,
    ModelError,
    read_manifest,
    resolve_model_dir,
)


def _model_dir(tmp_path: Path, **manifest) -> Path:
    d = tmp_path / "model"
    d.mkdir()
    doc = {"format": MODEL_FORMAT, "version": MODEL_VERSION,
           "stages": {s: {"status": "done"} for s in ("domain", "perception", "skills")}, **manifest}
    (d / "manifest.json").write_text(json.dumps(doc))
    for sub in ("domain", "perception", "skills"):
        (d / sub).mkdir()
    (d / "areas.json").write_text("{}")
    return d


def test_a_complete_manifest_reads(tmp_path):
    assert read_manifest(_model_dir(tmp_path))["format"] == MODEL_FORMAT


@pytest.mark.parametrize(("change", "message"), [
    ({"version": MODEL_VERSION + 1}, "retrain"),
    ({"format": "something-else"}, "format 'something-else'"),
    ({"stages": {"domain": {"status": "done"}}}, r"did not finish stage\(s\) \['perception', 'skills'\].*--resume"),
])
def test_other_versions_and_unfinished_trainings_are_refused(tmp_path, change, message):
    with pytest.raises(ModelError, match=message):
        read_manifest(_model_dir(tmp_path, **change))


def test_missing_directories_and_files_are_named(tmp_path):
    with pytest.raises(ModelError, match=r"no NSM model at .*nsm-agent train"):
        read_manifest(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ModelError, match=r"no manifest\.json"):
        read_manifest(tmp_path / "empty")
    d = _model_dir(tmp_path)
    (d / "areas.json").unlink()
    with pytest.raises(ModelError, match=r"areas\.json"):
        read_manifest(d)


def test_model_directory_resolution_order(tmp_path, monkeypatch):
    monkeypatch.delenv("NSM_AGENT_MODEL", raising=False)
    assert resolve_model_dir().parts[-2:] == ("models", "default")
    monkeypatch.setenv("NSM_AGENT_MODEL", str(tmp_path / "env"))
    assert resolve_model_dir() == tmp_path / "env"
    assert resolve_model_dir(tmp_path / "given") == tmp_path / "given"


def test_agent_availability_names_the_model_problem(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("diffusers")
    from nsm_agent.agent import NSMAgent

    reason = NSMAgent.availability(str(tmp_path / "nowhere"))
    assert reason is not None and "no NSM model" in reason and "--agent-opt model=DIR" in reason
    with pytest.raises(ModelError, match="no NSM model"):
        NSMAgent(model=str(tmp_path / "nowhere"))


def test_substep_timeouts_come_from_the_longest_demonstration_within_the_cap():
    pytest.importorskip("torch")
    pytest.importorskip("diffusers")
    from nsm_agent.agent import substep_timeouts
    from nsm_agent.agent.config import TimeoutConfig
    from nsm_agent.agent.executor import demonstrated_lengths

    summary = {"per_substep": {"reach_pick": {"frames_max": 70}, "grasp": {"frames_max": 12},
                               "reach_place": {"frames_max": 150}, "release": {}}}
    config = TimeoutConfig(cap=200)
    timeouts = substep_timeouts(demonstrated_lengths(summary), config)
    assert timeouts == {"reach_pick": int(config.factor * 70), "grasp": config.floor, "reach_place": 200,
                        "release": 200}
    assert substep_timeouts(demonstrated_lengths({}), TimeoutConfig(cap=120)) == \
        dict.fromkeys(("reach_pick", "grasp", "reach_place", "release"), 120)


@pytest.mark.parametrize("scale", [1.0, -3.0])  # a projection matrix is defined up to scale, sign included
def test_the_horizontal_viewing_direction_of_a_camera_matrix(scale):
    pytest.importorskip("torch")
    pytest.importorskip("diffusers")
    import numpy as np

    from nsm_agent.agent import horizontal_viewing_direction

    # a camera at (1.0, 0.3, 1.5) looking down at (0, 0, 0.8) (robosuite's agentview faces -x like this)
    centre, target = np.array([1.0, 0.3, 1.5]), np.array([0.0, 0.0, 0.8])
    forward = (target - centre) / np.linalg.norm(target - centre)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    R = np.stack([right, down, forward])  # camera axes x (right), y (down), z (optical axis) as rows
    K = np.array([[300.0, 0.0, 128.0], [0.0, 300.0, 128.0], [0.0, 0.0, 1.0]])
    P = scale * K @ np.c_[R, -R @ centre]
    expected = (target - centre)[:2] / np.linalg.norm((target - centre)[:2])
    np.testing.assert_allclose(horizontal_viewing_direction(P), expected, atol=1e-12)
