"""Issue 15 end to end, offline: query set -> planners -> Tables III and IV.

`hanoi-bench plan-queries` renders the paper's five tower configurations (one image pair
each here; all 50 in the slow test); `vla-agent plan` asks a loopback chat-completions
server (real HTTP, answering each query with its optimal plan, one query with a 429 first
and one with an empty answer) and a tiny local vision-language model built from config;
`nsm-agent plan-queries` plans with the NSM's learned domain; `hanoi-bench plans --paper`
classifies all of them: the NSM's and the server's plans optimal, the empty answer
unparseable, the tiny model's plans parsed and classified whatever they are.
"""

from __future__ import annotations

import base64
import json
import subprocess
import sys
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

pytest.importorskip("hanoi_env")
pytest.importorskip("vla_agent")
pytest.importorskip("nsm_agent")

from hanoi_env.benchmark.cli import main as bench
from hanoi_env.benchmark.plans.grading import optimal_plan_text

BIN = Path(sys.executable).parent


def _run(*cmd):
    return subprocess.run([str(BIN / cmd[0]), *cmd[1:]], capture_output=True, text=True, timeout=600)


class OracleServer:
    """POST /v1/chat/completions: the optimal plan of the query whose initial image was sent."""

    def __init__(self, manifest: Path, rate_limited: str, empty: str):
        doc = json.loads(manifest.read_text())
        self.by_image = {(manifest.parent / q["initial_image"]).read_bytes(): q for q in doc["queries"]}
        self.seen: list[str] = []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                parts = body["messages"][0]["content"]
                image = base64.b64decode(parts[1]["image_url"]["url"].split(",", 1)[1])
                q = server.by_image[image]
                first = q["id"] not in server.seen
                server.seen.append(q["id"])
                if q["id"] == rate_limited and first:
                    status, doc = 429, {"error": {"message": "Rate limit reached"}}
                else:
                    text = "" if q["id"] == empty else optimal_plan_text(q["initial"], q["goal"])
                    status, doc = 200, {"choices": [{"index": 0, "finish_reason": "stop",
                                                     "message": {"role": "assistant", "content": text}}]}
                data = json.dumps(doc).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                if status == 429:
                    self.send_header("Retry-After", "0")
                self.end_headers()
                self.wfile.write(data)

            def log_message(self, *args):
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


def _tiny_vlm(root: Path) -> Path:
    import torch
    from transformers import AutoProcessor, SmolVLMConfig, SmolVLMForConditionalGeneration

    from vla_agent.backbones import build_backbone

    d = build_backbone(root, "tiny")
    processor = AutoProcessor.from_pretrained(d)
    config = SmolVLMConfig.from_pretrained(d)
    config.text_config.vocab_size = config.vocab_size = len(processor.tokenizer)
    torch.manual_seed(1)
    SmolVLMForConditionalGeneration(config).save_pretrained(d)
    return d


def _verdicts(out: Path) -> dict[str, list[str]]:
    by: dict[str, list[str]] = {}
    for line in (out / "plan_verdicts.jsonl").read_text().splitlines():
        v = json.loads(line)
        by.setdefault(v["planner"], []).append(v["verdict"])
    return by


def test_query_set_to_tables_iii_and_iv(tmp_path, capsys):
    queries = tmp_path / "queries"
    assert bench(["plan-queries", "--out", str(queries), "--pairs", "1", "--camera-size", "96", "--no-bars"]) == 0
    doc = json.loads((queries / "manifest.json").read_text())
    assert [q["id"] for q in doc["queries"]] == ["brg-00", "bry-00", "bgy-00", "rgy-00", "brgy-00"]

    server = OracleServer(queries / "manifest.json", rate_limited="bry-00", empty="rgy-00")
    try:
        r = _run("vla-agent", "plan", "--backend", "openai", "--model", "oracle", "--base-url", server.url,
                 "--queries", str(queries), "--out", str(tmp_path / "vlm.jsonl"), "--backoff", "0", "--no-bars")
    finally:
        server.close()
    assert r.returncode == 0, r.stderr
    assert server.seen.count("bry-00") == 2  # the 429 was retried
    r = _run("nsm-agent", "plan-queries", "--queries", str(queries), "--out", str(tmp_path / "nsm.jsonl"))
    assert r.returncode == 0, r.stderr
    files = [tmp_path / "vlm.jsonl", tmp_path / "nsm.jsonl"]
    if all(__import__("importlib").util.find_spec(m) for m in ("torch", "transformers", "tokenizers")):
        model = _tiny_vlm(tmp_path / "tiny-vlm")
        r = _run("vla-agent", "plan", "--backend", "transformers", "--model-dir", str(model), "--device", "cpu",
                 "--max-new-tokens", "12", "--queries", str(queries), "--out", str(tmp_path / "tiny.jsonl"),
                 "--planner", "tiny-vlm", "--no-bars")
        assert r.returncode in (0, 1), r.stderr  # 1: every answer empty (special tokens only)
        files.append(tmp_path / "tiny.jsonl")

    capsys.readouterr()
    assert bench(["plans", *map(str, files), "--paper", "--out", str(tmp_path / "tables")]) == 0
    text = capsys.readouterr().out
    verdicts = _verdicts(tmp_path / "tables")
    assert verdicts["nsm"] == ["optimal"] * 5
    assert verdicts["oracle"] == ["optimal", "optimal", "optimal", "unparseable", "optimal"]
    if "tiny-vlm" in verdicts:
        assert len(verdicts["tiny-vlm"]) == 5 and set(verdicts["tiny-vlm"]) <= {"invalid", "unparseable"}
    assert "| Optimal (%) | 80 [38, 96] (4/5) | 100 [57, 100] (5/5) |" in text
    assert "GPT-5 (paper)" in text and "| Latency (s) |" in text
    latency = next(line for line in text.splitlines() if line.startswith("| Latency (s) |"))
    assert latency.count("(n=5)") >= 2  # every query of the server (the empty answer was an answer) and the NSM
    rows = [json.loads(x) for x in (tmp_path / "vlm.jsonl").read_text().splitlines()]
    assert {r["prompt_version"] for r in rows} == {"hanoi-commands-v1"}
    assert [r["attempts"] for r in rows] == [1, 2, 1, 1, 1]
    assert "only three of the four blocks are present" in rows[0]["prompt"]
    assert "However, only" not in rows[4]["prompt"]  # brgy: all four blocks


@pytest.mark.slow
def test_nsm_plans_on_the_papers_50_queries_are_all_optimal(tmp_path, capsys):
    queries = tmp_path / "paper"
    assert bench(["plan-queries", "--out", str(queries), "--camera-size", "64", "--no-bars"]) == 0
    r = _run("nsm-agent", "plan-queries", "--queries", str(queries), "--out", str(tmp_path / "nsm.jsonl"))
    assert r.returncode == 0, r.stderr
    capsys.readouterr()
    assert bench(["plans", str(tmp_path / "nsm.jsonl"), "--out", str(tmp_path / "tables")]) == 0
    assert "| Optimal (%) | 100 [93, 100] (50/50) |" in capsys.readouterr().out
    assert _verdicts(tmp_path / "tables")["nsm"] == ["optimal"] * 50
