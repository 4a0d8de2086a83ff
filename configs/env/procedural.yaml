# The training env on built-in procedural floor plans (explore/envs/factory.py).
source: procedural
num_maps: 2000          # training plans, seeds derived from map_seed
map_seed: 0
eval_num_maps: 32       # held-out plans for the periodic greedy evaluation
eval_map_seed: 1000003
houseexpo_path: null
id_file: null
eval_id_file: null
max_side_cells: 320
num_envs: 64            # robots stepped together (the env's batch size)
device: cpu
max_steps: 200          # episode budget (StepCounter)
frames: 4               # egocentric frames stacked (CatFrames)
global_map: true        # seed's global observation (GlobalMapTransform)
global_encoding: single # single (1 channel) | layers (4 channels)
apf:                    # seed's artificial-potential-field reward, eqs 6-9
  lambda_: 0.0          # 0 turns it off
  theta: 1.0
  beta: 1.0
  xi: 0.1
sim: {}                 # SimParams overrides; empty = the houseexpo preset
