from __future__ import annotations

import os

if os.environ.get("PYTEST_XDIST_WORKER"):
    # one worker per core (pyproject's -n auto): each keeps to one thread, its children
    # too, or the workers' OpenMP threads oversubscribe the cores
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[_var] = "1"

import sys
import textwrap
from pathlib import Path

import pytest

from pogs_bt import blackboard

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent / "support"))


@pytest.fixture(autouse=True)
def _clean_blackboard():
    blackboard.reset()
    yield
    blackboard.reset()


@pytest.fixture
def write(tmp_path: Path):
    """Write dedented YAML text to a file under tmp_path and return its path."""

    def _write(name: str, text: str) -> Path:
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text).lstrip("\n"), encoding="utf-8")
        return path

    return _write
