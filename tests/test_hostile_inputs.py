"""Hostile inputs: every case of ``tests/support/hostile.py`` through the real CLI, in-process.

Each case runs ``pogs_bt.cli.main(argv)`` in a forked child (the parent has imported
everything first, so a child starts at once) with its sandbox as the working directory,
the sandbox on ``sys.path`` (as ``python -m pogs_bt.cli`` run there would have it), stdout
and stderr in files, an address-space limit, a file-size limit and a wall-clock timeout.
Then: the exit code; no traceback and no internal exception names in the output; a located
message (the file, ``:LINE:COL`` where the input has a position, ``--set`` for overrides);
nothing created, changed or removed outside the sandbox's ``runs/`` (the sandbox and the
test's tmp folder around it, this session's pytest folder, names under /tmp carrying the
case's token); the child's peak RSS.

Most cases fail until the loader, CLI and records refuse them; the last test prints how
many failed, by kind (traceback, wrong-exit, hang, memory, escape, unlocated, message ...).

Knobs (environment): ``POGS_HOSTILE_TIMEOUT_S`` (default 10 s a case),
``POGS_HOSTILE_REPORT=FILE`` (write every case's result as JSON).
"""

from __future__ import annotations

import contextlib
import faulthandler
import glob
import hashlib
import io
import json
import logging
import os
import re
import resource
import shutil
import signal
import stat
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import pytest
from hostile import Case, hostile_cases, token

TIMEOUT_S = float(os.environ.get("POGS_HOSTILE_TIMEOUT_S", "10"))
# Address space a child may add to what it inherits (MemoryError beyond), and the peak RSS
# it may add: a trivial validate adds ~5 MB, a run in the simulated world ~60 MB, a 3-view
# scan ~180 MB, 100k nodes parsed ~100 MB (~530 MB built into a tree).
AS_HEADROOM = 2 * 1024**3
RSS_LIMIT = 1024**3
FSIZE_LIMIT = 256 * 1024**2  # no file the child writes may grow past this

# Names that only ever reach the user through a traceback or an unhandled str(exc).
INTERNAL = (
    "Traceback",
    "RecursionError",
    "UnicodeDecodeError",
    "UnicodeEncodeError",
    "UnicodeError",
    "KeyError",
    "MemoryError",
    "TypeError",
    "AttributeError",
    "AssertionError",
    "IndexError",
    "ValueError",
    "OverflowError",
    "ZeroDivisionError",
    "NameError",
    "RuntimeError",
    "JSONDecodeError",
    "FileNotFoundError",
    "FileExistsError",
    "IsADirectoryError",
    "NotADirectoryError",
    "PermissionError",
    "ConstructorError",
    "ComposerError",
    "ScannerError",
    "ParserError",
    "ReaderError",
    "ValidationError",
    "errors.pydantic.dev",
    "Fatal Python error",
)

CASES = hostile_cases(Path("/sandbox"))
CASE_IDS = [c.id for c in CASES]
RESULTS: dict[str, dict[str, Any]] = {}


# --- the parent: import everything a command needs once ------------------------------------


def _proc_status() -> dict[str, int]:
    out = {}
    with open("/proc/self/status") as f:
        for line in f:
            key, _, value = line.partition(":")
            if key in ("VmSize", "VmRSS", "VmPeak", "VmHWM"):
                out[key] = int(value.split()[0]) * 1024
    return out


@pytest.fixture(scope="module")
def preloaded() -> None:
    import pogs_bt.cli as cli
    import pogs_bt.mission
    import pogs_bt.records
    import pogs_bt.runner
    import pogs_bt.viz.report
    import pogs_bt.viz.svg
    import pogs_bt.viz.text  # noqa: F401
    from pogs_bt import world
    from pogs_bt.mission.sections import sections
    from pogs_bt.plugins import REGISTRY

    REGISTRY.ensure_loaded()
    sections()
    world.backend("sim")
    cli._parser()


# --- the child ---------------------------------------------------------------------------


def _child(case: Case, sandbox: Path, harness: Path, as_limit: int) -> None:
    """Runs in the forked child; never returns."""
    code = 1
    try:
        os.setpgid(0, 0)
        start = {"rss": _proc_status()["VmRSS"]}  # what the child holds before it starts
        (harness / "start.json").write_text(json.dumps(start))
        os.chdir(sandbox)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        for fd, name in ((1, "stdout"), (2, "stderr")):
            out = os.open(harness / name, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(out, fd)
            os.close(out)
        sys.stdin = open(0, encoding="utf-8", closefd=False)  # noqa: SIM115
        sys.stdout = io.TextIOWrapper(
            open(1, "wb", closefd=False),  # noqa: SIM115
            encoding="utf-8",
            errors="backslashreplace",
            line_buffering=True,
        )
        sys.stderr = io.TextIOWrapper(
            open(2, "wb", closefd=False),  # noqa: SIM115
            encoding="utf-8",
            errors="backslashreplace",
            line_buffering=True,
        )
        faulthandler.enable(file=sys.stderr)
        root = logging.getLogger()
        for handler in list(root.handlers):  # pytest's capture handlers: the CLI sets its own
            root.removeHandler(handler)
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails instead
        resource.setrlimit(resource.RLIMIT_AS, (as_limit, as_limit))
        resource.setrlimit(resource.RLIMIT_FSIZE, (FSIZE_LIMIT, FSIZE_LIMIT))
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
        sys.path.insert(0, str(sandbox))
        before = set(sys.modules)

        import pogs_bt.cli as cli

        try:
            code = cli.main(list(case.argv))
        except SystemExit as exc:  # argparse
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        except BaseException:
            traceback.print_exc()  # what the interpreter would show, and its exit status
            code = 1
        try:
            new = sorted(set(sys.modules) - before)
            (harness / "result.json").write_text(json.dumps({"code": code, "new_modules": new}))
        except BaseException:
            pass
    except BaseException:
        with contextlib.suppress(BaseException):
            traceback.print_exc()
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(BaseException):
                stream.flush()
        os._exit(code if isinstance(code, int) and 0 <= code < 256 else 1)


def _run_case(case: Case, sandbox: Path, harness: Path) -> dict[str, Any]:
    harness.mkdir(parents=True, exist_ok=True)
    parent = _proc_status()
    as_limit = parent["VmSize"] + AS_HEADROOM
    timeout = case.timeout_s or TIMEOUT_S
    sys.stdout.flush()
    sys.stderr.flush()
    start = time.monotonic()
    pid = os.fork()
    if pid == 0:
        _child(case, sandbox, harness, as_limit)
    hung = False
    status = rusage = None
    while True:
        done, status, rusage = os.wait4(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() - start > timeout:
            hung = True
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pid, signal.SIGKILL)
            _, status, rusage = os.wait4(pid, 0)
            break
        time.sleep(0.02)
    wall = time.monotonic() - start
    result: dict[str, Any] = {
        "wall_s": round(wall, 2),
        "hung": hung,
        "exit": os.waitstatus_to_exitcode(status),
        "rss_growth": rusage.ru_maxrss * 1024 - _start_rss(harness, parent["VmRSS"]),
        "stdout": _read(harness / "stdout"),
        "stderr": _read(harness / "stderr"),
    }
    with contextlib.suppress(OSError, ValueError):
        result.update(json.loads((harness / "result.json").read_text()))
    return result


def _start_rss(harness: Path, default: int) -> int:
    try:
        return int(json.loads((harness / "start.json").read_text())["rss"])
    except (OSError, ValueError, KeyError):
        return default


def _read(path: Path) -> str:
    try:
        return path.read_bytes()[:200_000].decode("utf-8", "backslashreplace")
    except OSError:
        return ""


# --- what changed on disk ----------------------------------------------------------------


def _snapshot(root: Path, skip: set[Path]) -> dict[str, tuple]:
    out: dict[str, tuple] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        here = Path(dirpath)
        dirnames[:] = [n for n in dirnames if here / n not in skip]
        for name in dirnames + filenames:
            path = here / name
            if path in skip:
                continue
            st = path.lstat()
            if stat.S_ISREG(st.st_mode):
                digest = ""
                if st.st_size <= 1024**2:
                    digest = hashlib.sha1(path.read_bytes()).hexdigest()
                sig: tuple = ("file", st.st_size, st.st_mtime_ns, digest)
            elif stat.S_ISLNK(st.st_mode):
                sig = ("link", os.readlink(path))
            elif stat.S_ISDIR(st.st_mode):
                sig = ("dir",)
            else:
                sig = ("other", stat.S_IFMT(st.st_mode))
            out[str(path.relative_to(root))] = sig
    return out


def _listing(folder: Path) -> set[str]:
    try:
        return set(os.listdir(folder))
    except OSError:
        return set()


def _watched(case: Case, sandbox: Path) -> list[str]:
    patterns = [*case.must_not_exist, f"/tmp/*{token(sandbox)}*"]
    return sorted({p for pattern in patterns for p in glob.glob(pattern)})


def _diff(root: Path, before: dict[str, tuple], after: dict[str, tuple]) -> list[str]:
    changes = [f"+{root / p}" for p in after if p not in before]
    changes += [f"-{root / p}" for p in before if p not in after]
    changes += [f"~{root / p}" for p in before if p in after and before[p] != after[p]]
    return changes


def _collapse(changes: list[str]) -> list[str]:
    """New folders once, not every file in them."""
    out: list[str] = []
    for change in sorted(changes):
        if not any(change.startswith(f"{kept}/") for kept in out if kept.startswith("+")):
            out.append(change)
    return out


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


# --- judging -----------------------------------------------------------------------------


def _exception_type(text: str) -> str:
    """The exception a traceback ends with (its last unindented line after the header)."""
    found = ""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("Traceback (most recent call last)"):
            for later in lines[i + 1 :]:
                if later and not later.startswith((" ", "\t")):
                    found = later.split(":", 1)[0].strip()
                    break
    return found or "?"


def _judge(case: Case, res: dict[str, Any], escaped: list[str], tmp: Path) -> list[str]:
    failures: list[str] = []
    # the tmp folder's name holds the case id: keep it out of what the message is searched for
    out = (res["stdout"] + "\n" + res["stderr"]).replace(str(tmp), "<tmp>")
    if res["hung"]:
        failures.append(f"hang: killed after {res['wall_s']:.0f} s")
    elif "MemoryError" in out or res["rss_growth"] > RSS_LIMIT:
        failures.append(f"memory: peak RSS +{res['rss_growth'] / 2**20:.0f} MB")
    if "Traceback (most recent call last)" in out:
        failures.append(f"traceback: {_exception_type(out)}")
    elif "Fatal Python error" in out or (res["exit"] < 0 and not res["hung"]):
        failures.append(f"crash: exit {res['exit']}")
    else:
        leaked = [name for name in INTERNAL if name in out]
        if leaked:
            failures.append(f"internal-names: {', '.join(leaked)} in the message")
    if not res["hung"] and res["exit"] not in case.exit_codes:
        want = " or ".join(str(c) for c in case.exit_codes)
        failures.append(f"wrong-exit: {res['exit']} (want {want})")
    message_expected = 0 not in case.exit_codes or res["exit"] != 0
    if not res["hung"] and message_expected and res["exit"] in case.exit_codes:
        if case.located and not re.search(case.located, out):
            failures.append(f"unlocated: no {case.located!r} in the message")
        elif case.located and case.line is not None:
            lines = case.line if isinstance(case.line, tuple) else (case.line,)
            if not any(re.search(rf"{case.located}:{n}:\d+", out) for n in lines):
                want = "|".join(str(n) for n in lines)
                failures.append(f"unlocated: no {case.located}:{want}:COL")
        for fragment in case.must_say:
            options = fragment if isinstance(fragment, tuple) else (fragment,)
            if not any(o.lower() in out.lower() for o in options):
                failures.append(f"message: does not say {' / '.join(map(repr, options))}")
    for text in case.must_not_say:
        if text in out:
            failures.append(f"imported: output contains {text!r}")
    imported = [m for m in case.modules_not_imported if m in res.get("new_modules", [])]
    if imported:
        failures.append(f"imported: {', '.join(imported)} in sys.modules")
    markers = [p for p in case.must_not_exist if "marker" in p and glob.glob(p)]
    if markers:
        failures.append(f"imported: marker written {markers}")
    others = _collapse([e for e in escaped if e[1:] not in markers])
    if others:
        failures.append(f"escape: {', '.join(others[:6])}" + (" ..." if len(others) > 6 else ""))
    return failures


# --- the tests ---------------------------------------------------------------------------


@pytest.mark.parametrize("case_id", CASE_IDS)
def test_hostile_input(case_id: str, tmp_path: Path, preloaded: None) -> None:
    sandbox = tmp_path / "sandbox"
    harness = tmp_path / "harness"
    case = {c.id: c for c in hostile_cases(sandbox)}[case_id]
    case.setup(sandbox)
    skip = {harness, sandbox / "runs", *(sandbox / p for p in case.may_write)}
    session = tmp_path.parent  # this session's pytest-N: only this test writes there now
    before = _snapshot(tmp_path, skip)
    listed = _listing(session)
    watched = _watched(case, sandbox)

    res = _run_case(case, sandbox, harness)

    escaped = _diff(tmp_path, before, _snapshot(tmp_path, skip))
    escaped += [f"+{session / n}" for n in _listing(session) - listed]
    new_watched = [p for p in _watched(case, sandbox) if p not in watched]
    escaped = sorted(set(escaped) | {f"+{p}" for p in new_watched})
    failures = _judge(case, res, escaped, tmp_path)
    if case.expect_run_dir and res["exit"] == 0 and case.argv[0] == "run":
        records = list((sandbox / "runs").glob("*/mission.resolved.yaml"))
        if len(records) != 1:
            failures.append(f"records: no run directory with records under runs/ ({records})")
    # what the child left outside, named with this case's token: ours to remove
    tok = token(sandbox)
    for path in [*new_watched, *(str(session / n) for n in _listing(session) - listed)]:
        if tok in path:
            _remove(Path(path))

    RESULTS[case_id] = {
        "kind": case.kind,
        "argv": case.argv,
        "exit": res["exit"],
        "wall_s": res["wall_s"],
        "rss_growth_mb": round(res["rss_growth"] / 2**20),
        "failures": failures,
        "message": (res["stderr"].strip().splitlines() or [""])[-1][:300],
    }
    assert not failures, (
        f"{case_id}: " + "; ".join(failures) + f"\n--- argv: {case.argv}"
        f"\n--- stdout:\n{res['stdout'][-2000:]}\n--- stderr:\n{res['stderr'][-3000:]}"
    )


@pytest.fixture(scope="module", autouse=True)
def _hostile_summary():
    """After this process's cases: the counts of what they found, on stderr, and every
    case's result in ``POGS_HOSTILE_REPORT`` (one file per test worker). A report, not
    a test: each case asserts its own outcome."""
    yield
    if not RESULTS:
        return
    kinds: dict[str, int] = {}
    for result in RESULTS.values():
        for failure in result["failures"]:
            word = failure.split(":", 1)[0]
            kinds[word] = kinds.get(word, 0) + 1
    failed = sum(1 for r in RESULTS.values() if r["failures"])
    lines = [
        f"hostile inputs: {len(RESULTS)} tried, {failed} failed, "
        f"{sum(r['wall_s'] for r in RESULTS.values()):.0f} s in children",
        "failures by kind: " + (", ".join(f"{k} {n}" for k, n in sorted(kinds.items())) or "none"),
    ]
    print("\n" + "\n".join(lines), file=sys.__stderr__)
    report = os.environ.get("POGS_HOSTILE_REPORT")
    if report:
        worker = os.environ.get("PYTEST_XDIST_WORKER")
        path = Path(report) if worker is None else Path(f"{report}.{worker}")
        path.write_text(json.dumps(RESULTS, indent=1), encoding="utf-8")
