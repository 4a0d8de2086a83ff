# A cheaper trunk for CPU training: 8 / 16 / 32 channels, a 3x3 / 2 second convolution and a
# 128-wide hidden layer (0.44M multiply-adds per observation, 2.7x fewer than qnet.yaml's).
# Select it with `model=qnet_small`. Its learner is 1.1-1.8x faster, but one default run learned
# less at equal frames (held-out AUC 0.443 against 0.502 at 600k frames), so it is not the
# default: README, "The learner: a smaller network".
defaults:
  - qnet
  - _self_

channels: [8, 16, 32]
kernels: [4, 3, 3]
hidden: 128
