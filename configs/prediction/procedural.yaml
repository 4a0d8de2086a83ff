# A few minutes on procedural plans (no download): the end-to-end check of the stages.
name: procedural
houses:
  source: procedural
  procedural_train_maps: 48
  procedural_val_maps: 8
rollout:
  episodes_per_house: 1
  captures_per_episode: 4
  max_step: 120
  batch_size: 16
val_rollout:
  episodes_per_house: 1
  captures_per_episode: 4
  max_step: 120
  batch_size: 8
model:
  cells_per_pixel: 4
  widths: [8, 16, 32, 64]
  norm: batch
train:
  steps: 600
  max_minutes: 10
  batch_size: 16
  crop_px: 48
  eval_interval: 100
  checkpoint_minutes: 1
