"""The examples in the dem docstrings run and give what they show (CPU)."""

import doctest
import importlib
import pkgutil

import pytest

import dem

MODULES = sorted(m.name for m in pkgutil.walk_packages(dem.__path__, "dem."))


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
