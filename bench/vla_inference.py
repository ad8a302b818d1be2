"""vla-agent: per-step inference latency and energy of each backend available here.

For each model, a policy directory is built from configuration (random weights: latency
and energy depend on the architecture, not on trained values; identity normalisation),
with the env's features (two 256x256 cameras, 8-d state, 7-d actions) and chunks of 50
actions, and loaded through the agent's own code:

- ``lerobot``: :class:`vla_agent.backends.lerobot.LeRobotBackend` in this process;
- ``openpi``: the same policy behind :class:`vla_agent.server.PolicyServer` on loopback,
  asked through openpi-client (:class:`vla_agent.backends.openpi.OpenpiBackend`):
  serialisation and the websocket included.

Models: SmolVLA on the backbones of :data:`vla_agent.backbones.PRESETS` (``tiny``,
``smolvlm2-500m``: the stock SmolVLA size, ``pi0-sized``: PaliGemma-2B dimensions, for
GPUs), and the language-free ``act`` and ``diffusion`` (LeRobot's default sizes). Each
request is one env observation made into a request by the adapter (resize with padding to
224); a request returns a chunk, of which the agent executes 50 actions, so the amortised
cost per control step is the request's divided by 50. Energy: an energy-meter window over
the timed requests (gross, idle included; estimated from CPU utilisation where there is no
RAPL, as on the development VM).

    python bench/vla_inference.py --threads 1 --write                # CPU: tiny, smolvlm2-500m, act, diffusion
    python bench/vla_inference.py --models pi0-sized,smolvlm2-500m --device cuda --write
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from _benchmarks_md import append_to_benchmarks  # bench/ is on sys.path when run as a script

from vla_agent.adapter import make_request
from vla_agent.conventions import Conventions

SMOLVLA = ("tiny", "smolvlm2-500m", "pi0-sized")
MODELS = (*SMOLVLA, "act", "diffusion")
HORIZON = 50


def build_policy(model: str, out: Path, device: str) -> Path:
    """A policy directory for ``model`` built from configuration (module docstring)."""
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.factory import (
        get_policy_class,
        make_policy_config,
        make_pre_post_processors,
    )

    from vla_agent.backbones import build_backbone

    image = PolicyFeature(FeatureType.VISUAL, (3, 256, 256))
    kwargs = {"input_features": {"observation.images.image": image, "observation.images.wrist_image": image,
                                 "observation.state": PolicyFeature(FeatureType.STATE, (8,))},
              "output_features": {"action": PolicyFeature(FeatureType.ACTION, (7,))},
              "device": device, "push_to_hub": False}
    if model in SMOLVLA:
        backbone = build_backbone(out / "vlm", model)
        layers = {"tiny": 2, "smolvlm2-500m": 16, "pi0-sized": 18}[model]
        side = {"tiny": 64, "smolvlm2-500m": 512, "pi0-sized": 224}[model]
        kwargs.update(vlm_model_name=str(backbone), load_vlm_weights=False, num_vlm_layers=layers,
                      chunk_size=HORIZON, n_action_steps=HORIZON, resize_imgs_with_padding=(side, side))
        if model == "pi0-sized":
            kwargs.update(expert_width_multiplier=0.5)  # Gemma-300M-like expert: 1024 wide
        ptype = "smolvla"
    elif model == "act":
        kwargs.update(chunk_size=HORIZON, n_action_steps=HORIZON, pretrained_backbone_weights=None)
        ptype = "act"
    else:
        kwargs.update(n_obs_steps=1, horizon=56, n_action_steps=HORIZON, pretrained_backbone_weights=None)
        ptype = "diffusion"
    config = make_policy_config(ptype, **kwargs)
    policy = get_policy_class(ptype)(config)
    policy.save_pretrained(out)
    ident = {k: {"mean": np.zeros(n), "std": np.ones(n), "min": -np.ones(n), "max": np.ones(n)}
             for k, n in (("observation.state", 8), ("action", 7))}
    for k in ("observation.images.image", "observation.images.wrist_image"):
        ident[k] = {
            "mean": np.zeros((3, 1, 1)), "std": np.ones((3, 1, 1)),
            "min": np.zeros((3, 1, 1)), "max": np.ones((3, 1, 1)),
        }
    pre, post = make_pre_post_processors(config, dataset_stats=ident)
    pre.save_pretrained(out)
    post.save_pretrained(out)
    Conventions(mode="e2e", replan_interval=HORIZON).save(out)
    return out


def _observation(rng: np.random.Generator) -> dict:
    return {"agentview_image": rng.integers(0, 255, (256, 256, 3), dtype=np.uint8),
            "wrist_image": rng.integers(0, 255, (256, 256, 3), dtype=np.uint8),
            "state": rng.normal(0, 0.1, 8)}


def time_backend(
    backend, requests: list[dict], warmup: int, meter, window: str, budget_s: float
) -> tuple[list[float], object]:
    """Seconds per timed request (at least 3, then until ``budget_s`` is spent) and the energy window."""
    for r in requests[:warmup]:
        backend.infer(r)
    seconds: list[float] = []
    if meter is not None:
        meter.begin(window)
    for r in requests[warmup:]:
        t0 = time.perf_counter()
        backend.infer(r)
        seconds.append(time.perf_counter() - t0)
        if len(seconds) >= 3 and sum(seconds) > budget_s:
            break
    return seconds, meter.end(window) if meter is not None else None


def _energy_cell(result, n: int) -> tuple[str, str]:
    if result is None:
        return "n/a", "n/a"
    total = result.totals["all"].energy_j
    if total.value is None:
        return "n/a", "n/a"
    tag = {"estimated": " (est.)", "integrated": " (int.)"}.get(str(total.provenance.value), "")
    per_request = total.value / n
    return f"{per_request:.2f}{tag}", f"{1000 * per_request / HORIZON:.1f}{tag}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--models", default="tiny,smolvlm2-500m,act,diffusion", help=f"comma-separated, of {list(MODELS)}")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    p.add_argument("--requests", type=int, default=10, help="timed requests per model and backend")
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--budget", type=float, default=120.0,
                   help="seconds of timed requests per model and backend, after the first 3 (default 120)")
    p.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    p.add_argument("--no-served", action="store_true", help="skip the openpi backend (loopback server)")
    p.add_argument("--no-energy", action="store_true")
    p.add_argument("--write", action="store_true", help="append the table to docs/BENCHMARKS.md")
    args = p.parse_args()
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    unknown = sorted(set(models) - set(MODELS))
    if unknown:
        p.error(f"unknown model(s) {unknown}; choose from {list(MODELS)}")

    import torch

    from vla_agent.backends.lerobot import LeRobotBackend

    if args.threads is not None:
        torch.set_num_threads(args.threads)

    meter = None
    if not args.no_energy:
        try:
            from energy_meter import EnergyMeter

            meter = EnergyMeter().start()
        except ImportError:
            print("energy-meter is not installed: latency only")
    rng = np.random.default_rng(0)
    conv = Conventions(replan_interval=HORIZON)
    requests = [make_request(_observation(rng), conv) for _ in range(args.warmup + args.requests)]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for model in models:
            policy_dir = build_policy(model, Path(tmp) / model, args.device)
            backend = LeRobotBackend(policy_dir, device=args.device)
            backend.reset(seed=0)
            params = backend.metadata["parameters"]
            backends = [("lerobot", backend)]
            server = None
            if not args.no_served:
                from vla_agent.backends.openpi import OpenpiBackend
                from vla_agent.server import PolicyServer

                server = PolicyServer(backend, "127.0.0.1", 0).start()
                backends.append(("openpi (loopback)", OpenpiBackend(f"127.0.0.1:{server.port}")))
            for name, b in backends:
                if args.device == "cuda":
                    torch.cuda.synchronize()
                seconds, energy = time_backend(b, requests, args.warmup, meter, f"{model}-{name}", args.budget)
                e_req, e_step = _energy_cell(energy, len(seconds))
                med = statistics.median(seconds)
                rows.append((
                    model, name, params, len(seconds), 1000 * med, 1000 * max(seconds), 1000 * med / HORIZON,
                    e_req, e_step,
                ))
                print(f"{model:14s} {name:18s} {params / 1e6:8.2f} M params  median {1000 * med:9.1f} ms/request  "
                      f"{1000 * med / HORIZON:7.2f} ms/step  energy {e_req} J/request")
            if server is not None:
                backends[1][1].close()
                server.shutdown()
            del backend, backends
    if meter is not None:
        meter.stop()
    gpu = torch.cuda.get_device_name(0) if args.device == "cuda" else "none"
    load = os.getloadavg()[0]
    text = (f"### VLA inference per step ({dt.date.today()}, {args.device})\n\n"
            f"Machine: {platform.machine()}, {os.cpu_count()} cores, GPU: {gpu}; load average at the end {load:.1f}; "
            f"torch {torch.__version__}, {torch.get_num_threads()} threads. Command: `python bench/vla_inference.py "
            f"--models {','.join(models)} --device {args.device} --requests {args.requests}"
            f"{f' --threads {args.threads}' if args.threads else ''}`. Random weights built from "
            f"configuration, chunks of {HORIZON} actions (the agent asks once per {HORIZON} control steps); "
            "energy gross (idle included), (est.) = estimated from CPU utilisation.\n\n"
            "| model | backend | parameters | requests | median per request (ms) | max (ms)"
            " | amortised per control step (ms) | energy per request (J) | energy per control step (mJ) |\n"
            "|---|---|---:|---:|---:|---:|---:|---:|---:|\n")
    for model, name, params, n, med, mx, step, e_req, e_step in rows:
        text += (
            f"| {model} | {name} | {params / 1e6:.2f} M | {n} | {med:.1f} | {mx:.1f} | {step:.2f}"
            f" | {e_req} | {e_step} |\n"
        )
    print()
    print(text)
    if args.write:
        append_to_benchmarks(text)


if __name__ == "__main__":
    main()
