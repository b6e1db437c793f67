"""Where a mission may read and write: its project's folders in, its run directory out.

A mission is data: it names folders to read (a saved model, a scene file) and to
write (a dataset, a trained model), and neither may leave the places it belongs to.

* Reads resolve (symlinks followed) inside the *read roots*: the mission's folder, the
  project's ``runs/``, ``data/`` and ``trees/`` beside it, the base of the run
  directories and the current run directory (never ``/`` or the home folder).
  ``--trust-paths`` (a person's choice on the command line, never a mission's) lifts
  this for trusted layouts, e.g. models on a shared drive.
* Writes go under the run directory: an output folder is a relative path without
  ``..``, joined to the run directory.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path, PurePath

from pogs_bt.errors import PogsError

MAX_PATH_CHARS = 1024
PROJECT_FOLDERS = ("runs", "data", "trees")  # beside the mission's folder, readable too


class PathRefused(PogsError):
    """A path a mission may not use: outside its folders, or malformed."""


def output_path_problem(text: str) -> str:
    """Why ``text`` cannot name a folder inside the run directory ('' when it can)."""
    if not text:
        return "an output folder needs a name"
    if "\x00" in text or len(text) > MAX_PATH_CHARS:
        return "not a usable folder name"
    path = PurePath(text)
    if path.is_absolute() or text.startswith("~"):
        return "an output folder is relative to the run directory, not an absolute path"
    if ".." in path.parts:
        return "an output folder may not climb out of the run directory ('..')"
    return ""


def _inside(path: Path, root: Path) -> bool:
    try:
        path.relative_to(root)
    except ValueError:
        return False
    return True


@dataclass
class PathPolicy:
    """The read roots and the run directory of one run (or one validation)."""

    mission_file: Path | None = None
    run_dir: Path | None = None
    runs_base: Path = Path("runs")
    trusted: bool = False
    extra_roots: list[Path] = field(default_factory=list)

    def read_roots(self) -> list[Path]:
        """The folders reads may resolve into: the mission's folder and the project's
        ``runs/``, ``data/`` and ``trees/`` beside it, the base of the run directories,
        the run directory; never the file system's root or the home folder."""
        roots = [*self.extra_roots, self.runs_base]
        if self.mission_file is not None:
            folder = Path(self.mission_file).resolve().parent
            roots += [folder, *(folder.parent / name for name in PROJECT_FOLDERS)]
        if self.run_dir is not None:
            roots.append(self.run_dir)
        too_wide = {Path("/").resolve(), Path.home().resolve()}
        return [r for r in (Path(x).resolve() for x in roots) if r not in too_wide]

    def read_problem(self, text: str | Path) -> str:
        """Why a mission may not read ``text`` ('' when it may)."""
        raw = str(text)
        if not raw or "\x00" in raw or len(raw) > MAX_PATH_CHARS:
            return "not a usable path"
        if self.trusted:
            return ""
        resolved = Path(raw).expanduser().resolve()
        if any(_inside(resolved, root) for root in self.read_roots()):
            return ""
        roots = ", ".join(str(r) for r in self.read_roots())
        return f"{raw} is outside the mission's folders ({roots}); --trust-paths allows it"

    def readable(self, text: str | Path, what: str) -> Path:
        """``text`` as a path to read, or :class:`PathRefused` naming ``what`` it is."""
        problem = self.read_problem(text)
        if problem:
            raise PathRefused(f"{what}: {problem}")
        return Path(text)

    def output(self, text: str, default: str) -> Path:
        """The folder to write: ``text`` (or ``default``) under the run directory, or
        under a fresh temporary folder when the run keeps no records."""
        name = text or default
        problem = output_path_problem(name)
        if problem:
            raise PathRefused(f"{name}: {problem}")
        base = self.run_dir if self.run_dir is not None else Path(tempfile.mkdtemp(prefix="pogs-"))
        return base / name
