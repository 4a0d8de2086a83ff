"""The typed config schema of ``train.py`` and ``eval.py``: every setting, its default, its range.

One dataclass per config group (``configs/<group>/``), in the style of CleanRL's ``Args``: each
field has its default and a docstring. :class:`TrainConfig` and :class:`EvalConfig` are
registered with Hydra's ``ConfigStore`` as ``train_schema`` and ``eval_schema``, the first entry
of the defaults lists of ``configs/train.yaml`` and ``configs/eval.yaml``, so a misspelt key or a
value of the wrong type fails when Hydra composes the config (importing this module registers
them: ``train.py``, ``eval.py``, :mod:`explore.agents.checkpoint` and the bench import it).

Each numeric range (and each set of choices) is declared once, in the field's metadata
(:func:`ranged`, :func:`one_of`); the values the simulator and the transforms check in their own
constructors (``env.sim``: :class:`~explore.sim.params.SimParams`; the transforms' nodes
``env.global_map``, ``env.frontier_field``, ``env.planner_hint``, ``env.apf`` and
``env.map_prediction`` (registered by :mod:`explore.prediction`, imported here for it), made from
their settings dataclasses in :data:`explore.transforms.TRANSFORMS`; ``baselines``) are checked
by building those objects once.
:func:`validate_train_config` and :func:`validate_eval_config` list every problem, one line
each; :class:`CheckConfig` runs them when Hydra has composed the config, before it creates the
run directory. :func:`upgrade_config` reads the config stored in an older checkpoint.
"""

import copy
import sys
from collections.abc import Callable, Mapping
from dataclasses import MISSING, dataclass, field, fields, is_dataclass, make_dataclass
from pathlib import Path
from typing import Any

import torch
from hydra.core.config_store import ConfigStore
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from explore.agents.goal_qnet import GoalQNetSettings
from explore.agents.qnet import QNetSettings
from explore.baselines import PLANNERS
from explore.baselines.goal_driver import GoalDriverSettings
from explore.maps import SOURCES
from explore.maps.houseexpo import GET_HOUSEEXPO, ID_LISTS, read_ids
from explore.prediction import SHIPPED_WEIGHTS  # noqa: F401  (the import registers map_prediction)
from explore.registry import Entry
from explore.sim.kernels import KERNELS
from explore.sim.params import SimParams
from explore.transforms import TRANSFORMS, EnvParts, build_transform, observed_fields

#: field metadata key of a setting's :class:`Range` or :class:`OneOf`
CHECK = "check"


class ConfigError(ValueError):
    """A config with impossible values; the message lists each problem on its own line."""


@dataclass(frozen=True)
class Range:
    """The values a numeric setting may take: ``low <= x <= high`` (``low < x`` when
    ``low_open``); a ``None`` bound is no bound. ``None`` values (optional settings) pass."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False

    def holds(self, value: float) -> bool:
        above = self.low is None or (value > self.low if self.low_open else value >= self.low)
        return above and (self.high is None or value <= self.high)

    def __str__(self) -> str:
        if self.high is None:
            return f"must be {'>' if self.low_open else '>='} {self.low:g}"
        if self.low is None:
            return f"must be <= {self.high:g}"
        return f"must be in {'(' if self.low_open else '['}{self.low:g}, {self.high:g}]"


@dataclass(frozen=True)
class OneOf:
    """The names a string setting may take."""

    choices: tuple[str, ...]

    def holds(self, value: str) -> bool:
        return value in self.choices

    def __str__(self) -> str:
        return f"must be one of {', '.join(self.choices)}"


def ranged(
    default: Any = MISSING,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    default_factory: Any = MISSING,
) -> Any:
    """A dataclass field whose value (each item, for a list) must lie in :class:`Range`."""
    check = {CHECK: Range(low, high, low_open)}
    return field(default=default, default_factory=default_factory, metadata=check)


def one_of(default: str, choices: Any) -> Any:
    """A dataclass field whose value must be one of ``choices``."""
    return field(default=default, metadata={CHECK: OneOf(tuple(choices))})


# ------------------------------------------------------------------------------ env group
def settings_fields(settings: type) -> list[tuple[str, Any, Any]]:
    """``make_dataclass`` fields of a settings dataclass, with its defaults (the settings check
    their own ranges)."""
    return [
        (f.name, f.type, field(default=f.default, default_factory=f.default_factory))
        for f in fields(settings)
    ]


ENABLED_BY_DEFAULT = ("global_map",)
"""The transforms of :data:`~explore.transforms.TRANSFORMS` the default env has: the
reference paper's global observation."""


def transform_node(entry: Entry) -> type:
    """The ``env.<name>`` config node of a registered transform: ``enabled`` and the fields of
    its settings dataclass, with their defaults (the settings check their own ranges)."""
    settings = settings_fields(entry.settings)
    enabled = ("enabled", bool, field(default=entry.name in ENABLED_BY_DEFAULT))
    name = "".join(part.capitalize() for part in entry.name.split("_")) + "Config"
    doc = f"``env.{entry.name}``: {entry.settings.__doc__.splitlines()[0]}"
    return make_dataclass(name, [enabled, *settings], namespace={"__doc__": doc})


SimConfig = make_dataclass(
    "SimConfig",
    settings_fields(SimParams),
    namespace={"__doc__": "``explore.sim.SimParams`` as settings (it checks its own ranges)."},
)


@dataclass
class EnvSettings:
    """The settings of ``configs/env/`` that are not a transform's."""

    source: str = one_of("procedural", SOURCES)
    """procedural | houseexpo"""
    num_maps: int | None = ranged(2000, 1)
    """training maps (procedural: plans from map_seed; houseexpo: first ids, null: all)"""
    map_seed: int = ranged(0, 0)
    eval_num_maps: int = ranged(32, 1)
    """held-out maps loaded for the periodic greedy evaluation (procedural: plans from
    eval_map_seed; houseexpo: the first ids of eval_id_file); eval.num_envs of them are run"""
    eval_map_seed: int = ranged(1000003, 0)
    houseexpo_path: str | None = None
    """HouseExpo's json.tar.gz or json/ directory (houseexpo only; configs/env/houseexpo.yaml
    reads $EXPLORE_HOUSEEXPO, default data/houseexpo/json.tar.gz)"""
    id_file: str | None = None
    """training ids (houseexpo only): a shipped id list name (explore.maps.ID_LISTS) or a file"""
    eval_id_file: str | None = None
    """held-out ids of the periodic evaluation (houseexpo only), never trained on; a shipped
    id list name or a file"""
    max_side_cells: int = ranged(320, 1)
    """maps with a longer side are skipped"""
    num_envs: int = ranged(64, 1)
    """robots stepped together (the env's batch size)"""
    device: str = "cpu"
    kernel: str = one_of("auto", KERNELS)
    """the env's step kernel: auto (the fused numba kernel on CPU, torch on CUDA), numba or torch
    (the reference; bit-identical outputs)"""
    max_steps: int = ranged(200, 1)
    """episode budget (StepCounter)"""
    frames: int = ranged(4, 1)
    """egocentric frames stacked (CatFrames)"""


TRANSFORM_CONFIGS = {name: transform_node(entry) for name, entry in TRANSFORMS.items()}
"""The config node type of each registered transform, by name."""

EnvConfig = make_dataclass(
    "EnvConfig",
    [
        *((name, node, field(default_factory=node)) for name, node in TRANSFORM_CONFIGS.items()),
        ("sim", SimConfig, field(default_factory=SimConfig)),
    ],
    bases=(EnvSettings,),
    namespace={
        "__doc__": "``configs/env/``: map source, the composed env (``explore.pipeline."
        "make_env``): one node per transform of ``explore.transforms.TRANSFORMS``, and the "
        "simulator."
    },
)


# ------------------------------------------------------------------- training groups
OBSERVATION_SETTINGS = (
    "frames",
    *(
        key
        for name, entry in TRANSFORMS.items()
        if observed_fields(entry.settings)
        for key in (f"{name}.enabled", *(f"{name}.{f}" for f in observed_fields(entry.settings)))
    ),
)
"""The ``env`` entries that decide what the Q-network observes (checkpoints must agree on
them): the stacked frames, and of each transform that adds an image its switch and the
settings its dataclass marks observed (:func:`explore.transforms.common.observed`)."""


ModelConfig = make_dataclass(
    "ModelConfig",
    [*settings_fields(QNetSettings), ("action_mask", bool, field(default=False))],
    namespace={
        "__doc__": "``configs/model/``: the Q-network's shape (``explore.agents.qnet."
        "QNetSettings``) and ``action_mask``: never pick a forward move the belief shows "
        "would collide (the env's ``action_mask``)."
    },
)


@dataclass
class CollectorConfig:
    """``configs/collector/``: ``explore.agents.dqn.make_collector``."""

    backend: str = one_of("sync", ("sync", "multi", "ray"))
    frames_per_batch: int = ranged(1024, 1)
    """a multiple of env.num_envs (x num_workers for multi / ray)"""
    num_workers: int = ranged(2, 1)
    """multi / ray only"""
    ray_options: dict[str, Any] = field(default_factory=dict)
    """ray only: passed to Collector(backend="ray", backend_options=...)"""


@dataclass
class BufferConfig:
    """``configs/buffer/``: proportional prioritized replay (Schaul et al. 2016)."""

    capacity: int = ranged(200_000, 1)
    """transitions kept (>= batch_size)"""
    batch_size: int = ranged(128, 1)
    alpha: float = ranged(0.6, 0.0, 1.0)
    """priority exponent"""
    beta_init: float = ranged(0.4, 0.0, 1.0)
    """importance-sampling exponent, annealed linearly to 1 over total_frames"""


@dataclass
class LossConfig:
    """``configs/loss/``: ``DQNLoss(double_dqn=True, delay_value=True)`` and its target updates."""

    gamma: float = ranged(0.95, 0.0, 1.0, low_open=True)
    """discount per step"""
    n_steps: int = ranged(1, 1)
    """n-step returns (MultiStep postproc) when > 1"""
    loss_function: str = one_of("l2", ("l1", "l2", "smooth_l1"))
    target_update: str = one_of("hard", ("hard", "soft"))
    hard_update_interval: int = ranged(100, 1)
    """gradient steps between target copies (hard)"""
    soft_update_tau: float = ranged(0.005, 0.0, 1.0, low_open=True)
    """soft"""
    max_grad_norm: float = ranged(10.0, 0.0, low_open=True)
    demo_weight: float = ranged(0.0, 0.0)
    """DQfD margin loss on env.planner_hint's actions (0: off)"""
    demo_margin: float = ranged(0.8, 0.0)
    """the margin a demonstrated action's Q-value must win by"""


@dataclass
class OptimConfig:
    """``configs/optim/``: Adam."""

    lr: float = ranged(2.5e-4, 0.0, low_open=True)
    eps: float = ranged(1.5e-4, 0.0, low_open=True)
    lr_end: float | None = ranged(None, 0.0, low_open=True)
    """anneal the learning rate linearly from ``lr`` to ``lr_end`` over ``lr_annealing_frames``
    frames collected, then hold it (null: ``lr`` throughout)"""
    lr_annealing_frames: int | None = ranged(None, 1)
    """null: the run's ``total_frames``"""


@dataclass
class LoggerConfig:
    """``configs/logger/``: ``torchrl.record.loggers.get_logger``."""

    backend: str = one_of("csv", ("csv", "tensorboard", "wandb"))
    experiment_name: str = "dqn"
    project: str | None = None
    """wandb only"""


@dataclass
class ExplorationConfig:
    """Epsilon-greedy, annealed linearly."""

    eps_init: float = ranged(1.0, 0.0, 1.0)
    eps_end: float = ranged(0.05, 0.0, 1.0)
    annealing_frames: int = ranged(200_000, 1)


@dataclass
class PeriodicEvalConfig:
    """The greedy evaluation on held-out maps during training (``eval/coverage_200``: coverage
    at step 200; ``eval/coverage_auc``: mean coverage over the ``steps`` budget)."""

    interval_frames: int = ranged(50_000, 1)
    num_envs: int = ranged(32, 1)
    """held-out maps evaluated, all together (the first ones of the held-out set; at most
    env.eval_num_maps, which loads them: all 198 validation houses need both at 198)"""
    starts: int = ranged(1, 1)
    """start poses per held-out map (start seeds 0 .. starts - 1); the figures are means over
    every episode"""
    steps: int = ranged(200, 200)
    """episode budget, no early termination (coverage_200 is read at step 200)"""


@dataclass
class CheckpointConfig:
    """Where and how often ``last.pt`` is written (``best.pt`` at each best held-out AUC)."""

    dir: str = "${hydra:runtime.output_dir}/checkpoints"
    interval_frames: int = ranged(50_000, 1)
    interval_minutes: float = ranged(10.0, 0.1)
    """also write ``last.pt`` when this much wall time has passed since the last one"""
    save_replay: bool = False
    """also save the replay buffer with ``last.pt`` (``<dir>/replay/``, TorchRL's dumps), so
    that ``resume=`` continues without refilling it"""


@dataclass
class TrainConfig:
    """``configs/train.yaml``: Double DQN with proportional prioritized replay."""

    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    seed: int = ranged(0, 0)
    device: str = "cpu"
    """the learner's device: both Q-networks, the loss, the optimiser and the replay storage
    (the env steps on env.device; the collector moves the batches across)"""
    threads: int = ranged(2, 1)
    """torch.set_num_threads"""
    total_frames: int = ranged(600_000, 1)
    """env steps collected (all robots), rounded up to whole collector batches"""
    init_random_frames: int = ranged(10_240, 0)
    """no learning before; uniform random actions (eps_init with model.action_mask)"""
    updates_per_batch: int = ranged(24, 1)
    """gradient steps per collected batch (replay ratio)"""
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    eval: PeriodicEvalConfig = field(default_factory=PeriodicEvalConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    resume: str | None = None
    """path of a checkpoint to continue from: the run continues with the config stored in it,
    changed only by the settings named on this command line, in the checkpoint's run directory
    (``hydra.run.dir`` says otherwise)"""
    init_from: str | None = None
    """a checkpoint, exported policy or shipped policy name whose online Q-network both networks
    of a new run start from (fine-tuning; its model and observation settings must match);
    optimiser, epsilon, counters and buffer start fresh. Ignored with ``resume``."""


# ---------------------------------------------------------------------- eval.py groups
BaselinesConfig = make_dataclass(
    "BaselinesConfig",
    [
        (name, entry.settings, field(default_factory=entry.settings))
        for name, entry in PLANNERS.items()
    ],
    namespace={
        "__doc__": "The settings of each baseline, by name (``explore.baselines.PLANNERS``: one "
        "node per registered planner, typed by its settings dataclass, which checks its own "
        "ranges)."
    },
)


@dataclass
class MapsConfig:
    """The evaluated maps."""

    num_maps: int = ranged("${env.eval_num_maps}", 1)
    """procedural: plans from seed"""
    seed: int = ranged("${env.eval_map_seed}", 0)
    id_file: str | None = "${env.eval_id_file}"
    """houseexpo: ids to evaluate (e.g. the official test split)"""
    ids: list[str] | None = None
    """houseexpo: explicit list of ids (overrides id_file)"""
    limit: int | None = ranged(None, 1)
    """keep only the first maps"""


@dataclass
class GifConfig:
    """The episode GIF."""

    policy: str | None = "dqn_houseexpo"
    """whose episode to draw (null: no GIF)"""
    map: int = ranged(0, 0)
    """position of the map in the evaluated list"""
    fps: int = ranged(8, 1)
    scale: int = ranged(2, 1)
    """pixels per cell"""


@dataclass
class EvalConfig:
    """``configs/eval.yaml``: every policy on the same maps, from the same starts, greedy."""

    env: EnvConfig = field(default_factory=EnvConfig)
    policies: list[str] = field(
        default_factory=lambda: [
            "dqn_houseexpo",
            "nearest_frontier",
            "info_gain_frontier",
            "explore_lite",
            "random",
        ]
    )
    """baseline names, shipped policy names or paths of checkpoints / exported policies"""
    baselines: BaselinesConfig = field(default_factory=BaselinesConfig)
    maps: MapsConfig = field(default_factory=MapsConfig)
    start_seed: int = ranged(0, 0)
    """start pose of map i: a pure function of (i, start_seed)"""
    starts: int = ranged(1, 1)
    """start poses per map (start seeds start_seed .. start_seed + starts - 1); every per-map
    figure is its mean over them, and the paired comparison pairs maps"""
    steps: int = ranged(200, 1)
    """episode budget; no early termination"""
    batch_size: int = ranged(100, 1)
    """maps stepped together"""
    seed: int = ranged(0, 0)
    device: str = "cpu"
    threads: int = ranged(2, 1)
    output_dir: str | None = None
    """null: the Hydra run dir"""
    compare_to: str | None = None
    """one of ``policies``: every other policy is paired against it map by map (mean difference,
    95% bootstrap interval, by house-size tercile; ``paired.md``)"""
    gif: GifConfig = field(default_factory=GifConfig)


@dataclass
class GoalBufferConfig:
    """``buffer`` of ``configs/train_goal.yaml``: proportional prioritized replay."""

    capacity: int = ranged(100_000, 1)
    batch_size: int = ranged(128, 1)
    alpha: float = ranged(0.6, 0.0)
    beta: float = ranged(0.4, 0.0, 1.0)


@dataclass
class GoalTrainConfig:
    """``configs/train_goal.yaml``: a goal-choosing Double DQN on the goal-level env
    (:mod:`explore.training.goal`)."""

    env: EnvConfig = field(default_factory=EnvConfig)
    goal: GoalDriverSettings = field(default_factory=GoalDriverSettings)
    """the motion core that lists the candidates and drives to the chosen one"""
    model: GoalQNetSettings = field(default_factory=GoalQNetSettings)
    buffer: GoalBufferConfig = field(default_factory=GoalBufferConfig)
    output_dir: str | None = None
    seed: int = ranged(0, 0)
    threads: int = ranged(1, 1)
    num_envs: int = ranged(32, 1)
    """env rows, each deciding once per goal-env step"""
    total_decisions: int = ranged(40_000, 1)
    """decisions collected over the run (frames of the goal env)"""
    decisions_per_batch: int = ranged(64, 1)
    init_random_decisions: int = ranged(2_000, 0)
    updates_per_batch: int = ranged(4, 1)
    gamma: float = ranged(0.95, 0.0, 1.0)
    """per env step: a decision of k steps is discounted gamma^k"""
    n_step: int = ranged(1, 1)
    """decisions chained into one transition (n-step returns over the semi-MDP)"""
    demo_weight: float = ranged(0.0, 0.0)
    """weight of DQfD's margin loss on the true-map oracle's choices; 0: no oracle"""
    demo_source: str = one_of("true_gain", ("true_gain", "lookahead"))
    """the oracle: true_gain labels every decision collected (explore.training.goal_oracle);
    lookahead replays the demonstrations of demo_file (explore.training.goal_demos)"""
    demo_file: str | None = None
    """the lookahead's demonstrations, on training houses (python -m explore.training.goal_demos)"""
    demo_pretrain_updates: int = ranged(0, 0)
    """updates on the lookahead's demonstrations alone, before collecting"""
    demo_updates_per_batch: int = ranged(1, 0)
    """updates on the lookahead's demonstrations per batch collected, beside updates_per_batch"""
    demo_margin: float = ranged(0.8, 0.0)
    """the margin the oracle's choice must win by"""
    demo_decisions: int = ranged(0, 0)
    """the first decisions are the oracle's own (its demonstrations; needs demo_weight > 0)"""
    oracle_min_gain_m2: float = ranged(1.0, 0.0)
    """the true new area the oracle's choice must promise, m^2"""
    lr: float = ranged(3e-4, 0.0, low_open=True)
    max_grad_norm: float = ranged(10.0, 0.0, low_open=True)
    target_update_interval: int = ranged(100, 1)
    """gradient steps between copies of the online network into the target"""
    eps_init: float = ranged(1.0, 0.0, 1.0)
    eps_end: float = ranged(0.05, 0.0, 1.0)
    eps_decisions: int = ranged(20_000, 1)
    checkpoint_every: int = ranged(10_000, 1)
    """decisions between policy files"""


ConfigStore.instance().store(name="train_schema", node=TrainConfig)
ConfigStore.instance().store(name="goal_train_schema", node=GoalTrainConfig)
ConfigStore.instance().store(name="eval_schema", node=EvalConfig)


# ----------------------------------------------------------------------------- checks
def range_problems(cfg: DictConfig, schema: type, prefix: str = "") -> list[str]:
    """One message per value of ``cfg`` outside the :class:`Range` / :class:`OneOf` its
    ``schema`` field declares, nested groups included."""
    problems = []
    for spec in fields(schema):
        name = f"{prefix}{spec.name}"
        if is_dataclass(spec.type):
            problems += range_problems(cfg[spec.name], spec.type, f"{name}.")
        elif CHECK in spec.metadata:
            value = cfg[spec.name]
            items = value if isinstance(value, ListConfig) else [value]
            if any(item is not None and not spec.metadata[CHECK].holds(item) for item in items):
                shown = list(value) if isinstance(value, ListConfig) else value
                problems.append(f"{name}={shown!r} {spec.metadata[CHECK]}")
    return problems


def _built_problems(builds: Mapping[str, Callable[[], object]]) -> list[str]:
    """``name: error`` for each builder whose constructor refuses its values."""
    problems = []
    for name, build in builds.items():
        try:
            build()
        except (TypeError, ValueError) as error:
            problems.append(f"{name}: {error}")
    return problems


def _sim_params(env: DictConfig) -> SimParams | str:
    """The env's :class:`SimParams`, or its refusal as a message."""
    try:
        return SimParams(**OmegaConf.to_container(env.sim, resolve=True))
    except (TypeError, ValueError) as error:
        return f"env.sim: {error}"


def _houseexpo_problems(cfg: DictConfig, id_keys: tuple[str, ...]) -> list[str]:
    """``env.houseexpo_path`` must exist and each id list be a shipped name or a file."""
    problems = []
    path = cfg.env.houseexpo_path
    if path is None or not Path(path).exists():
        problems.append(f"env.houseexpo_path={path!r}: no HouseExpo data there. {GET_HOUSEEXPO}")
    for key in id_keys:
        value = OmegaConf.select(cfg, key)
        if value is None or (value not in ID_LISTS and not Path(value).is_file()):
            problems.append(
                f"{key}={value!r} is neither a shipped id list ({', '.join(ID_LISTS)}) nor a file"
            )
    return problems


def _env_problems(env: DictConfig) -> list[str]:
    """What the transforms (their settings and constructors) and the simulator refuse, and
    settings that need one another."""
    params = _sim_params(env)
    if isinstance(params, str):
        return [params]
    parts = EnvParts(params)
    problems = _built_problems(
        {
            f"env.{name}": lambda name=name: build_transform(name, env[name], parts)
            for name in TRANSFORMS
        }
    )
    field_ = env.frontier_field
    if field_.progress_coef > 0 and not field_.enabled:
        problems.append("env.frontier_field.progress_coef > 0 needs env.frontier_field.enabled")
    if env.source == "procedural" and env.num_maps is None:
        problems.append("env.num_maps=None: procedural maps need a number of plans")
    return problems


def _device_problems(cfg: DictConfig, keys: tuple[str, ...]) -> list[str]:
    """One message per device setting of ``keys`` that torch does not know or cannot use here."""
    problems = []
    for key in keys:
        name = OmegaConf.select(cfg, key)
        try:
            device = torch.device(name)
        except (RuntimeError, TypeError):
            problems.append(f"{key}={name!r} is not a torch device (cpu, cuda, cuda:1, ...)")
            continue
        if device.type == "cuda" and not torch.cuda.is_available():
            problems.append(f"{key}={name!r}: torch sees no CUDA device on this machine")
    return problems


TEST_SPLIT = "map_id_test"
"""HouseExpo's official test split: for final evaluations (``eval.py``) only."""


def _test_split_problems(cfg: DictConfig, id_keys: tuple[str, ...]) -> list[str]:
    """One message per id list of ``id_keys`` (shipped names or files, read by content) that
    holds houses of the official test split: a run never trains on them nor chooses its
    ``best.pt`` on them."""
    test = set(read_ids(TEST_SPLIT))
    problems = []
    for key in id_keys:
        value = OmegaConf.select(cfg, key)
        if value is None or (value not in ID_LISTS and not Path(value).is_file()):
            continue  # _houseexpo_problems names it
        if inside := [i for i in read_ids(value) if i in test]:
            problems.append(
                f"{key}={value!r} holds {len(inside)} houses of HouseExpo's official test split "
                f"({TEST_SPLIT}, e.g. {inside[0]}): train and choose checkpoints on train-split "
                "ids (map_id_train, small_medium_train_200); eval.py evaluates on the test split"
            )
    return problems


def train_config_problems(cfg: DictConfig) -> list[str]:
    """Every impossible value of a ``configs/train.yaml`` config, one message each (the files
    it names, ``resume`` and ``init_from``, are checked by :mod:`explore.training.checks`)."""
    problems = range_problems(cfg, TrainConfig) + _env_problems(cfg.env)
    model = OmegaConf.to_container(cfg.model, resolve=True)
    model.pop("action_mask")
    problems += _built_problems({"model": lambda: QNetSettings(**model)})
    if cfg.env.source == "houseexpo":
        ids = ("env.id_file", "env.eval_id_file")
        problems += _houseexpo_problems(cfg, ids) + _test_split_problems(cfg, ids)
    if cfg.loss.demo_weight > 0 and not cfg.env.planner_hint.enabled:
        problems.append("loss.demo_weight > 0 needs env.planner_hint.enabled (its actions)")
    workers = 1 if cfg.collector.backend == "sync" else cfg.collector.num_workers
    robots = cfg.env.num_envs * workers
    if robots >= 1 and cfg.collector.frames_per_batch % robots:
        problems.append(
            f"collector.frames_per_batch={cfg.collector.frames_per_batch} must be a multiple of "
            f"env.num_envs x workers = {robots}"
        )
    problems += _device_problems(cfg, ("device", "env.device"))
    if cfg.total_frames < cfg.collector.frames_per_batch:
        problems.append(
            f"total_frames={cfg.total_frames} is less than one batch "
            f"(collector.frames_per_batch={cfg.collector.frames_per_batch})"
        )
    if cfg.eval.num_envs > cfg.env.eval_num_maps:
        problems.append(
            f"eval.num_envs={cfg.eval.num_envs} is more than the env.eval_num_maps="
            f"{cfg.env.eval_num_maps} held-out maps loaded: set env.eval_num_maps too"
        )
    if cfg.buffer.capacity < cfg.buffer.batch_size:
        problems.append(
            f"buffer.capacity={cfg.buffer.capacity} must be >= buffer.batch_size="
            f"{cfg.buffer.batch_size}"
        )
    return problems


def goal_train_config_problems(cfg: DictConfig) -> list[str]:
    """Every impossible value of a ``configs/train_goal.yaml`` config, one message each."""
    problems = range_problems(cfg, GoalTrainConfig) + _env_problems(cfg.env)
    problems += _built_problems(
        {
            "goal": lambda: GoalDriverSettings(**OmegaConf.to_container(cfg.goal)),
            "model": lambda: GoalQNetSettings(**OmegaConf.to_container(cfg.model)),
        }
    )
    if cfg.env.source == "houseexpo":
        ids = ("env.id_file", "env.eval_id_file")
        problems += _houseexpo_problems(cfg, ids) + _test_split_problems(cfg, ids)
    if cfg.buffer.capacity < cfg.buffer.batch_size:
        problems.append(
            f"buffer.capacity={cfg.buffer.capacity} must be >= buffer.batch_size="
            f"{cfg.buffer.batch_size}"
        )
    if cfg.total_decisions < cfg.decisions_per_batch:
        problems.append(
            f"total_decisions={cfg.total_decisions} is less than one batch "
            f"(decisions_per_batch={cfg.decisions_per_batch})"
        )
    if cfg.demo_decisions > 0 and cfg.demo_weight == 0:
        problems.append(
            f"demo_decisions={cfg.demo_decisions} needs demo_weight > 0 (the oracle's labels)"
        )
    return problems + _goal_demo_problems(cfg)


def _goal_demo_problems(cfg: DictConfig) -> list[str]:
    """The lookahead oracle's settings: ``demo_file`` exists, with ``demo_weight`` > 0, the
    lookahead does not drive (its labels are recorded, not made online) and the network reads
    no map image (the demonstrations hold none)."""
    if cfg.demo_source != "lookahead":
        if cfg.demo_file is not None:
            return [f"demo_file={cfg.demo_file!r} needs demo_source=lookahead"]
        return []
    problems = []
    if cfg.demo_file is None or not Path(cfg.demo_file).is_file():
        problems.append(
            f"demo_source=lookahead needs demo_file, the lookahead's demonstrations (python -m "
            f"explore.training.goal_demos); demo_file={cfg.demo_file!r} is no file"
        )
    if cfg.demo_weight == 0:
        problems.append("demo_source=lookahead needs demo_weight > 0 (its margin loss)")
    if cfg.demo_decisions > 0:
        problems.append(
            f"demo_decisions={cfg.demo_decisions} needs demo_source=true_gain: the lookahead's "
            "choices are recorded, it cannot drive the collection"
        )
    if cfg.model.context_size:
        problems.append(
            f"model.context_size={cfg.model.context_size} needs demo_source=true_gain: the "
            "lookahead's demonstrations hold no map image"
        )
    return problems


def eval_config_problems(cfg: DictConfig) -> list[str]:
    """Every impossible value of a ``configs/eval.yaml`` config, one message each."""
    problems = range_problems(cfg, EvalConfig)
    params = _sim_params(cfg.env)
    if isinstance(params, str):
        problems.append(params)
    else:
        problems += _built_problems(
            {
                f"baselines.{name}": lambda name=name, values=values: PLANNERS.build(
                    name, params, **values
                )
                for name, values in OmegaConf.to_container(cfg.baselines).items()
            }
        )
    if cfg.env.source == "houseexpo":
        problems += _houseexpo_problems(cfg, ("maps.id_file",) if cfg.maps.ids is None else ())
    if cfg.compare_to is not None and cfg.compare_to not in cfg.policies:
        problems.append(
            f"compare_to={cfg.compare_to!r} is not one of the evaluated policies "
            f"{list(cfg.policies)}"
        )
    return problems


def _raise_problems(problems: list[str]) -> None:
    if problems:
        raise ConfigError("invalid config:\n  " + "\n  ".join(problems))


def validate_train_config(cfg: DictConfig) -> None:
    """Raise :class:`ConfigError` listing every problem of a train config, if any."""
    _raise_problems(train_config_problems(cfg))


def validate_goal_train_config(cfg: DictConfig) -> None:
    """Raise :class:`ConfigError` listing every problem of a goal-level train config, if any."""
    _raise_problems(goal_train_config_problems(cfg))


def validate_eval_config(cfg: DictConfig) -> None:
    """Raise :class:`ConfigError` listing every problem of an eval config, if any."""
    _raise_problems(eval_config_problems(cfg))


class CheckConfig(Callback):
    """Hydra callback (``hydra.callbacks`` of ``configs/train.yaml``, ``train_goal.yaml`` and
    ``eval.yaml``; ``schema`` ``"train"``, ``"goal_train"`` or ``"eval"``): checks
    the composed config of a run before Hydra creates its directory, so a refused command
    writes nothing: it prints the problems and exits with status 2 (in a sweep, each job's
    config too, before the job runs)."""

    def __init__(self, schema: str) -> None:
        self.validate = {
            "train": validate_train_config,
            "goal_train": validate_goal_train_config,
            "eval": validate_eval_config,
        }[schema]

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        try:
            self.validate(config)
        except ConfigError as error:  # Hydra turns a callback's exception into a warning
            print(error, file=sys.stderr)
            raise SystemExit(2) from None

    on_multirun_start = on_run_start  # a sweep: the values it does not sweep, before any job

    def on_job_start(self, config: DictConfig, **kwargs: Any) -> None:
        if config.hydra.mode == RunMode.MULTIRUN:  # each job's swept values
            self.on_run_start(config)


def run_dir_of(resume: str | None, fresh: str) -> str:
    """The run directory of ``train.py``: ``fresh`` for a new run, and for ``resume=PATH`` the
    directory of the run that wrote the checkpoint (``<run>/checkpoints/last.pt`` -> ``<run>``),
    so one run keeps one directory however often it is resumed. Registered as the OmegaConf
    resolver ``explore.run_dir`` (``configs/train.yaml``: ``hydra.run.dir``)."""
    if resume is None:
        return fresh
    folder = Path(resume).resolve().parent
    return str(folder.parent if folder.name == "checkpoints" else folder)


OmegaConf.register_new_resolver("explore.run_dir", run_dir_of, replace=True)
# ``${explore.or:A,B}``: A unless it is null, else B (``configs/eval.yaml``: ``output_dir``)
OmegaConf.register_new_resolver(
    "explore.or", lambda value, fallback: fallback if value is None else value, replace=True
)


# ---------------------------------------------------------------------- older runs
#: what a run made before a setting existed had in effect (under the config it stored)
IMPLICIT_BEFORE = {
    "env": {
        "frontier_field": {"enabled": False, "progress_coef": 0.0},
        "planner_hint": {"enabled": False},
    },
    "model": {"action_mask": False, "kernels": [8, 4, 3], "strides": [4, 2, 1]},
    "loss": {"demo_weight": 0.0},
}

RENAMED_KEYS = {
    "env.global_map": "env.global_map.enabled",
    "env.global_encoding": "env.global_map.encoding",
}
"""Keys of older configs and where they live now. An older ``env.apf.lambda_`` stays, and its
run had ``env.apf.enabled`` where it was > 0 (the APF term was off at 0)."""


def _renamed(stored: Mapping[str, Any]) -> dict[str, Any]:
    """``stored`` (plain data) with the keys of :data:`RENAMED_KEYS` moved to their new place
    and ``env.apf.enabled`` set from an older ``lambda_``."""
    config = copy.deepcopy(dict(stored))
    env = config.get("env")
    if not isinstance(env, dict):
        return config
    if isinstance(env.get("global_map"), bool):
        env["global_map"] = {"enabled": env["global_map"]}
    if "global_encoding" in env:
        env.setdefault("global_map", {})["encoding"] = env.pop("global_encoding")
    apf = env.get("apf")
    if isinstance(apf, dict) and "lambda_" in apf and "enabled" not in apf:
        apf["enabled"] = apf["lambda_"] > 0
    return config


def upgrade_config(stored: Mapping[str, Any]) -> DictConfig:
    """The train config of a checkpoint as this version reads it.

    ``stored`` (a checkpoint's ``"config"``, plain data) has the keys of an older schema moved
    to their new place (:data:`RENAMED_KEYS`), then is merged onto the schema's defaults
    (:class:`TrainConfig`) and :data:`IMPLICIT_BEFORE`, the values a run made before a setting
    existed had in effect (no frontier field, no planner hint, no action mask, no margin loss,
    Nature DQN's convolution kernels), whatever today's defaults are. Every setting is then
    present and typed.

    Raises:
        ConfigError: ``stored`` holds a key the schema does not know or a value of the wrong
            type.
    """
    stored = {k: v for k, v in stored.items() if k != "demos"}  # settings older runs stored
    if isinstance(stored.get("collector"), Mapping):  # now the learner's ``device``
        stored["collector"] = {k: v for k, v in stored["collector"].items() if k != "device"}
    try:
        return OmegaConf.merge(OmegaConf.structured(TrainConfig), IMPLICIT_BEFORE, _renamed(stored))
    except OmegaConfBaseException as error:
        raise ConfigError(f"stored config does not fit the schema: {error}") from None
