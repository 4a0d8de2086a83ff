"""Checkpoints and policy files: written atomically, read in one place with ``weights_only=True``.

Two kinds of file, both plain dicts of tensors and config data:

* a **training checkpoint** (``train.py``'s ``last.pt`` / ``best.pt``) holds the loss module
  (online and target Q-networks), the optimiser, the exploration module (its epsilon), the
  counters (frames, updates), the best held-out AUC so far (the one ``best.pt`` was saved at),
  the RNG states, and the run's config: a run that resumes from it continues with that config
  (:func:`explore.training.resume.resumed_config`), whose :data:`SHAPE_KEYS` the command line
  may not change. The robots' ongoing episodes are not saved, and the replay buffer only with
  ``checkpoint.save_replay`` (:func:`save_replay`, beside ``last.pt``): a resumed run starts
  fresh episodes and otherwise refills the buffer (with the restored policy) before it takes
  gradient steps again;
* an **exported policy** (``format`` = :data:`POLICY_FORMAT`, :func:`explore.policies.
  export_policy`) holds the online Q-network's weights, the run's config and its counters.

:func:`read_checkpoint` is the only reader of either kind: every entry point (resume, eval,
export, the shipped policies) goes through it, so every load error names the file and says what
is wrong with it.
"""

import os
import pickle
import shutil
import time
import zipfile
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.data import ReplayBuffer

from explore.agents.replay import CompactTransitions
from explore.config import OBSERVATION_SETTINGS, upgrade_config

POLICY_FORMAT = "explore-policy-1"
"""``format`` entry of an exported policy file."""

#: config entries a checkpoint must agree with to be loaded into a run
SHAPE_KEYS = ("model", *(f"env.{key}" for key in OBSERVATION_SETTINGS))

_TRAINING_KEYS = frozenset({"loss", "optimizer", "config"})


class CheckpointError(ValueError):
    """A file that is not a checkpoint or policy file explore can use; the message names it."""


def shape_config(cfg: DictConfig) -> dict[str, Any]:
    """The entries of ``cfg`` named by :data:`SHAPE_KEYS`, as plain data."""
    out = {}
    for key in SHAPE_KEYS:
        value = OmegaConf.select(cfg, key)
        out[key] = (
            OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value
        )
    return out


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> Path:
    """Write ``state`` to ``path`` atomically: a temporary file in the same folder, then rename.

    A run killed while writing leaves the previous checkpoint intact.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        torch.save(state, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def is_exported_policy(state: dict[str, Any]) -> bool:
    """Whether a :func:`read_checkpoint` result is an exported policy (else a training one)."""
    return state.get("format") == POLICY_FORMAT


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a training checkpoint or an exported policy (``weights_only=True``: it cannot run
    code).

    Raises:
        FileNotFoundError: no file at ``path``.
        CheckpointError: the file is truncated, not a torch file, or a torch file of something
            else; the message names the file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint or policy file at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, EOFError, zipfile.BadZipFile, OSError) as error:
        raise CheckpointError(
            f"{path} is not a checkpoint or policy file: torch cannot read it "
            f"({type(error).__name__})"
        ) from None
    except RuntimeError:  # torch's zip reader: a truncated or corrupted archive
        raise CheckpointError(
            f"{path} is truncated or corrupted: torch cannot read its archive (a run writes "
            "its checkpoints atomically, so the file was cut or changed after it was written)"
        ) from None
    if not isinstance(state, dict) or "config" not in state:
        raise CheckpointError(
            f"{path} is neither a train.py checkpoint nor an exported policy (a torch file "
            f"without the run's config)"
        )
    if not is_exported_policy(state) and not _TRAINING_KEYS <= state.keys():
        missing = ", ".join(sorted(_TRAINING_KEYS - state.keys()))
        raise CheckpointError(
            f"{path} is neither a train.py checkpoint nor an exported policy (no {missing})"
        )
    return _upgraded(state, path)


def _upgraded(state: dict[str, Any], path: Path) -> dict[str, Any]:
    """``state`` as this version reads it: the one place older files are upgraded. The config
    gets every setting the schema has (:func:`~explore.config.upgrade_config`: what the run
    had in effect), a training checkpoint the counters it lacked."""
    try:
        config = upgrade_config(state["config"])
    except ValueError as error:
        raise CheckpointError(f"{path}: {error}") from None
    state["config"] = OmegaConf.to_container(config)
    if not is_exported_policy(state):
        state.setdefault("best_auc", -1.0)  # written since the first shipped policy
    return state


def online_weights(state: dict[str, Any], path: str | Path) -> dict[str, torch.Tensor]:
    """The online Q-network's weights (a ``QValueActor`` state dict) of a
    :func:`read_checkpoint` result of either kind, read from the file at ``path``."""
    if is_exported_policy(state):
        return state["q_network"]
    prefix = "value_network_params."
    weights = {k[len(prefix) :]: v for k, v in state["loss"].items() if k.startswith(prefix)}
    if not weights:
        raise CheckpointError(f"{path}: no online Q-network weights in its loss state")
    return weights


#: settings that name the files of one invocation, not the run itself
_INVOCATION_KEYS = frozenset({"resume", "init_from", "checkpoint.dir"})


def config_differences(state: dict[str, Any], cfg: DictConfig) -> list[str]:
    """Every setting where the config saved in a :func:`read_checkpoint` result and ``cfg``
    differ, as ``"key: checkpoint X, now Y"`` (dotted keys, sorted), leaving out the files of
    one invocation (``resume``, ``init_from``, ``checkpoint.dir``)."""

    def leaves(node: Any, prefix: str = "") -> dict[str, Any]:
        if not isinstance(node, dict):
            return {prefix.rstrip("."): node}
        out: dict[str, Any] = {}
        for key, value in node.items():
            out.update(leaves(value, f"{prefix}{key}."))
        return out

    stored = leaves(state["config"])
    current = leaves(OmegaConf.to_container(cfg, resolve=True))
    return [
        f"{key}: checkpoint {stored.get(key)!r}, now {current.get(key)!r}"
        for key in sorted(stored.keys() | current.keys())
        if key not in _INVOCATION_KEYS and stored.get(key) != current.get(key)
    ]


def _check_shapes(state: dict[str, Any], cfg: DictConfig, path: str | Path, use: str) -> None:
    """Raise a :class:`CheckpointError` naming every :data:`SHAPE_KEYS` entry where the file's
    config and ``cfg`` differ; ``use`` (the config key that names the file) starts the message."""
    stored, expected = shape_config(OmegaConf.create(state["config"])), shape_config(cfg)
    mismatched = [
        f"{key}: checkpoint {stored[key]!r}, config {expected[key]!r}"
        for key in SHAPE_KEYS
        if stored[key] != expected[key]
    ]
    if mismatched:
        raise CheckpointError(f"{use}: {path} does not match the config: " + "; ".join(mismatched))


def read_training_checkpoint(path: str | Path) -> dict[str, Any]:
    """:func:`read_checkpoint` a training checkpoint (``last.pt`` / ``best.pt``), refusing an
    exported policy.

    Raises:
        FileNotFoundError: no file at ``path``.
        CheckpointError: not a training checkpoint.
    """
    state = read_checkpoint(path)
    if is_exported_policy(state):
        raise CheckpointError(
            f"{path} is an exported policy (weights only); resume from a train.py "
            f"checkpoint (checkpoints/last.pt)"
        )
    return state


def load_checkpoint(path: str | Path, cfg: DictConfig) -> dict[str, Any]:
    """:func:`read_training_checkpoint` to resume the run of ``cfg`` from.

    Raises:
        FileNotFoundError: no file at ``path``.
        CheckpointError: not a training checkpoint, or made with a different network or
            observation shape (each mismatched entry named).
    """
    state = read_training_checkpoint(path)
    _check_shapes(state, cfg, path, "resume")
    return state


def load_initial_weights(path: str | Path, cfg: DictConfig) -> dict[str, torch.Tensor]:
    """The online Q-network weights of a checkpoint or exported policy, for a new run of
    ``cfg`` to start from (``init_from=``: fine-tuning).

    Raises:
        FileNotFoundError: no file at ``path``.
        CheckpointError: not a checkpoint or policy file, or made with a different network or
            observation shape (each mismatched entry named).
    """
    state = read_checkpoint(path)
    _check_shapes(state, cfg, path, "init_from")
    return online_weights(state, path)


REPLAY_DIR = "replay"
"""The folder, next to ``last.pt``, of the replay buffer ``checkpoint.save_replay`` writes."""


def save_replay(buffer: ReplayBuffer, directory: str | Path) -> tuple[int, float]:
    """Write ``buffer`` with TorchRL's ``dumps`` (storage, sampler priorities, writer) into
    ``directory``, replacing what was there only once the new copy is whole.

    Returns:
        ``(bytes, seconds)`` written and taken.
    """
    directory = Path(directory)
    start = time.perf_counter()
    directory.parent.mkdir(parents=True, exist_ok=True)  # a run's first last.pt may come first
    tmp = directory.with_name(f".{directory.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        buffer.dumps(tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)  # the previous copy stays whole
        raise
    shutil.rmtree(directory, ignore_errors=True)
    os.replace(tmp, directory)
    size = sum(f.stat().st_size for f in directory.rglob("*") if f.is_file())
    return size, time.perf_counter() - start


def load_replay(buffer: ReplayBuffer, directory: str | Path) -> bool:
    """Fill ``buffer`` from a :func:`save_replay` folder; False (buffer untouched) when there
    is none.

    Raises:
        CheckpointError: the saved transitions were packed for another observation or packing
            (their fields' widths differ from what ``buffer``'s
            :class:`~explore.agents.replay.CompactTransitions` stores); nothing on disk changes.
    """
    directory = Path(directory)
    if not directory.is_dir():
        return False
    buffer.loads(directory)
    packing = next(t for t in buffer.transform if isinstance(t, CompactTransitions))
    if len(buffer):
        stored = buffer.storage.get(torch.zeros(1, dtype=torch.int64))
        wrong = [
            f"{key}: {stored.get(key).shape[-1]} bytes, expected {width}"
            for key, width in packing.packed_widths().items()
            if stored.get(key).shape[-1] != width
        ]
        if wrong:
            raise CheckpointError(
                f"replay buffer {directory} was saved for another observation or packing "
                f"({'; '.join(wrong)}); start without it (checkpoint.save_replay=false) or "
                "delete the folder to refill the buffer"
            )
    return True
