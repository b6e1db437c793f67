"""Built-in node types; importing this package registers them (like any plugin)."""

from pogs_bt.behaviors import control, generic, motion, perception, scene, tracking  # noqa: F401
