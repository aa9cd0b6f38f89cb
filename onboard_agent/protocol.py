"""The agent <-> ground-station protocol, version 1 (``docs/protocol.md`` describes it).

One WebSocket per vehicle, opened by the agent. Text frames carry one JSON object each, told
apart by ``type`` (this module); binary frames carry one heatmap each (a fixed 44-byte
little-endian header followed by uint8 pixels: :mod:`onboard_agent.heatmap_frame`). The
first text frame from the agent must be :class:`Hello` (vehicle id, token, protocol
version); the station answers :class:`Welcome` or :class:`Reject` and closes. After that
the agent streams telemetry and answers every :class:`Command` with exactly one
:class:`Ack` carrying the command's id.

Anything that does not parse -- unknown ``type``, unknown or missing field, wrong type,
out-of-range value, oversized message, bad binary header -- raises :class:`ProtocolError`,
whose message names the field, the value and the limit.

Units and frames: times ``t`` are Unix seconds (the agent's clock) when the quantity was
measured; velocities ``vx, vy`` are m/s in the downward radar's array frame
(architecture.md 4.1); flow is rad/s in the same frame; altitude is m above ground; quality
is 0..255 as sent to PX4; poses are local NED (m) with a body-to-NED quaternion (w, x, y, z);
avoidance setpoints are body-frame FRD m/s and rad/s.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, model_validator

PROTOCOL_VERSION = 1
"""Bump on any incompatible change; the station rejects a hello of another version."""

MAX_TEXT_BYTES = 256 * 1024
"""Largest JSON message either side accepts (a profile or mission upload fits easily)."""

NAME_PATTERN = r"^[A-Za-z0-9_.-]{1,40}$"
KEY_PATTERN = r"^[a-z][a-z0-9_]{0,39}$"
COMMAND_ID_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"


class ProtocolError(ValueError):
    """A message that is not valid protocol: the text names field, value and limit."""


class _Msg(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


Name = Annotated[str, Field(pattern=NAME_PATTERN)]
Key = Annotated[str, Field(pattern=KEY_PATTERN)]
Time = Annotated[float, Field(ge=0, description="Unix time, s")]
Prob = Annotated[float, Field(ge=0.0, le=1.0)]
Vec3 = tuple[float, float, float]
Coord = Annotated[float, Field(ge=-1e4, le=1e4, description="m")]
MEMORY_POINTS_MAX = 2000


# ---- session --------------------------------------------------------------------------------
class Hello(_Msg):
    """First message of the agent: who it is and its token."""

    type: Literal["hello"] = "hello"
    version: int = Field(description="protocol version the agent speaks")
    vehicle_id: Name
    token: str = Field(min_length=16, max_length=256)
    agent_version: str = Field(default="", max_length=64)
    profile: Name | None = Field(default=None, description="active profile at connect time")
    profiles: list[Name] = Field(default_factory=list, max_length=64)


class Welcome(_Msg):
    """The station accepted the hello."""

    type: Literal["welcome"] = "welcome"
    version: int = PROTOCOL_VERSION
    vehicle_id: Name
    server_time: Time


class Reject(_Msg):
    """The station refused the hello (bad token, wrong version); it closes next."""

    type: Literal["reject"] = "reject"
    reason: str = Field(max_length=500)


# ---- telemetry ------------------------------------------------------------------------------
class Flow(_Msg):
    """One downward update: velocity, angular flow, altitude and quality (array frame 4.1)."""

    type: Literal["flow"] = "flow"
    t: Time
    frame: int = Field(ge=0)
    vx: float = Field(ge=-50, le=50, description="m/s along array +X")
    vy: float = Field(ge=-50, le=50, description="m/s along array +Y")
    flow_x: float = Field(ge=-100, le=100, description="rad/s, vx / altitude")
    flow_y: float = Field(ge=-100, le=100, description="rad/s, vy / altitude")
    altitude: float = Field(ge=0, le=100, description="m above ground")
    quality: int = Field(ge=0, le=255, description="as sent to PX4")


class Obstacles(_Msg):
    """One forward update: obstacle probability per sector (architecture.md 4.2)."""

    type: Literal["obstacles"] = "obstacles"
    t: Time
    frame: int = Field(ge=0)
    p_left: Prob
    p_center: Prob
    p_right: Prob


class Avoidance(_Msg):
    """The newest avoidance decision, the body-frame setpoint last sent to PX4 and the
    remembered obstacle points (the agent sends one with every ``state``)."""

    type: Literal["avoidance"] = "avoidance"
    t: Time
    action: Key = Field(description="e.g. continue, slow, stop, steer_left, steer_right")
    vx: float = Field(ge=-20, le=20, description="body forward, m/s")
    vy: float = Field(ge=-20, le=20, description="body right, m/s")
    vz: float = Field(ge=-20, le=20, description="body down, m/s")
    yaw_rate: float = Field(ge=-10, le=10, description="rad/s")
    reason: str = Field(default="", max_length=200)
    memory: list[tuple[Coord, Coord]] = Field(
        default_factory=list, max_length=MEMORY_POINTS_MAX,
        description="the agent's remembered obstacle points (its ObstacleMap), NED north / "
        "east m")


class Aiding(_Msg):
    """PX4 EKF2 aiding sources in use (estimator_status control flags)."""

    flow: bool = False
    range: bool = False
    baro: bool = False
    gps: bool = False


class Battery(_Msg):
    voltage_v: float = Field(ge=0, le=100)
    remaining: Prob | None = Field(default=None, description="fraction 0..1, None = unknown")


class Link(_Msg):
    """Health of the agent's own links, as seen on board."""

    px4_age_s: float | None = Field(default=None, ge=0, description="since last HEARTBEAT")
    down_radar_age_s: float | None = Field(default=None, ge=0, description="since last frame")
    front_radar_age_s: float | None = Field(default=None, ge=0, description="since last frame")


class VehicleState(_Msg):
    """Low-rate vehicle state (PX4 and agent)."""

    type: Literal["state"] = "state"
    t: Time
    mode: str = Field(max_length=40, description="PX4 flight mode, e.g. POSCTL, OFFBOARD")
    armed: bool
    aiding: Aiding
    battery: Battery | None = None
    link: Link = Field(default_factory=Link)
    profile: Name | None = None
    profile_modified: bool = Field(
        default=False, description="the active profile differs from the shipped one of its name")
    profile_mode: Literal["manual", "auto"] = Field(
        default="manual", description="auto: the agent chooses the profile (profile_auto)")
    profile_reason: str = Field(default="", max_length=500,
                                description="why the current profile (the last auto switch)")
    recording: bool = False


class Pose(_Msg):
    """Vehicle pose in local NED; ``source = truth`` only from a simulator."""

    type: Literal["pose"] = "pose"
    t: Time
    source: Literal["estimate", "truth"] = "estimate"
    position: Vec3 = Field(description="NED, m")
    q_wxyz: tuple[float, float, float, float] = Field(description="body -> NED")


class SceneObstacle(_Msg):
    shape: Literal["box", "cylinder"]
    center: Vec3 = Field(description="NED, m")
    size: Vec3 = Field(description="box: extents; cylinder: diameter, diameter, height (m)")


class Scene(_Msg):
    """The simulator's obstacles (sent once after connect, and on change)."""

    type: Literal["scene"] = "scene"
    obstacles: list[SceneObstacle] = Field(max_length=256)


class Timings(_Msg):
    """Stage durations of one pipeline update, ms (e.g. dsp, inference, mavlink, total)."""

    type: Literal["timings"] = "timings"
    t: Time
    pipeline: Literal["down", "front"]
    frame: int = Field(ge=0)
    stages_ms: dict[Key, Annotated[float, Field(ge=0, le=10_000)]] = Field(max_length=16)


class Counters(_Msg):
    """Monotonic counters (frames, dropped, late, telemetry_dropped, ...)."""

    type: Literal["counters"] = "counters"
    t: Time
    values: dict[Key, Annotated[int, Field(ge=0)]] = Field(max_length=32)


class Event(_Msg):
    """Something worth a line in the event log (failsafe, STATUSTEXT, avoidance, switch)."""

    type: Literal["event"] = "event"
    t: Time
    level: Literal["debug", "info", "warning", "error", "critical"]
    source: Key = Field(description="e.g. px4, failsafe, avoidance, profile, mission, agent")
    text: str = Field(min_length=1, max_length=500)


MissionStateName = Literal["idle", "uploaded", "running", "paused", "landing", "done", "aborted",
                           "failed"]


class MissionProgress(_Msg):
    """Where the vehicle is in its mission."""

    type: Literal["mission"] = "mission"
    t: Time
    state: MissionStateName
    mission_id: Name | None = None
    step: int = Field(default=0, ge=0, description="current step, 0-based")
    steps: int = Field(default=0, ge=0, description="steps in the mission")
    step_elapsed_s: float = Field(default=0.0, ge=0)


# ---- commands -------------------------------------------------------------------------------
class ProfileSwitch(_Msg):
    kind: Literal["profile_switch"] = "profile_switch"
    profile: Name


class ProfileEdit(_Msg):
    """A complete profile (the TOML tables as JSON); the agent validates it before applying."""

    kind: Literal["profile_edit"] = "profile_edit"
    profile: dict[str, Any]


class ProfileAuto(_Msg):
    """Adaptive profile selection: ``on``, ``off`` (keep the current profile) or ``pin``
    (switch to ``profile`` and keep it; auto off)."""

    kind: Literal["profile_auto"] = "profile_auto"
    mode: Literal["on", "off", "pin"]
    profile: Name | None = None

    @model_validator(mode="after")
    def _pin_names_a_profile(self) -> ProfileAuto:
        if (self.mode == "pin") != (self.profile is not None):
            raise ValueError("profile: 'pin' names a profile, 'on' and 'off' do not")
        return self


class MissionUpload(_Msg):
    """A mission document (the flight schema, as JSON); the agent validates it."""

    kind: Literal["mission_upload"] = "mission_upload"
    mission_id: Name
    mission: dict[str, Any]


class MissionStart(_Msg):
    kind: Literal["mission_start"] = "mission_start"


class MissionPause(_Msg):
    kind: Literal["mission_pause"] = "mission_pause"


class MissionAbort(_Msg):
    """Stop the mission now and hold position."""

    kind: Literal["mission_abort"] = "mission_abort"


class Land(_Msg):
    kind: Literal["land"] = "land"


class RecordingSwitch(_Msg):
    """Onboard raw capture / telemetry log on or off."""

    kind: Literal["recording"] = "recording"
    on: bool


CommandBody = Annotated[
    ProfileSwitch
    | ProfileEdit
    | ProfileAuto
    | MissionUpload
    | MissionStart
    | MissionPause
    | MissionAbort
    | Land
    | RecordingSwitch,
    Field(discriminator="kind"),
]
COMMAND_KINDS: tuple[str, ...] = (
    "profile_switch",
    "profile_edit",
    "profile_auto",
    "mission_upload",
    "mission_start",
    "mission_pause",
    "mission_abort",
    "land",
    "recording",
)

CommandId = Annotated[str, Field(pattern=COMMAND_ID_PATTERN)]


class Command(_Msg):
    """A command from the station; the agent answers with one :class:`Ack` of the same id."""

    type: Literal["command"] = "command"
    id: CommandId
    body: CommandBody


class Ack(_Msg):
    """The agent's answer to a command: ``ok`` or a reason it was refused or failed."""

    type: Literal["ack"] = "ack"
    id: CommandId
    ok: bool
    reason: str | None = Field(default=None, max_length=2000)
    detail: dict[str, Any] | None = Field(default=None, description="e.g. switch_time_ms")

    @classmethod
    def success(cls, command: Command, **detail: Any) -> Ack:
        return cls(id=command.id, ok=True, detail=detail or None)

    @classmethod
    def failure(cls, command: Command | str, reason: str) -> Ack:
        cid = command.id if isinstance(command, Command) else command
        return cls(id=cid, ok=False, reason=reason[:2000])


Telemetry = (
    Flow
    | Obstacles
    | Avoidance
    | VehicleState
    | Pose
    | Scene
    | Timings
    | Counters
    | Event
    | MissionProgress
)
AgentMessage = Annotated[Hello | Ack | Telemetry, Field(discriminator="type")]
StationMessage = Annotated[Welcome | Reject | Command, Field(discriminator="type")]

_AGENT = TypeAdapter(AgentMessage)
_STATION = TypeAdapter(StationMessage)


def _problems(exc: ValidationError) -> str:
    out = []
    for err in exc.errors()[:5]:
        loc = ".".join(str(p) for p in err["loc"]) or "(message)"
        got = err.get("input")
        secret = loc.endswith("token")  # never echo a token into a reply or a log
        shown = "" if secret or isinstance(got, dict | list) else f" (got {str(got)[:60]!r})"
        out.append(f"{loc}: {err['msg']}{shown}")
    return "; ".join(out)


def _parse(adapter: TypeAdapter[Any], text: str | bytes, who: str) -> Any:
    if len(text) > MAX_TEXT_BYTES:
        raise ProtocolError(f"{who} message: {len(text)} bytes exceeds {MAX_TEXT_BYTES}")
    try:
        return adapter.validate_json(text)
    except ValidationError as exc:
        raise ProtocolError(f"{who} message: {_problems(exc)}") from None


def parse_agent_message(text: str | bytes) -> Hello | Ack | Telemetry:
    """Validate one JSON text frame sent by an agent; :class:`ProtocolError` if invalid."""
    return _parse(_AGENT, text, "agent")


def parse_station_message(text: str | bytes) -> Welcome | Reject | Command:
    """Validate one JSON text frame sent by the station; :class:`ProtocolError` if invalid."""
    return _parse(_STATION, text, "station")


def encode(msg: BaseModel) -> str:
    """A message as its JSON text frame."""
    return msg.model_dump_json()
