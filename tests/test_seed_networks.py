"""The seed papers' networks as built-in policies: registry, adapters, checkpoints, a real observation each.

The architectures themselves are pinned in tests/test_net_*.py; here each one goes through the path a run
takes: the registry entry, its adapter on a rendered observation, and loading from a checkpoint.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from graspsim.errors import PolicyError
from graspsim.grasp import GraspPrediction
from graspsim.map_adapter import prepare_input
from graspsim.policy import PolicyRef, load_policy
from graspsim.registry import registered_policies
from graspsim.sensors.observation import Light
from graspsim_policies.architectures import ARCHITECTURES
from graspsim_policies.networks.build import build_network, build_segmenter
from graspsim_policies.networks.factories import untrained_policy

HMISR = "Grasp Detection with Hierarchical Multi-Scale Feature Fusion and Inverted Shuffle Residual"
SEED_NETWORKS = {
    "hmisr": (HMISR, "rgbd"),
    "hmisr-rgb": (HMISR, "rgb"),
    "hmisr-depth": (HMISR, "depth"),
    "bcmfn": ("Bilateral Cross-Modal Fusion Network for Robot Grasp Detection", "rgbd"),
    "mmfusion": ("Robust Robot Grasp Detection in Multimodal Fusion", "rgbd"),
    "drgnet": ("A Grasping CNN with Image Segmentation for Mobile Manipulating Robot", "rgbd"),
    "lahnet": ("LAH-Net: A Low-Light Aware Hybrid Network for Robotic Manipulation", "rgbd"),
}


@pytest.mark.parametrize("name", sorted(SEED_NETWORKS))
def test_each_seed_network_is_registered_with_its_paper(name):
    title, inputs = SEED_NETWORKS[name]
    entry = registered_policies()[name]
    assert entry.paper is not None and entry.paper.title == title and entry.inputs == inputs
    if name == "drgnet" and entry.checkpoint_present():  # shipped without its segmenter: the renderer's mask
        with pytest.raises(PolicyError, match="no segmenter.*--oracle-mask"):
            load_policy(PolicyRef(name))
        assert callable(load_policy(PolicyRef(name, (("oracle_mask", True),))).predict)
    elif entry.checkpoint_present():  # a shipped checkpoint: the network runs as it is
        assert callable(load_policy(PolicyRef(name)).predict)
    else:
        with pytest.raises(PolicyError, match="checkpoint"):
            load_policy(PolicyRef(name))


def test_drgnet_counts_its_segmenter_too():
    entry = registered_policies()["drgnet"]
    parts = entry.parameter_parts()
    assert set(parts) == {"grasp_net", "segmenter"}
    assert parts["grasp_net"] == sum(p.numel() for p in build_network(ARCHITECTURES["drgnet"], "rgbd").parameters())
    assert parts["segmenter"] == sum(p.numel() for p in build_segmenter().parameters())
    assert entry.parameter_count() == parts["grasp_net"] + parts["segmenter"]


@pytest.fixture(scope="module")
def observation(ec66_rig):
    """Attempt (0, 0) with the instance mask and, for DrGNet, the class to grasp: the family of its target."""
    obs = ec66_rig.observe(0, 0, frozenset({"mask", "target_class"}))
    assert obs.meta["target_class"] == ec66_rig.scene.target.family
    return obs


@pytest.mark.parametrize("name", ["hmisr", "hmisr-depth", "bcmfn", "mmfusion", "drgnet", "lahnet"])
def test_every_seed_network_predicts_on_a_rendered_observation(name, observation):
    torch.set_num_threads(1)
    policy = untrained_policy(name, oracle_mask=name == "drgnet", top_k=3)
    predictions = policy.predict(observation)
    assert 1 <= len(predictions) <= 3
    for p in predictions:
        assert isinstance(p, GraspPrediction)
        assert 0 <= p.u < observation.width and 0 <= p.v < observation.height
        assert -np.pi / 2 <= p.angle <= np.pi / 2 and np.isfinite(p.width) and p.width >= 0
    if name == "drgnet":  # the grasp centre is on an object of the class it was told
        instance = int(observation.mask[int(round(predictions[0].v)), int(round(predictions[0].u))])
        assert observation.meta["instance_classes"].get(instance) == observation.meta["target_class"]
    qualities = [p.quality for p in predictions]
    assert qualities == sorted(qualities, reverse=True)


def test_the_oracle_mask_is_only_for_target_class_networks():
    with pytest.raises(PolicyError, match="oracle-mask"):
        untrained_policy("hmisr", oracle_mask=True)


def _load(name: str, path) -> object:
    return load_policy(PolicyRef(name, (("checkpoint", str(path)),)))


def test_checkpoints_load_into_their_adapters(tmp_path):
    torch.manual_seed(1)
    net = build_network(ARCHITECTURES["hmisr"], "depth")
    path = tmp_path / "hmisr-depth.pt"
    torch.save({"arch": "hmisr", "input": "depth", "size": 224, "state_dict": net.state_dict()}, path)
    policy = _load("hmisr-depth", path)
    assert policy.input_kind == "depth" and policy.input_size == 224
    loaded = dict(policy.module.state_dict())
    assert all(torch.equal(loaded[k], v) for k, v in net.state_dict().items())

    grasp_net, segmenter = build_network(ARCHITECTURES["drgnet"], "rgbd"), build_segmenter()
    path = tmp_path / "drgnet.pt"
    torch.save({"arch": "drgnet", "input": "rgbd", "state_dict": grasp_net.state_dict()}, path)
    with pytest.raises(PolicyError, match="no segmenter"):
        _load("drgnet", path)
    oracle = load_policy(PolicyRef("drgnet", (("checkpoint", str(path)), ("oracle_mask", True))))
    assert oracle.segmenter is None
    torch.save(
        {
            "arch": "drgnet",
            "input": "rgbd",
            "state_dict": grasp_net.state_dict(),
            "segmenter_state_dict": segmenter.state_dict(),
        },
        path,
    )
    policy = _load("drgnet", path)
    assert policy.segmenter is not None and "mask" not in policy.needs and "target_class" in policy.needs


def test_a_checkpoint_of_another_network_is_refused(tmp_path):
    """The registry row says what the policy sees: a depth row cannot run an RGB-D checkpoint."""
    net = build_network(ARCHITECTURES["hmisr"], "rgbd")
    path = tmp_path / "hmisr.pt"
    torch.save({"arch": "hmisr", "input": "rgbd", "state_dict": net.state_dict()}, path)
    with pytest.raises(PolicyError, match="hmisr network for rgbd input; the policy is hmisr on depth"):
        _load("hmisr-depth", path)
    with pytest.raises(PolicyError, match="bcmfn"):
        _load("bcmfn", path)


def test_lahnet_sees_the_light_through_the_adapter(ec66_rig):
    """The map adapter gives LAH-Net uncentred RGB, so its illumination gate opens in the dark only."""
    policy = untrained_policy("lahnet")
    assert policy.centre_rgb is False
    gates = {}
    for level in ("normal", "D"):
        obs = ec66_rig.observe(0, 0, light=Light(level, 1.0))  # the rig's own light is restored after
        x, _ = prepare_input(obs, "rgbd", 224, policy.centre_rgb)
        with torch.no_grad():
            gates[level] = bool(policy.module.forward_train(x)["gate"][0])
    assert gates == {"normal": False, "D": True}
