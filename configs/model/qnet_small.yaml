# A cheaper trunk for CPU training: 8 / 16 / 32 channels, a 3x3 / 2 second convolution and a
# 128-wide hidden layer (0.44M multiply-adds per observation, 2.7x fewer than qnet.yaml's).
# Select it with `model=qnet_small`.
defaults:
  - qnet
  - _self_

channels: [8, 16, 32]
kernels: [4, 3, 3]
hidden: 128
