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

from explore.config import validate_train_config
from explore.contract import FREE, NUM_ACTIONS, OCCUPIED, UNKNOWN
from explore.envs import GridExplorerEnv
from explore.maps import procedural_mapset
from explore.pipeline import make_env
from explore.prediction import (
    MapPredictionSettings,
    MapPredictionTransform,
    MapPredictor,
    PredictorSettings,
    predict_free,
)
from explore.prediction.__main__ import config_of
from explore.prediction.dataset import CoarsePairs
from explore.prediction.encoding import input_features, pad_grid, pixel_counts, target_free
from explore.prediction.houses import HouseSettings, split_ids
from explore.prediction.model import fold_batch_norm
from explore.prediction.rollouts import RolloutSettings, rollout_pairs
from explore.prediction.scoring import PRIORS, ScoreSums, score, scored_cells
from explore.prediction.stages import PredictionConfig
from explore.prediction.training import TrainSettings, train, validation_loss
from explore.sim import SimParams
from explore.sim.frontier import frontier_mask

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
    assert {"_image_state", "_counts", "_steps"} <= set(buffers)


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


def _count_predicted_rows(transform: MapPredictionTransform) -> list[int]:
    """The number of rows of each call of the transform's prediction, as they happen."""
    calls = []
    predict = transform._predict

    def recorded(belief, counts):
        calls.append(belief.shape[0])
        return predict(belief, counts)

    transform._predict = recorded
    return calls


@pytest.mark.parametrize("refresh", ["always", "changed"])
def test_refresh_every_k_steps_refreshes_each_row_once_in_k_steps_in_turn(maps, refresh):
    batch, k, steps = 5, 3, 7
    actions = _actions(steps, batch)
    always, beliefs = _run(
        TransformedEnv(GridExplorerEnv(maps, batch, seed=1), _transform()), actions
    )
    transform = _transform(every_k_steps=k, refresh=refresh)
    calls = _count_predicted_rows(transform)
    staggered, _ = _run(TransformedEnv(GridExplorerEnv(maps, batch, seed=1), transform), actions)
    for step in range(steps + 1):
        for row in range(batch):
            # its last turn: the latest step t <= step with t % k == row % k, else the reset
            turns = [t for t in range(1, step + 1) if t % k == row % k]
            last = turns[-1] if turns else 0
            torch.testing.assert_close(staggered[step][row], always[last][row])
    # the reset predicts every row, then each step the rows whose turn it is (changed: of them,
    # those whose belief changed)
    due = [len(range(t % k, batch, k)) for t in range(1, steps + 1)]
    if refresh == "always":
        assert calls == [batch, *due]
    else:
        assert calls[0] == batch and sum(calls[1:]) <= sum(due)
    assert not torch.equal(beliefs[1], beliefs[3])


def test_a_reset_row_is_predicted_at_once(maps):
    batch = 3
    transform = _transform(every_k_steps=5)
    env = TransformedEnv(GridExplorerEnv(maps, batch, seed=2), transform)
    td = env.reset()
    for action in _actions(4, batch):
        td = step_mdp(env.step(td.set("action", action)))
    before = td["predicted_map"].clone()
    flags = torch.tensor([[False], [True], [False]])
    td = env.reset(td.set("_reset", flags))
    fresh = transform.forward(td.select("belief", "pose").clone())["predicted_map"]
    torch.testing.assert_close(td["predicted_map"][1], fresh[1])
    assert not torch.equal(before[1], td["predicted_map"][1])
    assert torch.equal(before[[0, 2]], td["predicted_map"][[0, 2]])


def _random_batch_norm_net() -> MapPredictor:
    """A small predictor whose BatchNorms hold trained-like statistics and affine weights."""
    torch.manual_seed(1)
    model = MapPredictor(PredictorSettings(widths=[4, 8, 16]))
    for layer in model.modules():
        if isinstance(layer, torch.nn.BatchNorm2d):
            layer.running_mean.uniform_(-1, 1)
            layer.running_var.uniform_(0.2, 3)
            layer.weight.data.uniform_(0.5, 2)
            layer.bias.data.uniform_(-1, 1)
    return model.eval()


def test_folding_batch_norm_keeps_the_logits(pairs):
    model = _random_batch_norm_net()
    folded = fold_batch_norm(model)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())  # a copy
    counts = pixel_counts(pairs[0].belief, 4, model.stride)
    features = input_features(counts, 4).contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        torch.testing.assert_close(folded(features), model(features), rtol=1e-4, atol=1e-5)


def test_pixel_counts_equal_the_sum_over_each_pixels_cells(pairs):
    belief = pairs[0].belief[:, :90, :75].contiguous()
    for c in (3, 4):
        padded = pad_grid(belief, c, 2)
        num, height, width = padded.shape
        layers = (padded == F, padded == W, frontier_mask(padded))
        expected = torch.stack(
            [m.view(num, height // c, c, width // c, c).sum((2, 4)) for m in layers], 1
        )
        assert torch.equal(pixel_counts(belief, c, 2), expected.to(torch.uint8))


@pytest.mark.parametrize("crop", [(128, 128), (120, 100)])
def test_transform_on_a_bare_tensordict_matches_predict_free(pairs, crop):
    # predict_free of the network as trained, centred on the canvas, averaged per pixel
    belief = pairs[0].belief[:2, : crop[0], : crop[1]].contiguous()
    td = TensorDict({"belief": belief, "pose": torch.zeros(2, 3)}, batch_size=[2])
    model = _random_batch_norm_net()
    image = MapPredictionTransform(MapPredictionSettings(size=32), model)(td)["predicted_map"]
    cells = predict_free(model, belief)
    scale = -(-max(crop) // 32)
    top, left = (scale * 32 - crop[0]) // 2, (scale * 32 - crop[1]) // 2
    canvas = torch.nn.functional.pad(
        cells, (left, scale * 32 - crop[1] - left, top, scale * 32 - crop[0] - top)
    )
    expected = canvas.view(2, 32, scale, 32, scale).mean((2, 4))[:, None]
    torch.testing.assert_close(image, expected)


def test_map_prediction_composes_into_the_training_env_through_the_config(maps):
    configs = Path(__file__).resolve().parents[1] / "configs"
    overrides = ["env.num_envs=2", "env.map_prediction.enabled=true"]
    with initialize_config_dir(config_dir=str(configs), version_base="1.3"):
        cfg = compose(config_name="train", overrides=overrides)
        plain = compose(config_name="train", overrides=overrides[:1])
    validate_train_config(cfg)
    env = make_env(cfg.env, maps, seed=0)
    check_env_specs(env)
    transforms = [t for t in env.transform if isinstance(t, MapPredictionTransform)]
    assert len(transforms) == 1 and transforms[0].settings == MapPredictionSettings()
    td = env.reset()
    assert td["predicted_map"].shape == (2, 1, 64, 64)
    observation = make_env(plain.env, maps, seed=0).observation_spec["observation"]
    assert env.observation_spec["observation"] == observation  # not observed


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
