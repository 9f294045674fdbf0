"""Shared fixtures and helpers: every test module takes what it shares with another from here, never by
importing the other module.

- Rigs are built once per test session (compiling the scene is the slow part).  A Rig has no policy; a test
  that needs one loads it with graspsim.policy.load_policy and runs an attempt with graspsim.protocol.run_attempt.
- Costs are counted, not timed (`work`, `render_passes`): "refused before any work" is no scene compiled and no
  attempt laid out, which holds on a loaded 2-core machine where a wall-clock bound does not.
- Bit-identity is a promise about one machine and one set of library versions (docs/DESIGN.md section 5): a committed
  record made elsewhere is compared as `graspsim check` compares it, and exactness is demanded only where the
  record's machine is this one (`made_here`).
- The repository's physical gate (`gate`, `checked`) and the tiny hand-built dataset (`tiny_dataset`) are used
  by several modules.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import graspsim  # noqa: F401  (sets MUJOCO_GL=egl before mujoco loads)
from graspsim.config import AttemptConfig, SceneConfig
from graspsim.protocol import Rig

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def ec66_rig() -> Rig:
    return Rig(AttemptConfig(scene=SceneConfig(robot="ec66")))


@pytest.fixture(scope="session")
def kinova_rig() -> Rig:
    return Rig(AttemptConfig(scene=SceneConfig(robot="kinova")))


@pytest.fixture
def one_torch_thread():
    """torch on one thread and seed 0 for the test, the thread count restored after: network tests that time
    nothing but must not fight the other jobs of a 2-core machine, and must draw the same weights each run."""
    import torch  # here, not at the top: most tests never import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    yield
    torch.set_num_threads(threads)


# ---- work counted, not timed ------------------------------------------------------------------------------------


@dataclasses.dataclass
class Work:
    """What ran in this process while the test did: MuJoCo scenes compiled (graspsim.scene.scene.Scene, every
    Rig's among them), Rigs built, and scenes laid out (Rig.reset: every attempt starts with one)."""

    scenes: int = 0
    rigs: int = 0
    resets: int = 0

    @property
    def nothing(self) -> bool:
        return self.scenes == self.rigs == self.resets == 0


@pytest.fixture
def work(monkeypatch: pytest.MonkeyPatch) -> Work:
    """Counts the work done in this process until the test ends (`work.nothing`: refused before any)."""
    from graspsim.scene.scene import Scene

    counted = Work()

    def counting(cls: type, method: str, field: str) -> None:
        original = getattr(cls, method)

        def wrapper(self: Any, *args: Any, **kwargs: Any) -> Any:
            setattr(counted, field, getattr(counted, field) + 1)
            return original(self, *args, **kwargs)

        monkeypatch.setattr(cls, method, wrapper)

    counting(Scene, "__init__", "scenes")
    counting(Rig, "__init__", "rigs")
    counting(Rig, "reset", "resets")
    return counted


@pytest.fixture
def render_passes(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """How many times mjr_render draws (the camera calls it through the mujoco module): one per pass."""
    import mujoco

    drawn: list[int] = []
    draw = mujoco.mjr_render
    monkeypatch.setattr(mujoco, "mjr_render", lambda *args: (drawn.append(1), draw(*args))[1])
    return drawn


@dataclasses.dataclass(frozen=True)
class Ran:
    """A command run in this process: its exit code, stdout, and the non-blank lines of its stderr."""

    code: int
    out: str
    err: str

    @property
    def lines(self) -> list[str]:
        return [line for line in self.err.splitlines() if line.strip()]


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> Callable[..., Ran]:
    """`graspsim ARGV` in this process (graspsim.cli.main, argparse's own exits included): what a user's shell
    would show, without an interpreter's start-up.  sys.path is restored afterwards (a policy file's folder is
    left on it by the loader)."""
    from graspsim.cli import main

    monkeypatch.setattr(sys, "path", list(sys.path))

    def run(*argv: str) -> Ran:
        capsys.readouterr()
        try:
            code = main(list(argv))
        except SystemExit as exc:
            code = int(exc.code or 0)
        captured = capsys.readouterr()
        return Ran(code, captured.out, captured.err)

    return run


# ---- committed records: compared as `graspsim check` compares them -------------------------------------------


def _made_here(baseline: str | Path | dict[str, Any]) -> bool:
    from graspsim.studies import check

    data = json.loads(Path(baseline).read_text()) if isinstance(baseline, str | Path) else baseline
    return not check.machine_differences(data["machine"], check.machine())


@pytest.fixture(scope="session")
def made_here() -> Callable[[str | Path | dict[str, Any]], bool]:
    """made_here(baseline): whether a baseline (a path or its JSON) was made on this machine under these
    library versions (graspsim.studies.check.machine_differences finds none).  Only then may a test demand its
    outcomes bit for bit; elsewhere a few may flip (docs/ci.md), and the test asserts what `graspsim check`
    decides."""
    return _made_here


def _run_command(argv: list[str]) -> tuple[int, str]:
    from graspsim.cli import main

    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(argv)
    return code, printed.getvalue()


@pytest.fixture(scope="session")
def run_command() -> Callable[[list[str]], tuple[int, str]]:
    """run_command(argv): graspsim.cli.main(argv) in this process, its exit code and what it printed on stdout
    (redirected, not captured by capsys: a module- or session-scoped fixture may use it too)."""
    return _run_command


@dataclasses.dataclass(frozen=True)
class Gate:
    """This repository's physical gate (docs/ci.md): graspsim/assets/protocols/ci-gate.toml, the baseline
    committed beside it, and the session's folder of kept candidate runs, one per policy name.  The candidate runs
    are made once in the session (`checked`) and reused by tests/test_check.py, tests/test_pytest_plugin.py and
    tests/test_physical_gate.py: a finished run there is re-decided, not re-run."""

    protocol: Path
    baseline: Path
    runs: Path
    degraded: str = f"{REPO / 'tests' / 'degraded_ggcnn.py'}:make_policy"
    # the unchanged network: the gate's own 40 attempts; the degraded one (grasp centres moved 3 cm) loses about
    # half its grasps, and 20 paired attempts show it at p ~ 0.002
    attempts: dict[str, int] = dataclasses.field(default_factory=lambda: {"unchanged": 40, "degraded": 20})
    min_rate: float = 0.7  # the baseline lifts 34 of 40 (85 %); below 70 % the network is broken

    @property
    def policies(self) -> dict[str, str]:
        return {"unchanged": "ggcnn", "degraded": self.degraded}

    @property
    def made_here(self) -> bool:
        """Whether the committed baseline's machine is this one (see the `made_here` fixture)."""
        return _made_here(self.baseline)

    def argv(self, name: str, *extra: str) -> list[str]:
        """`graspsim check` of policies[name] on the gate's first attempts[name] attempts, kept in runs/name."""
        return [
            "check",
            *("--protocol", str(self.protocol), "--policy", self.policies[name], "--baseline", str(self.baseline)),
            *("--attempts", str(self.attempts[name]), "--min-rate", str(self.min_rate)),
            *("--out", str(self.runs / name), "--quiet", *extra),
        ]


@pytest.fixture(scope="session")
def gate(tmp_path_factory: pytest.TempPathFactory) -> Gate:
    from graspsim.paths import PROTOCOLS_DIR

    runs = tmp_path_factory.getbasetemp() / "graspsim-check-runs"
    return Gate(PROTOCOLS_DIR / "ci-gate.toml", REPO / "tests" / "baselines" / "ci-gate-ggcnn.json", runs)


@pytest.fixture(scope="session")
def checked(gate: Gate) -> dict[str, tuple[int, str]]:
    """Both gate policies checked by the command, once in the session: {name: (exit code, explanation)}."""
    return {name: _run_command(gate.argv(name)) for name in gate.policies}


# ---- a tiny hand-built dataset (graspsim evaluate, train, dataset agreement) ------------------------------------

DEG = math.pi / 180
LABEL = {"u": 120.0, "v": 110.0, "angle": 0.0, "width": 60.0, "height": 30.0}  # height = half the width


def _label(**change: float) -> dict[str, float]:
    return {**LABEL, **change}


@dataclasses.dataclass(frozen=True)
class TinyDataset:
    """Nine scenes under two light levels, each scene's prediction chosen so its verdict is known by hand (the
    label itself, 31 degrees off, angles straddling +-90 degrees, IoU 1/3 and 0.2, a raising policy, a scene
    without a positive, a prediction on a negative's rectangle); `write(root)` lays it out with the store's
    writers, as the generator would."""

    size: tuple[int, int] = (240, 320)  # height, width
    K: tuple[tuple[float, ...], ...] = ((500.0, 0.0, 160.0), (0.0, 500.0, 120.0), (0.0, 0.0, 1.0))
    T_world_cam: tuple[tuple[float, ...], ...] = (
        (1.0, 0.0, 0.0, 0.0),
        (0.0, -1.0, 0.0, 0.0),
        (0.0, 0.0, -1.0, 0.7),
        (0.0, 0.0, 0.0, 1.0),
    )
    label: dict[str, float] = dataclasses.field(default_factory=lambda: dict(LABEL))
    targets: dict[int, str] = dataclasses.field(
        default_factory=lambda: {
            0: "box_a",
            1: "box_b",
            2: "box_a",
            3: "box_b",
            4: "box_a",
            5: "box_b",
            6: "box_b",
            7: "box_a",
            8: "box_a",
        }
    )
    image_test: tuple[int, ...] = (0, 1, 2, 3, 4, 7)
    object_test: tuple[str, ...] = ("box_b",)  # object-wise: scenes 1, 3, 5, 6 (scene 8: no test part)
    # scene -> (positive rectangles, negative rectangles, what the policy returns: a rectangle or "raise")
    scenes: dict[int, tuple[list[dict], list[dict], dict | str]] = dataclasses.field(
        default_factory=lambda: {
            0: ([LABEL], [], LABEL),  # the label itself: correct
            1: ([LABEL], [], _label(angle=31 * DEG)),  # 31 degrees off, IoU still high: wrong
            2: ([_label(angle=89 * DEG)], [], _label(angle=-89 * DEG)),  # 2 degrees apart across +-90: correct
            3: ([LABEL], [], _label(u=LABEL["u"] + 40)),  # 40 px along the opening: IoU 20/100 = 0.2, wrong
            4: ([LABEL], [], _label(u=LABEL["u"] + 30)),  # 30 px: IoU 30/90 = 1/3, correct
            5: ([LABEL], [], "raise"),  # the policy fails: wrong, and counted as failed
            6: ([], [LABEL], LABEL),  # no positive label: not scored
            7: ([_label(u=250.0)], [LABEL], LABEL),  # on the negative's rectangle: wrong
            8: ([LABEL], [], LABEL),  # a training scene (both splits): never shown
        }
    )

    @staticmethod
    def label_with(**change: float) -> dict[str, float]:
        return _label(**change)

    @staticmethod
    def depth_of(scene: int) -> float:
        """Each scene's flat depth tells a test policy which scene it sees."""
        return 0.5 + 0.01 * scene

    @property
    def chosen(self) -> dict[int, tuple[float, dict | str]]:
        """scene -> (its depth, what the policy returns there): what a test policy needs to choose."""
        return {scene: (self.depth_of(scene), choice) for scene, (_, _, choice) in self.scenes.items()}

    def _grasp(self, rect: dict[str, float], success: bool, target: str) -> dict:
        return {
            "object_id": target,
            "kind": "antipodal",
            "rectangle": rect,
            "pose": {"position": [0.0, 0.0, 0.02], "yaw": 0.0, "opening_m": 0.05, "surface_z": 0.02},
            "quality": 1.0,
            "success": success,
            "category": "success" if success else "missed",
            "reason": "success" if success else "missed",
        }

    def labels(self, scene: int) -> dict:
        positives, negatives, _ = self.scenes[scene]
        target = self.targets[scene]
        height, width = self.size
        return {
            "scene": scene,
            "seed": 0,
            "layout": "single",
            "target": target,
            "objects": [
                {"object_id": target, "family": "box", "instance": 1 if target == "box_a" else 2, "position": [0, 0, 0]}
            ],
            "camera": {
                "name": "femto_w",
                "width": width,
                "height": height,
                "K": [list(row) for row in self.K],
                "T_world_cam": [list(row) for row in self.T_world_cam],
            },
            "workspace_px": [10.0, 10.0, 310.0, 230.0],
            "grasps": [self._grasp(r, True, target) for r in positives]
            + [self._grasp(r, False, target) for r in negatives],
            **({"rng_seed": 12345, "gain": {"D": 8.0}} if scene == 3 else {}),  # what a generator may keep
        }

    def write(self, root: Path) -> Path:
        """The dataset under root: every scene's images and labels, and a manifest with its splits."""
        from graspsim.dataset.store import FORMAT, write_json, write_scene

        for scene in self.scenes:
            mask = np.zeros(self.size, np.int32)
            mask[100:120, 100:140] = 1 if self.targets[scene] == "box_a" else 2
            rgb = {level: np.full((*self.size, 3), value, np.uint8) for level, value in (("normal", 200), ("D", 10))}
            depth = np.full(self.size, self.depth_of(scene), np.float32)
            write_scene(root, scene, rgb, depth, mask, self.labels(scene))
        manifest = {
            "format": FORMAT,
            "settings": {"seed": 0, "objects": "primitives", "layout": "single", "scenes": len(self.scenes)},
            "config": AttemptConfig().to_dict(),
            "lights": ["normal", "D"],
            "objects": [{"id": "box_a", "family": "box"}, {"id": "box_b", "family": "box"}],
            "split": {
                "image": {"train": [s for s in self.scenes if s not in self.image_test], "test": list(self.image_test)},
                "object": {"train": ["box_a"], "test": list(self.object_test)},
            },
        }
        write_json(root / "manifest.json", manifest)
        return root


@pytest.fixture(scope="session")
def tiny_dataset() -> TinyDataset:
    return TinyDataset()


# ---- a policy that keeps what it is shown ------------------------------------------------------------------------


class Recorder:
    """The oracle, keeping every observation it is given and asking for every extra (and the images of `inputs`,
    where given)."""

    def __init__(self, inputs: str | None = None) -> None:
        from graspsim.policy import PolicyRef, load_policy
        from graspsim.protocol.rig import NEEDS

        self.needs = NEEDS
        if inputs is not None:
            self.inputs = inputs
        self.oracle = load_policy(PolicyRef("oracle"))
        self.seen: list = []

    def predict(self, obs):
        self.seen.append(obs)
        return self.oracle.predict(obs)


@pytest.fixture
def recorder() -> Callable[..., Recorder]:
    """recorder(inputs=None): a fresh Recorder."""
    return Recorder
