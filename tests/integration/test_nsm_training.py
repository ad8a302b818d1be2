"""nsm-agent train on a real (tiny) hanoi-env NSM collection: files, resume, determinism, the agent runs."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("hanoi_env")
pytest.importorskip("torch")
pytest.importorskip("diffusers")
pytest.importorskip("pyarrow")

from nsm_agent.cli import main as nsm_main


@pytest.fixture(scope="module")
def tiny_collection(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("nsm") / "nsm-2"
    hanoi_env_cli = Path(sys.executable).with_name("hanoi-env")
    subprocess.run([str(hanoi_env_cli), "collect", "--preset", "nsm-50", "--episodes", "2", "--out", str(out)],
                   check=True, capture_output=True)
    return out


def _train(dataset: Path, out: Path, *extra: str) -> int:
    return nsm_main(["train", "--dataset", str(dataset), "--out", str(out), "--iterations", "20", "--no-bars",
                     "--no-energy", *extra])


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def tiny_model(tiny_collection, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("model") / "m"
    assert _train(tiny_collection, out) == 0
    return out


def test_training_writes_a_complete_model(tiny_model, tiny_collection):
    from nsm_agent.model import NSMModel

    manifest = json.loads((tiny_model / "manifest.json").read_text())
    assert ({s: v["status"] for s, v in manifest["stages"].items()}
            == dict.fromkeys(("domain", "perception", "skills"), "done"))
    assert manifest["dataset"]["sha256"] and manifest["config"]["seed"] == 0
    assert manifest["versions"]["nsm-agent"] and manifest["versions"]["torch"]
    assert manifest["skills"]["reach_pick"]["samples"] > 0
    for substep in ("reach_pick", "grasp", "reach_place", "release"):  # what the agent's timeouts come from
        lengths = manifest["skills"][substep]
        assert 0 < lengths["frames_median"] <= lengths["frames_max"] < 400, (substep, lengths)
    runtime = manifest["runtime"]  # what the agent's runtime configuration is checked against
    assert runtime["substep_frames_max"] == {s: manifest["skills"][s]["frames_max"]
                                             for s in runtime["substep_frames_max"]}
    low, high = runtime["start_heights_m"]
    assert 0.05 < low <= high < 0.4, runtime
    model = NSMModel.load(tiny_model)
    assert model.skills.summary["per_substep"]["grasp"]["frames_max"] == manifest["skills"]["grasp"]["frames_max"]
    assert [a.name for a in model.domain.domain.actions] == ["move"]
    assert sorted(model.skills.policies) == ["grasp", "reach_pick", "reach_place", "release"]


def test_existing_output_needs_resume_or_overwrite(tiny_model, tiny_collection, capsys):
    assert _train(tiny_collection, tiny_model) == 2  # bad input: exit code 2
    assert "--resume" in capsys.readouterr().err
    # another seed is another training: resume refuses it
    assert _train(tiny_collection, tiny_model, "--resume", "--seed", "1") == 2
    assert "config differ" in capsys.readouterr().err


def test_a_killed_training_resumes_to_the_same_model_files(tiny_model, tiny_collection, tmp_path, monkeypatch,
                                                            capsys):
    """Killed in the skills stage, resumed: finished stages and sub-steps are kept, and the result
    is byte-identical to an uninterrupted training with the same seed (determinism)."""
    import nsm_agent.skills.training as skill_training

    real = skill_training.train_termination
    calls = []

    def crash_on_the_third(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt("simulated kill during reach_place")
        return real(*args, **kwargs)

    monkeypatch.setattr(skill_training, "train_termination", crash_on_the_third)
    out = tmp_path / "killed"
    with pytest.raises(KeyboardInterrupt):
        _train(tiny_collection, out)
    monkeypatch.setattr(skill_training, "train_termination", real)
    capsys.readouterr()
    assert _train(tiny_collection, out, "--resume") == 0
    log = capsys.readouterr().out
    assert "domain: done earlier, kept" in log and "perception: done earlier, kept" in log
    assert "skills: reach_pick done earlier, kept" in log and "skills: grasp done earlier, kept" in log
    for rel in ("domain/domain.pddl", "domain/grounding.json", "perception/perception.joblib",
                *(f"skills/{s}.safetensors" for s in ("reach_pick", "grasp", "reach_place", "release")),
                "skills/terminations.joblib"):
        assert _digest(tiny_model / rel) == _digest(out / rel), rel


def test_training_energy_is_measured_through_energy_meter_run(tiny_model, tiny_collection):
    """nsm-agent never imports energy-meter: it runs the training under `energy-meter run`."""
    pytest.importorskip("energy_meter")
    nsm = Path(sys.executable).with_name("nsm-agent")
    res = subprocess.run([str(nsm), "train", "--dataset", str(tiny_collection), "--out", str(tiny_model),
                          "--resume", "--iterations", "20", "--no-bars"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    manifest = json.loads((tiny_model / "manifest.json").read_text())
    name = manifest["energy"][-1]["file"]
    assert name.startswith("training_energy.session")  # a resumed session gets its own document
    doc = json.loads((tiny_model / name).read_text())
    assert doc["format"] == "energy-meter-run" and doc["result"]["duration_s"] > 0


def test_a_dataset_without_labels_is_refused(tmp_path, capsys):
    (tmp_path / "ds" / "meta").mkdir(parents=True)
    (tmp_path / "ds" / "meta" / "info.json").write_text(json.dumps({"features": {"observation.state": {}}}))
    assert _train(tmp_path / "ds", tmp_path / "m") == 2
    assert "no NSM training labels" in capsys.readouterr().err


def test_the_harness_runs_the_trained_agent_and_records_its_plan(tiny_model, tmp_path):
    """A 20-iteration model will not solve the task; the episode must still run and be recorded."""
    bench = Path(sys.executable).with_name("hanoi-bench")
    res = subprocess.run([str(bench), "run", "--agent", "nsm", "--agent-opt", f"model={json.dumps(str(tiny_model))}",
                          "--setting", "move", "--episodes", "1", "--max-steps", "30", "--out", str(tmp_path / "r"),
                          "--no-energy", "--idle-seconds", "0", "--no-bars"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    rows = [json.loads(line) for line in (tmp_path / "r" / "nsm_move.jsonl").read_text().splitlines()]
    episode = next(r for r in rows if r.get("type") == "episode")
    assert episode["termination"] in ("time_limit", "success"), episode.get("error")
    plans = episode["agent_record"]["plans"]
    assert plans[0]["reason"] == "start" and plans[0]["plan"][0].startswith("(move ")


def test_a_back_off_height_outside_the_demonstrations_start_heights_is_refused(tiny_model):
    from nsm_agent.agent import ConfigError, NSMAgent

    with pytest.raises(ConfigError, match=r"recovery\.back_off_height_m=0\.9 lies outside"):
        NSMAgent(model=str(tiny_model), **{"recovery.back_off_height_m": 0.9})
