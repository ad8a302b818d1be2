"""Where an agent's results came from: its code, its effective configuration, its model.

A results header records (:func:`run_provenance`):

- ``agent_code``: the agent's top-level import package (``nsm_agent`` for
  ``nsm_agent.agent:NSMAgent``), its folder ``path`` and, when that folder lies in a git
  checkout, ``commit`` (``git rev-parse HEAD``), ``tree`` (the git tree of the package
  folder at HEAD: equal whenever the package's committed code is, whatever else was
  committed since), ``dirty`` (tracked files of the package folder differ from HEAD:
  ``git status --porcelain --untracked-files=no``) and ``diff_sha256`` (digest of those
  differences, ``git diff HEAD``). Not a checkout, or no git: ``commit``, ``tree``,
  ``dirty`` and ``diff_sha256`` are null. Untracked files are left out on purpose: results
  and outputs written into a checkout must not make the agent's code "dirty".
- ``agent_config``: the built agent's attribute ``agent_config`` (a JSON-serialisable
  mapping, its full effective configuration), null when it has none.
- ``model_digest``: the built agent's attribute ``model_digest`` (a string digest of its
  model files), null when it has none.

The two attributes exist only on a *built* agent, and the header is written (and
``--resume`` decides) before any episode, while the executors build their agents later,
each in its own process or Ray actor. So :func:`run_provenance` builds the agent once in
the harness's process, reads the attributes, closes it and caches the result for the
process (``reproduce``'s settings build each agent configuration once). Every
:class:`~hanoi_env.benchmark.run.runner.EpisodeRunner` computes the same for the agent it
built and stamps each row with :func:`provenance_digest` (``provenance_sha256``); the
harness stops a run whose worker built another one (a Ray node with another checkout or
model files) with :class:`~hanoi_env.benchmark.errors.ProvenanceMismatchError`. The code
part is looked up once per process (:func:`imported_code_provenance`): a process runs the
code it first imported, whatever happens to the files later. The cost: one extra build
of the agent per configuration and invocation.

A build's *identity* (:func:`provenance_digest`, what ``--resume`` compares:
:func:`provenance_differences`) is its committed code, the package's ``tree`` (its
``commit`` when the tree is unknown), ``agent_config`` and ``model_digest``: not HEAD
itself, which moves with every unrelated commit of a monorepo, nor the uncommitted
changes. ``dirty`` and ``diff_sha256`` are recorded (header, every segment) to be read,
not compared: in a working tree shared by several people they change by the minute, and
a resume refused for every edit anywhere in the package would be refused always.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hanoi_env.benchmark.errors import AgentProtocolError

__all__ = [
    "PROVENANCE_KEYS",
    "built_provenance",
    "code_provenance",
    "describe_provenance",
    "imported_code_provenance",
    "provenance_differences",
    "provenance_digest",
    "provenance_of",
    "run_provenance",
]

PROVENANCE_KEYS = ("agent_code", "agent_config", "model_digest")
_GIT_TIMEOUT_S = 20.0


def _git(folder: Path, *args: str) -> str | None:
    """``git -C folder args`` stdout (stripped), or None when git is missing or the command fails."""
    try:
        done = subprocess.run(["git", "-C", str(folder), *args], capture_output=True, text=True,
                              timeout=_GIT_TIMEOUT_S, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def _package_folder(module: str) -> Path | None:
    """The folder of ``module``'s top-level package (a plain module: its file's folder)."""
    top = module.split(".", 1)[0]
    try:
        spec = importlib.util.find_spec(top)
    except (ImportError, ValueError):
        return None
    if spec is None:
        return None
    if spec.submodule_search_locations:
        return Path(next(iter(spec.submodule_search_locations))).resolve()
    return Path(spec.origin).resolve().parent if spec.origin else None


def code_provenance(target: str) -> dict[str, Any]:
    """``agent_code`` for an agent target ``module:attr`` (see the module docstring)."""
    module = target.partition(":")[0]
    folder = _package_folder(module)
    doc: dict[str, Any] = {"package": module.split(".", 1)[0], "path": str(folder) if folder else None,
                           "commit": None, "tree": None, "dirty": None, "diff_sha256": None}
    if folder is None or not folder.is_dir():
        return doc
    commit = _git(folder, "rev-parse", "--verify", "HEAD")
    if not commit:
        return doc
    doc["commit"] = commit
    tree = _git(folder, "rev-parse", "--verify", "HEAD:./")
    doc["tree"] = tree or None
    status = _git(folder, "status", "--porcelain", "--untracked-files=no", "--", ".")
    if status is not None:
        doc["dirty"] = bool(status)
        if status:
            diff = _git(folder, "diff", "HEAD", "--", ".")
            doc["diff_sha256"] = hashlib.sha256((diff or "").encode()).hexdigest()[:16]
    return doc


def built_provenance(agent: Any, name: str) -> dict[str, Any]:
    """``agent_config`` and ``model_digest`` of a built agent (null when it has none)."""
    config = getattr(agent, "agent_config", None)
    if config is not None:
        if not isinstance(config, Mapping):
            raise AgentProtocolError(f"agent {name!r}: attribute agent_config must be a mapping (its effective "
                                     f"configuration), got {type(config).__name__}")
        try:
            config = json.loads(json.dumps(dict(config), allow_nan=False, sort_keys=True))
        except (TypeError, ValueError) as err:
            raise AgentProtocolError(f"agent {name!r}: attribute agent_config is not JSON-serialisable: {err}") from err
    digest = getattr(agent, "model_digest", None)
    if digest is not None and not isinstance(digest, str):
        raise AgentProtocolError(f"agent {name!r}: attribute model_digest must be a string, got "
                                 f"{type(digest).__name__}")
    return {"agent_config": config, "model_digest": digest}


_CODE_CACHE: dict[str, dict[str, Any]] = {}


def imported_code_provenance(target: str) -> dict[str, Any]:
    """:func:`code_provenance` of ``target`` as first seen by this process.

    A process imports a module once, so later edits of its files do not change what it
    runs: the first look is the one that describes this process's code.
    """
    if target not in _CODE_CACHE:
        _CODE_CACHE[target] = code_provenance(target)
    return json.loads(json.dumps(_CODE_CACHE[target]))


def provenance_of(ref: Any, agent: Any) -> dict[str, Any]:
    """The ``agent_code``/``agent_config``/``model_digest`` record of ``agent``, built from ``ref``."""
    return {"agent_code": imported_code_provenance(ref.target), **built_provenance(agent, ref.name)}


def _identity(doc: Mapping[str, Any]) -> dict[str, Any]:
    """What identifies a build: the committed code (tree, else commit), configuration and model."""
    code = doc.get("agent_code")
    if isinstance(code, Mapping):
        code = {"tree": code.get("tree")} if code.get("tree") else {"commit": code.get("commit")}
    return {"agent_code": code, "agent_config": doc.get("agent_config"), "model_digest": doc.get("model_digest")}


def provenance_digest(doc: Mapping[str, Any]) -> str:
    """16 hex digits identifying the provenance in ``doc`` (a header, segment provenance or record)."""
    text = json.dumps(_identity(doc), sort_keys=True, allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def provenance_differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """``key: file A vs this run B`` for each provenance key whose identity differs.

    A key ``old`` does not record (a file written before provenance was) is unknown, not different.
    """
    a, b = _identity(old), _identity(new)
    out = []
    for key in PROVENANCE_KEYS:
        if key not in old or a[key] == b[key]:
            continue
        if key == "agent_code" and isinstance(a[key], dict) and isinstance(b[key], dict):
            out += [f"agent_code.{k}: file {json.dumps(a[key].get(k))} vs this run {json.dumps(b[key].get(k))}"
                    for k in sorted(set(a[key]) | set(b[key])) if a[key].get(k) != b[key].get(k)]
        elif key == "agent_config" and isinstance(a[key], dict) and isinstance(b[key], dict):
            keys = sorted(k for k in set(a[key]) | set(b[key]) if a[key].get(k, ...) != b[key].get(k, ...))
            out.append(f"agent_config: differs in {', '.join(keys[:8])}{' ...' if len(keys) > 8 else ''}")
        else:
            out.append(f"{key}: file {json.dumps(a[key])} vs this run {json.dumps(b[key])}")
    return out


def describe_provenance(doc: Mapping[str, Any] | None) -> str:
    """A short line for reports: code commit (dirty), model digest, configuration digest."""
    if not doc or not any(k in doc for k in PROVENANCE_KEYS):
        return "provenance not recorded"
    code = doc.get("agent_code") or {}
    parts = []
    if code.get("commit"):
        parts.append(f"code {code['commit'][:10]}" + (" (dirty)" if code.get("dirty") else ""))
    else:
        parts.append("code not in a git checkout")
    if doc.get("model_digest"):
        parts.append(f"model {doc['model_digest'][:16]}")
    if doc.get("agent_config") is not None:
        text = json.dumps(doc["agent_config"], sort_keys=True)
        parts.append(f"config {hashlib.sha256(text.encode()).hexdigest()[:8]}")
    return ", ".join(parts)


_CACHE: dict[tuple[str, str], dict[str, Any]] = {}


def run_provenance(ref: Any) -> dict[str, Any]:
    """Build ``ref``'s agent once (per configuration and process), read its provenance, close it."""
    key = (ref.target, json.dumps(dict(ref.options), sort_keys=True, default=repr))
    if key not in _CACHE:
        agent = ref.build()
        try:
            _CACHE[key] = provenance_of(ref, agent)
        finally:
            close = getattr(agent, "close", None)
            if callable(close):
                close()
    return json.loads(json.dumps(_CACHE[key]))
