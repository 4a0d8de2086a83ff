defaults:
  - qnet
  - _self_

channels: [8, 16, 32]
kernels: [4, 3, 3]
hidden: 128
