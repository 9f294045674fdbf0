"""Property-based fuzzing of the two files a user writes, protocols and object sets (issue 27): whatever the
file holds, loading it (and, for a protocol, building every cell's config against its object set) either
succeeds or ends in a graspsim error whose message is one line that names the file and holds no raw control
character; never another exception, never a hang.

Besides the drawn cases, every config field is given every odd value once (SWEEP_CASES files), and each
finding the fuzzer made is kept as a file of its own with the sentence it now ends in.

The documents are the shipped protocols (graspsim/assets/protocols) and the primitives object set, mutated:
keys dropped, unknown or known-but-absent keys added, values replaced by values of other kinds (huge and
negative numbers, nan, infinities, -0.0, 1e300, empty, long and odd unicode text, lists, nested tables,
booleans, dates, the names of other registries' entries) and numbers moved around their bounds; then written
back with tomli_w.  Raw garbage (bytes, text, a shipped file cut or spliced, pathological TOML) is fuzzed as
a file too.  Loading only: no Rig is built, no scene compiled, no run directory made; CoACD is replaced by the
convex hull, so a family that decomposes costs milliseconds.  Deterministic (derandomize, no database).
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import json
import math
import tomllib
import unicodedata
from collections.abc import Callable
from datetime import UTC, date, time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from graspsim.config import SECTIONS, AttemptConfig
from graspsim.errors import GraspsimError
from graspsim.paths import OBJECT_SETS_DIR
from graspsim.protocol.protocol_file import load_protocol, protocol_files
from graspsim.scene.lights import LIGHT_LEVELS
from graspsim.scene.objects import FAMILIES, available_sets, load_object_set
from graspsim.sensors.perturb import PERTURBATIONS

# cases per property (five properties, 1,500 drawn files): the file takes about 10 s on a quiet 2-core machine, 20 s
# on a loaded one (each case is a load, no Rig)
FUZZ_EXAMPLES = 200
FUZZ = settings(
    max_examples=FUZZ_EXAMPLES,
    derandomize=True,
    database=None,
    deadline=5000,  # ms: a case this slow is a hang (the slowest seen take tens of milliseconds)
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.large_base_example],
)

SHIPPED_PROTOCOLS = {path.stem: tomllib.loads(path.read_text()) for path in protocol_files()}
PRIMITIVES = tomllib.loads((OBJECT_SETS_DIR / "primitives.toml").read_text())
_HOUSEHOLD = {o["id"]: o for o in tomllib.loads((OBJECT_SETS_DIR / "household30.toml").read_text())["objects"]}
DONORS = [_HOUSEHOLD["soda_can"], _HOUSEHOLD["tennis_ball"]]  # entries with contents and mass_kg: cheap families

# ---- values of every kind ---------------------------------------------------------------------------------------

SPECIAL_FLOATS = [math.nan, math.inf, -math.inf, -0.0, 0.0, 1e300, -1e300, 5e-324, 1e-300, 2.0**53 + 1, 1e19]
HUGE_INTS = [10**30, -(10**30), 2**63, 2**63 - 1, -(2**63), 2**64, 10**400, -1, 0]
BOUNDS = [0, 1, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.15, 0.5, 1.0, 3.0, 20.0, 1900, 2100, 20000.0]
ODD_TEXT = [
    "",
    " ",
    "\t",
    "x" * 100_001,
    "\x00",
    "a\nb",
    "\r\n",
    "\x1b[31mred",
    "\u202eevil",
    "\u2028",
    "\x85",
    "\ufeff",
    "é",
    "名前",
    "😀",
    "Ω" * 300,
    "x.toml",
    "../x.toml",
    "/x.toml",
    "\x00.toml",
    "x" * 300 + ".toml",
    "a/" * 3000 + "b.toml",
    "primitives.toml",
    "nearest_centre",
    "class:box",
    "class:",
    "class:BOX",
    "blocks",
    "clutter",
    "closed-loop",
    "wrist",
    "gaussian_blur=1e999",
    "gaussian_noise=nan",
    "brightness=",
    "=1",
]


def _registry_names() -> list[str]:
    from graspsim.config import camera_names, mount_names, robot_names

    return sorted(
        {*robot_names(), *camera_names(), *mount_names(), *LIGHT_LEVELS, *available_sets(), *FAMILIES, *PERTURBATIONS}
    )


NAMES = _registry_names()
KNOWN_KEYS = sorted(
    {
        *(f.name for cls in SECTIONS.values() for f in dataclasses.fields(cls)),
        *SECTIONS,
        *{key for doc in SHIPPED_PROTOCOLS.values() for key in doc},
        *{key for doc in SHIPPED_PROTOCOLS.values() for key in doc.get("paper", {})},
        *("successes", "attempts", "light", "note", "rate"),
        *{key for o in [*PRIMITIVES["objects"], *DONORS] for key in o},
        *("wall_m", "fill_density", "fill_fraction", "version", "x", "y", "z", "radius", "height", "neck_radius"),
    }
)

text = st.text(st.characters(codec="utf-8"), max_size=24)  # any unicode a UTF-8 file can hold (no surrogates)
keys = st.one_of(st.sampled_from(KNOWN_KEYS), text, st.sampled_from(["", " ", "a.b", "\x00", "\n", "x" * 5000]))
scalars = st.one_of(
    st.booleans(),
    st.integers(),
    st.sampled_from(HUGE_INTS),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(SPECIAL_FLOATS + BOUNDS),
    text,
    st.sampled_from(ODD_TEXT + NAMES),
    st.dates(),
    st.times(),
    st.datetimes(timezones=st.sampled_from([None, UTC])),
)
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(keys, inner, max_size=4),
    max_leaves=10,
)


def _nudged(value: Any) -> st.SearchStrategy[Any]:
    """Values near `value`: a number moved around itself and the bounds fields use, a text changed a little."""
    if isinstance(value, bool):
        return st.sampled_from([not value, int(value), str(value).lower()])
    if isinstance(value, int):  # no float arithmetic: the int may be 10**400
        near = [value, -value, value + 1, value - 1, value * 2, value // 2, value * 10**20, value * 10**400]
    elif isinstance(value, float):
        near = [value, -value, value + 1, value - 1, value * 2, value / 2, value * 1e9, value * 1e-9]
        near += [math.nextafter(value, math.inf), math.nextafter(value, -math.inf)]
    if isinstance(value, (int, float)):
        edges = [b for bound in BOUNDS for b in (bound, math.nextafter(bound, math.inf), math.nextafter(bound, -1))]
        return st.sampled_from(near + edges + [int(b) for b in BOUNDS])
    if isinstance(value, str):
        changed = [value.upper(), f" {value}", f"{value} ", value[:-1], value + value, value + "\x00", f"{value}=2"]
        return st.sampled_from(changed + NAMES)
    return values


# ---- mutations of a document --------------------------------------------------------------------------------------


def _paths(node: Any, at: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every node's path (dict keys and list indices) below `node`."""
    found = []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, child in items:
        found.append((*at, key))
        found.extend(_paths(child, (*at, key)))
    return found


def _at(doc: Any, path: tuple[Any, ...]) -> Any:
    for key in path:
        doc = doc[key]
    return doc


@st.composite
def mutated(draw: st.DrawFn, base: dict[str, Any], extra: Callable[[st.DrawFn, dict[str, Any]], None] | None = None):
    """`base` with one to three mutations (drop, add, replace, nudge; `extra` for a document's own)."""
    doc = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):  # more and the first refused hides the others
        paths = _paths(doc)
        op = draw(
            st.sampled_from(["drop", "add", "replace", "replace", "nudge", "nudge"] + ["extra"] * 3 * bool(extra))
        )
        if op == "extra" and extra is not None:
            extra(draw, doc)
        elif op == "add" or not paths:
            containers = [()] + [p for p in paths if isinstance(_at(doc, p), (dict, list))]
            where = _at(doc, draw(st.sampled_from(containers)))
            if isinstance(where, dict):
                where[draw(keys)] = draw(values)
            else:
                where.append(draw(values))
        else:
            path = draw(st.sampled_from(paths))
            parent, key = _at(doc, path[:-1]), path[-1]
            if op == "drop":
                del parent[key]
            elif op == "replace":
                parent[key] = draw(values)
            else:
                parent[key] = draw(_nudged(parent[key]))
    return doc


def _protocol_extra(draw: st.DrawFn, doc: dict[str, Any]) -> None:
    """A protocol's own mutation: a known config field, absent from the file, given a value of any kind."""
    section = draw(st.sampled_from(list(SECTIONS)))
    if not isinstance(doc.get(section), dict):
        doc[section] = {}
    name = draw(st.sampled_from([f.name for f in dataclasses.fields(SECTIONS[section])]))
    doc[section][name] = draw(st.one_of(values, st.sampled_from(BOUNDS + HUGE_INTS + SPECIAL_FLOATS)))


def _object_set_extra(draw: st.DrawFn, doc: dict[str, Any]) -> None:
    """An object set's own mutation: an entry of another family with in-range parameters, or a donor entry
    (contents, mass_kg), or an entry's id repeated."""
    objects = doc.get("objects")
    if not isinstance(objects, list) or not objects:
        doc["objects"] = objects = [copy.deepcopy(DONORS[0])]
    kind = draw(st.sampled_from(["family", "donor", "repeat"]))
    if kind == "family":
        family = FAMILIES[draw(st.sampled_from(sorted(FAMILIES)))]
        where = draw(st.sampled_from([0.0, 0.5, 1.0]))
        params = {k: lo + where * (hi - lo) for k, (lo, hi) in family.params.items()}
        objects.append({"id": f"fuzz_{family.name}", "family": family.name, "params": params})
    elif kind == "donor":
        objects.append(copy.deepcopy(draw(st.sampled_from(DONORS))))
    else:
        objects.append(copy.deepcopy(draw(st.sampled_from(objects))))


@st.composite
def protocol_documents(draw: st.DrawFn) -> dict[str, Any]:
    base = SHIPPED_PROTOCOLS[draw(st.sampled_from(sorted(SHIPPED_PROTOCOLS)))]
    return draw(mutated(base, _protocol_extra))


@st.composite
def object_set_documents(draw: st.DrawFn) -> dict[str, Any]:
    """primitives.toml with one to three of its objects (each object built costs time), mutated."""
    base = copy.deepcopy(PRIMITIVES)
    chosen = draw(st.lists(st.sampled_from(range(len(base["objects"]))), min_size=1, max_size=3, unique=True))
    base["objects"] = [base["objects"][k] for k in chosen]
    return draw(mutated(base, _object_set_extra))


PATHOLOGICAL = [
    b"",
    b"\xff\xfe\x00\x00",  # not UTF-8
    b"\xef\xbb\xbfname = 'bom'",
    b"name = 'x'\x00",
    b"a = 1" + b"0" * 5000,  # over Python's 4300 digits of int conversion
    b"a = " + b"[" * 5000 + b"]" * 5000,  # deeper than the parser's recursion
    b"a = " + b"{b = " * 3000 + b"1" + b"}" * 3000,
    b"a" + b".a" * 3000 + b" = 1",  # a table 3000 keys deep
    b"[scene]\n" + b"[scene]\n",
    b"name = 'a'\nname = 'b'",
    b"seed = 1979-05-27T07:32:00Z",
    b"# " + b"x" * 1_000_001,  # past the size of any graspsim file
]


def _spliced(shipped: list[bytes]) -> st.SearchStrategy[bytes]:
    @st.composite
    def edit(draw: st.DrawFn) -> bytes:
        data = bytearray(draw(st.sampled_from(shipped)))
        for _ in range(draw(st.integers(1, 4))):
            at = draw(st.integers(0, len(data)))
            how = draw(st.sampled_from(["cut", "insert", "delete", "repeat"]))
            if how == "cut":
                del data[at:]
            elif how == "insert":
                data[at:at] = draw(st.binary(min_size=1, max_size=8) | text.map(str.encode))
            elif how == "delete":
                del data[at : at + draw(st.integers(1, 40))]
            else:
                data[at:at] = data[max(0, at - 40) : at]
        return bytes(data)

    return edit()


def garbage(shipped: list[bytes]) -> st.SearchStrategy[bytes]:
    return st.one_of(
        st.binary(max_size=300),
        text.map(str.encode),
        st.sampled_from(PATHOLOGICAL),
        _spliced(shipped),
    )


# ---- the property --------------------------------------------------------------------------------------------------

_NAMES = (f"f{k}" for k in itertools.count())  # each case its own file: load_object_set caches by path and mtime
_FOLDER: list[Path] = []  # the module's folder (the fixture below): hypothesis takes no function-scoped tmp_path


def _file(data: bytes) -> Path:
    path = _FOLDER[0] / f"{next(_NAMES)}.toml"
    path.write_bytes(data)
    return path


def _dumped(doc: dict[str, Any]) -> bytes:
    return tomli_w.dumps(doc).encode()


def _one_sentence(exc: GraspsimError, path: Path, read_too: Path | None = None) -> str:
    """The message of a refusal of `path`: one line, naming the file (or `read_too`, a file it reads), no raw
    control, format or separator character."""
    message = str(exc)
    assert len(message.splitlines()) == 1, message[:2000]
    assert str(path) in message or (read_too is not None and str(read_too) in message), message[:2000]
    odd = [ch for ch in message if unicodedata.category(ch) in ("Cc", "Cf", "Zl", "Zp", "Cs")]
    assert not odd, (odd[:5], message[:2000])
    return message


def _ends_in_a_sentence(load: Callable[[Path], Any], path: Path, read_too: Path | None = None) -> None:
    """load(path) succeeds, or raises a graspsim error in one sentence; never another exception."""
    try:
        load(path)
    except GraspsimError as exc:
        _one_sentence(exc, path, read_too)
    finally:
        path.unlink(missing_ok=True)


def _every_cell(path: Path) -> None:
    """A protocol loaded, then every cell of its sweep built and its resolved form what run.json records."""
    protocol = load_protocol(path)
    for light in protocol.lights:
        for perturbations in protocol.perturbation_sets:
            assert isinstance(protocol.config(light, perturbations), AttemptConfig)
    # what run.json records of it grows no faster than the file: its texts are bounded (docs/protocols.md)
    assert len(json.dumps(protocol.resolved())) <= 4 * path.stat().st_size + 20_000
    assert protocol.sha256


@pytest.fixture(scope="module", autouse=True)
def fuzz_folder_and_hull(tmp_path_factory):
    """A folder for the cases' files, and CoACD's place taken by the convex hull: a family that decomposes loads
    in milliseconds, and nothing is written to the decomposition cache."""
    _FOLDER[:] = [tmp_path_factory.mktemp("fuzz")]

    def hull(mesh: Any) -> list[tuple[np.ndarray, np.ndarray]]:
        convex = mesh.convex_hull
        return [(np.asarray(convex.vertices), np.asarray(convex.faces))]

    from graspsim.scene.objects import sets

    kept = dict(sets._CACHE)  # sets built with hulls must not outlive the module: later tests need CoACD's parts
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr("graspsim.scene.objects.spec.convex_decomposition", hull)
        for path in protocol_files():  # the shipped sets loaded once, before any case is timed
            load_protocol(path)
        yield
    sets._CACHE.clear()
    sets._CACHE.update(kept)


@pytest.mark.slow  # FUZZ_EXAMPLES drawn files: `make test` runs them, the quick loop keeps the regressions
@FUZZ
@given(protocol_documents())
def test_a_mutated_protocol_loads_or_ends_in_one_sentence(doc):
    _ends_in_a_sentence(_every_cell, _file(_dumped(doc)))


@pytest.mark.slow  # FUZZ_EXAMPLES drawn files: `make test` runs them, the quick loop keeps the regressions
@FUZZ
@given(protocol_documents(), object_set_documents())
def test_a_protocol_with_a_mutated_object_set_beside_it_ends_in_one_sentence(doc, objects):
    """The set is read through the protocol (`objects = "NAME.toml"`, relative to the protocol's folder)."""
    set_path = _file(_dumped(objects))
    doc.setdefault("scene", {})
    if isinstance(doc["scene"], dict):
        doc["scene"]["objects"] = set_path.name
    try:
        _ends_in_a_sentence(_every_cell, _file(_dumped(doc)), read_too=set_path)
    finally:
        set_path.unlink(missing_ok=True)


@pytest.mark.slow  # FUZZ_EXAMPLES drawn files: `make test` runs them, the quick loop keeps the regressions
@FUZZ
@given(garbage([path.read_bytes() for path in protocol_files()]))
def test_a_garbage_protocol_file_ends_in_one_sentence(data):
    _ends_in_a_sentence(_every_cell, _file(data))


@pytest.mark.slow  # FUZZ_EXAMPLES drawn files: `make test` runs them, the quick loop keeps the regressions
@FUZZ
@given(object_set_documents())
def test_a_mutated_object_set_loads_or_ends_in_one_sentence(doc):
    _ends_in_a_sentence(lambda path: load_object_set(str(path)), _file(_dumped(doc)))


@pytest.mark.slow  # FUZZ_EXAMPLES drawn files: `make test` runs them, the quick loop keeps the regressions
@FUZZ
@given(garbage([(OBJECT_SETS_DIR / "primitives.toml").read_bytes()]))
def test_a_garbage_object_set_file_ends_in_one_sentence(data):
    _ends_in_a_sentence(lambda path: load_object_set(str(path)), _file(data))


def test_the_fuzzed_documents_start_from_files_that_load():
    """The bases are good files: what the fuzzer finds, a mutation made."""
    assert set(SHIPPED_PROTOCOLS) == {path.stem for path in protocol_files()}
    assert load_object_set(str(OBJECT_SETS_DIR / "primitives.toml"))


# ---- every config field, every odd value ---------------------------------------------------------------------------

SWEEP_VALUES = [
    *HUGE_INTS,
    *SPECIAL_FLOATS,
    True,
    "",
    "x" * 100_001,
    "\x1b[2J",
    "nan",
    "1e999",
    [],
    [1.5, 2],
    [[]],
    ["a", "a"],
    ["gaussian_blur=1"] * 3,
    [["gaussian_blur", 10**400]],
    {},
    {"a": 1},
    date(2020, 1, 1),
    time(1, 2),
]
SWEEP_FIELDS = [(section, f.name) for section, cls in SECTIONS.items() for f in dataclasses.fields(cls)]
SWEEP_CASES = len(SWEEP_FIELDS) * len(SWEEP_VALUES)  # files, one per pair: 69 fields x 36 values = 2,484 as written


@pytest.mark.slow  # 2,484 files
def test_every_config_field_given_every_odd_value_ends_in_one_sentence():
    """Not drawn but every pair: a protocol of one field (the rest the dataclasses' defaults), in a file."""
    failures = []
    for section, name in SWEEP_FIELDS:
        for value in SWEEP_VALUES:
            doc = {"name": "sweep", "seed": 0, "attempts": 1, "scene": {"objects": "primitives"}}
            doc.setdefault(section, {})[name] = value
            try:
                _ends_in_a_sentence(_every_cell, _file(_dumped(doc)))
            except Exception as exc:  # every pair is tried: the report lists them all
                failures.append(f"{section}.{name} = {value!r:.60}: {type(exc).__name__}: {exc!s:.300}")
    assert not failures, "\n".join(failures)


# ---- what the fuzzer found, each as one file -----------------------------------------------------------------------

IDS = [f"id_{k}" for k in range(30_000)]
PROTOCOL_FINDINGS = [
    # (the file, what the one line says): each was a traceback (or a raw control character, or no refusal)
    (b"a = " + b"[" * 5000 + b"]" * 5000, "nested deeper than 16 tables and arrays"),  # RecursionError
    (b"a = " + b"{b = " * 3000 + b"1" + b"}" * 3000, "nested deeper than 16 tables and arrays"),  # RecursionError
    (b"a" + b".a" * 3000 + b" = 1", "nested deeper than 16 tables and arrays"),  # RecursionError in repr
    (b"a = 1" + b"0" * 5000, "a number of more than 4,300 digits"),  # ValueError from int()
    (b"# " + b"x" * 1_000_001, "at most 1,000,000"),
    (b'name = "a"\nseed = 0\nattempts = 1\n"\\u001b[2J" = 1', r"field '\x1b[2J'"),  # raw ESC in the message
    (b'name = "a"\nseed = 0\nattempts = 1\n[scene]\n"x\\u0085" = 1', r"field 'scene.x\x85'"),  # raw NEL
    (b'name = "a"\nseed = 0\nattempts = 1\n[execution]\nlatency_s = 1' + b"0" * 400, "execution.latency_s"),
    (b'name = "a"\nseed = 0\nattempts = 1\n[scene]\nlight_scale = 1' + b"0" * 400, "a float holds"),
    (b'name = "a"\nseed = 0\nattempts = 1\n[scene]\nobjects = "' + b"x" * 300 + b'.toml"', "no such object set"),
    (b'name = "' + b"a" * 101 + b'"\nseed = 0\nattempts = 1', "at most 100"),
    (b'name = "a"\ndescription = "' + b"x" * 10_001 + b'"\nseed = 0\nattempts = 1', "characters"),
    (b'name = "a"\nseed = 0\nattempts = 1\n[paper]\ntitle = "' + b"t" * 501 + b'"', "paper.title"),
    (b'name = "a"\nseed = 0\nattempts = 1\nperturbation_sets = [' + b"[]," * 101 + b"]", "perturbation_sets"),
    # 30,000 ids: SceneConfig's check of repeats is quadratic (11 s); a set holds at most 1,000 objects
    (tomli_w.dumps({"name": "a", "seed": 0, "attempts": 1, "scene": {"object_ids": IDS}}).encode(), "at most 1,000"),
]
OBJECT_SET_FINDINGS = [
    (b"\xff\xfe name = 'x'", "cannot be read"),  # UnicodeDecodeError
    (b"a = " + b"[" * 5000 + b"]" * 5000, "nested deeper than 16 tables and arrays"),  # RecursionError
    (b"a = 1" + b"0" * 5000, "a number of more than 4,300 digits"),  # ValueError from int()
]
_BOX = '[[objects]]\nid = "b"\nfamily = "box"\nparams = { x = 0.05, y = 0.05, z = 0.05 }\n'
OBJECT_SET_FINDINGS += [
    (f'name = "s"\n{_BOX}{extra}\n'.encode(), said)
    for extra, said in [
        ("density = nan", "objects.0.density.0' = nan: Input should be a finite number"),  # was accepted
        ("friction = [0.5, nan]", "objects.0.friction.1"),  # was accepted
        ("mass_kg = true", "objects.0.mass_kg' = True"),  # was accepted: a 1 kg object
        ("rgba = [2.0, 0.0, 0.0, 1.0]", "objects.0.rgba.0"),  # was accepted
        ("rgba = [nan, 0.0, 0.0, 1.0]", "objects.0.rgba.0"),  # was accepted
        ('"\\u001b[31m" = 1', r"objects.0.\x1b[31m"),  # a raw ESC in the message
    ]
]
OBJECT_SET_FINDINGS.append((f'name = "s"\nversion = 0\n{_BOX}'.encode(), "field 'version' = 0"))  # was accepted


@pytest.mark.parametrize("data, said", PROTOCOL_FINDINGS, ids=range(len(PROTOCOL_FINDINGS)))
def test_each_protocol_finding_ends_in_its_sentence(data, said):
    path = _file(data)
    with pytest.raises(GraspsimError) as caught:
        load_protocol(path)
    message = _one_sentence(caught.value, path)
    assert said in message, message[:500]


@pytest.mark.parametrize("data, said", OBJECT_SET_FINDINGS, ids=range(len(OBJECT_SET_FINDINGS)))
def test_each_object_set_finding_ends_in_its_sentence(data, said):
    path = _file(data)
    with pytest.raises(GraspsimError) as caught:
        load_object_set(str(path))
    message = _one_sentence(caught.value, path)
    assert said in message, message[:500]
