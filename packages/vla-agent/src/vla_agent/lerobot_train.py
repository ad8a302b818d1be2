"""``lerobot-train`` with LeRobot 0.4.4's LoRA resume fixed; ``vla-agent finetune`` runs this.

LeRobot 0.4.4 resumes a PEFT training by loading the saved adapter (frozen:
``PeftModel.from_pretrained`` without ``is_trainable``) and then wrapping the policy in a
*new*, freshly initialised adapter, so the resumed run silently restarts LoRA from scratch
(huggingface/lerobot#3459; fixed upstream by #3485, after 0.4.4). Measured here: the LoRA A
matrices of a resumed tiny SmolVLA moved by more than their own magnitude in one step.
This module applies the upstream fix for the duration of one training: the loaded adapter
stays trainable and is not wrapped again. Everything else is LeRobot's own ``lerobot-train``.

    python -m vla_agent.lerobot_train [lerobot-train arguments]
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Sequence
from typing import Any

__all__ = ["main", "patch_peft_resume"]


def patch_peft_resume() -> None:
    """Make a loaded adapter trainable and keep it instead of wrapping the policy again."""
    import peft
    from lerobot.policies.pretrained import PreTrainedPolicy

    if getattr(PreTrainedPolicy.wrap_with_peft, "_vla_agent_patched", False):
        return
    loaded: dict[str, Any] = {}
    original_load = peft.PeftModel.from_pretrained
    original_wrap = PreTrainedPolicy.wrap_with_peft

    def from_pretrained(model: Any, model_id: Any, *args: Any, **kwargs: Any) -> Any:
        kwargs["is_trainable"] = True
        loaded["model"] = original_load(model, str(model_id), *args, **kwargs)
        return loaded["model"]

    def wrap_with_peft(self: Any, *args: Any, **kwargs: Any) -> Any:
        if "model" in loaded:
            logging.info("vla-agent: keeping the resumed LoRA adapter (not wrapping the policy again)")
            return loaded["model"]
        return original_wrap(self, *args, **kwargs)

    wrap_with_peft._vla_agent_patched = True  # type: ignore[attr-defined]
    peft.PeftModel.from_pretrained = from_pretrained  # type: ignore[method-assign]
    PreTrainedPolicy.wrap_with_peft = wrap_with_peft  # type: ignore[method-assign]


def main(argv: Sequence[str] | None = None) -> None:
    from lerobot.scripts import lerobot_train

    patch_peft_resume()
    sys.argv = ["lerobot-train", *(sys.argv[1:] if argv is None else argv)]
    lerobot_train.main()


if __name__ == "__main__":
    main()
