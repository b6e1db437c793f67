"""Generic behaviours: wait, log, set/check blackboard values, succeed, fail."""

from __future__ import annotations

import logging
import operator
from typing import Any, Literal

from py_trees.common import Status
from pydantic import Field

from pogs_bt.behaviors.base import (
    Condition,
    NodeError,
    NodeParams,
    PogsBehaviour,
    ReadKey,
    WriteKey,
)
from pogs_bt.plugins import behavior

mission_log = logging.getLogger("pogs_bt.mission")


@behavior
class Wait(PogsBehaviour):
    type_name = "wait"
    summary = "Wait for a duration on the mission clock (simulated or wall), without blocking."

    class Params(NodeParams):
        duration: float = Field(1.0, ge=0, description="Seconds to wait.")

    def initialise(self) -> None:
        self._until = self.rt.clock.now() + self.params().duration

    def update(self) -> Status:
        remaining = self._until - self.rt.clock.now()
        if remaining <= 1e-9:
            self.feedback_message = "done"
            return Status.SUCCESS
        self.feedback_message = f"{remaining:.2f} s left"
        return Status.RUNNING


@behavior
class Log(PogsBehaviour):
    type_name = "log"
    summary = "Write a message to the run log; {key} in the text shows blackboard values."

    class Params(NodeParams):
        message: str = Field(description="Text; {key} is replaced by the key's value.")
        level: Literal["debug", "info", "warning", "error"] = Field("info", description="Level.")

    def update(self) -> Status:
        p = self.params()
        mission_log.log(logging.getLevelName(p.level.upper()), "%s", p.message)
        self.emit("log", level=p.level, message=p.message)
        self.feedback_message = p.message
        return Status.SUCCESS


@behavior
class SetValue(PogsBehaviour):
    type_name = "set"
    summary = "Set a blackboard key (or add to a number, or append to a list)."

    class Params(NodeParams):
        key: WriteKey = Field(description="Key to write, in this node's scope.")
        value: Any = Field(description="Value; may be a {key} reference.")
        mode: Literal["set", "add", "append"] = Field(
            "set", description="Replace, add to a number, or append to a list."
        )

    def update(self) -> Status:
        p = self.params()
        if p.mode == "set":
            new = p.value
        else:
            current = self.read("key", default=None)
            new = (current or 0) + p.value if p.mode == "add" else [*(current or []), p.value]
        self.write("key", new)
        self.feedback_message = f"{self.node.keys['key']} = {new!r}"
        return Status.SUCCESS


_OPS: dict[str, Any] = {
    "==": operator.eq,
    "!=": operator.ne,
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
    "in": lambda a, b: a in b,
    "not_in": lambda a, b: a not in b,
}
Op = Literal[
    "==", "!=", "<", "<=", ">", ">=", "in", "not_in", "exists", "missing", "truthy", "falsy"
]


@behavior
class Check(Condition):
    type_name = "check"
    summary = "Succeed when a blackboard value meets a comparison, else fail."

    class Params(NodeParams):
        key: ReadKey = Field(description="Key to test, in this node's scope.")
        op: Op = Field("==", description="Comparison; exists/missing/truthy/falsy take no value.")
        value: Any = Field(None, description="Right-hand side; may be a {key} reference.")

    def update(self) -> Status:
        p = self.params()
        present = True
        try:
            current = self._read_absolute(p.key)  # dotted names walk into mappings
        except NodeError:
            present, current = False, None
        if p.op in ("exists", "missing"):
            ok = present == (p.op == "exists")
        elif not present:
            self.feedback_message = f"{p.key} is not set"
            return Status.FAILURE
        elif p.op in ("truthy", "falsy"):
            ok = bool(current) == (p.op == "truthy")
        else:
            try:
                ok = bool(_OPS[p.op](current, p.value))
            except TypeError as exc:
                self.feedback_message = f"cannot compare {current!r} {p.op} {p.value!r}: {exc}"
                return Status.FAILURE
        self.feedback_message = f"{p.key}={current!r} {p.op} {p.value!r}: {'yes' if ok else 'no'}"
        return Status.SUCCESS if ok else Status.FAILURE


@behavior
class Succeed(PogsBehaviour):
    type_name = "succeed"
    summary = "Succeed at once (a placeholder or the end of a fallback)."

    def update(self) -> Status:
        return Status.SUCCESS


@behavior
class Fail(PogsBehaviour):
    type_name = "fail"
    summary = "Fail at once with a message (e.g. the last branch of a fallback)."

    class Params(NodeParams):
        message: str = Field("failed", description="Why; shown as feedback and logged.")

    def update(self) -> Status:
        self.feedback_message = self.params().message
        self.emit("fail", message=self.feedback_message)
        return Status.FAILURE
