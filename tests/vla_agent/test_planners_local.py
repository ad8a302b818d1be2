"""`vla-agent plan --backend transformers` with a tiny vision-language model built from config.

The model is a SmolVLM of a few hundred thousand random parameters (vla_agent.backbones'
``tiny`` preset and its word-level tokenizer, saved with ``save_pretrained``): nothing is
downloaded. Its plans are nonsense; the tests check that they are asked, recorded with
latency (and energy where energy-meter is installed), then parsed and classified.
"""

from __future__ import annotations

import importlib.util
import json

import pytest
from planner_fixtures import write_query_set

pytest.importorskip("torch")
pytest.importorskip("transformers")
pytest.importorskip("tokenizers")

from vla_agent.cli import main
from vla_agent.planners.errors import BackendConfigError
from vla_agent.planners.local_vlm import LocalVLMBackend

CHAT_TEMPLATE = ("{% for m in messages %}<|im_start|>{{ m['role'] }}: {% for c in m['content'] %}"
                 "{% if c['type'] == 'image' %}<image>{% else %}{{ c['text'] }}{% endif %}{% endfor %}"
                 "<end_of_utterance>\n{% endfor %}{% if add_generation_prompt %}<|im_start|>assistant:{% endif %}")


@pytest.fixture(scope="module")
def tiny_vlm(tmp_path_factory):
    """A SmolVLM directory (config, random weights, processor with a chat template)."""
    import torch
    from transformers import AutoProcessor, SmolVLMConfig, SmolVLMForConditionalGeneration

    from vla_agent.backbones import build_backbone

    d = build_backbone(tmp_path_factory.mktemp("tiny-vlm"), "tiny")
    processor = AutoProcessor.from_pretrained(d)
    config = SmolVLMConfig.from_pretrained(d)
    config.text_config.vocab_size = config.vocab_size = len(processor.tokenizer)  # every id decodes to a word
    torch.manual_seed(0)
    SmolVLMForConditionalGeneration(config).save_pretrained(d)
    processor.chat_template = CHAT_TEMPLATE
    processor.save_pretrained(d)
    return d


def test_tiny_vlm_plans_are_recorded_parsed_and_classified(tiny_vlm, tmp_path, capsys):
    queries = write_query_set(tmp_path / "q", n=3, size=48)
    out = tmp_path / "plans.jsonl"
    rc = main(["plan", "--backend", "transformers", "--model-dir", str(tiny_vlm), "--queries", str(queries),
               "--out", str(out), "--max-new-tokens", "16", "--device", "cpu", "--no-bars"])
    assert rc in (0, 1), capsys.readouterr().err  # 1: every answer was empty (all special tokens)
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    assert [r["id"] for r in rows] == ["q0", "q1", "q2"]
    assert all(r["planner"] == tiny_vlm.name and r["latency_s"] > 0 for r in rows)
    assert all(isinstance(r["plan"], str) and (r["plan"] or r["error_kind"] == "empty") for r in rows)
    backend = rows[0]["backend"]
    assert backend["backend"] == "transformers" and backend["model_type"] == "smolvlm" and backend["chat_template"]
    assert 0 < backend["parameters"] < 1_000_000 and rows[0]["answer"]["new_tokens"] <= 16
    if importlib.util.find_spec("energy_meter") is not None:
        energy = rows[0]["energy"]
        assert energy["format"] == "energy-meter-window" and energy["name"] == "q0"
        assert energy["totals"]["cpu"]["energy_j"]["provenance"] in ("counter", "integrated", "estimated")
    else:
        assert "energy" not in rows[0]
    if importlib.util.find_spec("hanoi_env") is None:
        return
    from hanoi_env.benchmark.cli import main as bench

    assert bench(["plans", str(out), "--out", str(tmp_path / "tables")]) == 0
    text = capsys.readouterr().out
    assert "| Plans | 3 |" in text and "| Latency (s) |" in text
    verdicts = [json.loads(x) for x in (tmp_path / "tables" / "plan_verdicts.jsonl").read_text().splitlines()]
    assert len(verdicts) == 3 and {v["verdict"] for v in verdicts} <= {"invalid", "unparseable"}
    assert all(v["reason"] for v in verdicts)


def test_a_processor_without_chat_template_gets_image_tokens_before_the_prompt(tiny_vlm, tmp_path):
    import shutil

    plain = tmp_path / "plain"
    shutil.copytree(tiny_vlm, plain)
    for name in ("chat_template.jinja", "chat_template.json"):
        (plain / name).unlink(missing_ok=True)
    cfg = json.loads((plain / "processor_config.json").read_text())
    cfg.pop("chat_template", None)
    (plain / "processor_config.json").write_text(json.dumps(cfg))
    backend = LocalVLMBackend(plain, device="cpu", max_new_tokens=4)
    assert not backend.describe()["chat_template"]
    from PIL import Image

    inputs = backend._inputs("Pick the blue block.", [Image.new("RGB", (48, 48))] * 2)
    token = backend.processor.tokenizer.convert_tokens_to_ids("<image>")
    assert int((inputs["input_ids"] == token).sum()) > 0 and "token_type_ids" not in inputs


def test_model_directory_errors(tmp_path):
    with pytest.raises(BackendConfigError, match=r"no config\.json"):
        LocalVLMBackend(tmp_path)
    with pytest.raises(BackendConfigError, match="unknown device"):
        LocalVLMBackend(tmp_path, device="tpu")
