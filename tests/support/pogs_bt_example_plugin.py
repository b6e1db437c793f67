"""Makes the example plugin importable in tests without installing it."""

import importlib.util
import sys
from pathlib import Path

_PATH = (
    Path(__file__).resolve().parents[2]
    / "examples/pogs_bt_example_plugin/pogs_bt_example_plugin/__init__.py"
)
_spec = importlib.util.spec_from_file_location("pogs_bt_example_plugin", _PATH)
_module = importlib.util.module_from_spec(_spec)
sys.modules[__name__] = _module
_spec.loader.exec_module(_module)
