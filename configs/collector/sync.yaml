# explore/agents/dqn.py make_collector. backend: sync | multi | ray
backend: sync
frames_per_batch: 1024      # a multiple of env.num_envs (x num_workers for multi/ray)
num_workers: 2              # multi / ray only
device: cpu
ray_options: {}             # ray only: passed to Collector(backend="ray", backend_options=...)
