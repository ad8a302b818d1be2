"""Where episodes run: in this process, in N local processes, or on a Ray cluster.

Every executor takes a :class:`~hanoi_env.benchmark.run.runner.WorkerConfig` and yields
results rows as episodes finish (in completion order); the caller writes them. Each
process (or Ray actor) builds the agent and its env(s) once and keeps them for all its
episodes, with its own renderer.

- :class:`SerialExecutor`: here; episodes are measured one energy window each.
- :class:`ProcessExecutor` (``--workers N``): a ``spawn`` process pool. ``spawn``, not
  ``fork``: an EGL context made by a parent that already rendered does not survive a
  fork, and robosuite/MuJoCo state should not be shared.
- :class:`RayExecutor` (``--ray ADDRESS``): N actors on an existing cluster
  (``ADDRESS`` as for ``ray.init``, e.g. ``auto`` or ``ray://head:10001``), or on a
  Ray instance started here for the run with ``--ray local``. Every node needs
  hanoi-env and the agent's package installed. Ray is the optional ``ray`` extra. An
  address that accepts no connection within ``--ray-timeout`` seconds (default 30) is a
  one-line error (:func:`check_ray_address`); ``ray.init`` alone would retry for minutes.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Iterator
from typing import Any

from hanoi_env.benchmark.errors import BenchmarkError, UsageError
from hanoi_env.benchmark.run.runner import EpisodeRunner, WorkerConfig, quiet_robosuite
from hanoi_env.benchmark.settings import EpisodeSpec

__all__ = ["DEFAULT_RAY_TIMEOUT_S", "ProcessExecutor", "RayExecutor", "SerialExecutor", "check_ray_address",
           "make_executor"]


class SerialExecutor:
    """Episodes one after another in this process, each in its own energy window."""

    mode = "serial"

    def __init__(self, config: WorkerConfig, energy=None) -> None:
        self.config = config
        self.energy = energy
        self.workers = 1
        self._runner: EpisodeRunner | None = None

    def __enter__(self) -> SerialExecutor:
        self._runner = EpisodeRunner(self.config)
        return self

    def run(self, specs: Iterable[EpisodeSpec]) -> Iterator[dict[str, Any]]:
        assert self._runner is not None, "use the executor as a context manager"
        for spec in specs:
            yield self._runner.run(spec, energy=self.energy)

    def __exit__(self, *exc: object) -> None:
        if self._runner is not None:
            self._runner.close()
            self._runner = None


# -- local processes -----------------------------------------------------------------------

_WORKER: EpisodeRunner | None = None
_CLOSE_REGISTERED = False


def _process_episode(config: WorkerConfig, spec: dict[str, Any]) -> dict[str, Any]:
    """Run one episode in a pool process (the runner is built on the first call and kept)."""
    global _WORKER
    if _WORKER is None or _WORKER.config != config:
        if _WORKER is not None:
            _WORKER.close()
        quiet_robosuite()
        _WORKER = EpisodeRunner(config)
    row = _WORKER.run(EpisodeSpec.from_dict(spec))
    global _CLOSE_REGISTERED
    if not _CLOSE_REGISTERED:
        # Registered after the first render, so it runs before MuJoCo's own EGL teardown
        # (atexit is last-in first-out): GL contexts are freed while EGL is still up.
        import atexit

        atexit.register(_close_worker)
        _CLOSE_REGISTERED = True
    return row


def _ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the parent, which terminates them."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _process_job(job: tuple[WorkerConfig, dict[str, Any]]) -> dict[str, Any]:
    return _process_episode(*job)


def _close_worker() -> None:
    global _WORKER
    if _WORKER is not None:
        _WORKER.close()
        _WORKER = None


class ProcessExecutor:
    """``workers`` spawned processes on this machine (a ``multiprocessing`` pool).

    Episodes are handed out one at a time (``imap_unordered``, chunk size 1). On an error
    or Ctrl-C the pool is terminated at once: episodes still running are lost (they were
    not written) and ``--resume`` runs them again.
    """

    mode = "processes"

    def __init__(self, config: WorkerConfig, workers: int) -> None:
        if workers < 2:
            raise UsageError("a process pool needs at least 2 workers (1 runs in this process)")
        self.config = config
        self.workers = workers
        self._pool = None

    def __enter__(self) -> ProcessExecutor:
        import multiprocessing as mp

        self._pool = mp.get_context("spawn").Pool(self.workers, initializer=_ignore_sigint)
        return self

    def run(self, specs: Iterable[EpisodeSpec]) -> Iterator[dict[str, Any]]:
        assert self._pool is not None, "use the executor as a context manager"
        jobs = [(self.config, spec.to_job()) for spec in specs]
        yield from self._pool.imap_unordered(_process_job, jobs, chunksize=1)

    def __exit__(self, exc_type, exc, tb) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if exc_type is None:
            pool.close()  # workers finish, run their exit handlers (GL teardown), and leave
        else:
            pool.terminate()
        pool.join()


# -- Ray -------------------------------------------------------------------------------------


class _RayEpisodeWorker:
    """The Ray actor: one agent and env(s), episodes one at a time."""

    def __init__(self, config: WorkerConfig) -> None:
        quiet_robosuite()
        self.runner = EpisodeRunner(config)

    def run(self, spec: dict[str, Any]) -> dict[str, Any]:
        return self.runner.run(EpisodeSpec.from_dict(spec))

    def close(self) -> None:
        self.runner.close()


DEFAULT_RAY_TIMEOUT_S = 30.0


def _ray_endpoint(address: str) -> tuple[str, int] | None:
    """The ``host, port`` that ``ray.init(address)`` connects to (None: local, or left to Ray)."""
    if address == "local":
        return None
    if address == "auto":
        try:
            from ray._private.services import canonicalize_bootstrap_address

            address = canonicalize_bootstrap_address("auto") or ""
        except Exception:  # no cluster recorded: ray.init says so at once
            return None
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        return None
    return host.strip("[]"), int(port)


def check_ray_address(address: str, timeout_s: float = DEFAULT_RAY_TIMEOUT_S) -> None:
    """Raise :class:`UsageError` unless ``address``'s Ray head accepts a connection within ``timeout_s``.

    ``ray.init`` itself retries an unreachable address for minutes; this bounds the wait.
    """
    import socket
    import time

    endpoint = _ray_endpoint(address)
    if endpoint is None:
        return
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        try:
            with socket.create_connection(endpoint, timeout=max(0.1, min(left, 2.0))):
                return
        except OSError as err:
            left = deadline - time.monotonic()
            if left <= 0:
                why = err.strerror or type(err).__name__
                raise UsageError(
                    f"cannot connect to Ray at {address!r} within {timeout_s:g} s ({endpoint[0]}:{endpoint[1]}: "
                    f"{why}); start a head there (`ray start --head`), pass --ray local to start Ray for this "
                    "run, or a longer --ray-timeout"
                ) from None
            time.sleep(min(0.5, left))  # a head that is starting up gets until the deadline


class RayExecutor:
    """``workers`` Ray actors (default: one per CPU of the cluster)."""

    mode = "ray"

    def __init__(self, config: WorkerConfig, address: str, workers: int | None = None,
                 connect_timeout_s: float = DEFAULT_RAY_TIMEOUT_S) -> None:
        self.config = config
        self.address = address
        self.workers = workers
        self.connect_timeout_s = connect_timeout_s
        self._ray: Any = None
        self._started_here = False
        self._actors: list[Any] = []

    def __enter__(self) -> RayExecutor:
        try:
            import ray
        except ImportError as err:
            raise UsageError(f"--ray needs Ray: pip install 'hanoi-env[ray]' ({err})") from err
        self._ray = ray
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if self.address == "local":
                kwargs["num_cpus"] = self.workers or None
            else:
                kwargs["address"] = self.address
                check_ray_address(self.address, self.connect_timeout_s)
            try:
                ray.init(**kwargs)
            except Exception as err:
                raise UsageError(f"cannot connect to Ray at {self.address!r}: {type(err).__name__}: {err}") from err
            self._started_here = True
        n = self.workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.workers = n
        actor = ray.remote(num_cpus=1)(_RayEpisodeWorker)
        self._actors = [actor.remote(self.config) for _ in range(n)]
        return self

    def run(self, specs: Iterable[EpisodeSpec]) -> Iterator[dict[str, Any]]:
        ray = self._ray
        queue = iter(list(specs))
        pending: dict[Any, Any] = {}
        for a in self._actors:
            spec = next(queue, None)
            if spec is None:
                break
            pending[a.run.remote(spec.to_job())] = a
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            ref = done[0]
            a = pending.pop(ref)
            try:
                row = ray.get(ref)
            except BenchmarkError:
                raise
            except Exception as err:
                cause = getattr(err, "cause", None)
                if isinstance(cause, BenchmarkError):
                    raise cause from None
                raise
            spec = next(queue, None)
            if spec is not None:
                pending[a.run.remote(spec.to_job())] = a
            yield row

    def __exit__(self, exc_type, exc, tb) -> None:
        ray = self._ray
        if ray is None:
            return
        for a in self._actors:
            if exc_type is None:  # a clean end: let each actor free its renderer first
                with contextlib.suppress(Exception):
                    ray.get(a.close.remote(), timeout=30)
            with contextlib.suppress(Exception):
                ray.kill(a)
        self._actors = []
        if self._started_here:
            ray.shutdown()


def make_executor(config: WorkerConfig, *, workers: int = 1, ray_address: str | None = None, energy=None,
                  ray_timeout_s: float = DEFAULT_RAY_TIMEOUT_S):
    """The executor for ``--workers``/``--ray`` (serial for 1 worker and no Ray)."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise UsageError(f"--workers must be a positive integer, got {workers!r}")
    if ray_address is not None:
        return RayExecutor(config, ray_address, workers if workers > 1 else None, ray_timeout_s)
    if workers == 1:
        return SerialExecutor(config, energy)
    return ProcessExecutor(config, workers)
