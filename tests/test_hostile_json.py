"""The landmarks and template JSON readers on wrong schemas (Hypothesis): a valid document with
one value replaced by a value of another JSON type, or one key deleted, is either still a valid
document or refused with a ValueError that names the key changed (never a TypeError, KeyError
or AttributeError from deep inside, never a message without the field)."""

from __future__ import annotations

import copy
import json
import math
from typing import Any

import faceexpr as fx
import pytest
from conftest import examples
from faceexpr import templates
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

SETTINGS = settings(
    max_examples=examples(300), deadline=None, suppress_health_check=[HealthCheck.too_slow]
)

json_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**40), 2**40),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=6),
)
json_values = st.recursive(
    json_scalars,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=6,
)


def _paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key / index path of a JSON document (lists: their first three items only)."""
    out = [prefix] if prefix else []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:3]):
            out += _paths(v, prefix + (i,))
    return out


def _named(path: tuple) -> str:
    """The field a message must name: the innermost key of the path (list indices skipped)."""
    return next(str(p) for p in reversed(path) if isinstance(p, str))


def _mutate(doc: dict, data: st.DataObject) -> tuple[dict, tuple]:
    doc = copy.deepcopy(doc)
    path = data.draw(st.sampled_from(_paths(doc)), label="path")
    parent = doc
    for p in path[:-1]:
        parent = parent[p]
    if isinstance(parent, dict) and data.draw(st.booleans(), label="delete"):
        del parent[path[-1]]
    else:
        parent[path[-1]] = data.draw(json_values, label="value")
    return doc, path


def _check_refusal(read, doc: dict, path: tuple) -> None:
    try:
        read(doc)
    except ValueError as e:
        assert _named(path) in str(e), f"{path}: {e}"


@pytest.fixture(scope="module")
def landmarks_doc() -> dict:
    return templates.reference_head().to_json()


@pytest.fixture(scope="module")
def template_doc() -> dict:
    return templates.load(templates.names()[0]).to_json()


@SETTINGS
@given(data=st.data())
def test_landmarks_json_with_one_wrong_value_names_the_field(landmarks_doc, data):
    doc, path = _mutate(landmarks_doc, data)
    _check_refusal(fx.Landmarks.from_json, doc, path)


@SETTINGS
@given(data=st.data())
def test_template_json_with_one_wrong_value_names_the_field(template_doc, data):
    doc, path = _mutate(template_doc, data)
    _check_refusal(fx.ExpressionTemplate.from_json, doc, path)


@SETTINGS
@given(st.binary(max_size=200) | st.text(max_size=200).map(str.encode))
def test_json_files_of_hostile_bytes_are_value_errors_naming_the_file(tmp_path_factory, raw):
    p = tmp_path_factory.mktemp("json") / "x.json"
    p.write_bytes(raw)
    for load in (fx.Landmarks.load, fx.ExpressionTemplate.load):
        with pytest.raises(ValueError, match="x.json"):
            load(p)


@pytest.mark.parametrize(
    ("path", "value", "msg"),
    [
        (("points", "prn", "xyz"), {"a": 1}, r"'points.prn.xyz' must be a list of numbers"),
        (("points", "prn", "xyz"), [True, 1, 2], r"'points.prn.xyz' must be a list of numbers"),
        (("meta",), 5, r"'meta' must be an object"),
        (("version",), "x", r"'version' is 'x'"),
        # found by the 10 000-example run: an unknown code did not name 'points'
        (("points",), {"": None}, r"key 'points': unknown landmark code ''"),
    ],
)
def test_landmarks_json_examples(landmarks_doc, path, value, msg):
    doc = copy.deepcopy(landmarks_doc)
    doc["points"].setdefault("prn", {"xyz": [1.0, 2.0, 3.0]})
    parent = doc
    for p in path[:-1]:
        parent = parent[p]
    parent[path[-1]] = value
    with pytest.raises(ValueError, match=msg):
        fx.Landmarks.from_json(doc)


@pytest.mark.parametrize(
    ("key", "value", "msg"),
    [
        ("ci95", None, r"'ci95' must be a list of numbers"),
        ("delta", 5, r"'delta' must be a list of numbers"),
        ("counts", {"a": 1}, r"'counts' must be a list of integers"),
        ("mm", "x", r"'mm' must be an object"),
        ("mm", {"a": 1}, r"'mm' is missing key"),
        ("head_size_mm", [1], r"'head_size_mm' must be a number"),
        ("head_size_mm", math.inf, r"'head_size_mm' must be finite"),
        ("trials", [1], r"'trials' must be an object"),
        ("provenance", 3, r"'provenance' must be an object"),
        ("expression", 3, r"'expression' must be a string"),
        # found by the 10 000-example run: a damaged code list did not name 'codes'
        ("codes", ["obi_R", "nose"], r"key 'codes' does not match .* first difference at index 1"),
    ],
)
def test_template_json_examples(template_doc, key, value, msg):
    doc = copy.deepcopy(template_doc)
    doc[key] = value
    with pytest.raises(ValueError, match=msg):
        fx.ExpressionTemplate.from_json(doc)


def test_the_documents_used_are_valid(landmarks_doc, template_doc):
    # the properties above start from valid documents: a round trip through json keeps them
    fx.Landmarks.from_json(json.loads(json.dumps(landmarks_doc)))
    fx.ExpressionTemplate.from_json(json.loads(json.dumps(template_doc)))
