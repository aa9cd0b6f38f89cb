"""``batmobility demo``: the whole system flying in simulation, in real time.

Composition (every arrow is the production interface; only the radars and PX4 are simulated):

    SimVehicle (PX4-like, MAVLink over UDP) --true state--> closed-loop radar simulator
      --raw LVDS bytes--> two EmulatedRadar rigs (TI CLI on a pty + DCA1000 on UDP)
      --dca1000:// sources--> Agent (DSP, ONNX models, flow to PX4, avoidance, missions)
      --WebSocket--> ground station (FastAPI + dashboard + viser) <-- browsers

The arena is a 6 x 6 m room (drywall, glass, metal and whiteboard walls) with a net and a
metal panel inside; the floor is one surface (``--floor``, textured carpet by default,
``polished_floor`` or ``whiteboard`` for textureless). The default mission takes off,
holds position (the loiter measurement), explores with avoidance, and lands.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import multiprocessing as mp
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from onboard_agent import protocol as proto
from onboard_agent.background import Background
from onboard_agent.errors import UserError
from onboard_agent.flight.clock import Clock, WallClock
from onboard_agent.flight.mission import Mission, MissionLimits, step_seconds
from onboard_agent.flight.params import recommended_for_profile
from onboard_agent.radar.capture import CaptureReader
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.profile import Profile, load_profile
from onboard_agent.runtime.agent import Agent
from onboard_agent.runtime.config import AgentConfig, GroundStationConfig, SourcesConfig
from onboard_agent.runtime.pipeline import single_threaded_blas
from onboard_agent.runtime.station_telemetry import euler_quaternion
from onboard_agent.sim.px4.hil_truth import (
    SIH_DRAG_PER_S,
    SIH_HEADING_ALIGN_SD_DEG,
    SIH_HEADING_CONVERGE_RAD,
    SIH_HOME_DECLINATION_DEG,
    SIH_TILT_JITTER_MRAD,
    SIH_TILT_JITTER_TAU_S,
    SIH_TRUTH_CONNECTION,
    HilTruth,
)
from onboard_agent.sim.px4.ideal import Wall
from onboard_agent.sim.px4.vehicle import SimVehicle, SimVehicleConfig, TrueState
from onboard_agent.sim.px4.wire import MemoryWire
from onboard_agent.sim.radar.adc import reconfigured, sample_impairments
from onboard_agent.sim.radar.closed_loop import RadarRenderer
from onboard_agent.sim.radar.dca1000_emulator import EmulatedRadar, FrameBytes
from onboard_agent.sim.radar.fmcw import Impairments
from onboard_agent.sim.radar.obstacles import nominal_thickness
from onboard_agent.sim.radar.scenes import make_down_scene, walls_scene
from onboard_agent.tomlio import load_model

ARENA_HALF_M = 3.0
ARENA_CENTER_NE = (2.0, 0.0)  # the vehicle starts at the NED origin, 2 m south of the centre
VEHICLE_RADIUS_M = 0.15
WALL_HEIGHT_M = 2.5


def arena_walls() -> list[tuple[str, Wall]]:
    """The arena's vertical surfaces as (material, NE segment), m."""
    h = ARENA_HALF_M
    cn, ce = ARENA_CENTER_NE

    def w(a: tuple[float, float], b: tuple[float, float]) -> Wall:
        return Wall((cn + a[0], ce + a[1]), (cn + b[0], ce + b[1]))

    return [
        ("drywall", w((h, -h), (h, h))),
        ("glass", w((h, h), (-h, h))),
        ("metal", w((-h, h), (-h, -h))),
        ("whiteboard", w((-h, -h), (h, -h))),
        ("net", w((0.6, -2.0), (0.6, -0.8))),
        ("metal", w((1.2, 0.8), (1.2, 2.0))),
    ]


def arena_scene_message() -> proto.Scene:
    """The arena's walls as boxes for the station's 3D view (NED, m)."""
    boxes = []
    for _, w in arena_walls():
        (n0, e0), (n1, e1) = w.a, w.b
        boxes.append(proto.SceneObstacle(
            shape="box", center=((n0 + n1) / 2, (e0 + e1) / 2, -WALL_HEIGHT_M / 2),
            size=(max(abs(n1 - n0), 0.05), max(abs(e1 - e0), 0.05), WALL_HEIGHT_M)))
    return proto.Scene(obstacles=boxes)


def segment_distance(p: tuple[float, float], w: Wall) -> float:
    """Distance (m) from NE point ``p`` to wall segment ``w``."""
    a, b = np.asarray(w.a), np.asarray(w.b)
    d = b - a
    t = float(np.clip(np.dot(np.asarray(p) - a, d) / max(float(np.dot(d, d)), 1e-12), 0, 1))
    return float(np.linalg.norm(np.asarray(p) - (a + t * d)))


def default_mission(duration_s: float, hover_s: float = 10.0) -> dict[str, Any]:
    """Take off, hold (loiter), explore with avoidance for the rest, land.

    A long run is split into legal steps: explore steps of at most ``limits.max_step_s``
    each, and ``limits.max_duration_s`` raised to the planned total (a ``duration_s`` whose
    plan exceeds the schema's largest ``max_duration_s`` raises ``UserError``)."""
    limits = MissionLimits()
    explore = max(5.0, duration_s - hover_s - 15.0)
    chunks = math.ceil(explore / limits.max_step_s)
    steps: list[dict[str, Any]] = [{"type": "takeoff", "altitude_m": 1.0},
                                   {"type": "hover", "duration_s": hover_s}]
    steps += [{"type": "explore", "speed_m_s": 0.4, "duration_s": explore / chunks}
              for _ in range(chunks)]
    steps.append({"type": "land"})
    doc: dict[str, Any] = {
        "name": "demo-explore",
        "description": "take off, loiter, explore the arena with avoidance, land",
        "limits": {"max_speed_m_s": 0.5, "max_altitude_m": 2.0},
        "steps": steps,
    }
    planned = sum(step_seconds(st) for st in load_model(Mission, doc, "demo mission").steps)
    most = next(m.le for m in MissionLimits.model_fields["max_duration_s"].metadata
                if hasattr(m, "le"))
    if planned > most:
        raise UserError(f"--duration {duration_s:g} s: the mission would last {planned:.0f} s, "
                        f"more than a mission may ({most:g} s)")
    doc["limits"]["max_duration_s"] = max(limits.max_duration_s, float(math.ceil(planned)))
    return doc


@dataclass
class FlightLog:
    """True-state track of the vehicle at 20 Hz and the derived summary."""

    track: list[TrueState] = field(default_factory=list)
    last_t: float = -math.inf
    hover_window: tuple[float, float] | None = None

    def record(self, s: TrueState) -> None:
        if s.t - self.last_t >= 0.05:
            self.last_t = s.t
            self.track.append(s)

    def summary(self, walls: list[tuple[str, Wall]]) -> dict[str, float]:
        """Distance flown, collisions and minimum clearance (m, from the vehicle's centre to
        the nearest wall surface: its segment less half its thickness) over ``walls``
        (material, segment), the closest approach (vehicle time, NE position, index of the
        wall in ``walls``) and the loiter deviation over the hover window."""
        flown = [s for s in self.track if s.altitude_m > 0.2]
        pts = [(s.position[0], s.position[1]) for s in flown]
        dist = sum(math.dist(a, b) for a, b in itertools.pairwise(pts))
        half = [(w, nominal_thickness(m) / 2) for m, w in walls]
        gaps = np.array([[segment_distance(p, w) - t for w, t in half] for p in pts])
        clear = list(gaps.min(axis=1)) if pts else [math.inf]
        collisions = 0
        inside = False
        for c in clear:
            hit = c < VEHICLE_RADIUS_M
            collisions += hit and not inside
            inside = hit
        out = {"distance_m": dist, "min_clearance_m": float(min(clear)),
               "collisions": float(collisions)}
        if pts:
            k = int(np.argmin(clear))
            out.update(closest_t_s=flown[k].t, closest_north_m=pts[k][0],
                       closest_east_m=pts[k][1], closest_wall=float(np.argmin(gaps[k])))
        if self.hover_window is not None:
            t0, t1 = self.hover_window
            hold = [s.position for s in self.track if t0 <= s.t <= t1]
            if len(hold) > 2:
                ref = np.asarray(hold[0][:2])
                dev = np.linalg.norm(np.asarray([h[:2] for h in hold]) - ref, axis=1)
                out["loiter_median_m"] = float(np.median(dev))
                out["loiter_p95_m"] = float(np.percentile(dev, 95))
                out["hover_height_m"] = float(np.median([-h[2] for h in hold]))
        return out


FLOOR_POINTS = 400
"""Floor scatterers of the downward scene at the start (the render budget then adapts it)."""


class ClosedLoopWorld:
    """The arena, both radars rendered from the vehicle's true state on request;
    ``floor_points`` floor scatterers (``budget_ms`` 0: that many for the whole flight)."""

    def __init__(self, truth: Callable[[], TrueState], floor: str, seed: int,
                 budget_ms: float, floor_points: int = FLOOR_POINTS) -> None:
        self.truth = truth
        self.seeds = np.random.SeedSequence(seed)
        rng = np.random.default_rng(self.seeds.spawn(1)[0])
        self.down_scene = make_down_scene(floor, rng, floor_points, center=(0.0, 0.0))
        self.front_scene = walls_scene([(m, w.a, w.b) for m, w in arena_walls()], rng, floor)
        self.budget_ms = budget_ms
        self._units: dict[str, tuple[Impairments, RadarConfig]] = {}  # role -> unit, its cfg
        self._units_lock = threading.Lock()

    def renderer(self, role: str, radar: RadarConfig) -> RadarRenderer:
        """A renderer of ``role``'s scene for ``radar`` (a random stream of its own: one per
        thread). Every renderer of a role is the same radar unit: the first draws it, a
        profile switch sends it another cfg (:func:`reconfigured`) instead of another board
        (before, each switch drew a new unit, noise 4-14 counts among it)."""
        scene = self.down_scene if role == "down" else self.front_scene
        rng = np.random.default_rng(self.seeds.spawn(1)[0])
        with self._units_lock:
            if role not in self._units:
                self._units[role] = (sample_impairments(rng, radar), radar)
            unit, was = self._units[role]
        return RadarRenderer(radar, role, scene, rng, impairments=reconfigured(unit, was, radar))

    def frames_for(self, role: str) -> Callable[[RadarConfig], FrameBytes]:
        """``EmulatedRadar`` callback: the frame source for the cfg the sensor was sent
        (each frame rendered at its start, the motion extrapolated from that state)."""
        def make(radar: RadarConfig) -> FrameBytes:
            renderer = self.renderer(role, radar)

            def frame(_index: int) -> bytes:
                raw = renderer.render(self.truth())
                renderer.adapt(self.budget_ms / 2)
                return raw

            return frame
        return make


def demo_vehicle(prof: Profile, clock: Clock, wire: MemoryWire | None = None,
                 seed: int = 0, drag_per_s: float = SIH_DRAG_PER_S) -> SimVehicle:
    """The demo's simulated PX4 for ``prof`` (on a free UDP port, or on ``wire``); ``seed``
    draws its IMU, baro, attitude and heading errors; ``drag_per_s``: its linear drag over
    mass, 1/s (SIH's airframe by default)."""
    # the parameters `batmobility px4 params --apply --mag-decl-deg 3.4` writes to a real PX4
    # (and that the SITL flights of docs/px4.md fly with), so both vehicles fly the same EKF2
    # settings, at PX4's default SITL home with its declination; SIH's linear drag (1/s)
    decl = SIH_HOME_DECLINATION_DEG
    px4_params = {prm.name: prm.value for prm in recommended_for_profile(prof, mag_decl_deg=decl)}
    return SimVehicle(SimVehicleConfig(listen_port=0, mag_declination_deg=decl,
                                       drag_per_s=drag_per_s,
                                       tilt_jitter_mrad=SIH_TILT_JITTER_MRAD,
                                       tilt_jitter_tau_s=SIH_TILT_JITTER_TAU_S,
                                       heading_align_sd_deg=SIH_HEADING_ALIGN_SD_DEG,
                                       heading_converge_rad=SIH_HEADING_CONVERGE_RAD,
                                       seed=seed),
                      clock, params=px4_params, wire=wire)


def world_state(tr: TrueState, flow_counts: list[int],
                frame_period_ms: dict[str, float | None]) -> dict[str, Any]:
    """The world's answer to a query: true state, flow messages PX4 received (quality 0 /
    > 0), radar frame periods."""
    return {"t": tr.t, "position": tr.position, "velocity": tr.velocity,
            "altitude_m": tr.altitude_m, "roll": tr.roll, "pitch": tr.pitch, "yaw": tr.yaw,
            "armed": tr.armed, "flow_counts": flow_counts, "frame_period_ms": frame_period_ms}


def _replayed(path: Path) -> Callable[[RadarConfig], FrameBytes]:
    """``EmulatedRadar`` callback streaming a capture folder's raw frames in a loop."""
    frames = [raw.data for raw in CaptureReader(path).raw_frames()]

    def make(_radar: RadarConfig) -> FrameBytes:
        return lambda index: frames[index % len(frames)]

    return make


def _world_main(conn: Connection, profile: str, floor: str, seed: int,
                budget_ms: float, replay: dict[str, Path] | None = None,
                px4_truth: str | None = None, drag_per_s: float = SIH_DRAG_PER_S) -> None:
    """The simulated hardware's process: PX4, both radar rigs, the true-state log.

    The radars render the arena from the vehicle's true state, or, with ``replay``, stream
    capture folders (role -> folder) in a loop at their real frame rate. With ``px4_truth``
    (a pymavlink connection string) the vehicle is a real PX4 SIH whose true state arrives as
    HIL_STATE_QUATERNION there; no simulated PX4 is started.

    Answers requests on ``conn``: ``("query",)`` -> state dict, ``("hover", t0, t1)`` sets the
    loiter window, ``("summary",)`` -> summary dict, ``("track", t0)`` -> true track since
    t0, ``("stop",)`` closes everything.
    """
    single_threaded_blas()  # the renderers' small matrix products, like the agent's
    prof = load_profile(profile)
    log = FlightLog()
    vehicle: SimVehicle | None = None
    hil: HilTruth | None = None
    if px4_truth is None:
        vehicle = demo_vehicle(prof, WallClock(), seed=seed, drag_per_s=drag_per_s)
        vehicle.on_step(log.record)
        vehicle.start()
        truth = vehicle.truth
    else:
        hil = HilTruth(px4_truth, on_state=log.record).start()
        truth = hil.truth
    world = ClosedLoopWorld(truth, floor, seed, budget_ms)
    rigs = {
        role: EmulatedRadar(prof.radar(role).board,
                            _replayed(replay[role]) if replay else world.frames_for(role)).start()
        for role in ("down", "front")
    }
    conn.send({"vehicle_port": vehicle.port if vehicle else None,
               "urls": {k: r.url() for k, r in rigs.items()}})
    walls = arena_walls()
    try:
        while True:
            msg = conn.recv()
            if msg[0] == "query":
                radars = {k: r.sensor.radar for k, r in rigs.items()}
                conn.send(world_state(
                    truth(), list(vehicle.flow_quality_counts) if vehicle else [0, 0],
                    {k: (r.frame_period_ms if r else None) for k, r in radars.items()}))
            elif msg[0] == "hover":
                log.hover_window = (float(msg[1]), float(msg[2]))
                conn.send(True)
            elif msg[0] == "summary":
                conn.send(log.summary(walls))
            elif msg[0] == "track":
                conn.send([(s.t, *s.position) for s in log.track if s.t >= float(msg[1])])
            else:
                break
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        for rig in rigs.values():
            rig.close()
        if vehicle is not None:
            vehicle.close()
        if hil is not None:
            hil.close()


class SimWorld:
    """The simulated PX4 and radars in a child process, reached only through their wire
    protocols (MAVLink/UDP, DCA1000/UDP, TI CLI/pty), like hardware; queries for the demo's
    bookkeeping go over a pipe."""

    def __init__(self, profile: str, floor: str = "carpet", seed: int = 0,
                 budget_ms: float = 8.0, replay: dict[str, Path] | None = None,
                 px4_truth: str | None = None, drag_per_s: float = SIH_DRAG_PER_S) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._lock = threading.Lock()
        self.proc = ctx.Process(target=_world_main, args=(child, profile, floor, seed,
                                                          budget_ms, replay, px4_truth,
                                                          drag_per_s),
                                name="sim-world",
                                daemon=True)
        self.proc.start()
        if not self._conn.poll(60):
            self.proc.kill()
            raise RuntimeError("the simulated world did not start within 60 s")
        info = self._conn.recv()
        self.vehicle_port: int | None = info["vehicle_port"]
        self.urls: dict[str, str] = info["urls"]

    def _ask(self, *msg: Any) -> Any:
        with self._lock:
            self._conn.send(msg)
            return self._conn.recv()

    def query(self) -> dict[str, Any]:
        """True state (NED position m, velocity m/s, yaw rad), flow messages received by PX4
        (quality 0 / > 0), radar frame periods."""
        return dict(self._ask("query"))

    def set_hover_window(self, t0: float, t1: float) -> None:
        self._ask("hover", t0, t1)

    def summary(self) -> dict[str, float]:
        return dict(self._ask("summary"))

    def track(self, since_t: float = -math.inf) -> np.ndarray:
        """True track since vehicle time ``since_t``: rows (t, north, east, down), 20 Hz."""
        rows = self._ask("track", since_t)
        return np.asarray(rows, dtype=float).reshape(-1, 4)

    def close(self) -> None:
        with self._lock, contextlib.suppress(BrokenPipeError, OSError):
            self._conn.send(("stop",))
        self.proc.join(10)
        if self.proc.is_alive():
            self.proc.kill()


@dataclass
class Demo:
    """Everything ``batmobility demo`` starts; :meth:`close` stops it in reverse order."""

    profile: Profile
    world: SimWorld
    agent: Agent
    station: Any
    url: str
    tokens: dict[str, str]
    _scene_sent_at: float = -math.inf

    def publish_truth(self, state: dict[str, Any]) -> None:
        """Send the simulator's true pose (and, every 5 s, the arena) to the station's 3D
        view, through the agent's station link."""
        gs = self.agent.gs
        if gs is None or not gs.connected:
            return
        now = time.monotonic()
        if now - self._scene_sent_at > 5.0:
            self._scene_sent_at = now
            gs.send(arena_scene_message())
        n, e, d = state["position"]
        gs.send(proto.Pose(t=time.time(), source="truth", position=(n, e, d),
                           q_wxyz=euler_quaternion(state["roll"], state["pitch"],
                                                   state["yaw"])))

    def land_before_closing(self, stop: threading.Event, timeout_s: float = 60.0) -> str:
        """Bring the vehicle down before :meth:`close` if it is still in the air.

        This covers a mission that failed or was cut off, or a PX4 that took over. PX4 is
        asked to land (MAV_CMD_NAV_LAND) unless a mission step is landing it already. The
        radars and the agent keep feeding PX4 flow and range until PX4 reports the vehicle
        on the ground (EXTENDED_SYS_STATE). Closing at once would leave a real PX4 landing
        blind on its distance-sensor failsafe, as a SITL flight showed.

        Returns ``"on ground"``, ``"landed"``, ``"stopped"`` (``stop`` was set) or
        ``"timeout"``. The timeout is in seconds.
        """
        tel = self.agent.stack.telemetry
        if not tel.state.in_air:
            return "on ground"
        ex = self.agent.missions.executor
        if ex is None or ex.state != "landing":
            with contextlib.suppress(UserError):
                self.agent.missions.land()
        down = tel.wait_for(lambda s: s.landed or stop.is_set(), timeout_s)
        if stop.is_set():
            return "stopped"
        if not down:
            return "timeout"
        ex = self.agent.missions.executor
        if ex is not None:  # let the mission see the touchdown and end
            ex.wait(5.0)
        return "landed"

    def close(self) -> None:
        self.agent.stop()
        self.world.close()
        if self.station is not None:
            self.station.stop()


class StationThread:
    """The ground station's uvicorn server on a background thread."""

    def __init__(self, port: int, data_dir: Path, tokens: dict[str, str], viser: bool) -> None:
        import uvicorn

        from groundstation.app import create_app
        from groundstation.settings import load_settings

        settings = load_settings(
            None, host="127.0.0.1", port=port, data_dir=data_dir, viser=viser,
            operator_token=tokens["operator"], viewer_token=tokens["viewer"],
        )
        config = uvicorn.Config(create_app(settings), host="127.0.0.1", port=port,
                                log_level="warning", ws_max_size=1 << 20, lifespan="on")
        self.server = uvicorn.Server(config)
        self.thread = Background("groundstation", self.server.run, join_timeout_s=10.0)
        self.thread.start()
        deadline = time.monotonic() + 20
        while not self.server.started and time.monotonic() < deadline:
            time.sleep(0.05)
        if not self.server.started:
            raise RuntimeError("the ground station did not start within 20 s")

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.stop()


def demo_agent_config(profile: str, sources: SourcesConfig, connection: str,
                      models_dir: Path | None, data_dir: Path, max_speed_m_s: float = 0.6,
                      profile_auto: dict[str, Any] | None = None,
                      station: GroundStationConfig | None = None) -> AgentConfig:
    """The demo agent's configuration (vehicle ``bat1``, the demo's setpoint limits)."""
    return AgentConfig(
        vehicle_id="bat1",
        profile=profile,
        models_dir=models_dir,
        sources=sources,
        mavlink={"connection": connection},  # type: ignore[arg-type]
        groundstation=station or GroundStationConfig(),
        limits={"max_horizontal_m_s": max_speed_m_s,  # type: ignore[arg-type]
                "max_vertical_m_s": 0.6},
        profile_auto=profile_auto or {},  # type: ignore[arg-type]
        recording={"dir": data_dir / "recordings"},  # type: ignore[arg-type]
    )


def start_demo(profile: str = "40hz", floor: str = "carpet", port: int = 8000,
               seed: int = 0, station: bool = True, viser: bool = True,
               data_dir: Path = Path("data/demo"), budget_ms: float = 8.0,
               models_dir: Path | None = None, px4: str | None = None,
               px4_truth: str = SIH_TRUTH_CONNECTION, max_speed_m_s: float = 0.6,
               profile_auto: dict[str, Any] | None = None,
               drag_per_s: float = SIH_DRAG_PER_S) -> Demo:
    """Start the simulated world, the radars, PX4, the agent and the ground station.

    ``px4``: fly a real PX4 SITL (pymavlink connection string, e.g. ``udpin:0.0.0.0:14540``)
    instead of the built-in vehicle; the radars then follow SIH's ground truth received on
    ``px4_truth`` (HIL_STATE_QUATERNION). ``max_speed_m_s``: the agent's horizontal setpoint
    limit; ``profile_auto``: the agent's ``[profile_auto]`` table (adaptive profiles);
    ``drag_per_s``: the built-in vehicle's linear drag over mass, 1/s.
    """
    prof = load_profile(profile)
    world = SimWorld(profile, floor, seed, budget_ms, px4_truth=px4_truth if px4 else None,
                     drag_per_s=drag_per_s)
    connection = px4 or f"udpout:127.0.0.1:{world.vehicle_port}"
    tokens = {k: secrets.token_urlsafe(18) for k in ("operator", "viewer")}
    key = None
    if station:  # the demo vehicle is enrolled at its own station, with a fresh key
        from groundstation.enrolment import VehicleKeys

        key = VehicleKeys.in_dir(data_dir).enrol("bat1")
    gs = StationThread(port, data_dir, tokens, viser) if station else None
    cfg = demo_agent_config(profile, SourcesConfig(down=world.urls["down"],
                                                   front=world.urls["front"]),
                            connection, models_dir, data_dir, max_speed_m_s, profile_auto,
                            GroundStationConfig(
                                url=f"ws://127.0.0.1:{port}/api/agent" if station else None,
                                token=key))
    agent = Agent(cfg).start()
    url = f"http://127.0.0.1:{port}/#token={tokens['operator']}"
    return Demo(prof, world, agent, gs, url, tokens)
