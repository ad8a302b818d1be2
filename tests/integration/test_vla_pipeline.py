"""vla-agent end to end on the real environment: `hanoi-env collect` (2 episodes) -> `vla-agent finetune`
(tiny SmolVLA, LoRA) in e2e and pg modes -> reload with verified weights -> `vla-agent serve` on
loopback driven through openpi-client by `hanoi-bench` for one short episode per mode, and the same
checkpoint in-process. Slow (a collection of about a minute, two trainings); the registration
check at the end is not.
"""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("hanoi_env")
pytest.importorskip("vla_agent")

BIN = Path(sys.executable).parent
STEPS = 30  # three chunks of 10: short episodes, each ~17 ms per step with cameras


def _bench_row(out: Path, agent: str) -> dict:
    rows = [json.loads(line) for line in (out / f"{agent}_move.jsonl").read_text().splitlines()]
    episodes = [r for r in rows if r.get("type") == "episode"]
    assert len(episodes) == 1, rows
    return episodes[0]


def _run_bench(agent: str, opt: str, out: Path) -> dict:
    cmd = [str(BIN / "hanoi-bench"), "run", "--agent", agent, "--agent-opt", opt, "--setting", "move",
           "--episodes", "1", "--max-steps", str(STEPS), "--no-energy", "--idle-seconds", "0", "--out", str(out),
           "--no-bars"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    return _bench_row(out, agent)


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    pytest.importorskip("lerobot")
    pytest.importorskip("peft")
    pytest.importorskip("openpi_client")
    if shutil.which("hanoi-env", path=str(BIN)) is None:
        pytest.skip("hanoi-env's CLI is not installed")
    root = tmp_path_factory.mktemp("vla-pipeline")
    data = root / "data"
    subprocess.run([str(BIN / "hanoi-env"), "collect", "--preset", "nsm-50", "--episodes", "2", "--out", str(data)],
                   check=True, capture_output=True)
    subprocess.run([sys.executable, "-m", "vla_agent.cli", "backbone", str(root / "vlm")], check=True,
                   capture_output=True)
    policies = {}
    for mode in ("e2e", "pg"):
        out = root / mode
        cmd = [sys.executable, "-m", "vla_agent.cli", "finetune", "--dataset", str(data), "--policy", "smolvla",
               "--mode", mode, "--out", str(out), "--vlm", str(root / "vlm"), "--lora-r", "4", "--steps", "3",
               "--batch-size", "2", "--save-freq", "3", "--log-freq", "1", "--action-horizon", "10", "--no-energy",
               "--policy-opt", "num_vlm_layers=2", "--policy-opt", "resize_imgs_with_padding=[64,64]",
               "--policy-opt", "num_steps=2"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-3000:]
        policies[mode] = out / "policy"
    return root, data, policies


@pytest.fixture
def serve():
    procs = []

    def start(policy: Path) -> int:
        proc = subprocess.Popen([sys.executable, "-m", "vla_agent.cli", "serve", "--policy", str(policy), "--port", "0",
                                 "--host", "127.0.0.1"], stderr=subprocess.PIPE, text=True)
        procs.append(proc)
        for line in proc.stderr:  # type: ignore[union-attr]
            m = re.search(r"on ws://127\.0\.0\.1:(\d+)", line)
            if m:
                return int(m.group(1))
        raise AssertionError("vla-agent serve never said where it listens")

    yield start
    for proc in procs:
        proc.terminate()
        proc.wait(timeout=20)


@pytest.mark.slow
def test_views_conventions_and_verified_reload(pipeline):
    import pandas as pd

    from vla_agent.backends.lerobot import load_policy, verify_weights

    _, data, policies = pipeline
    e2e_tasks = pd.read_parquet(policies["e2e"].parent / "dataset_view" / "meta" / "tasks.parquet")
    assert set(e2e_tasks.index) == {"Play Towers of Hanoi"}
    pg_tasks = pd.read_parquet(policies["pg"].parent / "dataset_view" / "meta" / "tasks.parquet")
    # the commands as collected
    assert list(pg_tasks.index) == list(pd.read_parquet(data / "meta" / "tasks.parquet").index)
    for mode, policy in policies.items():
        loaded = load_policy(policy)
        assert loaded.conventions.mode == mode and loaded.conventions.image == "upright"
        assert loaded.conventions.gripper == "close_positive"  # measured on the collected demonstrations
        assert all(n > 0 for n in verify_weights(loaded).values())
        inputs = set(loaded.policy.config.input_features)
        assert inputs == {"observation.state", "observation.images.image",
                          "observation.images.wrist_image"}  # no labels


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["e2e", "pg"])
def test_served_policy_plays_the_env_through_openpi_client(pipeline, serve, tmp_path, mode):
    _, _, policies = pipeline
    port = serve(policies[mode])
    row = _run_bench(f"vla-{mode}", f"server=127.0.0.1:{port}", tmp_path)
    assert row["termination"] == "time_limit" and row["steps"] == STEPS, row.get("error")
    record = row["agent_record"]
    assert record["backend"] == "openpi" and record["inferences"] == STEPS // 10
    if mode == "e2e":
        assert record["prompts"] == ["Play Towers of Hanoi"]
    else:
        assert record["prompts"][0].startswith("Pick the ")


@pytest.mark.slow
def test_in_process_backend_runs_the_same_checkpoint(pipeline, tmp_path):
    _, _, policies = pipeline
    row = _run_bench("vla-pg", f"policy={policies['pg']}", tmp_path)
    assert row["termination"] == "time_limit" and row["steps"] == STEPS, row.get("error")
    assert row["agent_record"]["backend"] == "lerobot" and row["agent_record"]["inferences"] == STEPS // 10


@pytest.mark.slow
def test_finetune_resumes_and_its_energy_feeds_table_1(pipeline, tmp_path):
    if shutil.which("energy-meter", path=str(BIN)) is None:
        pytest.skip("energy-meter is not installed")
    root, data, _ = pipeline
    out = tmp_path / "ft"
    base = [sys.executable, "-m", "vla_agent.cli", "finetune", "--dataset", str(data), "--policy", "smolvla",
            "--mode", "e2e", "--out", str(out), "--vlm", str(root / "vlm"), "--lora-r", "4", "--batch-size", "2",
            "--save-freq", "2", "--log-freq", "1", "--action-horizon", "10", "--policy-opt", "num_vlm_layers=2",
            "--policy-opt", "resize_imgs_with_padding=[64,64]", "--policy-opt", "num_steps=2"]
    first = subprocess.run([*base, "--steps", "2"], capture_output=True, text=True)
    assert first.returncode == 0, first.stderr[-3000:]
    second = subprocess.run([*base, "--steps", "3", "--resume"], capture_output=True, text=True)
    assert second.returncode == 0, second.stderr[-3000:]
    assert sorted(p.name for p in (out / "train" / "checkpoints").iterdir()) == ["000002", "000003", "last"]
    log = (out / "train.log").read_text()
    assert "step:2 " in log and "step:3 " in log and "keeping the resumed LoRA adapter" in log
    from safetensors.torch import load_file

    ckpt = out / "train" / "checkpoints"
    before = load_file(str(ckpt / "000002" / "pretrained_model" / "adapter_model.safetensors"))
    after = load_file(str(ckpt / "000003" / "pretrained_model" / "adapter_model.safetensors"))
    assert before.keys() == after.keys()
    # one more step at a warm-up learning rate: the adapter continues, not re-initialised (lerobot#3459)
    assert max(float((before[k] - after[k]).abs().max()) for k in before) < 1e-3
    assert json.loads((out / "finetune.json").read_text())["sessions"] == 2
    for name in ("training_energy.json", "training_energy.session2.json"):
        doc = json.loads((out / name).read_text())
        assert doc["format"] == "energy-meter-run" and doc["status"] == "completed" and doc["result"]["duration_s"] > 0
    results = tmp_path / "results"
    _run_bench("vla-e2e", f"policy={out / 'policy'}", results)
    report = subprocess.run([str(BIN / "hanoi-bench"), "report", str(results), "--out", str(tmp_path / "report"),
                             "--training", f"vla-e2e={out / 'training_energy.json'}"], capture_output=True, text=True)
    assert report.returncode == 0, report.stderr[-2000:]
    assert "Table I" in report.stdout and "vla-e2e" in report.stdout


def test_hanoi_bench_lists_the_vla_agents():
    proc = subprocess.run([str(BIN / "hanoi-bench"), "agents"], capture_output=True, text=True, check=True)
    lines = {line.split()[0]: line for line in proc.stdout.splitlines() if line.strip()}
    assert "vla-e2e" in lines and "vla-pg" in lines, proc.stdout
    assert "planner-guided" in lines["vla-pg"] and "planner-guided" not in lines["vla-e2e"]
