"""The one value checker (`backbones.values.coerce`) and the one override dialect (`bench.core.configs`)."""

from __future__ import annotations

from typing import Literal

import pytest

from backbones.values import coerce
from bench.core.configs import dotted, set_path, with_overrides
from s2contact.refine.diffcontact import RefineConfig
from s2contact.refine.evaluate import EvalConfig


def test_values_become_the_fields_types() -> None:
    assert coerce([64, 64], tuple[int, ...]) == (64, 64) and isinstance(coerce(2, float), float)
    assert coerce(None, int | None) is None and coerce(3, int | None) == 3
    assert coerce("edge_slice", Literal["paper", "edge_slice"]) == "edge_slice"


@pytest.mark.parametrize(
    ("value", "hint", "strict", "message"),
    [
        (True, int, False, "expected a whole number, got bool"),
        ("10", int, False, "expected a whole number, got str"),
        (0, int, True, "expected a whole number >= 1"),
        (float("nan"), float, True, "expected a finite number"),
        ("fast", float, False, "expected a number, got str"),
        (1, bool, False, "expected true or false"),
        (True, Literal[1, 2], False, r"expected one of \(1, 2\)"),  # True == 1, but a bool is not the number 1
        ((64, 0), tuple[int, ...], True, "item 1: expected a whole number >= 1"),
        ((), tuple[int, ...], True, "expected a non-empty tuple"),
        (5, tuple[int, ...], False, r"expected a list such as \[64, 64\]"),
        ("x", int | None, False, "expected null or a whole number, got str"),
    ],
)
def test_what_does_not_fit_is_refused_saying_what_was_expected(value: object, hint: object, strict: bool, message: str) -> None:
    with pytest.raises(ValueError, match=f"^{message}$"):
        coerce(value, hint, strict)


def test_a_nested_override_is_its_dotted_keys() -> None:
    nested = {"batch_size": 8, "refine": {"iterations": 5, "restarts": 2}}
    assert dotted(nested) == {"batch_size": 8, "refine.iterations": 5, "refine.restarts": 2}
    assert dotted({"model": {}, "a": {"b": {}}}) == {"model": {}, "a.b": {}}  # an override that empties a mapping
    assert dotted({"model": {}, "a": {"b": {}, "c": 1}}, keep_empty=False) == {"a.c": 1}  # a config compared key by key
    base = EvalConfig()
    by_dict = with_overrides(base, nested)
    by_keys = set_path(set_path(set_path(base, "batch_size", 8), "refine.iterations", 5), "refine.restarts", 2)
    assert by_dict == by_keys and by_dict.refine.iterations == 5 and by_dict.refine.restarts == 2


def test_nested_overrides_are_checked_like_dotted_ones() -> None:
    with pytest.raises(ValueError, match=r"^override refine.iterations='x': expected a whole number, got str$"):
        with_overrides(EvalConfig(), {"refine": {"iterations": "x"}})
    with pytest.raises(ValueError, match=r"^override refine.iterationz: RefineConfig: unknown field\(s\) iterationz$"):
        with_overrides(EvalConfig(), {"refine": {"iterationz": 5}})
    with pytest.raises(ValueError, match=r"^override restarts=0: RefineConfig needs"):
        with_overrides(RefineConfig(), {"restarts": 0})  # the config's own range check
