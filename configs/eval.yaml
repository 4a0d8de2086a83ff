# python eval.py [env=houseexpo] [key=value ...]   (Hydra, version_base 1.3)
# Every policy on the same maps, from the same start per map, for the full step budget, greedy.
#   python eval.py                                    # baselines on 32 held-out procedural plans
#   python eval.py env=houseexpo maps.id_file=../shared/houseexpo/small_medium_test_100.txt
#   python eval.py 'policies=[nearest_frontier,outputs/.../checkpoints/last.pt]'
# dqn_houseexpo is the policy shipped in explore/policies/ (see its model card there).
defaults:
  - env: procedural         # map source and simulator (the training groups; sim is shared by all)
  - _self_

# baseline names (random, nearest_frontier, info_gain_frontier), shipped policy names
# (dqn_houseexpo) or paths of train.py checkpoints / exported policies
policies: [dqn_houseexpo, nearest_frontier, info_gain_frontier, random]
baselines:                  # keyword arguments of each baseline (explore/baselines)
  random:
    seed: 0
  nearest_frontier:
    block: 4                # planning block side, cells (0.25 m at the houseexpo preset)
    min_cluster_cells: 8    # smallest frontier cluster worth a visit, cells
  info_gain_frontier:
    block: 4
    min_cluster_cells: 8
    lambda_: 1.0            # seed eq. 1: I(x) - lambda_ L(x); m^2 of unknown area per m of path
maps:
  num_maps: ${env.eval_num_maps}   # procedural: plans from seed
  seed: ${env.eval_map_seed}
  id_file: ${env.eval_id_file}     # houseexpo: ids to evaluate (e.g. the official test split)
  ids: null                        # houseexpo: explicit list of ids (overrides id_file)
  limit: null                      # keep only the first maps
start_seed: 0               # start pose of map i: a pure function of (i, start_seed)
steps: 200                  # episode budget; no early termination
batch_size: 100             # maps stepped together
seed: 0
device: cpu
threads: 2                  # torch.set_num_threads
output_dir: null            # null: the Hydra run dir
gif:
  policy: dqn_houseexpo     # whose episode to draw (null: no GIF)
  map: 0                    # position of the map in the evaluated list
  fps: 8
  scale: 2                  # pixels per cell
hydra:
  run:
    dir: outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}
