"""Station commands -> agent operations: one dispatch table, every outcome an ack.

:func:`command_table` maps each command body type of the protocol to the operation that
applies it; :class:`CommandHandler` looks the body up, counts it and turns a
:class:`~onboard_agent.errors.UserError` into a failure ack with the reason (never an
exception back to the link).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Protocol

from onboard_agent import protocol as proto
from onboard_agent.errors import UserError
from onboard_agent.radar.profile import Profile, profile_from_dict
from onboard_agent.runtime.missions import MissionControl
from onboard_agent.runtime.stats import Counters

Apply = Callable[[Any], dict[str, Any]]
"""One command body -> the ack's details."""


class Switcher(Protocol):
    """What the commands need of the agent besides its missions."""

    def switch_profile(self, ref: str) -> float: ...

    def switch_to(self, prof: Profile) -> float: ...

    def set_recording(self, on: bool) -> dict[str, Any]: ...

    @property
    def profile_mode(self) -> str: ...

    def set_profile_mode(self, mode: str, pin: str | None = None) -> dict[str, Any]: ...


def command_table(agent: Switcher, missions: MissionControl) -> dict[type, Apply]:
    """Each protocol command body type -> the operation applying it."""

    def manual(kind: str) -> None:
        if agent.profile_mode == "auto":
            raise UserError(f"{kind}: the agent chooses the profile (profile auto is on); "
                            "pin a profile or turn auto off first")

    def profile_switch(body: proto.ProfileSwitch) -> dict[str, Any]:
        manual("profile_switch")
        return {"switch_time_ms": agent.switch_profile(body.profile)}

    def profile_edit(body: proto.ProfileEdit) -> dict[str, Any]:
        manual("profile_edit")
        return {"switch_time_ms": agent.switch_to(profile_from_dict(body.profile,
                                                                    "profile_edit"))}

    return {
        proto.ProfileSwitch: profile_switch,
        proto.ProfileEdit: profile_edit,
        proto.ProfileAuto: lambda b: agent.set_profile_mode(b.mode, b.profile),
        proto.MissionUpload: lambda b: missions.upload(b.mission_id, b.mission),
        proto.MissionStart: lambda b: missions.start(),
        proto.MissionPause: lambda b: missions.pause(),
        proto.MissionAbort: lambda b: missions.abort(),
        proto.Land: lambda b: missions.land(),
        proto.RecordingSwitch: lambda b: agent.set_recording(b.on),
    }


class CommandHandler:
    """Applies one station command through the table (see module doc)."""

    def __init__(self, table: Mapping[type, Apply], counters: Counters,
                 event: Callable[[str, str, str], None]) -> None:
        self.table = table
        self.counters = counters
        self._event = event

    def __call__(self, cmd: proto.Command) -> proto.Ack:
        self.counters.inc("commands")
        body = cmd.body
        try:
            apply = self.table.get(type(body))
            if apply is None:
                raise UserError(f"command {getattr(body, 'kind', body)!r} is not supported")
            detail = apply(body)
        except UserError as exc:
            self.counters.inc("commands_refused")
            self._event("warning", "agent", f"{body.kind} refused: {exc}")
            return proto.Ack.failure(cmd, str(exc))
        return proto.Ack.success(cmd, **detail)
