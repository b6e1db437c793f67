"""pogs-bt: a behaviour-tree task executive for POGS manipulation."""

__version__ = "0.1.0"
