"""`vla-agent plan --backend openai` against a loopback chat-completions server (issue 15).

The server is real HTTP on 127.0.0.1 (tests/vla_agent/planner_fixtures.py); its answers are
scripted per request. Good answers, retries (429, 5xx, Retry-After), answers that are no
plan (rate limited for good, empty, non-text, not JSON, a timeout), an unreachable server
and a query folder with a missing image: each is a row with an error or a clear error, and
the run goes on. Classification by `hanoi-bench plans` is checked where hanoi-env is there.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from planner_fixtures import (
    GOAL,
    OPTIMAL,
    TOWER,
    ChatServer,
    completion,
    images_of,
    write_query_set,
)

from vla_agent.cli import main
from vla_agent.planners.errors import BackendConfigError, QuerySetError, ServerUnreachableError
from vla_agent.planners.openai_chat import OpenAIChatBackend, _retry_after
from vla_agent.planners.prompt import PROMPT_VERSION, build_prompt
from vla_agent.planners.queries import load_queries


def ok(body, n):
    return 200, {}, completion(OPTIMAL)


def plan(server, queries, out, *extra):
    return main(["plan", "--backend", "openai", "--model", "loopback-vlm", "--base-url", server.base_url,
                 "--queries", str(queries), "--out", str(out), "--backoff", "0", "--no-bars", *extra])


def rows(path):
    return [json.loads(x) for x in path.read_text().splitlines()]


def test_plans_from_a_chat_completions_server(tmp_path, monkeypatch):
    monkeypatch.setenv("LOOPBACK_KEY", "sk-test")
    queries = write_query_set(tmp_path / "q", n=3)
    out = tmp_path / "plans.jsonl"
    with ChatServer(ok) as server:
        assert plan(server, queries, out, "--api-key-env", "LOOPBACK_KEY", "--extra-body", '{"temperature": 0}') == 0
        reqs = list(server.requests)
        # a second run resumes: every query is there, nothing is asked again
        assert plan(server, queries, out, "--api-key-env", "LOOPBACK_KEY") == 0
        assert len(server.requests) == 3
    r = rows(out)
    assert [x["id"] for x in r] == ["q0", "q1", "q2"]
    assert all(x["planner"] == "loopback-vlm" and x["plan"] == OPTIMAL and x["error"] is None for x in r)
    assert all(x["initial"] == TOWER and x["goal"] == GOAL and x["plan_format"] == "commands" for x in r)
    assert all(x["latency_s"] > 0 and x["wall_s"] >= x["latency_s"] and x["attempts"] == 1 for x in r)
    assert {x["prompt_version"] for x in r} == {PROMPT_VERSION}
    assert r[0]["prompt"] == build_prompt([1, 2, 3]) and "only three of the four blocks" in r[0]["prompt"]
    assert r[0]["backend"]["backend"] == "openai" and r[0]["answer"]["usage"]["total_tokens"] == 15
    assert "energy" not in r[0]  # a remote model's hardware is not measured here
    # what went over the wire: the prompt, then the initial and the goal image, as data URLs
    body = reqs[1]["body"]
    assert body["model"] == "loopback-vlm" and body["temperature"] == 0
    assert body["messages"][0]["content"][0]["text"] == r[1]["prompt"]
    q1 = load_queries(queries).queries[1]
    assert images_of(body) == [q1.initial_image.read_bytes(), q1.goal_image.read_bytes()]
    assert reqs[0]["headers"]["Authorization"] == "Bearer sk-test"


def test_rate_limits_and_server_errors_are_retried_with_retry_after(tmp_path):
    queries = write_query_set(tmp_path / "q", n=2)

    def flaky(body, n):
        if n == 0:
            return 429, {"Retry-After": "0.3"}, {"error": {"message": "Rate limit reached", "type": "requests"}}
        if n == 2:
            return 503, {}, {"error": {"message": "overloaded"}}
        return ok(body, n)

    with ChatServer(flaky) as server:
        assert plan(server, queries, tmp_path / "plans.jsonl") == 0
        t = [x["t"] for x in server.requests]
    r = rows(tmp_path / "plans.jsonl")
    assert [x["attempts"] for x in r] == [2, 2] and all(x["error"] is None and x["plan"] == OPTIMAL for x in r)
    assert t[1] - t[0] >= 0.3  # the server's Retry-After, although --backoff is 0


def test_answers_that_are_no_plan_become_error_rows_and_the_run_goes_on(tmp_path, capsys):
    queries = write_query_set(tmp_path / "q", n=7)
    replies = [
        (429, {"Retry-After": "0"}, {"error": {"message": "You exceeded your current quota"}}),  # q0: for good
        (200, {}, completion("")),  # q1: empty
        (200, {}, completion([{"type": "image_url", "image_url": {"url": "data:,"}}])),  # q2: no text part
        (200, {}, completion(None, refusal="I can't help with that.")),  # q3: a refusal
        (200, {}, b"<html>bad gateway</html>"),  # q4: not JSON
        (400, {}, {"error": {"message": "image too large"}}),  # q5: not retried
        (200, {}, completion([{"type": "text", "text": OPTIMAL}])),  # q6: content parts with text
    ]

    def scripted(body, n):
        image = images_of(body)[0]
        i = next(i for i, q in enumerate(load_queries(queries).queries) if q.initial_image.read_bytes() == image)
        return replies[i]

    with ChatServer(scripted) as server:
        assert plan(server, queries, tmp_path / "plans.jsonl", "--retries", "2") == 0
        assert len(server.requests) == 3 + 6  # q0 tried 1 + 2 times, the others once
    err = capsys.readouterr().err
    assert "7 new rows (6 without an answer" in err and "rate_limited 1" in err
    r = {x["id"]: x for x in rows(tmp_path / "plans.jsonl")}
    kinds = {k: (v["error_kind"], v["plan"]) for k, v in r.items()}
    assert kinds == {"q0": ("rate_limited", ""), "q1": ("empty", ""), "q2": ("non_text", ""),
                     "q3": ("non_text", ""), "q4": ("bad_response", ""), "q5": ("http_error", ""),
                     "q6": (None, OPTIMAL)}
    assert "You exceeded your current quota" in r["q0"]["error"] and r["q0"]["attempts"] == 3
    assert r["q0"]["latency_s"] is None and r["q1"]["latency_s"] > 0  # the empty answer was an answer
    assert "refused" in r["q3"]["error"] and "HTTP 400" in r["q5"]["error"] and "image too large" in r["q5"]["error"]
    # --retry-errors asks those again (here the server now answers)
    with ChatServer(ok) as server:
        assert plan(server, queries, tmp_path / "plans.jsonl", "--retry-errors") == 0
        assert len(server.requests) == 6
    r = rows(tmp_path / "plans.jsonl")
    assert len(r) == 7 and all(x["error"] is None for x in r)


def test_every_query_without_an_answer_exits_1(tmp_path):
    queries = write_query_set(tmp_path / "q", n=2)
    with ChatServer(lambda body, n: (200, {}, completion("   "))) as server:
        assert plan(server, queries, tmp_path / "plans.jsonl") == 1
    assert [x["error_kind"] for x in rows(tmp_path / "plans.jsonl")] == ["empty", "empty"]


def test_a_slow_server_times_out_into_an_error_row(tmp_path):
    queries = write_query_set(tmp_path / "q", n=1)

    def slow(body, n):
        return 200, {}, lambda: (time.sleep(1.0), completion(OPTIMAL))[1]

    with ChatServer(slow) as server:
        assert plan(server, queries, tmp_path / "plans.jsonl", "--timeout", "0.2", "--retries", "1") == 1
    (row,) = rows(tmp_path / "plans.jsonl")
    assert row["error_kind"] == "timeout" and "within 0.2 s" in row["error"] and row["attempts"] == 2


def test_an_unreachable_server_is_a_clear_error(tmp_path, capsys):
    queries = write_query_set(tmp_path / "q", n=2)
    with ChatServer(ok) as server:  # a port that was just free
        url = server.base_url
    out = tmp_path / "plans.jsonl"
    assert main(["plan", "--backend", "openai", "--model", "m", "--base-url", url, "--queries", str(queries),
                 "--out", str(out), "--retries", "1", "--backoff", "0", "--no-bars"]) == 2
    err = capsys.readouterr().err
    assert "cannot reach" in err and "is the server running" in err and "after 2 attempt(s)" in err
    assert not out.exists() or out.read_text() == ""
    backend = OpenAIChatBackend("m", url, retries=0)
    with pytest.raises(ServerUnreachableError, match="Connection refused"):
        backend.generate("plan", [load_queries(queries).queries[0].initial_image])


def test_a_query_folder_missing_an_image_is_a_clear_error_before_any_request(tmp_path, capsys):
    queries = write_query_set(tmp_path / "q", n=3)
    (queries / "images" / "q1_goal.png").unlink()
    with pytest.raises(QuerySetError, match=r"query 'q1': goal image .*q1_goal.png"):
        load_queries(queries)
    with ChatServer(ok) as server:
        assert plan(server, queries, tmp_path / "plans.jsonl") == 2
        assert server.requests == []
    assert "missing image(s)" in capsys.readouterr().err
    with pytest.raises(QuerySetError, match=r"manifest\.json is missing"):
        load_queries(tmp_path / "q" / "images")


def test_backend_options_are_checked(monkeypatch, tmp_path):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with pytest.raises(BackendConfigError, match=r"\$OPENAI_API_KEY is not set"):
        OpenAIChatBackend("gpt-5")  # the hosted API needs a key; a local server does not
    assert OpenAIChatBackend("qwen", "http://localhost:8000/v1").api_key is None
    with pytest.raises(BackendConfigError, match="not an http"):
        OpenAIChatBackend("m", "localhost:8000")
    with pytest.raises(BackendConfigError, match="may not set"):
        OpenAIChatBackend("m", "http://x/v1", extra_body={"messages": []})
    queries = write_query_set(tmp_path / "q", n=1)
    assert main(["plan", "--backend", "transformers", "--queries", str(queries), "--out", str(tmp_path / "p")]) == 2


def test_retry_after_forms():
    assert _retry_after({"Retry-After": "2"}) == 2.0
    assert _retry_after({"retry-after-ms": "250", "Retry-After": "9"}) == 0.25
    date = time.strftime("%a, %d %b %Y %H:%M:%S GMT", time.gmtime(time.time() + 30))
    assert 25 < _retry_after({"Retry-After": date}) <= 31
    assert _retry_after({"Retry-After": "soon"}) is None and _retry_after(None) is None


def test_hanoi_bench_classifies_the_rows(tmp_path):
    pytest.importorskip("hanoi_env")
    from hanoi_env.benchmark.plans.grading import evaluate, load_plans

    queries = write_query_set(tmp_path / "q", n=3)
    with ChatServer(lambda body, n: (200, {}, completion(OPTIMAL if n != 1 else ""))) as server:
        assert plan(server, queries, tmp_path / "plans.jsonl") == 0
    verdicts = evaluate(load_plans([tmp_path / "plans.jsonl"]))
    assert [v["verdict"] for v in verdicts] == ["optimal", "unparseable", "optimal"]
    assert verdicts[1]["reason"].startswith("no plan (empty)")


def test_retry_errors_replaces_rows_even_when_every_row_is_an_error(tmp_path):
    queries = write_query_set(tmp_path / "q", n=2)
    with ChatServer(lambda body, n: (200, {}, completion("   "))) as server:
        assert plan(server, queries, tmp_path / "plans.jsonl") == 1
    with ChatServer(ok) as server:
        assert plan(server, queries, tmp_path / "plans.jsonl", "--retry-errors") == 0
    r = rows(tmp_path / "plans.jsonl")
    assert len(r) == 2 and all(x["error"] is None for x in r)  # replaced, not appended after the errors


@pytest.mark.parametrize("out", ["{file}/plans.jsonl", "{dir}"])
def test_a_bad_out_is_a_one_line_error_before_any_request(tmp_path, capsys, out):
    queries = write_query_set(tmp_path / "q", n=1)
    a_file = tmp_path / "a_file"
    a_file.write_text("keep")
    (tmp_path / "a_dir").mkdir()
    path = Path(out.format(file=a_file, dir=tmp_path / "a_dir"))
    with ChatServer(ok) as server:
        assert plan(server, queries, path) == 2
        assert server.requests == []
    err = capsys.readouterr().err
    assert ("is a file, not a folder" in err or "is a folder; give a file name" in err) and "Errno" not in err
    assert a_file.read_text() == "keep"
