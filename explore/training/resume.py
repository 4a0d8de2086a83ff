"""A resumed run's config: the one its checkpoint stored, with this command line's changes.

``python train.py resume=<run>/checkpoints/last.pt`` continues the run as it was configured
(its number of envs, its total frames, every setting it was started or last resumed with);
settings named on the same command line change it, and are logged by name. The config name
(``--config-name``) of a resuming command changes nothing: its settings are in the checkpoint.
"""

import shlex
from collections.abc import Sequence
from pathlib import Path

from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig, OmegaConf

from explore.agents.checkpoint import config_differences, read_training_checkpoint
from explore.config import TrainConfig


def overridden_keys(overrides: Sequence[str]) -> list[str]:
    """The config keys (``env.num_envs``) and groups (``env``) that command-line
    ``overrides`` set, without Hydra's own (``hydra.*``) and ``resume``."""
    parsed = OverridesParser.create().parse_overrides(list(overrides))
    keys = [override.key_or_group for override in parsed]
    return [key for key in keys if key != "resume" and key.split(".")[0] != "hydra"]


def resumed_config(cfg: DictConfig, overrides: Sequence[str]) -> tuple[DictConfig, list[str]]:
    """The config a run of ``cfg`` (composed from the command line ``overrides``) trains with,
    and the settings this command line changes in it.

    Without ``cfg.resume``: ``cfg`` itself, nothing changed. With it: the config stored in
    that checkpoint (upgraded to this version's schema), with the value ``cfg`` has for each
    key or group ``overrides`` set, ``resume``, and ``checkpoint.dir`` the checkpoint's folder
    unless the overrides name one (a run keeps writing next to the checkpoint it continues).
    The changes are ``"key: checkpoint X, now Y"`` lines.

    Raises:
        FileNotFoundError: no file at ``cfg.resume``.
        CheckpointError: the file is not a training checkpoint explore can read.
    """
    if cfg.resume is None:
        return cfg, []
    state = read_training_checkpoint(cfg.resume)
    run = OmegaConf.merge(OmegaConf.structured(TrainConfig), state["config"])
    run.resume = cfg.resume
    run.checkpoint.dir = str(Path(cfg.resume).parent)
    for key in overridden_keys(overrides):
        value = OmegaConf.select(cfg, key)
        if OmegaConf.is_config(value):
            value = OmegaConf.to_container(value, resolve=False)
        OmegaConf.update(run, key, value, merge=True)  # a group: every key of it
    return run, config_differences(state, run)


def resume_command(path: str | Path) -> str:
    """The shell command that continues the run whose checkpoint is at ``path``."""
    return shlex.join(["python", "train.py", f"resume={path}"])
