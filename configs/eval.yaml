# python eval.py [env=houseexpo] [key=value ...]   (Hydra, version_base 1.3)
# Every policy on the same maps, from the same start per map, for the full step budget, greedy.
#   python eval.py                                    # baselines on 32 held-out procedural plans
#   python eval.py env=houseexpo maps.id_file=small_medium_test_100
#   python eval.py 'policies=[nearest_frontier,outputs/.../checkpoints/last.pt]'
# dqn_houseexpo is the policy shipped in explore/policies/ (see its model card there).
# Every setting, its default, its range and what it means: explore/config.py (EvalConfig);
# `python eval.py --cfg job` prints the composed config.
defaults:
  - eval_schema             # explore.config.EvalConfig: a misspelt key or a wrong type fails
  - env: procedural         # map source and simulator (the training groups; sim is shared by all)
  - _self_

hydra:
  run:                      # output_dir, when given, is the run directory (eval.log included)
    dir: ${explore.or:${output_dir},outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}}
  callbacks:
    check_config:           # every range and policy, before the run directory is created
      _target_: explore.evaluation.runner.CheckEvalRun
