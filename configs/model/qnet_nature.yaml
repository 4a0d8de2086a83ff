defaults:
  - qnet
  - _self_

kernels: [8, 4, 3]
