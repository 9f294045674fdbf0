"""DrGNet, the FPN segmenter and the target-selection pipeline of seed paper 003 (sec. II, Algorithm 1)."""

import math

import numpy as np
import pytest
import torch
from scipy import ndimage

from graspsim.grasp import WIDTH_UNIT_PX
from graspsim.sensors.observation import Observation
from graspsim_policies.instance_isolation import TargetConfig, cluster_points, isolate_instance, kmeans
from graspsim_policies.networks.drgnet import (
    CRPLW,
    FULW,
    RCULW,
    DrGNet,
    SeparableConv,
    SpatialSE,
    multi_scale,
    scaled_sizes,
)
from graspsim_policies.networks.fpn_seg import IMAGENET_MEAN, IMAGENET_STD, FPNSegmenter
from graspsim_policies.target_selection import (
    TargetGraspPolicy,
    background_depth,
    decode_on_target,
    masked_images,
    network_input,
    oracle_class_mask,
    sample_nearest,
    segment,
    segmenter_class_mask,
)

torch.set_num_threads(1)

K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
TABLE_M, BOX_M, MUG_M = 0.70, 0.65, 0.62
H, W = 480, 640


def _grads_finite(module: torch.nn.Module) -> bool:
    return all(p.grad is not None and bool(torch.isfinite(p.grad).all()) for p in module.parameters())


# ---- DrGNet -----------------------------------------------------------------------------------------------


def test_encoder_kernels_strides_and_channels_are_the_papers():
    net = DrGNet()
    layers = list(net.encoder)
    assert len(layers) == 7  # F_1..F_7
    assert [m.depthwise.kernel_size[0] for m in layers] == [5, 5, 5, 5, 5, 5, 5]
    assert [m.depthwise.stride[0] for m in layers] == [3, 2, 2, 1, 1, 1, 1]
    assert [m.pointwise.out_channels for m in layers] == [32] * 7
    # depthwise separable: a per-channel k x k convolution, then a 1x1 one
    assert all(m.depthwise.groups == m.depthwise.in_channels and m.pointwise.kernel_size == (1, 1) for m in layers)
    assert layers[0].depthwise.in_channels == 2  # depth + grayscale
    # the eighth kernel: the 3x3 convolutions on the inputs at 1/3, 1/6, 1/12
    assert [m.depthwise.kernel_size[0] for m in net.input_convs] == [3, 3, 3]
    assert [m.depthwise.stride[0] for m in net.input_convs] == [1, 1, 1]


@pytest.mark.parametrize("size, sides", [(224, [75, 38, 19, 19, 19, 19, 19]), (300, [100, 50, 25, 25, 25, 25, 25])])
def test_feature_maps_are_at_one_third_one_sixth_one_twelfth(size, sides):
    features = DrGNet().encode(torch.zeros(1, 2, size, size))
    assert [tuple(f.shape) for f in features] == [(1, 32, s, s) for s in sides]


def test_multi_scale_inputs_sizes_and_area_averages():
    assert scaled_sizes(224, 224) == ((224, 224), (75, 75), (38, 38), (19, 19))
    assert scaled_sizes(300, 300) == ((300, 300), (100, 100), (50, 50), (25, 25))
    assert scaled_sizes(300, 240) == ((300, 240), (100, 80), (50, 40), (25, 20))
    x = torch.arange(2 * 300 * 300, dtype=torch.float32).reshape(1, 2, 300, 300)
    scaled = multi_scale(x)
    assert [tuple(s.shape) for s in scaled] == [(1, 2, 300, 300), (1, 2, 100, 100), (1, 2, 50, 50), (1, 2, 25, 25)]
    assert scaled[0] is x
    # at 300 px every scale divides evenly: a pixel is the mean of its 3x3, 6x6, 12x12 block
    assert scaled[1][0, 1, 4, 7].item() == pytest.approx(x[0, 1, 12:15, 21:24].mean().item())
    assert scaled[2][0, 0, 2, 3].item() == pytest.approx(x[0, 0, 12:18, 18:24].mean().item())
    assert scaled[3][0, 0, 24, 24].item() == pytest.approx(x[0, 0, 288:300, 288:300].mean().item())


def test_decoder_has_four_sse_blocks_and_the_refinenet_lw_modules():
    net = DrGNet()
    kinds = [type(m) for m in net.modules()]
    assert kinds.count(SpatialSE) == 4
    assert kinds.count(FULW) == 3
    assert kinds.count(CRPLW) == 4
    assert kinds.count(RCULW) == 8
    assert kinds.count(SeparableConv) == 10  # seven encoder layers, three input convolutions


def test_parameter_count_by_hand():
    # encoder F_1: depthwise 2*25 + bn 2*2 + pointwise 2*32 + bn 2*32 = 182; F_2..F_7: 800 + 64 + 1024 + 64 each
    encoder = 182 + 6 * 1952
    inputs = 3 * (2 * 9 + 4 + 2 * 32 + 64)  # the 3x3 separable convolutions on the scaled inputs
    chain = 2 * (32 * 32 + 32 * 32 * 9) + 4 * 32 * 32 + (32 + 1)  # RCU-LW x2, CRP-LW (4 stages), sSE
    fusions = 3 * 2 * 32 * 32
    heads = 5 * (32 * 9 + 1)
    expected = encoder + inputs + 4 * chain + fusions + heads
    assert expected == 118_369
    assert sum(p.numel() for p in DrGNet().parameters()) == expected


def test_sse_weights_each_pixel_by_a_sigmoid_of_a_1x1_convolution():
    sse = SpatialSE(2)
    with torch.no_grad():
        sse.conv.weight[:] = torch.tensor([1.0, -2.0]).reshape(1, 2, 1, 1)
        sse.conv.bias[:] = 0.5
    u = torch.tensor([[[[1.0, 0.0]], [[0.0, 1.0]]]])  # two pixels: (1, 0) and (0, 1)
    s1, s2 = 1 / (1 + math.exp(-1.5)), 1 / (1 + math.exp(1.5))
    expected = torch.tensor([[[[s1, 0.0]], [[0.0, s2]]]])
    assert torch.allclose(sse(u), expected)


def test_fusion_upsamples_by_nearest_neighbour():
    fu = FULW(1)
    with torch.no_grad():
        fu.conv_deep.weight.fill_(1.0)
        fu.conv_skip.weight.fill_(2.0)
    deep = torch.tensor([[[[1.0, 2.0], [3.0, 4.0]]]])
    skip = torch.zeros(1, 1, 4, 4)
    skip[0, 0, 0, 0] = 1.0
    out = fu(deep, skip)
    expected = torch.tensor([[1, 1, 2, 2], [1, 1, 2, 2], [3, 3, 4, 4], [3, 3, 4, 4]], dtype=torch.float32)
    expected[0, 0] += 2.0
    assert torch.equal(out[0, 0], expected)
    assert torch.equal(fu(deep, torch.zeros(1, 1, 2, 2)), deep)  # same scale: no upsampling


def test_drgnet_forward_backward_batch_of_two_at_224():
    torch.manual_seed(0)
    net = DrGNet()
    outputs = net(torch.randn(2, 2, 224, 224))
    assert len(outputs) == 5  # q, cos 2θ, sin 2θ, width, height
    assert all(tuple(o.shape) == (2, 1, 224, 224) for o in outputs)
    sum(o.square().mean() for o in outputs).backward()
    assert _grads_finite(net)
    assert net.encoder[0].depthwise.weight.grad.abs().sum() > 0


def test_heads_map_to_the_documented_order():
    net = DrGNet()
    with torch.no_grad():
        for i, head in enumerate((net.pos_output, net.cos_output, net.sin_output, net.width_output, net.height_output)):
            head.weight.zero_()
            head.bias.fill_(float(i))
    with torch.no_grad():
        outputs = net(torch.zeros(1, 2, 48, 48))
    assert [float(o.mean()) for o in outputs] == [0.0, 1.0, 2.0, 3.0, 4.0]


# ---- FPN segmenter ----------------------------------------------------------------------------------------


@pytest.mark.slow  # ResNet-50 FPN forward and backward at 224
def test_fpn_resnet50_forward_backward_batch_of_two_at_224():
    torch.manual_seed(0)
    seg = FPNSegmenter(num_classes=5)
    # torchvision's resnet50 has 25,557,032 parameters, 2,049,000 of them in its 1000-way classifier
    assert sum(p.numel() for p in seg.encoder.parameters()) == 25_557_032 - 2_049_000
    pyramid = seg.pyramid(torch.zeros(1, 3, 224, 224))
    assert [tuple(p.shape) for p in pyramid] == [(1, 256, s, s) for s in (56, 28, 14, 7)]
    logits = seg(torch.randn(2, 3, 224, 224))
    assert tuple(logits.shape) == (2, 5, 224, 224)
    torch.nn.functional.cross_entropy(logits, torch.randint(0, 5, (2, 224, 224))).backward()
    assert _grads_finite(seg)


def test_fpn_keeps_any_input_size_and_checks_its_arguments():
    seg = FPNSegmenter(num_classes=3, backbone="resnet18").eval()
    assert tuple(seg(torch.zeros(1, 3, 101, 133)).shape) == (1, 3, 101, 133)
    with pytest.raises(ValueError, match="backbone"):
        FPNSegmenter(3, backbone="vgg16")
    with pytest.raises(ValueError, match="background"):
        FPNSegmenter(1)


# ---- target selection on a synthetic scene ----------------------------------------------------------------

BOX_A = (290, 220, 60, 40)  # u0, v0, width, height in pixels: near the principal point, so nearest the camera
BOX_B_BESIDE = (350, 220, 60, 40)  # touching A along its 40 px side
BOX_B_BELOW = (290, 260, 60, 40)  # touching A along its 60 px side


def _scene(boxes, target="box", with_mug=True, seed=7):
    depth = np.full((H, W), TABLE_M, np.float32)
    mask = np.zeros((H, W), np.int32)
    rgb = np.full((H, W, 3), 120, np.uint8)
    classes = {}
    for i, (u0, v0, w, h) in enumerate(boxes, start=1):
        depth[v0 : v0 + h, u0 : u0 + w] = BOX_M
        mask[v0 : v0 + h, u0 : u0 + w] = i
        rgb[v0 : v0 + h, u0 : u0 + w] = (200, 60 * i, 40)
        classes[i] = "box"
    if with_mug:
        vv, uu = np.mgrid[:H, :W]
        disc = (uu - 150) ** 2 + (vv - 350) ** 2 <= 30**2  # nearer the camera than the boxes, but not a box
        depth[disc], mask[disc], rgb[disc] = MUG_M, len(boxes) + 1, (40, 40, 220)
        classes[len(boxes) + 1] = "mug"
    meta = {"workspace_px": [40, 20, 600, 460], "rng_seed": seed, "instance_classes": classes}
    if target is not None:
        meta["target_class"] = target
    return Observation(rgb=rgb, depth=depth, K=K, T_world_cam=np.eye(4), mask=mask, meta=meta)


def _box_mask(box):
    u0, v0, w, h = box
    m = np.zeros((H, W), bool)
    m[v0 : v0 + h, u0 : u0 + w] = True
    return m


def test_gripper_size_prior():
    prior = TargetConfig().max_area_m2
    assert prior == pytest.approx(0.085**2)  # 72.25 cm^2
    # one 60x40 px box at 0.65 m with f = 500 px is 0.078 x 0.052 m: 40.56 cm^2, two touching are 81.12 cm^2
    one_box = (60 * BOX_M / 500) * (40 * BOX_M / 500)
    assert one_box == pytest.approx(40.56e-4) and one_box < prior < 2 * one_box
    assert prior > 0.12 * 0.04  # graspsim's long 120 x 40 mm primitive box stays one object


def test_kmeans_separates_two_blobs():
    rng = np.random.default_rng(0)
    points = np.concatenate([rng.normal(0, 0.01, (300, 3)), rng.normal(0, 0.01, (200, 3)) + [0.3, 0, 0]])
    centres, labels = kmeans(points, 2, np.random.default_rng(1), max_points=150)
    first = labels[0]
    assert np.all(labels[:300] == first) and np.all(labels[300:] == 1 - first)
    assert np.allclose(sorted(centres[:, 0]), [0.0, 0.3], atol=0.005)


def test_class_mask_is_the_union_of_the_class_instances():
    obs = _scene([BOX_A, BOX_B_BESIDE])
    m = oracle_class_mask(obs, "box")
    assert m.sum() == 2 * 60 * 40
    assert np.array_equal(m, _box_mask(BOX_A) | _box_mask(BOX_B_BESIDE))
    assert oracle_class_mask(obs, "banana").sum() == 0


@pytest.mark.parametrize("other", [BOX_B_BESIDE, BOX_B_BELOW])
def test_kmeans_isolates_one_of_two_touching_boxes(other):
    obs = _scene([BOX_A, other])
    class_mask = oracle_class_mask(obs, "box")  # one blob: the instance ids are not used for the split
    sel = isolate_instance(obs, class_mask, np.random.default_rng(7))
    assert sel.k == 2
    a = _box_mask(BOX_A)
    assert not (sel.target_mask & ~a).any()  # within box A alone, none of the other
    assert (sel.target_mask & a).sum() >= 0.9 * a.sum()  # and most of it
    assert set(np.unique(sel.labels[class_mask])) == {0, 1}
    assert np.all(sel.labels[~class_mask] == -1)
    # cluster 0 is the nearer the camera (at the origin): box A's centroid, (319.5 - 320, 239.5 - 240) px off axis
    dist = np.linalg.norm(sel.centroids, axis=1)
    assert dist[0] < dist[1]
    assert sel.centroids[0] == pytest.approx([-0.5 / 500 * BOX_M, -0.5 / 500 * BOX_M, BOX_M], abs=2e-3)


def test_a_lone_box_stays_one_cluster_and_missing_depth_joins_it():
    obs = _scene([BOX_A])
    obs.depth[230:235, 300:305] = 0.0  # no reading on part of the box
    sel = isolate_instance(obs, oracle_class_mask(obs, "box"), np.random.default_rng(0))
    assert sel.k == 1
    assert np.array_equal(sel.target_mask, _box_mask(BOX_A))


def test_specks_are_dropped_before_clustering():
    obs = _scene([BOX_A])
    noisy = _box_mask(BOX_A)
    noisy[100:103, 500:503] = True  # 9 stray pixels, nearer the image centre than nothing: only noise
    sel = isolate_instance(obs, noisy, np.random.default_rng(0))
    assert np.array_equal(sel.target_mask, _box_mask(BOX_A))


@pytest.mark.parametrize("length, k", [(0.08, 1), (0.24, 2), (0.30, 3)])
def test_cluster_count_grows_until_every_cluster_is_graspable(length, k):
    # a uniform 6 cm wide strip: 0.24 m shows 144 cm^2, two halves of 72 cm^2 fit the 72.25 cm^2 prior;
    # 0.30 m shows 180 cm^2, halves of 90 do not, thirds of 60 do; K-means cuts a uniform strip into equal parts
    x, y = np.meshgrid(np.arange(0.0025, length, 0.005), np.arange(0.0025, 0.06, 0.005))
    points = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    areas = np.full(len(points), 0.005**2)
    centres, labels = cluster_points(points, areas, np.random.default_rng(3))
    assert len(centres) == k
    assert np.allclose(sorted(centres[:, 0]), [(i + 0.5) * length / k for i in range(k)], atol=1e-3)
    assert np.bincount(labels).tolist() == [len(points) // k] * k


def test_objects_apart_in_one_cluster_become_separate_candidates():
    pen_a, pen_b = (200, 150, 100, 10), (200, 300, 100, 10)  # two thin 100x10 px boxes, 150 px apart
    obs = _scene([pen_a, pen_b], with_mug=False)
    sel = isolate_instance(obs, oracle_class_mask(obs, "box"), np.random.default_rng(0))
    assert sel.k == 2  # together they show 2 x 16.9 cm^2, one cluster, but two pieces
    assert np.array_equal(sel.target_mask, _box_mask(pen_b))  # its centre row 304.5 is nearer the axis (240)


def test_masked_inputs_are_g_o_and_d_o_outside_the_instance():
    obs = _scene([BOX_A, BOX_B_BESIDE])
    target = isolate_instance(obs, oracle_class_mask(obs, "box"), np.random.default_rng(7)).target_mask
    assert background_depth(obs, target) == pytest.approx(TABLE_M)  # the table around it
    gray, depth = masked_images(obs, target)
    assert np.all(gray[~target] == 0.0)
    assert np.all(depth[~target] == np.float32(TABLE_M))
    assert np.all(depth[target] == np.float32(BOX_M))
    r, g, b = 200, 60, 40  # box A's colour; OpenCV's gray is 0.299 R + 0.587 G + 0.114 B
    assert gray[target] == pytest.approx(round(0.299 * r + 0.587 * g + 0.114 * b) / 255.0, abs=1 / 255)
    gray2, depth2 = masked_images(obs, target, g_o=0.5, d_o=1.0)
    assert np.all(gray2[~target] == 0.5) and np.all(depth2[~target] == 1.0)


def test_network_input_is_depth_then_grayscale():
    obs = _scene([BOX_A, BOX_B_BESIDE])
    policy = TargetGraspPolicy(DrGNet(), oracle_mask=True, input_size=300)
    prepared = policy.prepare(obs)
    assert tuple(prepared.x.shape) == (1, 2, 300, 300)
    # the table crop: side 480 (the image height caps the 561 px workspace), u0 = 320 - 239.5 rounded
    crop = prepared.crop
    assert (crop.u0, crop.v0, crop.side) == (80, 0, 480)
    depth_in, gray_in = prepared.x[0, 0].numpy(), prepared.x[0, 1].numpy()
    # box A (60x40 px) at 300/480 of its size: 37.5 x 25 network pixels; grasp centres keep off a 2-pixel rim
    inner = prepared.on_target
    assert abs(int(inner.sum()) - (37.5 - 4) * (25 - 4)) < 60
    on = sample_nearest(prepared.selection.target_mask, crop)
    assert abs(int(on.sum()) - 37.5 * 25) < 80 and not (inner & ~on).any()
    assert depth_in[on].max() < depth_in[~on].min()  # the object is nearer than d_o
    assert np.ptp(depth_in[on]) == 0.0 and np.ptp(depth_in[~on]) == 0.0  # the box's top; d_o everywhere else
    away = ~ndimage.binary_dilation(on, iterations=2)  # area resampling blends gray along the edge
    assert np.ptp(gray_in[away]) < 1e-6 and abs(float(gray_in.mean())) < 1e-6  # g_o everywhere else; centred
    assert gray_in[away].max() < gray_in[on].min()  # black g_o is darker than box A (gray 100 / 255)
    assert np.array_equal(network_input(*masked_images(obs, prepared.selection.target_mask), crop), prepared.x)


def test_decoding_keeps_the_centre_on_the_target():
    size = 64
    q = np.zeros((size, size))
    q[10, 10], q[40, 50] = 1.0, 0.6  # the stronger peak is off the target
    on = np.zeros((size, size), bool)
    on[35:46, 45:56] = True
    angle = 0.4
    cos2, sin2 = np.full_like(q, math.cos(2 * angle)), np.full_like(q, math.sin(2 * angle))
    width, height = np.full_like(q, 30 / WIDTH_UNIT_PX), np.full_like(q, 12 / WIDTH_UNIT_PX)
    (g,) = decode_on_target(q, cos2, sin2, width, height, on)
    assert (g.row, g.col) == (40, 50)
    assert g.angle == pytest.approx(angle)
    assert g.width_px == pytest.approx(30.0) and g.height_px == pytest.approx(12.0)


def test_policy_grasps_the_chosen_box():
    obs = _scene([BOX_A, BOX_B_BESIDE])
    torch.manual_seed(0)
    policy = TargetGraspPolicy(DrGNet(), oracle_mask=True, top_k=3)
    assert policy.needs == frozenset({"rgb", "depth", "target_class", "mask"}) and policy.input_size == 300
    assert policy.name == "drgnet"
    preds = policy.predict(obs)
    assert 1 <= len(preds) <= 3
    box_a = _box_mask(BOX_A)
    for p in preds:
        assert box_a[round(p.v), round(p.u)]  # the centre's pixel is box A's
        assert -math.pi / 2 < p.angle <= math.pi / 2
        assert p.height is not None and p.height >= 0
    assert [p.u for p in policy.predict(obs)] == [p.u for p in preds]  # deterministic


def test_policy_errors():
    policy = TargetGraspPolicy(DrGNet(), oracle_mask=True)
    with pytest.raises(ValueError, match="target_class"):
        policy.predict(_scene([BOX_A], target=None))
    with pytest.raises(ValueError, match="no pixel of the target class 'banana'"):
        policy.predict(_scene([BOX_A], target="banana"))
    with pytest.raises(ValueError, match="segmenter"):
        TargetGraspPolicy(DrGNet())


class _ColourSegmenter(torch.nn.Module):
    """A fake segmenter that knows the synthetic scene's colours: red is a box (1), blue a mug (2)."""

    def forward(self, x):
        mean, std = torch.tensor(IMAGENET_MEAN).reshape(1, 3, 1, 1), torch.tensor(IMAGENET_STD).reshape(1, 3, 1, 1)
        rgb = x * std + mean
        box = (rgb[:, 0] > 0.6).float()
        mug = ((rgb[:, 2] > 0.6) & (rgb[:, 0] < 0.3)).float()
        return torch.stack([0.5 * torch.ones_like(box), box, mug], dim=1)


def test_segmenter_path_finds_the_class_by_its_index():
    obs = _scene([BOX_A, BOX_B_BESIDE])
    classes = ("background", "box", "mug")
    labels = np.zeros((H, W), np.int64)
    labels[oracle_class_mask(obs, "box")] = 1
    labels[oracle_class_mask(obs, "mug")] = 2
    seg = _ColourSegmenter()
    assert np.array_equal(segment(seg, obs), labels)
    assert np.array_equal(segmenter_class_mask(seg, obs, "mug", classes), labels == 2)
    cropped = segment(seg, obs, size=240)  # the table crop at half size, pasted back
    assert (cropped[:, :80] == 0).all() and (cropped[:, 560:] == 0).all()
    assert abs(int((cropped == 1).sum()) - 4800) < 200
    with pytest.raises(ValueError, match="not one the segmenter knows"):
        segmenter_class_mask(seg, obs, "banana", classes)
    policy = TargetGraspPolicy(DrGNet(), segmenter=seg, classes=classes)
    assert policy.needs == frozenset({"rgb", "depth", "target_class"})
    (pred,) = policy.predict(obs)
    assert _box_mask(BOX_A)[round(pred.v), round(pred.u)]
    with pytest.raises(ValueError, match="background"):
        TargetGraspPolicy(DrGNet(), segmenter=seg, classes=("box", "mug"))
