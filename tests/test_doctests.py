"""The examples in the public API's docstrings run as written (doctest)."""
import doctest
import importlib

import pytest

MODULES = ["pyflow.schema", "pyflow.engine.params", "pyflow.engine.numerics",
           "pyflow.engine.order", "pyflow.engine.simulation", "pyflow.analysis.displacement",
           "pyflow.analysis.fields", "pyflow.ensemble.keys", "configs"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    mod = importlib.import_module(name)
    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
