# TensorDictPrioritizedReplayBuffer, proportional (Schaul et al. 2016); bit-packed transitions.
capacity: 200_000
batch_size: 128
alpha: 0.6
beta_init: 0.4              # annealed linearly to 1 over total_frames
