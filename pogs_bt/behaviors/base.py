"""Base classes every behaviour (built-in or plugin) derives from.

A behaviour declares, once, as class attributes:

    type_name = "wait"                       # the short name used in missions
    category = "action"                      # or "condition"
    summary = "Wait for a duration on the mission clock."
    class Params(NodeParams):                # typed parameters with defaults/descriptions
        duration: float = Field(1.0, ge=0, description="Seconds to wait.")
    reads = ("scene_model",)                 # fixed blackboard keys (scoped like ports)
    writes = ()

Parameters may be ``{key}`` references, resolved at tick time and validated with
the same field type. Fields typed :data:`OutputKey` name the key a result is
written to; :data:`KeyName` fields name a key to read or write directly.
"""

from __future__ import annotations

import functools
import logging
import types
from abc import abstractmethod
from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar, Literal, Union, get_args, get_origin

import py_trees
from py_trees.common import Access, Status
from pydantic import BaseModel, ConfigDict, PydanticUserError, TypeAdapter, ValidationError

from pogs_bt import blackboard
from pogs_bt.blackboard import Scope
from pogs_bt.errors import PogsError
from pogs_bt.jobs import Job, JobFailed, JobState, SteppedJob
from pogs_bt.paths import PathRefused
from pogs_bt.refs import Ref, RefList, Template, render_template
from pogs_bt.runtime import Runtime

log = logging.getLogger("pogs_bt.behaviors")


class _OutputMarker:
    def __repr__(self) -> str:
        return "OutputKey"


class _KeyMarker:
    def __init__(self, access: str) -> None:
        self.access = access

    def __repr__(self) -> str:
        return f"KeyName({self.access})"


class _PathMarker:
    def __init__(self, kind: str) -> None:
        self.kind = kind  # "output" (under the run directory) or "input" (to read)

    def __repr__(self) -> str:
        return f"Path({self.kind})"


OUTPUT = _OutputMarker()
OutputKey = Annotated[str, OUTPUT]
"""A parameter naming the blackboard key a behaviour writes a result to."""
ReadKey = Annotated[str, _KeyMarker("read")]
WriteKey = Annotated[str, _KeyMarker("write")]
OutputDir = Annotated[str, _PathMarker("output")]
"""A folder a behaviour writes, relative to the run directory (no absolute path, no
``..``); the loader checks a literal one, :meth:`PathPolicy.output` every one."""
InputPath = Annotated[str, _PathMarker("input")]
"""A file or folder a behaviour reads, inside the mission's folders; the loader checks
a literal one, :meth:`PathPolicy.readable` every one."""


class NodeParams(BaseModel):
    """Base of every node's parameter model: unknown parameters are errors, and no
    number is NaN or infinite."""

    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True, allow_inf_nan=False)


def path_marker(params: type[BaseModel], name: str) -> _PathMarker | None:
    """The path marker (:data:`OutputDir`, :data:`InputPath`) of a field, or None."""
    info = params.model_fields[name]
    metas = list(info.metadata)
    if get_origin(info.annotation) is Annotated:
        metas += list(get_args(info.annotation)[1:])
    return next((m for m in metas if isinstance(m, _PathMarker)), None)


def field_marker(params: type[BaseModel], name: str) -> Any:
    """The OutputKey/KeyName marker of a field, or None."""
    info = params.model_fields[name]
    for meta in info.metadata:
        if meta is OUTPUT or isinstance(meta, _KeyMarker):
            return meta
    ann = info.annotation
    if get_origin(ann) is Annotated:
        for meta in get_args(ann)[1:]:
            if meta is OUTPUT or isinstance(meta, _KeyMarker):
                return meta
    return None


@functools.cache
def field_adapter(params: type[BaseModel], name: str) -> TypeAdapter:
    """A validator for one field (its type plus constraints such as ``ge=0``); cached."""
    info = params.model_fields[name]
    annotation = (
        info.annotation if not info.metadata else Annotated[info.annotation, *info.metadata]  # type: ignore[valid-type]
    )
    try:  # the parameter model's rules hold at tick time too (no NaN from the blackboard)
        return TypeAdapter(annotation, config=ConfigDict(allow_inf_nan=False))
    except PydanticUserError:  # a model type carries its own config
        return TypeAdapter(annotation)


@dataclass(frozen=True)
class ParamInfo:
    name: str
    type: str
    default: Any
    required: bool
    description: str
    role: str  # "input", "output", "read-key", "write-key"


def _type_text(annotation: Any) -> str:
    """A short, human type name: ``float``, ``'all' | 'one'``, ``int | 'forever'``."""
    origin = get_origin(annotation)
    if origin is Annotated:
        return _type_text(get_args(annotation)[0])
    if origin is Literal:
        return " | ".join(repr(a) for a in get_args(annotation))
    if origin in (Union, types.UnionType):
        return " | ".join(_type_text(a) for a in get_args(annotation))
    if origin is not None:
        args = ", ".join(_type_text(a) for a in get_args(annotation))
        return f"{getattr(origin, '__name__', str(origin))}[{args}]" if args else str(origin)
    if annotation is Any:
        return "any"
    if annotation is type(None):
        return "None"
    return getattr(annotation, "__name__", str(annotation).replace("typing.", ""))


def param_infos(params: type[BaseModel]) -> list[ParamInfo]:
    infos = []
    for name, info in params.model_fields.items():
        marker = field_marker(params, name)
        role = "input"
        if marker is OUTPUT:
            role = "output"
        elif isinstance(marker, _KeyMarker):
            role = f"{marker.access}-key"
        required = info.is_required()
        infos.append(
            ParamInfo(
                name=name,
                type=_type_text(info.annotation),
                default=None if required else info.get_default(call_default_factory=True),
                required=required,
                description=info.description or "",
                role=role,
            )
        )
    return infos


@dataclass
class BuiltNode:
    """What the builder hands a node: where it is and its (possibly referencing) params."""

    path: str
    scope: Scope
    values: dict[str, Any] = field(default_factory=dict)  # literal | Ref | Template
    keys: dict[str, str] = field(default_factory=dict)  # output/key fields -> absolute key
    fixed_keys: dict[str, str] = field(default_factory=dict)  # declared reads/writes -> absolute


class NodeError(PogsError):
    """A behaviour failed in a way that is a bug or a misconfiguration, not a task failure."""


class PogsBehaviour(py_trees.behaviour.Behaviour):
    """A leaf of a pogs-bt tree: reads its parameters and the blackboard, writes results."""

    type_name: ClassVar[str] = ""
    category: ClassVar[str] = "action"
    summary: ClassVar[str] = ""
    Params: ClassVar[type[NodeParams]] = NodeParams
    reads: ClassVar[tuple[str, ...]] = ()
    writes: ClassVar[tuple[str, ...]] = ()

    def __init__(self, name: str, node: BuiltNode) -> None:
        super().__init__(name=name)
        self.node = node
        self.pogs_path = node.path
        self.runtime: Runtime | None = None
        self._client = self.attach_blackboard_client(name=node.path)
        for absolute in self._keys_of_access("read"):
            self._client.register_key(blackboard.storage_key(absolute), access=Access.READ)
        for absolute in self._keys_of_access("write"):
            self._client.register_key(blackboard.storage_key(absolute), access=Access.WRITE)

    @classmethod
    def build(cls, name: str, node: BuiltNode, children: list[Any]) -> PogsBehaviour:
        return cls(name=name, node=node)

    def _keys_of_access(self, access: str) -> set[str]:
        keys: set[str] = set()
        for fname, absolute in self.node.keys.items():
            marker = field_marker(self.Params, fname)
            writes = marker is OUTPUT or (
                isinstance(marker, _KeyMarker) and marker.access == "write"
            )
            if (access == "write") == writes:
                keys.add(absolute)
        for value in self.node.values.values():
            refs = [value] if isinstance(value, Ref) else list(getattr(value, "refs", ()))
            if access == "read":
                keys.update(r.absolute for r in refs)
        for local, absolute in self.node.fixed_keys.items():
            if (access == "read" and local in self.reads) or (
                access == "write" and local in self.writes
            ):
                keys.add(absolute)
        return keys

    # -- lifecycle -----------------------------------------------------------------
    def setup(self, **kwargs: Any) -> None:
        self.runtime = kwargs.get("runtime")

    @property
    def rt(self) -> Runtime:
        if self.runtime is None:
            raise NodeError(f"{self.pogs_path}: behaviour used before setup(runtime=...)")
        return self.runtime

    # -- parameters ----------------------------------------------------------------
    def params(self) -> Any:
        """This node's parameters with every reference resolved now, validated by type."""
        resolved: dict[str, Any] = {}
        for fname, value in self.node.values.items():
            if isinstance(value, Ref):
                raw = self._read_absolute(value.absolute, what=f"parameter '{fname}'")
                try:
                    resolved[fname] = field_adapter(self.Params, fname).validate_python(raw)
                except ValidationError as exc:
                    raise NodeError(
                        f"{self.pogs_path}: parameter '{fname}' from {{{value.key}}} = {raw!r}: "
                        f"{exc.errors()[0]['msg']}"
                    ) from None
            elif isinstance(value, RefList):
                resolved[fname] = [
                    self._read_absolute(i.absolute, what=f"parameter '{fname}'")
                    if isinstance(i, Ref)
                    else i
                    for i in value.items
                ]
            elif isinstance(value, Template):
                values = {
                    r.key: self._read_absolute(r.absolute, what=f"parameter '{fname}'")
                    for r in value.refs
                }
                resolved[fname] = render_template(value, values)
            else:
                resolved[fname] = value
        for fname, absolute in self.node.keys.items():
            resolved[fname] = absolute
        return self.Params.model_validate(resolved)

    # -- blackboard ----------------------------------------------------------------
    def _read_absolute(self, absolute: str, what: str = "key") -> Any:
        head, _, path = absolute.partition(".")
        try:
            value = self._client.get(head)
        except KeyError:
            raise NodeError(
                f"{self.pogs_path}: {what} reads blackboard key {head}, which is not set"
            ) from None
        for part in path.split(".") if path else ():
            # dotted access walks mappings by key and objects by attribute
            if isinstance(value, dict) and part in value:
                value = value[part]
            elif hasattr(value, part):
                value = getattr(value, part)
            else:
                raise NodeError(
                    f"{self.pogs_path}: {what} reads {absolute}, but {head} has no '{part}'"
                    + (
                        f" (it has: {', '.join(map(str, value))})"
                        if isinstance(value, dict)
                        else ""
                    )
                )
        return value

    def _key(self, key: str) -> str:
        if key in self.node.keys:
            return self.node.keys[key]
        if key in self.node.fixed_keys:
            return self.node.fixed_keys[key]
        return self.node.scope.resolve(key)

    def read(self, key: str, default: Any = ...) -> Any:
        """Read a declared key (or an output/key parameter) in this node's scope; dotted
        names walk into mappings and attributes (``target.name``)."""
        absolute = self._key(key)
        try:
            return self._read_absolute(absolute)
        except NodeError:
            if default is not ...:
                return default
            raise

    def write(self, key: str, value: Any) -> None:
        """Write a declared key or the key named by an output parameter."""
        absolute = self._key(key)
        value = blackboard.check_type(absolute, value)
        self._client.set(blackboard.storage_key(absolute), value, overwrite=True)

    def emit(
        self, kind: str, *, attach: dict[str, Any] | None = None, record: bool = True, **data: Any
    ) -> dict[str, Any]:
        """Record a domain event (``events.jsonl``) attributed to this node, and return
        its record: ``data`` plus what the run's observers added (in simulation, the
        true errors), without the time, kind and node. ``attach``: in-process objects
        for the observers (arrays, the scene model), never recorded; ``record=False``:
        for the observers only."""
        if self.runtime is None:
            return dict(data)
        event = self.runtime.events.emit(
            kind, node=self.pogs_path, attach=attach, record=record, **data
        )
        return {k: v for k, v in event.items() if k not in ("t", "event", "node")}


class Condition(PogsBehaviour):
    """A leaf that answers a question at once: SUCCESS (holds) or FAILURE (does not)."""

    category: ClassVar[str] = "condition"


class JobBehaviour(PogsBehaviour):
    """The one template for long actions: start a job, poll each tick, cancel on halt.

    Subclasses implement :meth:`make_job` (called in ``initialise``) and may
    override :meth:`on_success` to write outputs from the job's result. A job's
    ``JobFailed`` ends the behaviour with FAILURE; any other error in the job is a
    bug and raises :class:`NodeError`, which halts the run naming this node.
    """

    def __init__(self, name: str, node: BuiltNode) -> None:
        super().__init__(name, node)
        self.job: Job | None = None

    @abstractmethod
    def make_job(self) -> Job:
        """Create (not start) the job for this activation; parameters are resolved here."""

    def on_success(self, result: Any) -> Status:
        return Status.SUCCESS

    def on_failure(self, message: str) -> Status:
        return Status.FAILURE

    def initialise(self) -> None:
        try:
            self.job = self.make_job()
        except (JobFailed, PathRefused) as exc:  # bad input found before starting: a FAILURE
            self.job = None
            self.feedback_message = str(exc)
            self.emit("job_failed", job=self.type_name, message=str(exc))
            return
        self.rt.jobs.add(self.job)
        self.job.start()
        self.feedback_message = f"started {self.job.name}"
        self.emit("job_started", job=self.job.name)

    def update(self) -> Status:
        job = self.job
        if job is None:
            return Status.FAILURE
        state = job.poll_at(self.rt.clock.now()) if isinstance(job, SteppedJob) else job.poll()
        if state is JobState.RUNNING or state is JobState.PENDING:
            pct = f" {job.progress * 100:.0f}%" if job.progress is not None else ""
            self.feedback_message = f"{job.name}{pct} {job.message}".strip()
            return Status.RUNNING
        if state is JobState.SUCCEEDED:
            self.emit("job_succeeded", job=job.name)
            self.feedback_message = job.message or f"{job.name} done"
            return self.on_success(job.result)
        if state is JobState.FAILED:
            if job.error is not None and job.error_trace:
                raise NodeError(
                    f"{self.pogs_path}: job {job.name} crashed: {job.message}\n{job.error_trace}"
                )
            self.emit("job_failed", job=job.name, message=job.message)
            self.feedback_message = job.message or f"{job.name} failed"
            return self.on_failure(job.message)
        self.feedback_message = f"{job.name} cancelled"
        return Status.FAILURE

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self.job is not None and not self.job.state.done:
            self.job.cancel()
            self.emit("job_cancelled", job=self.job.name)
            self.feedback_message = f"{self.job.name} cancelled"
