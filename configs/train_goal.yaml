# python -m explore.training.goal [env=houseexpo] [key=value ...]   (Hydra, version_base 1.3)
# A goal-choosing Double DQN with proportional prioritized replay on the goal-level env
# (explore.envs.GoalExplorerEnv): one decision picks one of the nearest frontier clusters, the
# motion core drives there; the reward is the area found until the next decision, gamma^k.
# Every setting, its default, its range and what it means: explore/config.py (GoalTrainConfig).
defaults:
  - goal_train_schema       # explore.config.GoalTrainConfig: a misspelt key or a wrong type fails
  - env: procedural         # map source and simulator (the training groups)
  - _self_

hydra:
  run:
    dir: ${explore.or:${output_dir},outputs/goal/${now:%Y-%m-%d}/${now:%H-%M-%S}}
  callbacks:
    check_config:           # every range, id list and setting, before the run directory is created
      _target_: explore.config.CheckConfig
      schema: goal_train
