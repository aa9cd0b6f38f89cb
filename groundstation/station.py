"""The ground station's state: settings, tokens, vehicle keys, vehicles, browser hub,
recorder, 3D view.

One :class:`Station` lives on ``app.state.station`` for the app's lifetime. Agent messages
enter through :meth:`Station.ingest_text` / :meth:`Station.ingest_heatmap` (validated by the
protocol module), are remembered per vehicle, fanned out to browsers unchanged, and offered
to the recorder and the 3D view (both on their own threads). Commands leave through
:meth:`Station.command`, which logs them and their acks to browsers and the recording.

Browser-only messages (JSON, on the browser stream besides the agent's own):
``{"type": "link", "vehicle_id", "connected", "t"}`` when an agent connects or goes away,
``{"type": "command_log", "t", "id", "kind", "ok", "reason"}`` when a command is sent
(``ok`` null) and when its ack arrives, ``{"type": "client", "t", "dropped", "queued"}`` once
a second with that browser's own drop counter.
"""

from __future__ import annotations

import json
import logging
import time
import uuid
from collections import Counter
from typing import Any

from groundstation.enrolment import VehicleKeys
from groundstation.hub import TelemetryHub
from groundstation.profiles import ProfileStore
from groundstation.recorder import CommandRecord, Recorder
from groundstation.scene import SceneView
from groundstation.security import Role, Tokens
from groundstation.settings import Settings
from groundstation.shares import RecordingShares
from groundstation.vehicles import VehicleRegistry, VehicleSession
from onboard_agent.heatmap_frame import decode_heatmap
from onboard_agent.protocol import (
    Ack,
    Command,
    CommandBody,
    Hello,
    ProtocolError,
    parse_agent_message,
)

log = logging.getLogger(__name__)
DEFAULT_PROFILE = "40hz"


class Station:
    def __init__(self, settings: Settings, tokens: Tokens, scene: SceneView | None) -> None:
        self.settings = settings
        self.tokens = tokens
        self.keys = VehicleKeys.in_dir(settings.data_dir)
        self.scene = scene
        self.hub = TelemetryHub(settings.browser_queue)
        self.vehicles = VehicleRegistry(settings.vehicle_expiry_s)
        self.recorder = Recorder(settings.recordings_dir)
        self.shares = RecordingShares()
        self.profiles = ProfileStore(settings.profiles_dir)
        self.started = time.time()
        # per token (role): 3D-view session key -> expiry (monotonic s)
        self.viz_sessions: dict[Role, dict[str, float]] = {}
        self.streams: Counter[Role] = Counter()  # browser streams open, per token (role)

    def close(self) -> None:
        self.recorder.close()
        if self.scene is not None:
            self.scene.close()

    # ---- agents -------------------------------------------------------------------------
    def connect(self, hello: Hello) -> VehicleSession:
        session = self.vehicles.attach(hello)
        self._link(session, True)
        log.info("vehicle %s connected (agent %s)", hello.vehicle_id, hello.agent_version)
        return session

    def disconnect(self, session: VehicleSession) -> None:
        if self.vehicles.sessions.get(session.vehicle_id) is not session:
            session.connected = False  # replaced by a newer connection: stay quiet
            return
        self.vehicles.detach(session)
        self._link(session, False)
        log.info("vehicle %s disconnected", session.vehicle_id)

    def _link(self, session: VehicleSession, up: bool) -> None:
        self.hub.publish(session.vehicle_id, link_message(session, up))

    def ingest_text(self, session: VehicleSession, text: str) -> None:
        """One JSON frame from an agent. Malformed ones are counted and logged, then ignored."""
        session.last_seen = time.time()
        try:
            msg = parse_agent_message(text)
            if isinstance(msg, Hello):
                raise ProtocolError("agent message: a second 'hello' on one connection")
        except ProtocolError as exc:
            session.malformed += 1
            log.warning("vehicle %s: rejected message: %s", session.vehicle_id, exc)
            return
        session.received += 1
        if isinstance(msg, Ack):
            if not self.vehicles.resolve(session, msg):
                log.warning("vehicle %s: ack for unknown command %s", session.vehicle_id, msg.id)
            return
        session.remember(msg, text)
        self.hub.publish(session.vehicle_id, text)
        self.recorder.offer(session.vehicle_id, msg)
        if self.scene is not None:
            self.scene.offer(session.vehicle_id, msg)

    def ingest_heatmap(self, session: VehicleSession, data: bytes) -> None:
        """One binary heatmap frame from an agent."""
        session.last_seen = time.time()
        try:
            heatmap = decode_heatmap(data)
        except ProtocolError as exc:
            session.malformed += 1
            log.warning("vehicle %s: rejected heatmap: %s", session.vehicle_id, exc)
            return
        session.received += 1
        session.heatmaps[heatmap.kind] = data
        self.hub.publish(session.vehicle_id, data)
        self.recorder.offer(session.vehicle_id, heatmap)
        if self.scene is not None:
            self.scene.offer(session.vehicle_id, heatmap)

    # ---- commands -----------------------------------------------------------------------
    async def command(self, vehicle_id: str, body: CommandBody) -> Ack:
        """Relay one command and return the vehicle's ack (see VehicleRegistry.command)."""
        cmd = Command(id=uuid.uuid4().hex, body=body)
        self._command_log(vehicle_id, cmd.id, body.kind, None, None)
        try:
            ack = await self.vehicles.command(vehicle_id, cmd, self.settings.command_timeout_s)
        except Exception as exc:
            self._command_log(vehicle_id, cmd.id, body.kind, False, str(exc))
            raise
        self._command_log(vehicle_id, cmd.id, body.kind, ack.ok, ack.reason)
        return ack

    def _command_log(
        self, vid: str, cid: str, kind: str, ok: bool | None, reason: str | None
    ) -> None:
        t = time.time()
        msg = {"type": "command_log", "t": t, "id": cid, "kind": kind, "ok": ok, "reason": reason}
        self.hub.publish(vid, json.dumps(msg))
        state = "sent" if ok is None else ("ok" if ok else f"refused: {reason}")
        self.recorder.offer(vid, CommandRecord(t, f"{kind} {cid}: {state}", ok))

    # ---- snapshots ----------------------------------------------------------------------
    def snapshot(self, vehicle_id: str) -> list[str | bytes]:
        """What a newly connected browser gets first: link state, latest of each type,
        recent events and the last heatmap of each kind."""
        session = self.vehicles.current().get(vehicle_id)
        if session is None:
            return [
                json.dumps(
                    {"type": "link", "vehicle_id": vehicle_id, "connected": False, "t": time.time()}
                )
            ]
        out: list[str | bytes] = [link_message(session, session.connected)]
        out += [t for k, t in session.latest_text.items() if k != "event"]
        out += [e.model_dump_json() for e in session.events]
        out += list(session.heatmaps.values())
        return out

    def vehicle_profile(self, session: VehicleSession) -> str:
        """The vehicle's active profile: from its latest state, else its hello, else 40hz."""
        state = session.latest.get("state")
        name = getattr(state, "profile", None) or session.hello.profile
        return name or DEFAULT_PROFILE

    def vehicle_summary(self, session: VehicleSession) -> dict[str, Any]:
        return {
            "vehicle_id": session.vehicle_id,
            "connected": session.connected,
            "connected_at": session.connected_at,
            "last_seen_age_s": max(0.0, time.time() - session.last_seen),
            "agent_version": session.hello.agent_version,
            "profile": self.vehicle_profile(session),
            "profiles": session.hello.profiles,
            "received": session.received,
            "malformed": session.malformed,
            "browsers": self.hub.subscribers(session.vehicle_id),
            "browser_dropped": self.hub.dropped(session.vehicle_id),
        }


def link_message(session: VehicleSession, up: bool) -> str:
    return json.dumps(
        {
            "type": "link",
            "vehicle_id": session.vehicle_id,
            "connected": up,
            "t": time.time(),
            "since": session.connected_at,
        }
    )
