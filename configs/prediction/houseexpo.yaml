# HouseExpo: train-split houses less the validation list (small_medium_train_200, which is scored);
# the official test split is refused. Needs the download: EXPLORE_HOUSEEXPO=/path/to/json.tar.gz.
name: houseexpo
houses:
  source: houseexpo
  houseexpo_path: ${oc.env:EXPLORE_HOUSEEXPO,data/houseexpo/json.tar.gz}
  train_id_file: map_id_train
  val_id_file: small_medium_train_200
  num_train_houses: 4000    # a random 4,000 of the train-split ids less the validation list (seed below)
  max_side_cells: 320
  seed: 0
rollout:
  episodes_per_house: 1
  captures_per_episode: 4
  min_step: 10
  max_step: 200
  epsilon_max: 0.3
  batch_size: 32
val_rollout:
  episodes_per_house: 2
  captures_per_episode: 4
  min_step: 10
  max_step: 200
  epsilon_max: 0.3
  batch_size: 32
model:
  cells_per_pixel: 4
  widths: [8, 16, 32, 64]
  norm: batch
train:
  steps: 5000
  max_minutes: 65
  batch_size: 32
  crop_px: 48
  lr: 0.002
  eval_interval: 500
  val_pairs: 400
  checkpoint_minutes: 3
