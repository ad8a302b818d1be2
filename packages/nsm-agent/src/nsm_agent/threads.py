"""One-thread OpenMP sections: fitting the gradient-boosted trees (their float sums depend on the
thread count, so training is deterministic only with one).

``threadpoolctl.threadpool_limits`` inspects every loaded library on each use (1.3 ms
here); a ``ThreadpoolController`` created once and reused limits in 0.01 ms. It is created
on first use, after scikit-learn's OpenMP runtime is loaded.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from functools import lru_cache

__all__ = ["single_openmp_thread"]


@lru_cache(maxsize=1)
def _controller():
    import sklearn.ensemble  # noqa: F401  (loads the OpenMP runtime the controller must see)
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def single_openmp_thread() -> AbstractContextManager:
    """A context in which OpenMP runs one thread (threads cost more than they save on one row)."""
    return _controller().limit(limits=1, user_api="openmp")
