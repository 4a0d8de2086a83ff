"""Config validation: every impossible value gets one clear message, before anything starts."""

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from explore.maps import SOURCES
from explore.sim.params import SimParams


class ConfigError(ValueError):
    """A config with impossible values; the message lists each problem on its own line."""


def _env_problems(env: DictConfig) -> list[str]:
    problems = []
    if env.source not in SOURCES:
        problems.append(f"env.source={env.source!r} is not one of {sorted(SOURCES)}")
    elif env.source == "houseexpo":
        for key in ("houseexpo_path", "id_file", "eval_id_file"):
            value = env.get(key)
            if value is None or not Path(value).exists():
                problems.append(f"env.{key}={value!r} does not exist (HouseExpo data)")
    else:
        for key in ("num_maps", "eval_num_maps"):
            if env[key] < 1:
                problems.append(f"env.{key}={env[key]} must be >= 1")
    for key in ("num_envs", "max_steps", "frames"):
        if env[key] < 1:
            problems.append(f"env.{key}={env[key]} must be >= 1")
    if env.global_encoding not in ("single", "layers"):
        problems.append(f"env.global_encoding={env.global_encoding!r} must be single or layers")
    if env.apf.lambda_ < 0:
        problems.append(f"env.apf.lambda_={env.apf.lambda_} must be >= 0")
    field = env.frontier_field
    if field.progress_coef < 0:
        problems.append(f"env.frontier_field.progress_coef={field.progress_coef} must be >= 0")
    if field.progress_coef > 0 and not field.enabled:
        problems.append("env.frontier_field.progress_coef > 0 needs env.frontier_field.enabled")
    if not 1 <= field.block <= 15:
        problems.append(f"env.frontier_field.block={field.block} must be in [1, 15] cells")
    elif not 1 <= field.min_frontier_cells <= field.block**2:
        problems.append(
            f"env.frontier_field.min_frontier_cells={field.min_frontier_cells} must be in "
            f"[1, block**2]"
        )
    hint = env.get("planner_hint")
    if hint is not None and hint.enabled:
        if hint.block < 1 or hint.min_cluster_cells < 1:
            problems.append(
                f"env.planner_hint.block={hint.block} and min_cluster_cells="
                f"{hint.min_cluster_cells} must be >= 1"
            )
    try:
        SimParams(**OmegaConf.to_container(env.sim, resolve=True))
    except (TypeError, ValueError) as error:
        problems.append(f"env.sim: {error}")
    return problems


def train_config_problems(cfg: DictConfig) -> list[str]:
    """Every impossible value of a ``configs/train.yaml`` config, one message each."""
    problems = _env_problems(cfg.env)
    demo_weight = cfg.loss.get("demo_weight", 0.0)
    if demo_weight < 0 or cfg.loss.get("demo_margin", 0.0) < 0:
        problems.append(
            f"loss.demo_weight={demo_weight} and loss.demo_margin={cfg.loss.demo_margin} must "
            f"be >= 0"
        )
    hint = cfg.env.get("planner_hint")
    if demo_weight > 0 and (hint is None or not hint.enabled):
        problems.append("loss.demo_weight > 0 needs env.planner_hint.enabled (its actions)")
    if cfg.optim.lr <= 0:
        problems.append(f"optim.lr={cfg.optim.lr} must be > 0")
    workers = 1 if cfg.collector.backend == "sync" else cfg.collector.num_workers
    if cfg.collector.backend not in ("sync", "multi", "ray"):
        problems.append(f"collector.backend={cfg.collector.backend!r} must be sync, multi or ray")
    elif workers < 1:
        problems.append(f"collector.num_workers={workers} must be >= 1")
    elif cfg.collector.frames_per_batch % (cfg.env.num_envs * workers):
        problems.append(
            f"collector.frames_per_batch={cfg.collector.frames_per_batch} must be a multiple of "
            f"env.num_envs x workers = {cfg.env.num_envs * workers}"
        )
    if cfg.total_frames < cfg.collector.frames_per_batch:
        problems.append(
            f"total_frames={cfg.total_frames} is less than one batch "
            f"(collector.frames_per_batch={cfg.collector.frames_per_batch})"
        )
    if cfg.buffer.batch_size < 1 or cfg.buffer.capacity < cfg.buffer.batch_size:
        problems.append(
            f"buffer.capacity={cfg.buffer.capacity} must be >= buffer.batch_size="
            f"{cfg.buffer.batch_size} >= 1"
        )
    for key in ("alpha", "beta_init"):
        if not 0 <= cfg.buffer[key] <= 1:
            problems.append(f"buffer.{key}={cfg.buffer[key]} must be in [0, 1]")
    if not 0 < cfg.loss.gamma <= 1:
        problems.append(f"loss.gamma={cfg.loss.gamma} must be in (0, 1]")
    if cfg.loss.n_steps < 1:
        problems.append(f"loss.n_steps={cfg.loss.n_steps} must be >= 1")
    if cfg.loss.target_update not in ("hard", "soft"):
        problems.append(f"loss.target_update={cfg.loss.target_update!r} must be hard or soft")
    for key in ("eps_init", "eps_end"):
        if not 0 <= cfg.exploration[key] <= 1:
            problems.append(f"exploration.{key}={cfg.exploration[key]} must be in [0, 1]")
    if cfg.updates_per_batch < 0:
        problems.append(f"updates_per_batch={cfg.updates_per_batch} must be >= 0")
    if cfg.resume is not None and not Path(cfg.resume).is_file():
        problems.append(f"resume={cfg.resume!r}: no such checkpoint file")
    return problems


def validate_train_config(cfg: DictConfig) -> None:
    """Raise :class:`ConfigError` listing every problem of ``cfg``, if any."""
    problems = train_config_problems(cfg)
    if problems:
        raise ConfigError("invalid config:\n  " + "\n  ".join(problems))
