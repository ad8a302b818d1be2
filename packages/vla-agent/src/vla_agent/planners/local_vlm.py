"""A local transformers vision-language model from a directory (``save_pretrained`` output).

The directory holds a model config and weights loadable by
``AutoModelForImageTextToText`` (Qwen2.5-VL, PaliGemma, SmolVLM/Idefics3, Gemma 3, LLaVA,
...; ``AutoModelForVision2Seq`` is tried as well) and its processor. A processor with a
chat template gets one user turn with the two images followed by the prompt (as the
paper's Qwen script sent them); one without (PaliGemma's mix checkpoints) gets the prompt
after one image token per image (as the paper's PaliGemma script: ``"<image> <image> " +
prompt``). Decoding is greedy, ``max_new_tokens`` at most. Images are the query's PNG
files, read with Pillow as RGB.

Nothing is downloaded: the directory must be local (``HF_HUB_OFFLINE`` is not needed).
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vla_agent.planners.errors import AnswerError, BackendConfigError
from vla_agent.planners.openai_chat import Answer

__all__ = ["LocalVLMBackend"]

DEVICES = ("auto", "cpu", "cuda")
DTYPES = ("auto", "float32", "bfloat16", "float16")


class LocalVLMBackend:
    """Greedy generation with a local vision-language model (see the module docstring)."""

    local = True

    def __init__(self, model_dir: str | Path, *, device: str = "auto", dtype: str = "auto",
                 max_new_tokens: int = 1024) -> None:
        if device not in DEVICES:
            raise BackendConfigError(f"unknown device {device!r}; valid devices are {list(DEVICES)}")
        if dtype not in DTYPES:
            raise BackendConfigError(f"unknown dtype {dtype!r}; valid dtypes are {list(DTYPES)}")
        if max_new_tokens < 1:
            raise BackendConfigError(f"--max-new-tokens must be >= 1, got {max_new_tokens}")
        self.model_dir = Path(model_dir)
        if not (self.model_dir / "config.json").is_file():
            raise BackendConfigError(f"{self.model_dir} is not a transformers model directory (no config.json); "
                                     "give the folder a model's save_pretrained (or a Hub download) wrote")
        try:
            import torch
            import transformers
            from PIL import Image  # noqa: F401
        except ImportError as err:
            raise BackendConfigError(f"the transformers backend needs torch, transformers and Pillow: "
                                     f"pip install 'vla-agent[planners]' ({err})") from err
        self.torch = torch
        self.device = ("cuda" if torch.cuda.is_available() else "cpu") if device == "auto" else device
        if self.device == "cuda" and not torch.cuda.is_available():
            raise BackendConfigError("--device cuda, but torch sees no CUDA device")
        torch_dtype = None if dtype == "auto" else getattr(torch, dtype)
        try:
            self.processor = transformers.AutoProcessor.from_pretrained(self.model_dir, local_files_only=True)
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise BackendConfigError(f"cannot load a processor from {self.model_dir}: {err}") from err
        self.model = None
        errors = []
        for name in ("AutoModelForImageTextToText", "AutoModelForVision2Seq"):
            auto = getattr(transformers, name, None)
            if auto is None:
                continue
            try:
                self.model = auto.from_pretrained(self.model_dir, local_files_only=True, torch_dtype=torch_dtype)
                break
            except (OSError, ValueError, KeyError) as err:
                errors.append(f"{name}: {err}")
        if self.model is None:
            raise BackendConfigError(f"cannot load a vision-language model from {self.model_dir}: {'; '.join(errors)}")
        self.model.to(self.device).eval()
        self._forward_args = set(inspect.signature(self.model.forward).parameters)
        self.max_new_tokens = int(max_new_tokens)
        self.transformers_version = transformers.__version__

    def describe(self) -> dict[str, Any]:
        cfg = self.model.config
        return {"backend": "transformers", "model_dir": str(self.model_dir),
                "model_type": getattr(cfg, "model_type", None),
                "architectures": getattr(cfg, "architectures", None), "device": self.device,
                "dtype": str(next(self.model.parameters()).dtype).removeprefix("torch."),
                "parameters": sum(p.numel() for p in self.model.parameters()), "max_new_tokens": self.max_new_tokens,
                "decoding": "greedy", "transformers": self.transformers_version,
                "chat_template": bool(getattr(self.processor, "chat_template", None))}

    def _inputs(self, prompt: str, images: Sequence[Any]):
        proc = self.processor
        if getattr(proc, "chat_template", None):
            content = [{"type": "image"} for _ in images] + [{"type": "text", "text": prompt}]
            text = proc.apply_chat_template([{"role": "user", "content": content}], add_generation_prompt=True)
        else:
            token = getattr(proc, "image_token", None) or "<image>"
            text = token * len(images) + prompt
        inputs = proc(text=[text], images=[list(images)], return_tensors="pt")
        for key in [k for k in inputs if k not in self._forward_args]:  # e.g. token_type_ids SmolVLM does not take
            del inputs[key]
        return inputs

    def generate(self, prompt: str, images: Sequence[Path]) -> Answer:
        from PIL import Image, UnidentifiedImageError

        t0 = time.perf_counter()
        pics = []
        for path in images:
            try:
                with Image.open(path) as im:
                    pics.append(im.convert("RGB"))
            except (OSError, UnidentifiedImageError) as err:
                raise AnswerError(f"cannot read image {path}: {err}", "image") from err
        try:
            inputs = self._inputs(prompt, pics).to(self.device)
            if self.model.dtype.is_floating_point:
                for key in ("pixel_values",):
                    if key in inputs:
                        inputs[key] = inputs[key].to(self.model.dtype)
            with self.torch.inference_mode():
                out = self.model.generate(**inputs, max_new_tokens=self.max_new_tokens, do_sample=False)
            new = out[:, inputs["input_ids"].shape[1]:]
            text = self.processor.batch_decode(new, skip_special_tokens=True)[0]
        except (RuntimeError, ValueError, TypeError, IndexError) as err:
            raise AnswerError(f"generation failed: {type(err).__name__}: {err}", "generation") from err
        if self.device == "cuda":
            self.torch.cuda.synchronize()
        latency = time.perf_counter() - t0
        meta = {"new_tokens": int(new.shape[1]), "prompt_tokens": int(inputs["input_ids"].shape[1])}
        if not text.strip():
            raise AnswerError(f"the model's answer is empty ({meta['new_tokens']} new tokens, all special)", "empty",
                              1, latency)
        return Answer(text, 1, latency, meta)
