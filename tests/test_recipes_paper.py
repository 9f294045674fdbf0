"""The training recipes of LAH-Net, DrGNet, the grid regressor and BCMFN (graspsim_policies.networks.recipes_paper).

Each recipe's loss runs on a hand-built two-sample batch of the training contract: a finite scalar with its
named parts, gradients on the network's parameters, and for the small networks one optimiser step that lowers
the loss.  The inputs the recipes build are compared bit for bit with what the policies feed at inference.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from graspsim import Observation
from graspsim.dataset.targets import grasp_maps
from graspsim.rectangles import GraspRectangle
from graspsim_policies.architectures import ARCHITECTURES
from graspsim_policies.networks import recipes_paper
from graspsim_policies.networks.factories import untrained_network_policy
from graspsim_policies.networks.iat import IATTeacher
from graspsim_policies.target_selection import TargetGraspPolicy

TARGET_INSTANCE = 3
LABELS = {
    "scene": 7,
    "target": "box_red",
    "objects": [
        {"object_id": "mug_blue", "family": "mug", "instance": 1},
        {"object_id": "box_red", "family": "box", "instance": TARGET_INSTANCE},
    ],
}


pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tests/conftest.py


def scene_observation() -> Observation:
    """A 240 x 320 top-down RGB-D capture: a table 0.70 m away, a red box (30 x 30 px, 0.62 m) and a blue mug
    (instance 1) elsewhere, a few missing depth readings, sensor-like noise."""
    rng = np.random.default_rng(5)
    h, w = 240, 320
    depth = np.full((h, w), 0.70, np.float32) + rng.normal(0, 0.001, (h, w)).astype(np.float32)
    rgb = np.clip(rng.normal(120, 6, (h, w, 3)), 0, 255).astype(np.uint8)
    mask = np.zeros((h, w), np.int32)
    box, mug = np.s_[100:130, 140:170], np.s_[40:70, 230:260]
    depth[box], depth[mug] = 0.62, 0.64
    rgb[box] = np.clip(rng.normal((200, 40, 40), 3, (30, 30, 3)), 0, 255).astype(np.uint8)
    rgb[mug] = (40, 40, 200)
    mask[box], mask[mug] = TARGET_INSTANCE, 1
    depth[rng.integers(0, h, 40), rng.integers(0, w, 40)] = 0.0
    K = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])
    T = np.array([[1.0, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 0.7], [0, 0, 0, 1]])
    meta = {
        "target_class": "box",
        "instance_classes": {TARGET_INSTANCE: "box", 1: "mug"},
        "workspace_px": [20, 10, 300, 230],
        "rng_seed": 0,
    }
    return Observation(rgb, depth, K, T, mask=mask, meta=meta)


def map_batch(size: int, channels: int, rgb: bool = True) -> dict:
    """Two samples per the contract: "x", the four maps of one positive rectangle each, "height", "light"."""
    x = torch.randn(2, channels, size, size)
    if rgb:
        x[:, :3] = torch.rand(2, 3, size, size) * torch.tensor([0.2, 0.9]).view(2, 1, 1, 1)  # one dark, one lit
    rects = [
        GraspRectangle(size * 0.4, size * 0.5, 0.3, size * 0.3, size * 0.1),
        GraspRectangle(size * 0.6, size * 0.3, -1.2, 40, 15),
    ]
    maps = torch.from_numpy(np.stack([grasp_maps([r], (size, size)).stack() for r in rects]))
    height = maps[:, 3:4] * 0.4
    return {"x": x, "maps": maps, "height": height, "rectangles": [[r] for r in rects], "light": ["C", "normal"]}


def trained_parameters(recipe) -> list[torch.nn.Parameter]:
    return [*recipe.module.parameters(), *(p for m in recipe.trainable.values() for p in m.parameters())]


def check_loss(recipe, batch: dict, parts: set[str]) -> dict:
    """The loss is a finite scalar with the named parts, and every network parameter receives a gradient."""
    out = recipe.loss(batch)
    assert set(out) == {"loss", *parts}
    assert out["loss"].dim() == 0 and torch.isfinite(out["loss"])
    assert all(torch.isfinite(v).all() for v in out.values())
    out["loss"].backward()
    missing = [n for n, p in recipe.module.named_parameters() if p.requires_grad and p.grad is None]
    assert not missing, f"no gradient reaches {missing[:5]}"
    assert sum(float(p.grad.abs().sum()) for p in recipe.module.parameters()) > 0
    return out


def step_lowers_loss(recipe, batch: dict) -> tuple[float, float]:
    optimiser = recipe.optimiser(trained_parameters(recipe))
    optimiser.zero_grad()
    before = recipe.loss(batch)["loss"]
    before.backward()
    optimiser.step()
    with torch.no_grad():
        after = recipe.loss(batch)["loss"]
    return float(before.detach()), float(after)


# ---- LAH-Net -----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def lahnet_recipe():
    torch.manual_seed(0)
    return recipes_paper.lahnet_recipe(ARCHITECTURES["lahnet"], "rgbd", "lahnet")


@pytest.mark.slow  # LAHNet forward and backward
def test_lahnet_loss_has_eq7_parts_and_its_alphas_are_trained_and_saved(lahnet_recipe):
    recipe = lahnet_recipe
    assert recipe.input_size == 224 and recipe.batch_size == 8 and recipe.needs == {"maps"}
    out = check_loss(recipe, map_batch(224, 4), {"gd", "le", "alpha_gd", "alpha_le"})
    criterion = recipe.trainable["loss_state_dict"]
    assert {"log_alpha_gd", "log_alpha_le"} == set(criterion.state_dict())
    assert criterion.log_alpha_gd.grad is not None and criterion.log_alpha_le.grad is not None
    # Eq. (7) at alpha = 1: L_gd / 2 + L_le / 2
    assert float(out["loss"].detach()) == pytest.approx(0.5 * float(out["gd"]) + 0.5 * float(out["le"]), rel=1e-5)
    teacher = recipe.stages[0].module
    assert all(p.grad is None for p in teacher.parameters()), "the frozen teacher must take no gradient"


@pytest.mark.slow  # LAHNet forward and backward
def test_lahnet_one_adam_step_lowers_the_loss(lahnet_recipe):
    before, after = step_lowers_loss(lahnet_recipe, map_batch(224, 4))
    assert after < before


@pytest.mark.slow  # LAHNet forward and backward
def test_lahnet_distils_from_its_teacher_stage(lahnet_recipe):
    """The loss's teacher is the stage-0 module itself: changing that module changes L_le."""
    recipe, batch = lahnet_recipe, map_batch(224, 4)
    stage = recipe.stages[0]
    assert isinstance(stage.module, IATTeacher) and stage.needs == {"reference"} and stage.input_kind == "rgb"
    with torch.no_grad():
        le = float(recipe.loss(batch)["le"])
        stage.module.global_net.gamma_base.fill_(2.0)
        assert float(recipe.loss(batch)["le"]) != pytest.approx(le, rel=1e-3)
        stage.module.global_net.gamma_base.fill_(1.0)


def test_the_teacher_stage_learns_to_brighten_a_pair():
    stage = recipes_paper.iat_teacher_recipe()
    size = stage.input_size
    reference = torch.rand(2, 3, size, size) * 0.8
    batch = {"x": reference * 0.25, "reference": reference, "light": ["C", "D"]}
    optimiser = stage.optimiser(list(stage.module.parameters()))
    losses = []
    for _ in range(4):
        optimiser.zero_grad()
        out = stage.loss(batch)
        assert set(out) == {"loss", "l1"}
        out["loss"].backward()
        optimiser.step()
        losses.append(float(out["l1"]))
    assert losses[-1] < losses[0] and all(b < a for a, b in zip(losses, losses[1:], strict=False))


@pytest.mark.parametrize("kind", ["rgbd", "rgb"])
def test_lahnet_input_is_what_its_policy_feeds_at_inference(kind):
    obs = scene_observation()
    policy = untrained_network_policy(ARCHITECTURES["lahnet"], kind, "lahnet")
    x, crop = policy.network_input(obs)
    recipe = recipes_paper.lahnet_recipe(ARCHITECTURES["lahnet"], kind, "lahnet")
    sample = recipe.input_fn(obs, crop, LABELS)
    assert sample.dtype == np.float32 and sample.shape == tuple(x.shape[1:])
    assert np.array_equal(sample, x[0].numpy())
    assert sample[:3].min() >= 0.0 and sample[:3].mean() > 0.3  # RGB uncentred, as the illumination gate needs


# ---- DrGNet ------------------------------------------------------------------------------------------------


@pytest.mark.slow  # DrGNet forward and backward
def test_drgnet_loss_is_mse_on_five_maps_and_one_step_lowers_it():
    recipe = recipes_paper.drgnet_recipe(ARCHITECTURES["drgnet"], "rgbd", "drgnet")
    assert recipe.needs == {"maps", "height"} and recipe.input_size == 300 and not recipe.trainable
    batch = map_batch(300, 2, rgb=False)
    out = check_loss(recipe, batch, {"q", "cos", "sin", "width", "height"})
    assert float(out["loss"].detach()) == pytest.approx(
        sum(float(out[k]) for k in ("q", "cos", "sin", "width", "height"))
    )
    before, after = step_lowers_loss(recipe, batch)
    assert after < before


def test_drgnet_input_is_bit_for_bit_what_the_target_policy_feeds():
    """With the renderer's mask the policy isolates the box; the recipe, told the box by the stored instance
    mask, must give DrGNet the same tensor."""
    obs = scene_observation()
    recipe = recipes_paper.drgnet_recipe(ARCHITECTURES["drgnet"], "rgbd", "drgnet")
    policy = TargetGraspPolicy(recipe.module, oracle_mask=True, input_size=recipe.input_size)
    prepared = policy.prepare(obs)
    assert np.array_equal(prepared.selection.target_mask, obs.mask == TARGET_INSTANCE)
    sample = recipe.input_fn(obs, prepared.crop, LABELS)
    assert sample.dtype == np.float32 and sample.shape == (2, 300, 300)
    assert np.array_equal(sample, prepared.x[0].numpy())
    # the mug (instance 1) is masked out: the same input as a scene without it
    assert np.array_equal(sample, recipe.input_fn(obs, prepared.crop, {"labels": LABELS}))


def test_drgnet_input_names_a_target_it_cannot_find():
    obs = scene_observation()
    crop = (
        TargetGraspPolicy(
            recipes_paper.drgnet_recipe(ARCHITECTURES["drgnet"], "rgbd", "drgnet").module, oracle_mask=True
        )
        .prepare(obs)
        .crop
    )
    hidden = {**LABELS, "objects": [{**LABELS["objects"][1], "instance": 9}]}
    with pytest.raises(ValueError, match="box_red.*not in view"):
        recipes_paper.drgnet_input(obs, crop, hidden)
    with pytest.raises(ValueError, match="not among its objects"):
        recipes_paper.drgnet_input(obs, crop, {**LABELS, "target": "pen"})


def test_drgnet_refuses_a_crop_its_target_left_and_learns_only_the_targets_grasps():
    """An augmentation that moves the box out of the crop gives a ValueError (the trainer then redraws); the
    positives it learns in clutter are the target's alone (its neighbour is masked out of its input)."""
    from graspsim.map_adapter import Crop

    obs = scene_observation()
    with pytest.raises(ValueError, match="box_red.*outside the crop"):
        recipes_paper.drgnet_input(obs, Crop(0, 0, 90, 300), LABELS)  # the box spans rows 100-130
    keep = recipes_paper.drgnet_input.grasp_filter
    assert keep({"object_id": "box_red", "success": True}, LABELS)
    assert not keep({"object_id": "mug_blue", "success": True}, LABELS)


# ---- grid regressor and BCMFN (too large to train here: one step checks the recipe) ------------------------


def test_grid_targets_put_each_rectangle_in_its_32_px_block():
    rect = GraspRectangle(50.0, 100.0, 0.3, 40.0, 20.0)
    grid = recipes_paper.grid_targets([[rect], []], 224)
    assert grid.shape == (2, 7, 7, 7)
    assert grid[0, 1].sum() == 1 and grid[0, 1, 3, 1] == 1 and grid[1, 1].sum() == 0
    assert grid[0, 2:, 3, 1].tolist() == pytest.approx([18 / 32, 4 / 32, 40 / 224, 20 / 224, 0.3], rel=1e-6)


@pytest.mark.slow  # 48.4 M parameters: about 7 s on one core
def test_grid_regressor_welsch_loss_and_sgd():
    recipe = recipes_paper.mmfusion_recipe(ARCHITECTURES["mmfusion"], "rgbd", "mmfusion")
    assert recipe.needs == {"rectangles"} and recipe.checkpoint_extras() == {
        "adapter_args": {"w_max": 224.0, "h_max": 224.0}
    }
    out = check_loss(recipe, map_batch(224, 4), {"classification", "regression"})
    assert float(out["regression"]) > 0 and float(out["classification"]) > 0
    optimiser = recipe.optimiser(trained_parameters(recipe))
    assert isinstance(optimiser, torch.optim.SGD) and optimiser.defaults["momentum"] == 0.9


@pytest.mark.slow  # 39.6 M parameters: about 5 s on one core
def test_bcmfn_smooth_l1_loss():
    recipe = recipes_paper.bcmfn_recipe(ARCHITECTURES["bcmfn"], "rgbd", "bcmfn")
    assert recipe.batch_size == 16 and recipe.needs == {"maps"}
    check_loss(recipe, map_batch(224, 4), {"q", "cos", "sin", "width"})


def test_bcmfn_schedule_warms_up_then_halves_every_ten_epochs_and_survives_a_resume():
    weight = torch.nn.Parameter(torch.zeros(3))
    optimiser = recipes_paper.WarmupStepAdamW([weight], lr=1e-4, steps_per_epoch=4)
    lrs = []
    for _ in range(44):
        weight.grad = torch.ones(3)
        optimiser.step()
        lrs.append(optimiser.param_groups[0]["lr"])
    assert lrs[:4] == pytest.approx([2.5e-5, 5e-5, 7.5e-5, 1e-4])
    assert lrs[4:40] == pytest.approx([1e-4] * 36) and lrs[40:44] == pytest.approx([5e-5] * 4)
    resumed = recipes_paper.WarmupStepAdamW([weight], lr=1e-4, steps_per_epoch=4)
    resumed.load_state_dict(optimiser.state_dict())
    weight.grad = torch.ones(3)
    resumed.step()
    assert resumed.param_groups[0]["scheduled_steps"] == 45 and resumed.param_groups[0]["lr"] == pytest.approx(5e-5)
    assert math.isclose(recipes_paper.WarmupStepAdamW.lr_at(resumed.param_groups[0], 80), 2.5e-5)
    with pytest.raises(ValueError, match="steps_per_epoch"):
        recipes_paper.WarmupStepAdamW([weight], steps_per_epoch=0)


def test_the_trainer_may_set_bcmfn_epoch_length():
    weight = torch.nn.Parameter(torch.zeros(1))
    optimiser = recipes_paper.WarmupStepAdamW([weight], lr=1e-4)
    assert optimiser.param_groups[0]["steps_per_epoch"] == recipes_paper.BCMFN_JACQUARD_STEPS_PER_EPOCH
    optimiser.set_steps_per_epoch(2)
    assert optimiser.param_groups[0]["lr"] == pytest.approx(5e-5)  # step 0 of a 2-step warm-up
    assert recipes_paper.WarmupStepAdamW.lr_at(optimiser.param_groups[0], 20) == pytest.approx(5e-5)


# ---- registration and checkpoints --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("policy", "function"),
    [
        ("lahnet", "lahnet_recipe"),
        ("drgnet", "drgnet_recipe"),
        ("mmfusion", "mmfusion_recipe"),
        ("bcmfn", "bcmfn_recipe"),
    ],
)
def test_each_policy_is_trained_by_its_paper_recipe(policy, function):
    from graspsim_policies.networks.recipes import RECIPES

    assert RECIPES[ARCHITECTURES[policy].name] is getattr(recipes_paper, function)


def test_a_trained_drgnet_loads_without_its_segmenter_under_oracle_mask(tmp_path):
    """The recipe trains DrGNet alone: its checkpoint runs with --oracle-mask and says what is missing without."""
    from graspsim.errors import PolicyError
    from graspsim.registry import policy_entry

    recipe = recipes_paper.drgnet_recipe(ARCHITECTURES["drgnet"], "rgbd", "drgnet")
    path = tmp_path / "drgnet.pt"
    payload = {
        "arch": "drgnet",
        "input": "rgbd",
        "size": 300,
        "crop": "table",
        "state_dict": recipe.module.state_dict(),
    }
    torch.save(payload, path)
    policy = policy_entry("drgnet").make(checkpoint=str(path), oracle_mask=True)
    prediction = policy.predict(scene_observation())[0]
    assert 140 <= prediction.u < 170 and 100 <= prediction.v < 130  # on the box: DrGNet decodes on the target
    with pytest.raises(PolicyError, match="no segmenter.*--oracle-mask"):
        policy_entry("drgnet").make(checkpoint=str(path))


def test_a_trained_lahnet_checkpoint_with_its_loss_state_loads_as_the_policy(tmp_path, lahnet_recipe):
    from graspsim.registry import policy_entry

    path = tmp_path / "lahnet.pt"
    payload = {
        "arch": "lahnet",
        "input": "rgbd",
        "size": 224,
        "state_dict": lahnet_recipe.module.state_dict(),
        "loss_state_dict": lahnet_recipe.trainable["loss_state_dict"].state_dict(),
    }
    torch.save(payload, path)
    policy = policy_entry("lahnet").make(checkpoint=str(path))
    assert policy.centre_rgb is False and policy.module.student is not None
