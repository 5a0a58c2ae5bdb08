"""Lazy package attributes load on first use, once, and name the package when missing."""

from __future__ import annotations

import json
import re

import pytest

from logscan._lazy import lazy_getattr


def test_a_name_is_imported_on_first_use_and_kept() -> None:
    ns: dict[str, object] = {}
    get = lazy_getattr("pkg", ns, {"dumps": "json", "Loader": "json:JSONDecoder"})
    assert "dumps" not in ns
    assert get("dumps") is json.dumps and ns["dumps"] is json.dumps
    assert get("Loader") is json.JSONDecoder  # "module:attr" renames


def test_an_unknown_name_is_an_attribute_error_naming_the_package() -> None:
    get = lazy_getattr("logscan.fake", {}, {})
    with pytest.raises(AttributeError, match=re.escape("'logscan.fake' has no attribute 'nope'")):
        get("nope")
