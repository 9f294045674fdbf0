"""The shape of the house: graspsim never imports policies, policies use only graspsim's public API, `import
graspsim` stays light, no function in graspsim/ is over 60 lines, and the whole policy registry holds."""

from __future__ import annotations

import ast
import importlib
import importlib.metadata
import json
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest

import graspsim
from graspsim.errors import PolicyError
from graspsim.paths import WEIGHTS_DIR
from graspsim.registry import ENTRY_POINT_GROUP, registered_policies

REPO = Path(__file__).resolve().parents[1]
GRASPSIM_DIR = REPO / "graspsim"
POLICIES_DIR = REPO / "graspsim_policies"
# graspsim modules a policy may import: the package itself (names in __all__), and the public modules for
# policy writers
PUBLIC_MODULES = {
    "graspsim.checkpoint",
    "graspsim.errors",
    "graspsim.feeding",
    "graspsim.map_adapter",
    "graspsim.published",
    "graspsim.registry",
    "graspsim.toolkit",
}
MAX_FUNCTION_LINES = 60


def _modules(root: Path) -> Iterator[tuple[Path, ast.Module]]:
    for path in sorted(root.rglob("*.py")):
        yield path, ast.parse(path.read_text(), filename=str(path))


def _imports(tree: ast.Module) -> Iterator[tuple[int, str, tuple[str, ...]]]:
    """(line, module, imported names) of every import, at any depth (also inside functions); a relative
    import is reported as '.'."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, ()
        elif isinstance(node, ast.ImportFrom):
            module = "." if node.level else (node.module or "")
            yield node.lineno, module, tuple(alias.name for alias in node.names)
        elif isinstance(node, ast.Call) and _imported_by_name(node):
            yield node.lineno, node.args[0].value, ()


def _imported_by_name(call: ast.Call) -> bool:
    """importlib.import_module("x") or __import__("x") with a literal name."""
    function = getattr(call.func, "attr", getattr(call.func, "id", ""))
    literal = bool(call.args) and isinstance(call.args[0], ast.Constant) and isinstance(call.args[0].value, str)
    return function in ("import_module", "__import__") and literal


def _top(module: str) -> str:
    return module.split(".")[0]


def test_no_graspsim_module_imports_policies():
    offenders = [
        f"{path.relative_to(REPO)}:{line} imports {module}"
        for path, tree in _modules(GRASPSIM_DIR)
        for line, module, _ in _imports(tree)
        if _top(module) == "graspsim_policies"
    ]
    assert not offenders, "\n".join(offenders)


def test_policies_import_only_the_public_graspsim_api():
    offenders = []
    for path, tree in _modules(POLICIES_DIR):
        for line, module, names in _imports(tree):
            where = f"{path.relative_to(REPO)}:{line}"
            if module == "graspsim":
                private = [n for n in names if n not in graspsim.__all__]
                if private or not names:
                    offenders.append(f"{where}: from graspsim import {', '.join(private) or '(module)'}")
            elif _top(module) == "graspsim" and module not in PUBLIC_MODULES:
                offenders.append(f"{where}: {module} is not public API")
    assert not offenders, "\n".join(offenders)


def test_the_architecture_test_sees_a_private_import():
    """The import checks above would catch the imports they forbid."""
    tree = ast.parse("from graspsim.grasp import robust_depth\ndef f():\n    import graspsim_policies.baselines\n")
    found = {module for _, module, _ in _imports(tree)}
    assert found == {"graspsim.grasp", "graspsim_policies.baselines"}
    assert "graspsim.grasp" not in PUBLIC_MODULES


def test_import_graspsim_loads_neither_torch_nor_mujoco():
    code = (
        "import sys, json, graspsim\n"
        "tops = ('torch', 'mujoco', 'graspsim_policies');"
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in tops)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert json.loads(out.stdout) == []


def test_no_function_in_graspsim_is_over_60_lines():
    long = []
    for path, tree in _modules(GRASPSIM_DIR):
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                first = min([node.lineno, *(d.lineno for d in node.decorator_list)])
                lines = node.end_lineno - first + 1
                if lines > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(REPO)}:{node.lineno} {node.name}() is {lines} lines")
    assert not long, "\n".join(long)


# ---- the policy registry ------------------------------------------------------------------------------------

PARAMETERS = {
    "ggcnn": 62_420,
    "ggcnn2": 66_676,
    "grconvnet": 1_900_900,
    "hmisr": 1_089_604,
    "hmisr-rgb": 1_088_128,
    "hmisr-depth": 1_089_856,
    "bcmfn": 39_569_718,
    "mmfusion": 48_391_303,
    "drgnet": 26_394_297,
    "lahnet": 6_843_872,
}


def test_the_builtin_entry_point_is_installed():
    points = {e.name: e.value for e in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}
    assert points.get("builtin") == "graspsim_policies.registry:entries"
    assert {"oracle", "random", "heuristic", *PARAMETERS} <= set(registered_policies())


def test_every_entry_cites_a_paper_or_is_a_baseline():
    for entry in registered_policies().values():
        assert entry.baseline or (entry.paper is not None and entry.paper.title), entry.name
        assert entry.baseline == (not entry.needs_checkpoint), entry.name
        if entry.paper is not None:
            assert "seed" not in entry.paper.citation().lower() and "/" not in entry.paper.citation(), entry.name


@pytest.mark.parametrize("name", sorted(PARAMETERS))
def test_parameter_counts_equal_the_published_ones(name):
    assert registered_policies()[name].parameter_count() == PARAMETERS[name]


def test_drgnet_counts_its_segmenter():
    parts = registered_policies()["drgnet"].parameter_parts()
    assert parts == {"grasp_net": 118_369, "segmenter": PARAMETERS["drgnet"] - 118_369}


def test_parameters_are_counted_on_the_meta_device(monkeypatch):
    """Counting builds every module on torch's meta device: shapes only, no weights allocated."""
    import torch

    from graspsim_policies.networks import factories

    devices = set()
    numel = factories._numel

    def spy(module: torch.nn.Module) -> int:
        devices.update(p.device.type for p in module.parameters())
        return numel(module)

    monkeypatch.setattr(factories, "_numel", spy)
    for entry in registered_policies().values():
        entry.parameter_parts()
    assert devices == {"meta"}


@pytest.mark.parametrize("name", sorted(n for n, e in registered_policies().items() if e.needs_checkpoint))
def test_every_network_refuses_to_run_without_its_checkpoint(name, tmp_path):
    entry = registered_policies()[name]
    assert entry.checkpoint == WEIGHTS_DIR / f"{name}.pt"
    missing = tmp_path / f"{name}.pt"
    with pytest.raises(PolicyError, match="checkpoint") as caught:
        entry.make(checkpoint=str(missing))
    assert str(missing) in str(caught.value)
    if not entry.checkpoint_present():
        with pytest.raises(PolicyError, match=str(entry.checkpoint)):
            entry.make()


# ---- a third party registers its policies the same way ------------------------------------------------------


def _install_fake_package(root: Path, target: str) -> None:
    """A package `thirdparty_nets` with an entry point `thirdparty = TARGET` in the graspsim.policies group,
    installed as a dist-info directory on sys.path (what pip would write)."""
    (root / "thirdparty_nets").mkdir()
    (root / "thirdparty_nets" / "__init__.py").write_text(
        textwrap.dedent(
            """
            from graspsim import GraspPrediction, Paper, PolicyEntry


            class Centre:
                def predict(self, obs):
                    return GraspPrediction(obs.width / 2, obs.height / 2, 0.0, 40.0)


            def entries():
                paper = Paper("A Network of Our Own", ("Doe",), "ICRA", 2031)
                return [PolicyEntry("thirdparty-centre", Centre, "none", "the image centre", paper=paper)]
            """
        )
    )
    info = root / "thirdparty_nets-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: thirdparty-nets\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\nthirdparty = {target}\n")


@pytest.fixture
def third_party(tmp_path: Path) -> Iterator[Path]:
    sys.path.insert(0, str(tmp_path))
    importlib.invalidate_caches()
    try:
        yield tmp_path
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("thirdparty_nets", None)
        importlib.invalidate_caches()
        registered_policies(refresh=True)


def test_a_third_party_entry_point_is_listed_and_loads(third_party, capsys):
    from graspsim.cli import main
    from graspsim.policy import PolicyRef, load_policy

    _install_fake_package(third_party, "thirdparty_nets:entries")
    registered_policies(refresh=True)
    assert main(["policies", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["thirdparty-centre"]["paper"] == 'Doe: "A Network of Our Own", ICRA 2031'
    assert "oracle" in rows
    assert type(load_policy(PolicyRef("thirdparty-centre"))).__name__ == "Centre"


def test_a_broken_entry_point_is_a_clear_policy_error(third_party, capsys):
    from graspsim.cli import main

    _install_fake_package(third_party, "thirdparty_nets.missing:entries")
    with pytest.raises(PolicyError, match="entry point 'thirdparty'.*thirdparty_nets.missing:entries"):
        registered_policies(refresh=True)
    assert main(["policies"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "thirdparty" in err[0] and "Traceback" not in err[0]
