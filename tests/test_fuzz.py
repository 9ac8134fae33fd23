"""Fuzzing every reader: random bytes and mutated valid files end in a result or a PqsrError.

Each reader gets :data:`EXAMPLES` generated files: 300 for each of eight formats in the
quick suite, and ``PQSR_FUZZ_EXAMPLES`` changes it (``.ci/run`` runs 1,500 each). A file that
reads must then be usable: a model predicts, knowledge scores a scene, a cloud has finite
points. Any other exception, a warning that is not a PqsrWarning aside, is a bug.

Mutations are of three kinds, mixed: bytes (flip, cut, insert, repeat a span), tokens (a
number replaced by an extreme one: 1e309, -0, 2^64, NaN, a boolean, a huge integer) and, for
JSON, structure (a value replaced by another type, a key removed, a list emptied).
"""

from __future__ import annotations

import functools
import io
import json
import os
import re
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import synthetic_desks
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pqsr
from pqsr.errors import PqsrError, PqsrWarning
from pqsr.io.annotations import kth_xml, load_kth_json, load_kth_xml, read_viewpoint
from pqsr.io.clouds import PointCloud, read_pcd, read_ply, write_pcd_arrays
from pqsr.io.probabilities import read_probabilities
from pqsr.models.registry import load_model, make_model, save_model
from pqsr.perception.classifier import FeatureClassifier
from pqsr.perception.front_ends import BoxObserver
from pqsr.relations.knowledge import SpatialKnowledge

EXAMPLES = int(os.environ.get("PQSR_FUZZ_EXAMPLES", 300))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
EXTREME = [
    b"1e309",
    b"-1e309",
    b"nan",
    b"NaN",
    b"-0",
    b"0",
    b"18446744073709551617",
    b"9" * 400,
    b"true",
    b"null",
    b"-1",
    b"1_000",
    b"0x10",
    b"1e-320",
    b'"7"',
    b"2147483648",
    b"-9223372036854775809",
    b"[]",
    b"{}",
]
NUMBER = re.compile(rb"-?\d+(\.\d+)?([eE][-+]?\d+)?")


# ---- the valid files every mutation starts from -------------------------------------------


def _desks():
    return synthetic_desks(4, 2)


def _scene():
    return _desks()[0]


def _seed_files() -> dict[str, list[bytes]]:
    folder = Path(tempfile.mkdtemp())
    desks = _desks()
    observer = BoxObserver()
    items = [observer(s) for s in desks]
    seeds: dict[str, list[bytes]] = {}
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (12, 3))
    points[3] = np.nan
    colours = rng.integers(0, 255, (12, 3))
    clouds = []
    for encoding in ("ascii", "binary", "binary_compressed"):
        write_pcd_arrays(folder / "c.pcd", points, colours, 4, 3, encoding=encoding)
        clouds.append((folder / "c.pcd").read_bytes())
    seeds["pcd"] = clouds
    seeds["ply"] = [_ply(points, binary) for binary in (False, True)]
    seeds["xml"] = [kth_xml(desks[0], "c.pcd").encode()]
    bundle = [
        {
            "file": f"{s.id}.xml",
            "objects": [
                {
                    "name": o.label,
                    "x": float(o.centre[0]),
                    "y": float(o.centre[1]),
                    "z": float(o.centre[2]),
                    "roll": 0.0,
                    "pitch": 0.0,
                    "yaw": float(o.yaw),
                    "length": float(o.extents[0]),
                    "width": float(o.extents[1]),
                    "height": float(o.extents[2]),
                }
                for o in s.objects
                if o.label != "Table"
            ],
        }
        for s in desks[:2]
    ]
    seeds["bundle"] = [json.dumps(bundle).encode()]
    knowledge = SpatialKnowledge(classes=items[0].classes).fit(desks)
    knowledge.save(folder / "k.json")
    seeds["knowledge"] = [(folder / "k.json").read_bytes()]
    perception = FeatureClassifier().fit(
        np.vstack([i.features for i in items]), np.concatenate([i.labels for i in items])
    )
    perception.save(folder / "p.json", list(observer.features))
    seeds["perception"] = [(folder / "p.json").read_bytes()]
    models = []
    for name, params in (
        ("paper", {}),
        ("learned", {"trees": 0}),  # the fourth seed holds the trees' fields
        ("metric", {}),
        ("learned", {"trees": 3, "boosted_weight": 0.5}),
    ):
        save_model(make_model(name, **params).fit(items), folder / "m.json")
        models.append((folder / "m.json").read_bytes())
    seeds["model"] = models
    scene = desks[0]
    probabilities = {o.id: {"Keyboard": 0.5, "Mouse": 0.3, "Mug": 0.2} for o in scene.objects}
    seeds["probabilities"] = [json.dumps(probabilities).encode()]
    seeds["viewpoint"] = [
        json.dumps(
            {"position": [0.2, -1.0, 1.5], "direction": [0, 1, -0.5], "R_world_camera": []}
        ).encode()
    ]
    return seeds


def _ply(points: np.ndarray, binary: bool) -> bytes:
    import plyfile

    vertex = np.array(
        [tuple(p) for p in points.astype(np.float32)], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")]
    )
    buffer = io.BytesIO()
    plyfile.PlyData([plyfile.PlyElement.describe(vertex, "vertex")], text=not binary).write(buffer)
    return buffer.getvalue()


@functools.cache
def seeds() -> dict[str, list[bytes]]:
    """The seed files, made once per process and only where a fuzzing test runs (a worker
    that only collects this module fits nothing)."""
    return _seed_files()


SEED_COUNTS = {"knowledge": 1, "perception": 1, "model": 4, "probabilities": 1, "bundle": 1}
"""How many seed files :func:`_seed_files` makes of each swept format."""
SCENE = _scene()
OBSERVATION = BoxObserver()(SCENE)


# ---- mutations -----------------------------------------------------------------------------


@st.composite
def mutated_bytes(draw, seeds: list[bytes]) -> bytes:
    data = bytearray(draw(st.sampled_from(seeds)))
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "cut", "insert", "repeat", "token", "delete"]))
        at = draw(st.integers(0, max(len(data) - 1, 0)))
        if kind == "flip" and data:
            data[at] ^= 1 << draw(st.integers(0, 7))
        elif kind == "cut":
            del data[at:]
        elif kind == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=16))
        elif kind == "repeat":
            span = bytes(data[at : at + draw(st.integers(1, 64))])
            data[at:at] = span * draw(st.integers(1, 50))
        elif kind == "delete":
            del data[at : at + draw(st.integers(1, 32))]
        else:
            numbers = list(NUMBER.finditer(bytes(data)))
            if numbers:
                match = draw(st.sampled_from(numbers))
                data[match.start() : match.end()] = draw(st.sampled_from(EXTREME))
    return bytes(data)


json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.sampled_from(
        [0.0, -0.0, 1e308, -1e308, 1e-320, float("nan"), float("inf"), 0.5, -1.0, 3.0]
    )
    | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=3)
    ),
    max_leaves=8,
)


def _paths(value, prefix=()):
    yield prefix
    if isinstance(value, dict):
        for key, child in value.items():
            yield from _paths(child, (*prefix, key))
    elif isinstance(value, list):
        for index, child in enumerate(value[:6]):  # the first rows stand for all
            yield from _paths(child, (*prefix, index))


@st.composite
def mutated_json(draw, seeds: list[bytes]) -> bytes:
    document = json.loads(draw(st.sampled_from(seeds)))
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(document))
        path = draw(st.sampled_from(paths))
        kind = draw(st.sampled_from(["replace", "remove", "empty", "scale"]))
        if not path:
            if kind == "replace":
                document = draw(json_values)
            continue
        parent = document
        for step in path[:-1]:
            parent = parent[step]
        key = path[-1]
        if kind == "replace":
            parent[key] = draw(json_values)
        elif kind == "remove":
            del parent[key]
        elif kind == "empty":
            parent[key] = [] if isinstance(parent[key], list) else {}
        elif isinstance(parent[key], int | float) and not isinstance(parent[key], bool):
            parent[key] = parent[key] * draw(st.sampled_from([-1, 0, 1e300, 1e-300, 10]))
    return json.dumps(document).encode()


def files(seeds: list[bytes], structured: bool = False):
    kinds = [st.binary(max_size=400), mutated_bytes(seeds)]
    if structured:
        kinds.append(mutated_json(seeds))
    return st.one_of(*kinds)


# ---- what each reader must do --------------------------------------------------------------


def _check_cloud(cloud: PointCloud) -> None:
    assert cloud.points.ndim == 2 and np.all(np.isfinite(cloud.points))
    assert len(cloud.indices) == len(cloud.points) <= cloud.n_input
    assert np.all(np.diff(cloud.indices) > 0) and (cloud.indices < cloud.n_input).all()


def _use_scene(scene) -> None:
    assert isinstance(scene, pqsr.Scene)


def _use_knowledge(knowledge: SpatialKnowledge) -> None:
    classes = knowledge.classes_
    P = np.full((len(SCENE), len(classes)), 1 / len(classes))
    scores = knowledge.rerank(SCENE, P)
    assert np.all(np.isfinite(scores)) and np.allclose(scores.sum(axis=1), 1)


def _use_perception(loaded) -> None:
    model, features = loaded
    X = np.abs(np.random.default_rng(0).normal(size=(3, len(features)))) + 0.01
    P = model.predict_proba(X)
    assert np.all(np.isfinite(P)) and np.allclose(P.sum(axis=1), 1)


def _use_model(model) -> None:
    observation = OBSERVATION
    if list(model.features_) != list(observation.feature_names):
        return  # a model of other features refuses such observations itself
    P = model.predict_proba(observation)
    assert np.all(np.isfinite(P)) and np.allclose(P.sum(axis=1), 1)
    where = model.where(SCENE, model.classes_[-1], resolution=0.05)  # every path, fewer cells
    assert np.all(np.isfinite(where.density))


def _use_probabilities(P) -> None:
    assert np.all(np.isfinite(P)) and np.allclose(P.sum(axis=1), 1) and np.all(P >= 0)


READERS: dict[str, tuple[str, Callable, Callable, bool]] = {
    "pcd": (".pcd", read_pcd, _check_cloud, False),
    "ply": (".ply", read_ply, _check_cloud, False),
    "xml": (".xml", load_kth_xml, _use_scene, False),
    "bundle": (".json", load_kth_json, lambda scenes: [_use_scene(s) for s in scenes], True),
    "knowledge": (".json", SpatialKnowledge.load, _use_knowledge, True),
    "perception": (".json", FeatureClassifier.load, _use_perception, True),
    "model": (".json", load_model, _use_model, True),
    "probabilities": (
        ".json",
        lambda path: read_probabilities(path, SCENE, ["Table", "Keyboard", "Mouse", "Mug"]),
        _use_probabilities,
        True,
    ),
}


@pytest.fixture(scope="module")
def folder():
    with tempfile.TemporaryDirectory() as name:
        yield Path(name)


def _run(name: str, data: bytes, folder: Path) -> None:
    suffix, read, use, _ = READERS[name]
    path = folder / f"fuzzed{suffix}"
    path.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning but the project's is a problem not handled
        warnings.simplefilter("ignore", PqsrWarning)
        try:
            result = read(path)
        except PqsrError as error:
            assert str(path) in str(error) or "fuzzed" in str(error), error
            return
        try:
            use(result)
        except PqsrError:
            pass  # refused when used, with the project's own message


@pytest.mark.parametrize("name", list(READERS))
def test_every_reader_ends_in_a_result_or_its_own_error(name, folder):
    seeds_ = seeds()[name]
    suffix, read, use, _ = READERS[name]
    for seed in seeds_:  # the seeds themselves are valid
        (folder / f"seed{suffix}").write_bytes(seed)
        use(read(folder / f"seed{suffix}"))

    @FUZZ
    @given(data=files(seeds_, READERS[name][3]))
    def fuzz(data):
        _run(name, data, folder)

    fuzz()


def test_viewpoint_files_end_in_a_viewpoint_or_an_error(folder):
    @settings(max_examples=max(EXAMPLES // 5, 10), deadline=None)
    @given(data=files(seeds()["viewpoint"], True))
    def fuzz(data):
        path = folder / "fuzzed.viewpoint.json"
        path.write_bytes(data)
        try:
            viewpoint = read_viewpoint(path)
        except PqsrError:
            return
        assert np.all(np.isfinite(viewpoint.position)) and np.all(np.isfinite(viewpoint.direction))

    fuzz()


SWEPT = [1e308, -1, 1e-320, None, "x", True, 10**30]
"""What every field of a pqsr file is set to, one field at a time."""


def _leaves(value, path=()):
    if isinstance(value, dict):
        for key, child in value.items():
            yield from _leaves(child, (*path, key))
    elif isinstance(value, list) and value:
        for index in sorted({0, len(value) - 1}):  # the first and last rows stand for all
            yield from _leaves(value[index], (*path, index))
    else:
        yield path


SWEEPS = [
    pytest.param(
        name,
        index,
        id=f"{name}-{index}",
        # The learned, metric and boosted model files hold thousands of fields: their sweeps
        # run with the long tests (.ci/run runs them); the paper model's runs every time.
        marks=[pytest.mark.slow] if name == "model" and index > 0 else [],
    )
    for name in ("knowledge", "perception", "model", "probabilities", "bundle")
    for index in range(SEED_COUNTS[name])
]


@pytest.mark.parametrize(("name", "index"), SWEEPS)
def test_every_field_set_to_an_extreme_is_read_or_refused(name, index, folder):
    """Each field of a seed file, one at a time, set to each of :data:`SWEPT`."""
    assert len(seeds()[name]) == SEED_COUNTS[name]
    document = json.loads(seeds()[name][index])
    for path in list(_leaves(document)):
        if not path:
            for value in SWEPT:
                _run(name, json.dumps(value).encode(), folder)
            continue
        parent = document
        for step in path[:-1]:
            parent = parent[step]
        original = parent[path[-1]]
        for value in SWEPT:
            parent[path[-1]] = value  # one field changed, put back below
            _run(name, json.dumps(document).encode(), folder)
        parent[path[-1]] = original
