# explore/agents/qnet.py: conv trunk over the uint8 observation, optional dueling head
# (explore.config.ModelConfig: channels [16, 32, 32], kernels [4, 4, 3], strides [4, 2, 1],
# hidden 256, no dueling, no action mask). model=qnet_nature: Nature DQN's 8x8 / 4 first layer;
# model=qnet_small: a cheaper trunk.
