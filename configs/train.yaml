# python train.py [group=option] [key=value ...]   (Hydra, version_base 1.3)
# Defaults: Double DQN with proportional prioritized replay on procedural maps, CPU.
# Every setting, its default, its range and what it means: explore/config.py (TrainConfig and
# one dataclass per group below); `python train.py --cfg job` prints the composed config.
defaults:
  - train_schema            # explore.config.TrainConfig: a misspelt key or a wrong type fails
  - env: procedural
  - model: qnet
  - collector: sync
  - buffer: prioritized
  - loss: double_dqn
  - optim: adam
  - logger: csv
  - _self_

hydra:
  run:                      # a resumed run continues in its own directory (explore.config.run_dir_of)
    dir: ${explore.run_dir:${resume},outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}}
  callbacks:
    check_config:           # every range and file, before the run directory is created
      _target_: explore.training.CheckTrainConfig
