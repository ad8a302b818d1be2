"""``vla-agent``: fine-tune, serve and inspect VLA policies for the Hanoi benchmark.

    vla-agent finetune --dataset DIR --policy smolvla --mode e2e --out OUT [--lora-r R]
    vla-agent serve --policy OUT/policy --port 8000
    vla-agent backbone OUT [--preset tiny]          # a SmolVLA backbone built offline
    vla-agent annotate DIR --mode e2e --image upright --command-style paper
    vla-agent info DIR                              # a policy directory's files, conventions, checks
    vla-agent plan --backend openai --model gpt-5 --queries Q --out plans.jsonl   # VLM planners (Tables III, IV)
    vla-agent plan --backend transformers --model-dir DIR --queries Q --out plans.jsonl

Episodes run through the harness: ``hanoi-bench run --agent vla-e2e --agent-opt policy=OUT/policy``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from vla_agent.conventions import (
    COMMAND_STYLES,
    E2E_PROMPT,
    GRIPPER_CONVENTIONS,
    IMAGE_CONVENTIONS,
    MODES,
)

__all__ = ["main"]


def _positive(value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value!r}")
    return n


def _key_value(item: str) -> tuple[str, str]:
    key, sep, value = item.partition("=")
    if not sep or not key.replace(".", "_").isidentifier():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {item!r}")
    return key, value


def _parser() -> argparse.ArgumentParser:
    from vla_agent.finetune import PAPER, POLICIES

    p = argparse.ArgumentParser(
        prog="vla-agent", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="command", required=True)

    f = sub.add_parser(
        "finetune", help="fine-tune a policy on a hanoi-env collection with LeRobot (LoRA where supported)",
        description="Fine-tune through lerobot-train. Defaults follow the paper's pi0 fine-tuning: "
                    f"{PAPER['steps']} steps, batch {PAPER['batch_size']}, cosine schedule with "
                    f"{PAPER['warmup_steps']} warm-up steps, peak LR {PAPER['lr']}, action horizon "
                    f"{PAPER['action_horizon']}, LoRA rank 16 (SmolVLA, pi0, pi05). Writes OUT/policy "
                    "(the agent's and `serve`'s input) and, under energy-meter, OUT/training_energy.json.",
    )
    f.add_argument("--dataset", type=Path, required=True, help="a `hanoi-env collect` output (LeRobot v3.0)")
    f.add_argument("--policy", choices=POLICIES, default="smolvla")
    f.add_argument("--mode", choices=MODES, default="e2e", help="e2e: the constant prompt; pg: the sub-task commands")
    f.add_argument("--out", type=Path, required=True)
    lora = f.add_mutually_exclusive_group()
    lora.add_argument("--lora-r", type=_positive, default=None, help="LoRA rank (default 16 for smolvla/pi0/pi05)")
    lora.add_argument("--full", action="store_true", help="full fine-tuning instead of LoRA")
    f.add_argument("--steps", type=_positive, default=PAPER["steps"], help=f"training steps (default {PAPER['steps']})")
    f.add_argument("--batch-size", type=_positive, default=PAPER["batch_size"], help=f"(default {PAPER['batch_size']})")
    f.add_argument("--lr", type=float, default=PAPER["lr"],
                   help=f"peak learning rate of the cosine schedule (default {PAPER['lr']})")
    f.add_argument("--warmup-steps", type=int, default=PAPER["warmup_steps"], help=f"(default {PAPER['warmup_steps']})")
    f.add_argument("--action-horizon", type=_positive, default=PAPER["action_horizon"],
                   help=f"actions per chunk (default {PAPER['action_horizon']})")
    f.add_argument("--save-freq", type=_positive, default=5000, help="checkpoint every N steps (default 5000)")
    f.add_argument("--log-freq", type=_positive, default=100, help="log the loss every N steps (default 100)")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    f.add_argument("--num-workers", type=int, default=0, help="data loader workers (default 0)")
    f.add_argument("--base", default=None,
                   help="pretrained policy to fine-tune (directory or Hub id, e.g. lerobot/smolvla_base)")
    f.add_argument("--rename-map", type=_camera_map, default=None, metavar="JSON",
                   help="--base: our camera features onto the base's, e.g. '{\"observation.images.image\": "
                        "\"observation.images.camera1\", \"observation.images.wrist_image\": "
                        "\"observation.images.camera2\"}' (default: ours in order onto the base's cameras)")
    f.add_argument("--vlm", default=None,
                   help="SmolVLA without --base: the VLM backbone (Hub id, or a `vla-agent backbone` directory)")
    f.add_argument("--prompt", default=E2E_PROMPT, help=f"the e2e prompt (default {E2E_PROMPT!r}, the env's)")
    f.add_argument("--command-style", choices=COMMAND_STYLES, default=None,
                   help="pg: restyle the commands (default: the dataset's)")
    f.add_argument("--image-convention", choices=IMAGE_CONVENTIONS, default=None,
                   help="the dataset's image convention (required for datasets not from hanoi-env collect)")
    f.add_argument("--policy-opt", action="append", type=_key_value, default=[], metavar="KEY=VALUE",
                   help="a LeRobot policy config field (repeatable), e.g. num_steps=10")
    f.add_argument("--resume", action="store_true", help="continue the training in OUT from its last checkpoint")
    f.add_argument("--no-energy", action="store_true",
                   help="do not measure energy (default: under `energy-meter run` when installed)")

    s = sub.add_parser("serve", help="serve a policy directory over openpi's websocket policy protocol")
    s.add_argument("--policy", type=Path, required=True, help="a policy directory (OUT/policy of `finetune`)")
    s.add_argument("--port", type=int, default=8000)
    s.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only; the protocol has no "
                        "authentication, so 0.0.0.0 serves the policy to anyone who can reach the port)")
    s.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    s.add_argument("--seed", type=int, default=0, help="seeds the policy's sampling noise once at start")

    b = sub.add_parser("backbone", help="write a SmolVLA vision-language backbone built from configuration (offline)")
    b.add_argument("out", type=Path)
    from vla_agent.backbones import PRESETS

    b.add_argument("--preset", choices=list(PRESETS), default="tiny")

    a = sub.add_parser("annotate", help="write vla_conventions.json into a LeRobot policy directory trained elsewhere")
    a.add_argument("policy", type=Path)
    a.add_argument("--mode", choices=MODES, required=True)
    a.add_argument("--image", choices=IMAGE_CONVENTIONS, required=True)
    a.add_argument("--command-style", choices=COMMAND_STYLES, required=True)
    a.add_argument("--gripper", choices=GRIPPER_CONVENTIONS, default="close_positive")
    a.add_argument("--replan-interval", type=_positive, default=50)
    a.add_argument("--prompt", default=E2E_PROMPT)

    e = sub.add_parser("export", help="a policy directory of one checkpoint of a `finetune` output (learning curves)")
    e.add_argument("run", type=Path, help="the `finetune --out` folder")
    e.add_argument("--step", type=_positive, default=None, help="the checkpoint's training step (default: the last)")
    e.add_argument("--out", type=Path, required=True, help="the policy directory to write (replaced)")

    i = sub.add_parser("info", help="check a policy directory and print what it records")
    i.add_argument("policy", type=Path)
    i.add_argument("--load", action="store_true", help="also build the policy and verify its weights")

    _plan_parser(sub)
    return p


def _json_object(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r} ({err.msg})") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return value


def _non_negative_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v >= 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text}")
    return v


def _plan_parser(sub) -> None:
    from vla_agent.planners.energy import ENERGY_MODES
    from vla_agent.planners.prompt import PROMPT_VERSION, PROMPTS

    q = sub.add_parser(
        "plan", help="ask a VLM for a plan per query of a `hanoi-bench plan-queries` folder (Tables III, IV)",
        description="One row per query in the plans format `hanoi-bench plans` reads (docs/formats/plans.md): "
                    "the answer, the prompt and its version, latency, and for local models energy per query "
                    "(energy-meter). Rows already in --out for this planner are skipped (resume). A query "
                    "without a usable answer (rate limited after the retries, an HTTP error, an empty or "
                    "non-text answer) is a row with an 'error'; an unreachable server stops the run (exit 2). "
                    "Exit status 1 when every query of this run got an error.")
    q.add_argument("--backend", choices=("openai", "transformers"), required=True,
                   help="openai: an OpenAI-compatible chat-completions server (the OpenAI API, vLLM, Ollama); "
                        "transformers: a local model directory")
    q.add_argument("--queries", type=Path, required=True, help="a query folder (hanoi-bench plan-queries --out)")
    q.add_argument("--out", type=Path, required=True, help="plans JSONL to append to")
    q.add_argument("--planner", help="the planner's name in the tables (default: --model, or --model-dir's name)")
    q.add_argument("--prompt", choices=list(PROMPTS), default=PROMPT_VERSION,
                   help=f"prompt version (default {PROMPT_VERSION}: the paper's wording with the sub-task command "
                        "formats; released-v1: the released script's text verbatim, read with --parse lenient)")
    q.add_argument("--limit", type=_positive, help="ask at most N queries now (the rest on a later run)")
    q.add_argument("--retry-errors", action="store_true", help="ask again the queries whose rows have an error")
    q.add_argument("--no-bars", action="store_true", help="no progress bar")
    o = q.add_argument_group("openai backend")
    o.add_argument("--model", help="model name sent to the server (e.g. gpt-5, Qwen/Qwen2.5-VL-7B-Instruct)")
    o.add_argument("--base-url", default="https://api.openai.com/v1",
                   help="server URL up to /v1 (default %(default)s; vLLM: http://localhost:8000/v1, "
                        "Ollama: http://localhost:11434/v1)")
    o.add_argument("--api-key-env", default="OPENAI_API_KEY", metavar="VAR",
                   help="environment variable holding the API key (default %(default)s; optional for local servers)")
    o.add_argument("--timeout", type=_non_negative_float, default=300.0,
                   help="seconds per request (default %(default)g)")
    o.add_argument("--retries", type=int, default=4,
                   help="retries after 429/5xx/failed connections (default %(default)s)")
    o.add_argument("--backoff", type=_non_negative_float, default=2.0,
                   help="first retry wait in seconds, doubled each retry, unless the server sends Retry-After "
                        "(default %(default)g)")
    o.add_argument("--max-wait", type=_non_negative_float, default=120.0,
                   help="longest wait between retries, Retry-After included (default %(default)g)")
    o.add_argument("--extra-body", type=_json_object, default=None, metavar="JSON",
                   help='fields added to each request, e.g. \'{"max_completion_tokens": 4096}\' or '
                        '\'{"temperature": 0}\'')
    t = q.add_argument_group("transformers backend")
    t.add_argument("--model-dir", type=Path, help="a local model directory (config, weights, processor)")
    t.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    t.add_argument("--dtype", choices=("auto", "float32", "bfloat16", "float16"), default="auto")
    t.add_argument("--max-new-tokens", type=_positive, default=1024, help="(default %(default)s)")
    t.add_argument("--energy", choices=ENERGY_MODES, default="auto",
                   help="per-query energy through energy-meter: auto (when installed, local models), on, off")
    t.add_argument("--idle-seconds", type=_non_negative_float, default=0.0,
                   help="measure an idle baseline first, for net energy (default 0: none; figures are gross)")


def _camera_map(text: str) -> dict[str, str]:
    """``--rename-map``: a JSON object of feature names."""
    value = _json_object(text)
    if not all(isinstance(v, str) for v in value.values()):
        raise argparse.ArgumentTypeError(f"must map feature names to feature names, got {text!r}")
    return value


def _end_stopped(out: Path, what: str, name: str) -> int:
    """End a stopped fine-tuning as a process killed by signal ``name`` (the parent sees it:
    energy-meter records "interrupted" or "killed by SIGTERM", a shell shows 130 or 143), not
    with the status of a failed training."""
    import signal

    from vla_agent.finetune import checkpoint_steps

    if checkpoint_steps(out):
        print(f"vla-agent: {what}; {out} keeps its checkpoints: continue with --resume", file=sys.stderr)
    else:
        print(f"vla-agent: {what} before the first checkpoint; rerun the command (with or without --resume) to "
              f"start again from step 0 ({out}'s log and energy document are kept beside the new ones)",
              file=sys.stderr)
    signum = signal.Signals[name]
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)
    return 128 + signum  # not reached where the signal ends the process


def _finetune(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from vla_agent.finetune import (
        LORA_POLICIES,
        FinetuneConfig,
        StoppedBySigterm,
        energy_wrapped,
        finetune,
        finished_training,
    )

    done = finished_training(args.out, args.steps) if args.resume else None
    if done is not None:  # before energy-meter: a rerun of a finished recipe measures nothing
        print(f"vla-agent: {args.out} is trained to step {done:,} (--steps {args.steps:,}); nothing to resume. "
              f"Its policy: {args.out / 'policy'} (pass a larger --steps to train on)", file=sys.stderr)
        return 0
    wrapped = energy_wrapped(args.out, args.no_energy, argv)
    if wrapped is not None:
        return wrapped
    lora_r = None if args.full or args.policy not in LORA_POLICIES else (args.lora_r or 16)
    if args.lora_r is not None and args.policy not in LORA_POLICIES:
        lora_r = args.lora_r  # FinetuneConfig names the problem
    cfg = FinetuneConfig(
        dataset=args.dataset, out=args.out, policy=args.policy, mode=args.mode, lora_r=lora_r, steps=args.steps,
        batch_size=args.batch_size, lr=args.lr, warmup_steps=args.warmup_steps, action_horizon=args.action_horizon,
        save_freq=args.save_freq, log_freq=args.log_freq, seed=args.seed, device=args.device,
        num_workers=args.num_workers, base=args.base, vlm=args.vlm, prompt=args.prompt,
        command_style=args.command_style, image_convention=args.image_convention, policy_options=dict(args.policy_opt),
        rename_map=args.rename_map,
    )
    try:
        policy = finetune(cfg, resume=args.resume)
    except KeyboardInterrupt:
        return _end_stopped(args.out, "interrupted", "SIGINT")
    except StoppedBySigterm:
        return _end_stopped(args.out, "stopped by SIGTERM", "SIGTERM")
    print(f"policy: {policy} (run it: hanoi-bench run --agent vla-{args.mode} --agent-opt policy={policy})")
    return 0


def _serve(args: argparse.Namespace) -> int:
    import logging

    from vla_agent.backends.lerobot import LeRobotBackend
    from vla_agent.server import PolicyServer, check_port_free

    check_port_free(args.host, args.port)  # before the model loads (tens of seconds)
    backend = LeRobotBackend(args.policy, device=args.device)
    backend.reset(seed=args.seed)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", stream=sys.stderr)
    server = PolicyServer(backend, args.host, args.port)
    meta = backend.metadata
    print(f"serving {meta['policy_type']} ({meta['parameters']:,} parameters, {meta['device']}) from {args.policy} "
          f"on ws://{server.host}:{server.port}", file=sys.stderr, flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        server.shutdown()
    return 0


def _info(args: argparse.Namespace) -> int:
    from vla_agent.checkpoint import inspect_checkpoint

    info = inspect_checkpoint(args.policy)
    out = {"directory": str(info.directory), "policy_type": info.policy_type, "peft": info.peft,
           "base": str(info.base) if info.base else None, "vlm": str(info.vlm) if info.vlm else None,
           "chunk_size": info.chunk_size, "conventions": info.conventions.to_dict()}
    if args.load:
        from vla_agent.backends.lerobot import load_policy, verify_weights

        loaded = load_policy(args.policy)
        out["parameters"] = loaded.parameter_count()
        out["verified_tensors"] = verify_weights(loaded)
    print(json.dumps(out, indent=2))
    return 0


def _check_out_file(path: Path) -> None:
    """``--out`` is (or can be made) a file this process can write: checked before the model
    loads. (hanoi-env and nsm-agent check theirs alike; the packages do not import each other.)"""
    if path.is_dir():
        raise ValueError(f"--out {path} is a folder; give a file name")
    existing = next((p for p in path.parents if p.exists()), None)
    if existing is not None and not existing.is_dir():
        raise ValueError(f"--out {path}: {existing} is a file, not a folder")
    if existing is not None and not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"--out {path}: {existing} is not writable")


def _plan(args: argparse.Namespace) -> int:
    from vla_agent.planners.energy import open_meter
    from vla_agent.planners.errors import BackendConfigError
    from vla_agent.planners.queries import load_queries
    from vla_agent.planners.run import plan_queries

    _check_out_file(args.out)
    queries = load_queries(args.queries)  # every image checked before the model loads
    if args.backend == "openai":
        if args.model_dir is not None:
            raise BackendConfigError("--model-dir is for --backend transformers; the openai backend takes --model")
        from vla_agent.planners.openai_chat import OpenAIChatBackend

        backend = OpenAIChatBackend(args.model, args.base_url, api_key_env=args.api_key_env, timeout=args.timeout,
                                    retries=args.retries, backoff=args.backoff, max_wait=args.max_wait,
                                    extra_body=args.extra_body)
        name = args.planner or args.model
    else:
        if args.model_dir is None:
            raise BackendConfigError("--backend transformers needs --model-dir DIR")
        if args.model is not None:
            raise BackendConfigError("--model is for --backend openai; the transformers backend takes --model-dir")
        from vla_agent.planners.local_vlm import LocalVLMBackend

        backend = LocalVLMBackend(args.model_dir, device=args.device, dtype=args.dtype,
                                  max_new_tokens=args.max_new_tokens)
        name = args.planner or args.model_dir.resolve().name
    meter, note = open_meter(args.energy, backend.local)
    try:
        if meter is not None and args.idle_seconds > 0:
            print(f"measuring idle power for {args.idle_seconds:g} s ...", file=sys.stderr)
            meter.measure_idle(args.idle_seconds)
        print(f"{name}: {len(queries)} queries from {args.queries}; energy {note}", file=sys.stderr)
        summary = plan_queries(queries, backend, args.out, planner=name, prompt_version=args.prompt, meter=meter,
                               retry_errors=args.retry_errors, limit=args.limit, progress=not args.no_bars)
    finally:
        if meter is not None:
            meter.close()
    kinds = ", ".join(f"{k} {n}" for k, n in sorted(summary.error_kinds.items()))
    print(f"{args.out}: {summary.new} new rows ({summary.errors} without an answer{': ' + kinds if kinds else ''}), "
          f"{summary.skipped} already there; classify: hanoi-bench plans {args.out}", file=sys.stderr)
    if summary.first_error:
        print(f"  first error: {summary.first_error}", file=sys.stderr)
    return 1 if summary.new and summary.errors == summary.new else 0


def main(argv: Sequence[str] | None = None) -> int:
    from vla_agent.checkpoint import CheckpointError
    from vla_agent.conventions import ConventionError, Conventions
    from vla_agent.finetune import FinetuneError
    from vla_agent.planners.errors import PlannerError

    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    try:
        if args.command == "finetune":
            return _finetune(args, argv)
        if args.command == "serve":
            return _serve(args)
        if args.command == "backbone":
            from vla_agent.backbones import build_backbone

            print(build_backbone(args.out, args.preset))
            return 0
        if args.command == "annotate":
            if not (args.policy / "config.json").is_file():
                raise CheckpointError(f"{args.policy / 'config.json'} is missing: not a LeRobot policy directory")
            path = Conventions(mode=args.mode, image=args.image, command_style=args.command_style, gripper=args.gripper,
                               replan_interval=args.replan_interval, prompt=args.prompt).save(args.policy)
            print(path)
            return 0
        if args.command == "plan":
            return _plan(args)
        if args.command == "export":
            from vla_agent.finetune import export_checkpoint

            print(export_checkpoint(args.run, args.step, args.out))
            return 0
        return _info(args)
    except (CheckpointError, ConventionError, FinetuneError, PlannerError, OSError, ValueError) as err:
        # ConventionError is a ValueError; it is named for readers
        print(f"vla-agent: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
