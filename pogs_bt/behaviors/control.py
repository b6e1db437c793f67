"""Composites and decorators, registered like any behaviour.

They wrap py_trees' own classes where those fit. Timeout and the guard are ours:
py_trees' Timeout reads the wall clock (wrong under simulated time) and its
EternalGuard takes a Python callable, which a YAML mission cannot give.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated, Any, ClassVar, Literal

import py_trees
from py_trees import composites, decorators
from py_trees.common import OneShotPolicy, ParallelPolicy, Status
from pydantic import Field

from pogs_bt.behaviors.base import BuiltNode, NodeParams
from pogs_bt.plugins import behavior


class _Control:
    """Mixin giving composites/decorators the same declaration as behaviours."""

    type_name: ClassVar[str]
    category: ClassVar[str]
    summary: ClassVar[str]
    Params: ClassVar[type[NodeParams]] = NodeParams
    aliases: ClassVar[tuple[str, ...]] = ()
    pogs_path: str = ""


# --- composites ----------------------------------------------------------------------


@behavior
class SequenceNode(_Control):
    type_name = "sequence"
    category = "composite"
    summary = "Run children in order; fail on the first failure, succeed when all succeed."

    class Params(NodeParams):
        memory: bool = Field(
            True,
            description="Resume at the running child (True) or re-check earlier children every "
            "tick (False).",
        )

    @classmethod
    def build(cls, name: str, node: BuiltNode, children: list[Any]) -> py_trees.behaviour.Behaviour:
        return composites.Sequence(name=name, memory=node.values["memory"], children=children)


@behavior
class SelectorNode(_Control):
    type_name = "selector"
    category = "composite"
    aliases = ("fallback",)
    summary = "Try children in order until one succeeds (a fallback); fail if all fail."

    class Params(NodeParams):
        memory: bool = Field(
            False,
            description="Resume at the running child (True) or re-try higher-priority children "
            "every tick (False, reactive).",
        )

    @classmethod
    def build(cls, name: str, node: BuiltNode, children: list[Any]) -> py_trees.behaviour.Behaviour:
        return composites.Selector(name=name, memory=node.values["memory"], children=children)


@behavior
class ParallelNode(_Control):
    type_name = "parallel"
    category = "composite"
    summary = "Tick all children every tick; any failure fails; success per policy."

    class Params(NodeParams):
        policy: Literal["all", "one", "selected"] = Field(
            "all", description="Succeed when all, any one, or the selected children succeed."
        )
        selected: list[str] = Field(
            default_factory=list, description="Child names for policy 'selected'."
        )
        synchronise: bool = Field(
            True, description="Do not re-tick children that already succeeded."
        )

    @classmethod
    def build(cls, name: str, node: BuiltNode, children: list[Any]) -> py_trees.behaviour.Behaviour:
        v = node.values
        if v["policy"] == "all":
            policy: Any = ParallelPolicy.SuccessOnAll(synchronise=v["synchronise"])
        elif v["policy"] == "one":
            policy = ParallelPolicy.SuccessOnOne()
        else:
            chosen = [c for c in children if c.name in set(v["selected"])]
            policy = ParallelPolicy.SuccessOnSelected(children=chosen, synchronise=v["synchronise"])
        return composites.Parallel(name=name, policy=policy, children=children)


# --- decorators ----------------------------------------------------------------------


@behavior
class RetryNode(_Control):
    type_name = "retry"
    category = "decorator"
    summary = "Re-run the child after a failure, up to N attempts in all."

    class Params(NodeParams):
        attempts: int = Field(3, ge=1, description="Attempts in all, the first included.")

    @classmethod
    def build(cls, name: str, node: BuiltNode, children: list[Any]) -> py_trees.behaviour.Behaviour:
        return decorators.Retry(name=name, child=children[0], num_failures=node.values["attempts"])


class _ClockTimeout(decorators.Decorator):
    """Fail and halt the child once it has been RUNNING longer than ``duration`` (mission clock)."""

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, duration: float) -> None:
        super().__init__(name=name, child=child)
        self.duration = duration
        self.runtime: Any = None
        self._started = 0.0

    def setup(self, **kwargs: Any) -> None:
        self.runtime = kwargs.get("runtime")

    def _now(self) -> float:
        return self.runtime.clock.now() if self.runtime is not None else 0.0

    def initialise(self) -> None:
        self._started = self._now()

    def update(self) -> Status:
        elapsed = self._now() - self._started
        if self.decorated.status == Status.RUNNING and elapsed >= self.duration:
            self.feedback_message = f"timed out after {elapsed:.2f} s (limit {self.duration:g} s)"
            return Status.FAILURE
        self.feedback_message = f"{elapsed:.1f}/{self.duration:g} s"
        return self.decorated.status


@behavior
class TimeoutNode(_Control):
    type_name = "timeout"
    category = "decorator"
    summary = "Fail and halt the child if it runs longer than a duration on the mission clock."

    class Params(NodeParams):
        duration: float = Field(gt=0, description="Seconds the child may run.")

    @classmethod
    def build(cls, name: str, node: BuiltNode, children: list[Any]) -> py_trees.behaviour.Behaviour:
        return _ClockTimeout(name=name, child=children[0], duration=node.values["duration"])


@behavior
class RepeatNode(_Control):
    type_name = "repeat"
    category = "decorator"
    summary = "Re-run the child after each success, N times or forever; a failure stops it."

    class Params(NodeParams):
        count: Annotated[int, Field(ge=1)] | Literal["forever"] = Field(
            "forever", description="Successes required, or 'forever'."
        )

    @classmethod
    def build(cls, name: str, node: BuiltNode, children: list[Any]) -> py_trees.behaviour.Behaviour:
        count = node.values["count"]
        n = -1 if count == "forever" else int(count)
        return decorators.Repeat(name=name, child=children[0], num_success=n)


@behavior
class InverterNode(_Control):
    type_name = "inverter"
    category = "decorator"
    summary = "Swap the child's SUCCESS and FAILURE."

    @classmethod
    def build(cls, name: str, node: BuiltNode, children: list[Any]) -> py_trees.behaviour.Behaviour:
        return decorators.Inverter(name=name, child=children[0])


@behavior
class ForceSuccessNode(_Control):
    type_name = "force_success"
    category = "decorator"
    summary = "Report SUCCESS whenever the child finishes."

    @classmethod
    def build(cls, name: str, node: BuiltNode, children: list[Any]) -> py_trees.behaviour.Behaviour:
        return decorators.FailureIsSuccess(name=name, child=children[0])


@behavior
class ForceFailureNode(_Control):
    type_name = "force_failure"
    category = "decorator"
    summary = "Report FAILURE whenever the child finishes."

    @classmethod
    def build(cls, name: str, node: BuiltNode, children: list[Any]) -> py_trees.behaviour.Behaviour:
        return decorators.SuccessIsFailure(name=name, child=children[0])


@behavior
class OneShotNode(_Control):
    type_name = "one_shot"
    category = "decorator"
    summary = "Run the child to completion once, then keep returning its final status."

    class Params(NodeParams):
        policy: Literal["on_success", "on_completion"] = Field(
            "on_success", description="Latch only after a success, or after any completion."
        )

    @classmethod
    def build(cls, name: str, node: BuiltNode, children: list[Any]) -> py_trees.behaviour.Behaviour:
        policy = (
            OneShotPolicy.ON_SUCCESSFUL_COMPLETION
            if node.values["policy"] == "on_success"
            else OneShotPolicy.ON_COMPLETION
        )
        return decorators.OneShot(name=name, child=children[0], policy=policy)


class _Guard(composites.Composite):
    """Tick ``condition`` before ``child`` every tick; when it stops holding, halt the child."""

    def __init__(
        self,
        name: str,
        condition: py_trees.behaviour.Behaviour,
        child: py_trees.behaviour.Behaviour,
    ) -> None:
        super().__init__(name=name, children=[condition, child])
        self.condition, self.guarded = condition, child

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        if self.status != Status.RUNNING:
            self.initialise()
        yield from self.condition.tick()
        if self.condition.status != Status.SUCCESS:
            was_running = self.guarded.status == Status.RUNNING
            self.feedback_message = (
                "condition stopped holding: child halted"
                if was_running
                else "condition does not hold"
            )
            if was_running:
                self.guarded.stop(Status.INVALID)  # Composite.stop(FAILURE) would leave it running
            self.current_child = self.condition
            self.stop(Status.FAILURE)
            yield self
            return
        self.current_child = self.guarded
        yield from self.guarded.tick()
        new_status = self.guarded.status
        if new_status != Status.RUNNING:
            self.stop(new_status)
        self.status = new_status
        self.feedback_message = ""
        yield self

    def update(self) -> Status:
        return self.status


@behavior
class GuardNode(_Control):
    type_name = "guard"
    category = "decorator"
    summary = "Run the child only while a condition holds; halt it and fail when it stops."

    @classmethod
    def build(cls, name: str, node: BuiltNode, children: list[Any]) -> py_trees.behaviour.Behaviour:
        condition, child = children
        return _Guard(name=name, condition=condition, child=child)


@behavior
class SubtreeNode(_Control):
    """An included subtree file; shown as one node whose child is the subtree's root."""

    type_name = "subtree"
    category = "decorator"
    summary = "Include a subtree file with arguments; its keys live in its own namespace."

    class Params(NodeParams):
        file: str = Field(description="Subtree file: a path, or a name in a trees/ folder.")
        args: dict[str, Any] = Field(default_factory=dict, description="Values for its ${params}.")
        remap: dict[str, str] = Field(
            default_factory=dict,
            description="Subtree key -> parent key, e.g. {result: '{pick_target}'}.",
        )

    @classmethod
    def build(cls, name: str, node: BuiltNode, children: list[Any]) -> py_trees.behaviour.Behaviour:
        return decorators.PassThrough(name=name, child=children[0])
