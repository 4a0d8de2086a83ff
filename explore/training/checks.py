"""The whole check of a ``train.py`` command, run before Hydra creates the run directory.

:func:`training_problems` adds to :func:`explore.config.train_config_problems` (the values)
what needs the files a config names: the ``resume`` checkpoint (readable, a training checkpoint,
of the same network and observation as the command's config) and the ``init_from`` policy.
:class:`CheckTrainConfig` is the Hydra callback of ``configs/train.yaml``: a refused command
prints one message per problem, exits 2 and writes nothing.
"""

from collections.abc import Sequence
from typing import Any

from omegaconf import DictConfig

from explore.agents.checkpoint import CheckpointError, load_checkpoint, load_initial_weights
from explore.config import CheckConfig, ConfigError, train_config_problems
from explore.policies import resolve_policy
from explore.training.resume import resumed_config


def _file_problems(run: DictConfig) -> list[str]:
    """What is wrong with the checkpoint ``run.resume`` or the policy ``run.init_from``."""
    try:
        if run.resume is not None:
            load_checkpoint(run.resume, run)
        elif run.init_from is not None:
            load_initial_weights(resolve_policy(run.init_from), run)
    except (FileNotFoundError, CheckpointError) as error:
        key = "resume" if run.resume is not None else "init_from"
        return [f"{key}={run[key]!r}: {error}"]
    return []


def training_problems(cfg: DictConfig, overrides: Sequence[str] = ()) -> list[str]:
    """Every problem of the run that ``cfg`` (composed from the command-line ``overrides``)
    starts or resumes (:func:`~explore.training.resume.resumed_config`), one message each."""
    try:
        run, _ = resumed_config(cfg, overrides)
    except (FileNotFoundError, CheckpointError) as error:
        return [f"resume={cfg.resume!r}: {error}"]
    return train_config_problems(run) + _file_problems(run)


def validate_training(cfg: DictConfig, overrides: Sequence[str] = ()) -> None:
    """Raise :class:`~explore.config.ConfigError` listing every :func:`training_problems`."""
    if problems := training_problems(cfg, overrides):
        raise ConfigError("invalid config:\n  " + "\n  ".join(problems))


class CheckTrainConfig(CheckConfig):
    """:class:`~explore.config.CheckConfig` for ``train.py``: :func:`validate_training` of the
    composed config and its command-line overrides."""

    def __init__(self) -> None:
        self.validate = self._validate

    @staticmethod
    def _validate(config: DictConfig, **kwargs: Any) -> None:
        validate_training(config, list(config.hydra.overrides.task))
