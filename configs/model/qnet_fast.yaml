# explore/agents/qnet.py with a 4x4 / 4 first convolution (non-overlapping 4x4 patches) instead
# of Nature DQN's 8x8 / 4: about 3.5x fewer multiply-adds in the layer that costs most on CPU.
# Select it with `model=qnet_fast` (explore.config.ModelConfig holds every other default).
kernels: [4, 4, 3]
