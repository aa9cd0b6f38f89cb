"""Mission control of the agent: the uploaded mission, its executor and its progress reports.

Commands arrive from the station (:mod:`onboard_agent.runtime.commands`); every refusal is a
:class:`~onboard_agent.errors.UserError` with the reason. Progress goes to the station as
``MissionProgress`` (through ``send``) on every executor event and every change of its
state, so the last report is always the true state (``landing`` while an aborted mission
comes down, then ``aborted``); mission events go to the event log as agent events (through
``event``), except the once-a-second ``progress`` ticks, which only move the progress bar.
``mission_start`` on a paused mission resumes it; ``mission_pause`` pauses (a second pause
changes nothing).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from pydantic import BaseModel

from onboard_agent import protocol as proto
from onboard_agent.errors import UserError
from onboard_agent.flight.executor import MissionEvent, MissionExecutor
from onboard_agent.flight.mission import Mission, mission_from_dict
from onboard_agent.flight.stack import FlightStack

ACTIVE = ("running", "paused", "landing")
PROGRESS_STATES = ("idle", "uploaded", "running", "paused", "landing", "done", "aborted",
                   "failed")


class MissionControl:
    """Upload, start/resume, pause, abort and land (see module doc)."""

    def __init__(self, stack: FlightStack, speed_cap: Callable[[], float],
                 event: Callable[[str, str, str], None],
                 send: Callable[[BaseModel], object] | None) -> None:
        self.stack = stack
        self._speed_cap = speed_cap
        self._event = event
        self.send = send  # None: no station to report progress to
        self.mission: Mission | None = None
        self.mission_id: str | None = None
        self.executor: MissionExecutor | None = None

    @property
    def active(self) -> bool:
        return self.executor is not None and self.executor.state in ACTIVE

    def upload(self, mission_id: str, data: dict[str, Any]) -> dict[str, Any]:
        if self.active:
            raise UserError("mission_upload: a mission is running; abort it first")
        mission = mission_from_dict(data, f"mission {mission_id}", self._speed_cap())
        self.mission, self.mission_id = mission, mission_id
        self._progress("uploaded", 0)
        return {"steps": len(mission.steps)}

    def start(self) -> dict[str, Any]:
        if self.mission is None:
            raise UserError("mission_start: no mission uploaded")
        ex = self.executor
        if ex is not None and ex.state == "paused":
            ex.resume()
            return {"state": "running"}
        if self.active:
            raise UserError(f"mission_start: the mission is already {ex.state if ex else ''}")
        self.executor = self.stack.executor(self.mission, self._on_event, self._on_state)
        self.executor.start()
        return {"state": "running"}

    def pause(self) -> dict[str, Any]:
        ex = self._running()
        if ex.state == "landing":
            raise UserError("mission_pause: the vehicle is landing")
        ex.pause()
        return {"state": ex.state}

    def abort(self) -> dict[str, Any]:
        self._running().abort("operator abort")
        return {"state": "aborting"}

    def land(self) -> dict[str, Any]:
        ex = self.executor
        if ex is not None and ex.state in ACTIVE:
            ex.abort("operator land")
        res = self.stack.offboard.land_px4()
        if not res.accepted:
            raise UserError(f"land: PX4 answered {res.result_name}")
        return {"result": res.result_name}

    def shutdown(self) -> None:
        """The agent stops: abort a running mission (the vehicle is left to PX4)."""
        if self.executor is not None and self.active:
            self.executor.abort("agent shutting down")

    def _running(self) -> MissionExecutor:
        ex = self.executor
        if ex is None or ex.state not in ACTIVE:
            raise UserError("no mission is running")
        return ex

    def _on_event(self, ev: MissionEvent) -> None:
        if ev.kind != "progress":
            level = "warning" if ev.kind in ("failsafe", "aborted", "failed") else "info"
            self._event(level, "mission", f"{ev.kind}: {ev.message}" if ev.message else ev.kind)
        ex = self.executor
        if ex is not None:
            self._progress(ex.state, max(ex.step, 0))

    def _on_state(self, state: str) -> None:
        ex = self.executor
        self._progress(state, max(ex.step, 0) if ex is not None else 0)

    def _progress(self, state: str, step: int) -> None:
        if self.send is None or self.mission is None:
            return
        st = "done" if state == "finished" else state if state in PROGRESS_STATES else "running"
        self.send(proto.MissionProgress(t=time.time(), state=st,  # type: ignore[arg-type]
                                        mission_id=self.mission_id, step=step,
                                        steps=len(self.mission.steps)))
