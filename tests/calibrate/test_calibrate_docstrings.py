"""The examples in the calibrate docstrings run and give what they show; every public
function and class has a docstring."""

import doctest
import importlib
import inspect

import pytest

MODULES = ["calibrate.campaign", "calibrate.calibrated", "calibrate.cli", "calibrate.decisions", "calibrate.executors",
           "calibrate.experiments", "calibrate.ledger", "calibrate.provenance", "calibrate.report", "calibrate.runner",
           "calibrate.stages", "calibrate.rigs.batch"]


@pytest.mark.parametrize("name", MODULES)
def test_docstrings(name):
    module = importlib.import_module(name)
    assert module.__doc__
    assert doctest.testmod(module, optionflags=doctest.ELLIPSIS).failed == 0
    for attr, obj in vars(module).items():
        if attr.startswith("_") or getattr(obj, "__module__", None) != name:
            continue
        if inspect.isfunction(obj) or inspect.isclass(obj):
            assert obj.__doc__, f"{name}.{attr} has no docstring"
