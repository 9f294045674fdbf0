"""The probe bars at load (graspsim.feed_check): a mis-declared network refused or noted, a right one passes.

graspsim's own GG-CNN and GR-ConvNet (shipped, trained on graspsim's renders) stand for any trained network:
declared against their conventions they must be caught; declared right, pass unflagged.  The authors' Cornell
GR-ConvNet in ../shared/external is checked where that folder exists (the repository ships no third-party
weights)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest

from graspsim.config import AttemptConfig
from graspsim.errors import PolicyError
from graspsim.feed_check import bar_probes, judge
from graspsim.policy import PolicyRef, load_policy
from graspsim.policy_check import check_policy, probe_verdict
from graspsim.registry import policy_entry

EXTERNAL = Path(__file__).resolve().parents[2] / "shared" / "external" / "grconvnet-cornell-rgbd-ch16"
AUTHORS_FILE = EXTERNAL / "epoch_17_iou_0.96"
needs_external = pytest.mark.skipif(not AUTHORS_FILE.is_file(), reason=f"the authors' weights are not at {EXTERNAL}")


@pytest.fixture(scope="module")
def config() -> AttemptConfig:
    return AttemptConfig()


@pytest.fixture(scope="module")
def ggcnn() -> Any:
    return load_policy(PolicyRef("ggcnn"))


@pytest.fixture(scope="module")
def grconvnet() -> Any:
    return load_policy(PolicyRef("grconvnet"))


def _declared(policy: Any, **changes: Any) -> Any:
    """The same network with some feed keys declared otherwise, as --policy-arg would declare them."""
    copy = dataclasses.replace  # Feed is frozen: a new one, on a shallow copy of the policy
    other = object.__new__(type(policy))
    other.__dict__.update(policy.__dict__)
    other.feed = copy(policy.feed, **changes)
    other.feed_sources = {**policy.feed_sources, **{key: f"--policy-arg {key}" for key in changes}}
    return other


def test_the_probe_bars_lie_where_they_are_said_to(config: AttemptConfig) -> None:
    for probe in bar_probes(config):
        u, v = (round(c) for c in probe.centre_px)
        assert probe.obs.depth[v, u] < probe.obs.depth[5, 5] - 0.03  # the bar's top, not the desk
        assert -90 < probe.closing_deg <= 90


@pytest.mark.parametrize("name", ["ggcnn", "grconvnet"])
def test_graspsim_s_own_networks_pass_unflagged(name: str, config: AttemptConfig, request: Any) -> None:
    policy = request.getfixturevalue(name)
    assert check_policy(policy, config, name) == []
    verdict = probe_verdict(policy, config, name)  # what check_policy found (cached), with its measurements
    assert verdict.report is not None and verdict.report.on_bar == 8 and verdict.report.angle_error() < 10


@pytest.mark.parametrize("name", ["ggcnn", "grconvnet"])
def test_a_reversed_angle_is_refused_naming_the_setting(name: str, config: AttemptConfig, request: Any) -> None:
    policy = _declared(request.getfixturevalue(name), angle="y-up")
    with pytest.raises(
        PolicyError, match=r"came back at [+-]\d+ deg: the angle direction looks reversed.*set angle=y-down"
    ):
        check_policy(policy, config, name)


def test_an_angle_of_the_jaws_axis_is_refused_as_turned(ggcnn: Any, config: AttemptConfig) -> None:
    with pytest.raises(PolicyError, match=r"the jaws' axis, not their closing direction.*set angle_of=closing"):
        check_policy(_declared(ggcnn, angle_of="jaw-axis"), config, "ggcnn")


def test_a_width_unit_ten_times_off_is_refused_as_another_scale(ggcnn: Any, config: AttemptConfig) -> None:
    with pytest.raises(PolicyError, match=r"as wide as the bars: the network looks fed at another scale"):
        check_policy(_declared(ggcnn, width_unit=1500.0), config, "ggcnn")


def test_a_crop_that_hides_the_bars_is_refused_naming_the_crop_that_shows_them(
    ggcnn: Any, config: AttemptConfig
) -> None:
    hidden = _declared(ggcnn, crop="native", size=96)  # 96 camera pixels around the centre: 0.13 m of desk
    with pytest.raises(PolicyError, match=r"2 of 8 grasps landed on the bars as declared against 8 with crop=object"):
        check_policy(hidden, config, "ggcnn")


def test_the_other_channel_order_is_noted_in_the_header(grconvnet: Any, config: AttemptConfig) -> None:
    notes = check_policy(_declared(grconvnet, channels="depth-first"), config, "grconvnet")
    assert len(notes) == 1 and "channels=rgb-first grasps them better" in notes[0]


def test_an_untrained_network_is_not_judged(config: AttemptConfig) -> None:
    untrained = policy_entry("ggcnn").untrained(seed=0)
    verdict = judge(untrained, config, "ggcnn-untrained")
    assert verdict.refusal == "" and verdict.note == ""
    assert check_policy(untrained, config, "ggcnn-untrained") == []


@pytest.fixture(scope="module")
def authors() -> Any:
    return load_policy(PolicyRef("grconvnet", (("checkpoint", str(AUTHORS_FILE)), ("profile", "grconvnet-cornell"))))


@needs_external
class TestTheAuthorsCornellGRConvNet:
    def test_declared_by_its_profile_it_passes_unflagged(self, authors: Any, config: AttemptConfig) -> None:
        assert check_policy(authors, config, "grconvnet") == []

    def test_graspsim_s_channel_order_is_noted(self, authors: Any, config: AttemptConfig) -> None:
        [note] = check_policy(_declared(authors, channels="rgb-first"), config, "grconvnet")
        assert "channels=depth-first grasps them better" in note

    def test_graspsim_s_angle_direction_is_refused(self, authors: Any, config: AttemptConfig) -> None:
        with pytest.raises(PolicyError, match=r"the angle direction looks reversed.*set angle=y-up"):
            check_policy(_declared(authors, angle="y-down"), config, "grconvnet")

    def test_the_table_crop_is_noted_with_the_scale_it_feeds(self, authors: Any, config: AttemptConfig) -> None:
        [note] = check_policy(_declared(authors, crop="table"), config, "grconvnet")
        assert "overrides profile grconvnet-cornell's crop=object" in note and "mm of desk per pixel" in note
