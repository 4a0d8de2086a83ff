# python -m explore.prediction [prediction=procedural|houseexpo] [stage=all|pairs|train|score] [key=value ...]
# The map predictor (explore/prediction/): pairs from nearest_frontier rollouts on training houses,
# a small U-Net trained on them, its held-out score against trivial priors. Every stage resumes:
# run the same command again. Settings and their meaning: explore.prediction.stages.PredictionConfig.
defaults:
  - prediction: procedural
  - _self_

stage: all

hydra:
  run:                      # Hydra's own logs; checkpoints go to prediction.output_dir/<name>
    dir: outputs/prediction/hydra/${prediction.name}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
