#!/usr/bin/env bash
# The GPU end to end: the simulator's speed, a learner on the GPU, a short training run, an eval.
#
#   bash scripts/gpu_check.sh [OUT_DIR]        # default OUT_DIR: outputs/gpu_check
#
# 1. every learner tensor on cuda (both Q-networks, optimiser state, replay storage), after
#    gradient steps on batches collected from a CPU env and from a CUDA env;
# 2. python -m explore.bench --devices cuda (env steps/s at large batches);
# 3. two minutes of train.py with device=cuda env.device=cuda, stopped by SIGINT (last.pt);
# 4. eval.py of its checkpoint against nearest_frontier on the GPU.
# Prints each part's figures; exits non-zero at the first part that fails.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-outputs/gpu_check}
PY=${PYTHON:-python}
mkdir -p "$OUT"
export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}

echo "== 1. the learner's tensors on cuda, with the env on cpu and on cuda"
"$PY" - <<'PY'
import torch
from hydra import compose, initialize_config_dir
from pathlib import Path

from explore.pipeline import make_env, make_maps
from explore.training.learner import learner_tensors, make_learner
from explore.training.loop import learn, make_training_collector

assert torch.cuda.is_available(), "torch sees no CUDA device"
for env_device in ("cpu", "cuda"):
    overrides = ["device=cuda", f"env.device={env_device}", "init_random_frames=0"]
    with initialize_config_dir(config_dir=str(Path("configs").resolve()), version_base="1.3"):
        cfg = compose(config_name="smoke", overrides=overrides)
    maps = make_maps(cfg.env)
    learner = make_learner(cfg, make_env(cfg.env, maps, seed=0))
    collector = make_training_collector(cfg, lambda: make_env(cfg.env, maps, seed=0), learner)
    for batch, data in zip(range(4), collector):
        assert data.device == torch.device("cpu"), data.device
        learner.frames += data.numel()
        learner.buffer.extend(data.reshape(-1))
    collector.shutdown()
    figures = learn(learner, cfg)
    wrong = {k: t.device for k, t in learner_tensors(learner).items() if t.device.type != "cuda"}
    assert not wrong, wrong
    print(f"env on {env_device}: {len(learner_tensors(learner))} learner tensors on cuda, "
          f"loss {figures['train/loss']:.4f}, {len(learner.buffer)} transitions stored")
PY

echo "== 2. bench on cuda"
"$PY" -m explore.bench --devices cuda --out "$OUT/bench.json"

echo "== 3. two minutes of training on the GPU"
RUN="$OUT/train"
rm -rf "$RUN"
set +e
timeout -s INT 120 "$PY" train.py device=cuda env.device=cuda env.num_envs=256 \
    collector.frames_per_batch=4096 total_frames=2000000 eval.interval_frames=100000 \
    "hydra.run.dir=$RUN"
status=$?
set -e
if [ "$status" -ne 0 ] && [ "$status" -ne 130 ] && [ "$status" -ne 124 ]; then
    echo "train.py failed with status $status"; exit 1
fi
"$PY" - "$RUN" <<'PY'
import sys
from pathlib import Path

import torch

run = Path(sys.argv[1])
state = torch.load(run / "checkpoints" / "last.pt", map_location="cpu", weights_only=True)
rates = (run / "dqn" / "scalars" / "train" / "frames_per_s.csv").read_text().split()[1:]
print(f"training: {state['frames']} frames, {state['updates']} gradient steps, "
      f"{float(rates[-1].split(',')[1]):.0f} frames/s at the end")
PY

echo "== 4. eval on the GPU"
"$PY" eval.py "policies=[$RUN/checkpoints/last.pt,nearest_frontier]" device=cuda \
    gif.policy=null "output_dir=$OUT/eval"
"$PY" - "$OUT/eval/summary.json" <<'PY'
import json
import sys

summary = json.load(open(sys.argv[1]))
for policy, groups in summary.items():
    if policy != "meta":
        print(policy, json.dumps(groups.get("all", groups))[:300])
PY
echo "gpu check done: $OUT"
