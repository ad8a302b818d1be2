"""Vision-language backbones for SmolVLA built locally, from configuration alone (no download).

SmolVLA (LeRobot) reads its backbone's config and processor from ``vlm_model_name``, a Hub
id or a directory. Offline, :func:`build_backbone` writes such a directory: a
``SmolVLMConfig`` of a preset size, a SmolVLM processor and a word-level tokenizer trained
here on this task's vocabulary (the prompt and every sub-task command), with SmolVLM's
image special tokens. Weights are random (SmolVLA builds the VLM from the config when
``load_vlm_weights`` is false), which is what tests and latency/energy benchmarks need:
latency and energy depend on the architecture, not on trained values.

Presets (:data:`PRESETS`): ``tiny`` (a few hundred thousand parameters: tests),
``smolvlm2-500m`` (SmolVLM2-500M's dimensions: the stock SmolVLA backbone), ``pi0-sized``
(PaliGemma-2B's vision and language dimensions, about pi0's 3B parameters with SmolVLA's
action expert at half width: a stand-in for pi0 in GPU benchmarks, since LeRobot's own pi0
needs a patched transformers).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["PRESETS", "TASK_VOCABULARY", "build_backbone", "build_tokenizer"]

COLOURS = ("blue", "red", "green", "yellow", "purple")
AREAS = ("left", "middle", "right")
TASK_VOCABULARY = (
    "Play Towers of Hanoi . Pick Place the block in on top of area "
    + " ".join(COLOURS) + " " + " ".join(AREAS)
)
SPECIAL = (
    "<pad>", "<unk>", "<|im_start|>", "<end_of_utterance>", "<fake_token_around_image>", "<image>", "<global-img>"
)

PRESETS: dict[str, dict[str, Any]] = {
    "tiny": {
        "vision": {"hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 1, "num_attention_heads": 2,
                   "image_size": 64, "patch_size": 16},
        "text": {"hidden_size": 64, "intermediate_size": 128, "num_hidden_layers": 2, "num_attention_heads": 4,
                 "num_key_value_heads": 2, "head_dim": 16, "vocab_size": 128},
        "scale_factor": 2,
    },
    "smolvlm2-500m": {
        "vision": {"hidden_size": 768, "intermediate_size": 3072, "num_hidden_layers": 12, "num_attention_heads": 12,
                   "image_size": 512, "patch_size": 16},
        "text": {"hidden_size": 960, "intermediate_size": 2560, "num_hidden_layers": 32, "num_attention_heads": 15,
                 "num_key_value_heads": 5, "head_dim": 64, "vocab_size": 49280},
        "scale_factor": 4,
    },
    "pi0-sized": {
        "vision": {"hidden_size": 1152, "intermediate_size": 4304, "num_hidden_layers": 27, "num_attention_heads": 16,
                   "image_size": 224, "patch_size": 14},
        "text": {"hidden_size": 2048, "intermediate_size": 16384, "num_hidden_layers": 18, "num_attention_heads": 8,
                 "num_key_value_heads": 1, "head_dim": 256, "vocab_size": 257152},
        "scale_factor": 2,
    },
}


def build_tokenizer() -> Any:
    """A word-level tokenizer of :data:`TASK_VOCABULARY` with SmolVLM's special tokens."""
    from tokenizers import Tokenizer, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    rows = [f"<row_{r}_col_{c}>" for r in range(1, 7) for c in range(1, 7)]
    tok = Tokenizer(models.WordLevel(unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    tok.train_from_iterator([TASK_VOCABULARY], trainers.WordLevelTrainer(special_tokens=[*SPECIAL, *rows]))
    return PreTrainedTokenizerFast(
        tokenizer_object=tok,
        pad_token="<pad>", unk_token="<unk>", bos_token="<|im_start|>", eos_token="<end_of_utterance>",
        extra_special_tokens={"fake_image_token": "<fake_token_around_image>", "image_token": "<image>",
                              "global_image_token": "<global-img>", "end_of_utterance_token": "<end_of_utterance>"},
    )


def build_backbone(out: str | Path, preset: str = "tiny") -> Path:
    """Write a SmolVLM backbone directory (config, processor, tokenizer) for ``preset``; returns it."""
    if preset not in PRESETS:
        raise ValueError(f"unknown backbone preset {preset!r}; valid presets are {list(PRESETS)}")
    from transformers import SmolVLMConfig, SmolVLMImageProcessor, SmolVLMProcessor
    from transformers.models.smolvlm.video_processing_smolvlm import SmolVLMVideoProcessor

    spec = PRESETS[preset]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tokenizer = build_tokenizer()
    text = {
        **spec["text"], "vocab_size": max(spec["text"]["vocab_size"], len(tokenizer)), "max_position_embeddings": 8192
    }
    image_token = tokenizer.convert_tokens_to_ids("<image>")
    config = SmolVLMConfig(vision_config=dict(spec["vision"]), text_config=text, scale_factor=spec["scale_factor"],
                           image_token_id=image_token, vocab_size=text["vocab_size"])
    config.save_pretrained(out)
    side = spec["vision"]["image_size"]
    image_processor = SmolVLMImageProcessor(size={"longest_edge": side}, max_image_size={"longest_edge": side},
                                            do_image_splitting=False)
    seq = (side // spec["vision"]["patch_size"]) ** 2 // spec["scale_factor"] ** 2
    SmolVLMProcessor(image_processor=image_processor, tokenizer=tokenizer, video_processor=SmolVLMVideoProcessor(),
                     image_seq_len=seq).save_pretrained(out)
    return out
