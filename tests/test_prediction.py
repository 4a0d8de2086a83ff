"""The map predictor: encoding, priors and score, training and resume, the transform."""

import doctest
import importlib
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf.errors import ConfigKeyError
from tensordict import TensorDict
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs, step_mdp

from explore.contract import FREE, NUM_ACTIONS, OCCUPIED, UNKNOWN
from explore.envs import GridExplorerEnv
from explore.maps import procedural_mapset
from explore.prediction import (
    MapPredictionSettings,
    MapPredictionTransform,
    MapPredictor,
    PredictorSettings,
    predict_free,
)
from explore.prediction.__main__ import config_of
from explore.prediction.dataset import CoarsePairs
from explore.prediction.encoding import pixel_counts, target_free
from explore.prediction.houses import HouseSettings, split_ids
from explore.prediction.rollouts import RolloutSettings, rollout_pairs
from explore.prediction.scoring import PRIORS, ScoreSums, score, scored_cells
from explore.prediction.stages import PredictionConfig
from explore.prediction.training import TrainSettings, train, validation_loss
from explore.sim import SimParams

U, F, W = UNKNOWN, FREE, OCCUPIED  # W: a wall
TINY_NET = PredictorSettings(cells_per_pixel=4, widths=[4, 8])


@pytest.fixture(scope="module")
def maps():
    return procedural_mapset(3, seed=5)


@pytest.fixture(scope="module")
def pairs(maps):
    """A few (belief, world) pairs of short rollouts."""
    settings = RolloutSettings(captures_per_episode=2, min_step=5, max_step=25, batch_size=3)
    return list(rollout_pairs(maps, SimParams(), settings, seed=0))


def _coarse(pairs_list, cells_per_pixel=4) -> CoarsePairs:
    belief = torch.cat([p.belief for p in pairs_list])
    world = torch.cat([p.world for p in pairs_list])
    return CoarsePairs(pixel_counts(belief, cells_per_pixel), target_free(world, cells_per_pixel))


# ------------------------------------------------------------------ encoding
def test_pixel_counts_count_free_occupied_and_frontier_cells():
    belief = torch.full((1, 4, 8), U, dtype=torch.uint8)
    belief[0, :, :3] = F
    belief[0, 0, 4] = W
    counts = pixel_counts(belief, 4)
    assert counts.shape == (1, 3, 1, 2)
    assert counts[0, :, 0, 0].tolist() == [12, 0, 4]  # frontier: column 2 touches unknown
    assert counts[0, :, 0, 1].tolist() == [0, 1, 0]


def test_pixel_counts_pad_with_occupied_to_the_stride():
    belief = torch.full((1, 5, 6), F, dtype=torch.uint8)
    counts = pixel_counts(belief, 4, multiple=2)
    assert counts.shape == (1, 3, 2, 2)
    assert int(counts[:, 0].sum()) == 30 and int(counts[:, 1].sum()) == 64 - 30


def test_rollout_pairs_are_beliefs_of_their_true_maps(pairs):
    for batch in pairs:
        known = batch.belief != U
        assert known.any()
        assert torch.equal(batch.belief[known], batch.world[known])
        assert ((batch.step >= 5) & (batch.step <= 25)).all()


# ------------------------------------------------------------- priors, score
def test_trivial_priors_and_metrics_on_a_hand_made_belief():
    belief = torch.tensor([[[F, F, U, U, W, U]]], dtype=torch.uint8)
    world = torch.tensor([[[F, F, F, W, W, F]]], dtype=torch.uint8)
    scored = scored_cells(belief, reach_cells=3.0)
    assert scored[0, 0].tolist() == [False, False, True, True, False, False]
    assert PRIORS["nearest_known"](belief)[0, 0].tolist() == [1, 1, 1, 0, 0, 0]
    expected = {
        "unknown_free": (0.5, 0.5, 0.5),
        "unknown_occupied": (0.5, 0.0, 0.5),
        "nearest_known": (1.0, 1.0, 0.0),
    }
    for name, (accuracy, iou, brier) in expected.items():
        sums = ScoreSums()
        sums.add(PRIORS[name](belief), world, scored)
        result = sums.result()
        assert (result["accuracy"], result["free_iou"], result["brier"]) == (accuracy, iou, brier)
        assert result["cells"] == 2


def test_score_counts_only_unknown_cells_within_reach(pairs):
    belief, world = pairs[0].belief, pairs[0].world
    scores = score({"truth": lambda b: (world == F).float()}, [(belief, world)], 32.0)
    assert scores["truth"]["accuracy"] == 1.0 and scores["truth"]["brier"] == 0.0
    assert scores["truth"]["cells"] == int(scored_cells(belief, 32.0).sum()) > 0


def test_test_split_ids_are_refused():
    with pytest.raises(ValueError, match="test split"):
        split_ids(HouseSettings(source="houseexpo", val_id_file="small_medium_test_100"), "val")
    with pytest.raises(ValueError, match="test split"):
        split_ids(HouseSettings(source="houseexpo", train_id_file="map_id_test"), "train")


def test_training_ids_leave_out_the_validation_houses():
    settings = HouseSettings(source="houseexpo", num_train_houses=None)
    train_ids, val_ids = split_ids(settings, "train"), split_ids(settings, "val")
    assert len(val_ids) == 200 and not set(train_ids) & set(val_ids)


# ------------------------------------------------------------------- network
@pytest.mark.parametrize("norm", ["batch", "group"])
def test_predict_free_has_the_belief_shape_and_keeps_known_cells(pairs, norm):
    belief = pairs[0].belief[:, :70, :90].contiguous()
    model = MapPredictor(PredictorSettings(widths=[4, 8, 16], norm=norm))
    probability = predict_free(model, belief)
    assert probability.shape == belief.shape and probability.dtype == torch.float32
    assert ((probability >= 0) & (probability <= 1)).all()
    assert (probability[belief == F] == 1).all() and (probability[belief == W] == 0).all()


def _train_settings(**kw) -> TrainSettings:
    values = dict(steps=6, batch_size=4, crop_px=16, eval_interval=3, lr=1e-2)
    return TrainSettings(**{**values, **kw})


def test_training_resumes_exactly(pairs, tmp_path):
    coarse = _coarse(pairs)
    straight = train(coarse, coarse, TINY_NET, _train_settings(), tmp_path / "a", progress=False)
    train(coarse, coarse, TINY_NET, _train_settings(), tmp_path / "b", progress=False, stop_at=4)
    resumed = train(coarse, coarse, TINY_NET, _train_settings(), tmp_path / "b", progress=False)
    assert resumed["step"] == straight["step"] == 6
    for (name, a), b in zip(
        straight["model"].state_dict().items(), resumed["model"].state_dict().values(), strict=True
    ):
        assert torch.equal(a, b), name
    assert [e["val_loss"] for e in resumed["log"]] == [e["val_loss"] for e in straight["log"]]


def test_training_lowers_the_validation_loss(pairs, tmp_path):
    coarse = _coarse(pairs)
    settings = _train_settings(steps=80, eval_interval=80, lr=3e-3)
    torch.manual_seed(settings.seed)  # the initial weights of train()
    before = validation_loss(MapPredictor(TINY_NET), coarse, settings)
    state = train(coarse, coarse, TINY_NET, settings, tmp_path, progress=False)
    assert state["log"][-1]["val_loss"] < before - 0.02


@pytest.mark.slow
def test_trained_predictor_beats_unknown_free_on_held_out_maps(tmp_path):
    params = SimParams()
    rollout = RolloutSettings(captures_per_episode=4, min_step=10, max_step=60, batch_size=8)
    train_pairs = list(rollout_pairs(procedural_mapset(16, seed=11), params, rollout, seed=0))
    held_out = list(rollout_pairs(procedural_mapset(4, seed=12), params, rollout, seed=1))
    net = PredictorSettings(widths=[8, 16, 32])
    settings = TrainSettings(steps=300, batch_size=16, crop_px=32, eval_interval=300, lr=3e-3)
    coarse = _coarse(train_pairs)
    model = train(coarse, coarse, net, settings, tmp_path, progress=False)["model"]
    scores = score(
        {"predictor": lambda b: predict_free(model, b)},
        [(p.belief, p.world) for p in held_out],
        params.laser_range_cells,
    )
    for prior in ("unknown_free", "nearest_known"):
        assert scores["predictor"]["accuracy"] > scores[prior]["accuracy"] + 0.02
        assert scores["predictor"]["brier"] < scores[prior]["brier"] - 0.05


# ------------------------------------------------------------------ transform
def _transform(**settings) -> MapPredictionTransform:
    torch.manual_seed(0)
    return MapPredictionTransform(MapPredictionSettings(**settings), MapPredictor(TINY_NET))


def test_transform_passes_check_env_specs(maps):
    env = TransformedEnv(GridExplorerEnv(maps, batch_size=2, seed=0), _transform())
    check_env_specs(env)


def test_transform_docstring_example_runs():
    result = doctest.testmod(importlib.import_module("explore.prediction.transform"))
    assert result.attempted > 0 and result.failed == 0


def test_transform_state_lives_in_buffers(maps):
    env = TransformedEnv(GridExplorerEnv(maps, batch_size=2, seed=0), _transform())
    env.reset()
    buffers = dict(env.transform.named_buffers())
    assert {"_image_state", "_counts", "_age"} <= set(buffers)


def _run(env, actions):
    td = env.reset()
    images = [td["predicted_map"].clone()]
    beliefs = [td["belief"].clone()]
    for action in actions:
        td = step_mdp(env.step(td.set("action", action)))
        images.append(td["predicted_map"].clone())
        beliefs.append(td["belief"].clone())
    return images, beliefs


def _actions(num_steps, batch):
    generator = torch.Generator().manual_seed(3)
    return [torch.randint(NUM_ACTIONS, (batch,), generator=generator) for _ in range(num_steps)]


def test_transform_never_reads_the_true_map(maps):
    actions = _actions(12, 2)
    env_a = TransformedEnv(GridExplorerEnv(maps, batch_size=2, seed=4), _transform())
    images_a, beliefs_a = _run(env_a, actions)
    # cells still unknown at the end, far from every known cell: no laser or move reached them
    known = (beliefs_a[-1] != U).float()[:, None]
    near = torch.nn.functional.max_pool2d(known, 2 * 40 + 1, stride=1, padding=40)[:, 0] > 0
    base = GridExplorerEnv(maps, batch_size=2, seed=4)
    env_b = TransformedEnv(base, _transform())
    original_reset = base._reset

    def reset_and_rewrite(tensordict=None, **kwargs):
        out = original_reset(tensordict, **kwargs)
        world = base.world()  # a view of the env's true map
        world[~near] = torch.where(world[~near] == F, W, F).to(torch.uint8)
        return out

    base._reset = reset_and_rewrite
    images_b, beliefs_b = _run(env_b, actions)
    assert (~near).any()
    for a, b in zip(beliefs_a, beliefs_b, strict=True):
        assert torch.equal(a, b)
    for a, b in zip(images_a, images_b, strict=True):
        assert torch.equal(a, b)


def test_refresh_changed_gives_the_same_images_as_always(maps):
    actions = _actions(8, 2)
    always, _ = _run(TransformedEnv(GridExplorerEnv(maps, 2, seed=1), _transform()), actions)
    changed, _ = _run(
        TransformedEnv(GridExplorerEnv(maps, 2, seed=1), _transform(refresh="changed")), actions
    )
    for a, b in zip(always, changed, strict=True):
        torch.testing.assert_close(a, b)


def test_refresh_every_k_steps_keeps_the_image_between_refreshes(maps):
    actions = _actions(6, 2)
    always, beliefs = _run(TransformedEnv(GridExplorerEnv(maps, 2, seed=1), _transform()), actions)
    every3, _ = _run(
        TransformedEnv(GridExplorerEnv(maps, 2, seed=1), _transform(every_k_steps=3)), actions
    )
    for step in range(7):
        expected = always[3 * (step // 3)]
        torch.testing.assert_close(every3[step], expected)
    assert not torch.equal(beliefs[0], beliefs[2])


def test_transform_on_a_bare_tensordict_matches_predict_free(pairs):
    belief = pairs[0].belief[:2, :128, :128].contiguous()
    td = TensorDict({"belief": belief, "pose": torch.zeros(2, 3)}, batch_size=[2])
    transform = _transform(size=32)
    image = transform(td)["predicted_map"]
    cells = predict_free(transform.predictor, belief)
    expected = cells.view(2, 32, 4, 32, 4).mean((2, 4))[:, None]
    torch.testing.assert_close(image, expected)


def test_predictor_settings_refuse_impossible_values():
    with pytest.raises(ValueError, match="norm"):
        PredictorSettings(norm="layer")
    with pytest.raises(ValueError, match="cells_per_pixel"):
        PredictorSettings(cells_per_pixel=16)


def test_transform_settings_refuse_impossible_values():
    with pytest.raises(ValueError, match="refresh"):
        MapPredictionSettings(refresh="sometimes")
    with pytest.raises(ValueError, match="every_k_steps"):
        MapPredictionSettings(every_k_steps=0)


# ------------------------------------------------------------------- configs
@pytest.mark.parametrize("option", ["procedural", "houseexpo"])
def test_config_group_options_compose_into_a_typed_config(option):
    configs = Path(__file__).resolve().parents[1] / "configs"
    with initialize_config_dir(config_dir=str(configs), version_base="1.3"):
        cfg = compose(config_name="predict_train", overrides=[f"prediction={option}"])
    config = config_of(cfg)
    assert isinstance(config, PredictionConfig) and config.name == option
    assert isinstance(config.train, TrainSettings) and config.houses.source == option


def test_config_refuses_a_misspelt_key():
    configs = Path(__file__).resolve().parents[1] / "configs"
    with initialize_config_dir(config_dir=str(configs), version_base="1.3"):
        cfg = compose(config_name="predict_train", overrides=["+prediction.train.stepz=3"])
    with pytest.raises(ConfigKeyError, match="stepz"):
        config_of(cfg)


def test_shipped_weights_load_into_the_default_transform(pairs):
    transform = MapPredictionTransform()
    assert transform.predictor.num_parameters() <= 2_000_000
    belief = pairs[0].belief[:1]
    td = TensorDict({"belief": belief, "pose": torch.zeros(1, 3)}, batch_size=[1])
    image = transform(td)["predicted_map"]
    assert image.shape == (1, 1, 64, 64) and ((image >= 0) & (image <= 1)).all()
