"""Train Double DQN with proportional prioritized replay (the reference paper's Algorithm 1).

    python train.py                                  # procedural maps, CPU
    python train.py env=houseexpo total_frames=2_000_000
    python train.py env.global_map.enabled=false env.apf.enabled=true   # + APF reward
    python train.py resume=outputs/.../checkpoints/last.pt     # continue a run as it was
    python train.py --config-name hinted init_from=dqn_houseexpo   # fine-tune a policy

The loop is :func:`explore.training.train`; the config is checked whole (the ``resume``
checkpoint and ``init_from`` policy included) before Hydra creates the run directory
(:class:`explore.training.CheckTrainConfig`). A resumed run continues with the config stored
in its checkpoint, changed only by the settings on its command line.
"""

import logging
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from explore.memory import keep_freed_memory
from explore.training import resumed_config, train

logger = logging.getLogger("train")


@hydra.main(config_path="configs", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    keep_freed_memory()
    hydra_cfg = HydraConfig.get()
    cfg, changed = resumed_config(cfg, list(hydra_cfg.overrides.task))
    if cfg.resume is not None:
        logger.info(
            "resume: continuing with the config stored in %s; %s",
            cfg.resume,
            f"changed on this command line: {'; '.join(changed)}" if changed else "no change",
        )
        if hydra_cfg.output_subdir is not None:  # the config the run continues with
            OmegaConf.save(
                cfg, Path(hydra_cfg.runtime.output_dir, hydra_cfg.output_subdir, "config.yaml")
            )
    figures = train(cfg, Path(hydra_cfg.runtime.output_dir))
    if "stopped_by" in figures:
        sys.exit(figures["stopped_by"])


if __name__ == "__main__":
    main()
