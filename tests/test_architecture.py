"""The shape of the house: graspsim never imports policies, policies use only graspsim's public API, every import
goes down the layers of LAYERS (docs/DESIGN.md section 2), no module imports another in a circle, no module uses
another's underscore names, `import graspsim` stays light, no function in graspsim/ is over 60 lines and no module
over 500, and the whole policy registry holds."""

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


# ---- layers, circles, private names, module size ----------------------------------------------------------

# graspsim's layers, lowest first: a module imports from its own layer or a lower one (module names, longest
# prefix wins).  `commands` is the command layer: nothing below it imports it.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (
        "base",
        (
            "graspsim.errors", "graspsim.paths", "graspsim.atomic", "graspsim.provenance", "graspsim.validate",
            "graspsim.time_limit", "graspsim.records", "graspsim.feeding", "graspsim.progress",
        ),
    ),
    (
        "physics",
        (
            "graspsim.config", "graspsim.world", "graspsim.robots", "graspsim.scene", "graspsim.sensors",
            "graspsim.grasp", "graspsim.rectangles", "graspsim.scoring", "graspsim.control",
        ),
    ),
    (
        "policies",
        (
            "graspsim", "graspsim.registry", "graspsim.policy", "graspsim.policy_folder", "graspsim.policy_check",
            "graspsim.feed_check", "graspsim.map_adapter", "graspsim.published", "graspsim.checkpoint",
            "graspsim.toolkit", "graspsim.onnx_network",
        ),
    ),
    ("report", ("graspsim.report",)),
    ("protocol", ("graspsim.protocol",)),
    ("studies", ("graspsim.studies", "graspsim.dataset", "graspsim.training", "graspsim.api", "graspsim.gym_env")),
    ("commands", ("graspsim.commands", "graspsim.cli", "graspsim.__main__", "graspsim.pytest_plugin")),
)
MAX_MODULE_LINES = 500


def _module_names() -> dict[str, Path]:
    """Every module of graspsim/ and graspsim_policies/ by its dotted name (a package by its own name)."""
    names = {}
    for root in (GRASPSIM_DIR, POLICIES_DIR):
        for path in sorted(root.rglob("*.py")):
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            names[".".join(parts)] = path
    return names


def _import_edges(names: dict[str, Path]) -> dict[str, set[tuple[str, int]]]:
    """module -> {(imported module, line)}: every import at any depth, TYPE_CHECKING ones too; `from P import m`
    is an import of the module P.m where m is one, and a relative import is resolved."""
    edges: dict[str, set[tuple[str, int]]] = {}
    for name, path in names.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found = edges.setdefault(name, set())
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                    base = f"{up}.{base}" if base else up
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in names else base for a in node.names]
            else:
                continue
            for target in targets:
                while target and target not in names:
                    target = target.rpartition(".")[0]
                if target and target != name:
                    found.add((target, node.lineno))
    return edges


def _layer(module: str) -> int:
    best, layer = -1, -1
    for index, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, layer = len(prefix), index
    return layer


def _circles(edges: dict[str, set[tuple[str, int]]]) -> list[list[str]]:
    """The import graph's strongly connected components of more than one module (Tarjan's algorithm)."""
    order: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    circles: list[list[str]] = []

    def visit(module: str) -> None:
        order[module] = low[module] = len(order)
        stack.append(module)
        for target, _ in edges.get(module, ()):
            if target not in order:
                visit(target)
                low[module] = min(low[module], low[target])
            elif target in stack:
                low[module] = min(low[module], order[target])
        if low[module] == order[module]:
            component = []
            while True:
                member = stack.pop()
                component.append(member)
                if member == module:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for module in sorted(edges):
        if module not in order:
            visit(module)
    return circles


def test_every_module_has_a_layer():
    unplaced = [name for name in _module_names() if name.startswith("graspsim.") and _layer(name) < 0]
    assert not unplaced, f"add these to LAYERS (and DESIGN's layout): {unplaced}"


def test_imports_go_down_the_layers():
    names = _module_names()
    upward = [
        f"{names[module].relative_to(REPO)}:{line} ({LAYERS[_layer(module)][0]}) imports {target} "
        f"({LAYERS[_layer(target)][0]})"
        for module, targets in _import_edges(names).items()
        if _top(module) == "graspsim"
        for target, line in sorted(targets)
        if _top(target) == "graspsim" and _layer(target) > _layer(module)
    ]
    assert not upward, "\n".join(upward)


def test_no_import_circle():
    """Counting the imports inside functions and under TYPE_CHECKING: a circle that only a late import keeps
    from failing is still one."""
    circles = _circles(_import_edges(_module_names()))
    assert not circles, "\n".join(" <-> ".join(c) for c in circles)


def test_the_circle_finder_finds_a_circle():
    edges = {"a": {("b", 1)}, "b": {("c", 1)}, "c": {("a", 1)}, "d": {("a", 1)}}
    assert _circles(edges) == [["a", "b", "c"]]
    assert _layer("graspsim.commands.run") == len(LAYERS) - 1 and _layer("graspsim.grasp") == 1


def _private_uses(tree: ast.Module, own: str, names: dict[str, Path]) -> Iterator[tuple[int, str]]:
    """(line, what) for each underscore name this module takes from another of ours: `from m import _x`, or
    `m._x` where m is a module of ours it imported."""
    modules: dict[str, str] = {}  # local name -> module
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and _top(node.module) in ("graspsim", "graspsim_policies"):
            for alias in node.names:
                full = f"{node.module}.{alias.name}"
                if full in names:
                    modules[alias.asname or alias.name] = full
                elif alias.name.startswith("_") and not alias.name.startswith("__") and node.module != own:
                    yield node.lineno, f"from {node.module} import {alias.name}"
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.asname and alias.name in names:
                    modules[alias.asname] = alias.name
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in modules):
            continue
        if node.attr.startswith("_") and not node.attr.startswith("__") and modules[node.value.id] != own:
            yield node.lineno, f"{modules[node.value.id]}.{node.attr}"


def test_no_module_uses_another_modules_underscore_names():
    """A leading underscore means private: a name another module needs is public."""
    names = _module_names()
    offenders = [
        f"{path.relative_to(REPO)}:{line} uses {what}"
        for own, path in names.items()
        for line, what in _private_uses(ast.parse(path.read_text()), own, names)
    ]
    assert not offenders, "\n".join(offenders)


def test_the_private_name_finder_sees_both_forms():
    tree = ast.parse("from graspsim.report.summary import _hidden\nfrom graspsim import cli\ncli._flag(1)\n")
    uses = [what for _, what in _private_uses(tree, "graspsim.other", _module_names())]
    assert uses == ["from graspsim.report.summary import _hidden", "graspsim.cli._flag"]


def test_no_module_is_over_500_lines():
    long = [
        f"{path.relative_to(REPO)} is {n} lines"
        for path in _module_names().values()
        if (n := len(path.read_text().splitlines())) > MAX_MODULE_LINES
    ]
    assert not long, "\n".join(long)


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

    from graspsim_policies.networks import build

    devices = set()
    numel = build.learned_parameters

    def spy(module: torch.nn.Module) -> int:
        devices.update(p.device.type for p in module.parameters())
        return numel(module)

    monkeypatch.setattr(build, "learned_parameters", spy)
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
