"""Built-in node types; importing this package registers them (like any plugin)."""

from pogs_bt.behaviors import (  # noqa: F401
    cameras,
    control,
    generic,
    grasp,
    human,
    looks,
    motion,
    perception,
    place,
    scene,
    servo,
    tracking,
    tracking_checks,
    verify,
)
