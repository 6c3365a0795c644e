"""The examples in the docstrings run and give what they show."""

import doctest
import importlib
import pkgutil

import pytest

import imaging

MODULES = sorted(m.name for m in pkgutil.iter_modules(imaging.__path__, "imaging."))


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
