"""Runs a validated :class:`~onboard_agent.flight.mission.Mission` against PX4.

:class:`MissionExecutor` flies the steps on its own thread at the offboard rate:
``start()``, ``pause()`` (hover; step timers stop), ``resume()``, ``abort()`` (PX4 lands:
MAV_CMD_NAV_LAND) and ``wait()``. Every change is a :class:`MissionEvent` (``started``,
``step``, ``progress``, ``paused``, ``resumed``, ``failsafe``, ``blocked``, ``finished``,
``aborted``, ``failed``) passed to ``on_event`` and kept in ``events``; every change of
``state`` (``idle`` -> ``running`` <-> ``paused`` -> [``landing``] -> ``finished`` /
``aborted`` / ``failed``) is passed to ``on_state`` as well, so a report of the state is
never left behind (``landing``: aborted or a failsafe LAND, PX4 is bringing it down).

Safety does not depend on the mission: the avoidance gate is installed as the offboard guard
(forward motion stops before an obstacle whatever a step asks), :class:`Failsafes` is
evaluated every tick (HOVER pauses the step, LAND hands the landing to PX4, STOP stops
commanding), and vertical motion is held inside the mission's altitude limits.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

from onboard_agent.background import Background
from onboard_agent.errors import UserError
from onboard_agent.flight import px4
from onboard_agent.flight.avoidance import Avoidance
from onboard_agent.flight.failsafe import Action, Failsafes
from onboard_agent.flight.mission import (
    Explore,
    ForwardUntilBlocked,
    Hover,
    Land,
    Mission,
    Takeoff,
    Turn,
    Velocity,
)
from onboard_agent.flight.offboard import Offboard, Setpoint
from onboard_agent.flight.telemetry import Telemetry

log = logging.getLogger(__name__)
HEIGHT_GAIN = 1.0  # height hold, 1/s (m/s of vz per m of height error)
HEIGHT_HOLD_M_S = 0.3  # largest vz the height hold commands, m/s
POSITION_HOLD_M_S = 0.3  # largest horizontal speed the position hold commands, m/s


@dataclass(frozen=True)
class HoldTuning:
    """The position hold's gains, from the vehicle's PX4 (FlightStack reads them at each
    link-up; PX4's defaults until then or when PX4 does not answer).

    ``position_gain``: m/s per m of position error (MPC_XY_P), 1/s. ``brake_tau_s``: PX4's
    velocity-loop time constant, 1 / MPC_XY_VEL_P_ACC, s: where a vehicle moving at v comes
    to rest is about v x brake_tau_s ahead.
    """

    position_gain: float = 0.95
    brake_tau_s: float = 1 / 1.8


@dataclass(frozen=True)
class MissionEvent:
    """One executor event; ``step`` is the 0-based step index (-1 outside steps)."""

    t: float
    kind: str
    step: int
    message: str


class _Stop(Exception):
    pass


class _Land(Exception):
    pass


class _Px4TookOver(Exception):
    pass


class MissionExecutor:
    """Flies a mission with pause/resume/abort, progress events, avoidance and failsafes."""

    def __init__(
        self,
        mission: Mission,
        offboard: Offboard,
        telemetry: Telemetry,
        avoidance: Avoidance,
        failsafes: Failsafes,
        on_event: Callable[[MissionEvent], None] | None = None,
        ready_timeout_s: float = 30.0,
        on_state: Callable[[str], None] | None = None,
        tuning: Callable[[], HoldTuning] | None = None,
    ) -> None:
        self.mission = mission
        self._tuning = tuning or HoldTuning
        self.ob = offboard
        self.tel = telemetry
        self.avoid = avoidance
        self.fs = failsafes
        self.clock = offboard.clock
        self.on_event = on_event
        self.ready_timeout_s = ready_timeout_s
        self.events: list[MissionEvent] = []
        self.on_state = on_state
        self._state = "idle"
        self.step = -1
        self._paused = threading.Event()
        self._abort = threading.Event()
        self._abort_reason = ""
        self._done = threading.Event()
        self._thread = Background("mission", self._run, clock=self.clock)
        self._fs_action = Action.NONE
        self._last_progress = -math.inf
        self._in_offboard = False  # True from take-off until the land step ends
        self._px4_landing = False  # PX4 took the land step over (its own mode)
        self._hold_m = math.nan  # height above the ground that level flight holds, m
        self._hold_xy: tuple[float, float] | None = None  # local (x, y) a stop holds, m
        self._taking_off = False  # the take-off step runs (the flow rule waits for 0.3 m)

    @property
    def tuning(self) -> HoldTuning:
        """The hold's gains now (the stack re-reads PX4's at each link-up, mid-mission too)."""
        return self._tuning()

    @property
    def state(self) -> str:
        return self._state

    @state.setter
    def state(self, value: str) -> None:
        changed = value != self._state
        self._state = value
        if changed and self.on_state is not None:
            self.on_state(value)

    # ---- control ------------------------------------------------------------------------
    def start(self) -> MissionExecutor:
        """Check the steps against the vehicle's setpoint limits, then fly on a new thread."""
        if self._thread.running:
            raise UserError(f"mission {self.mission.name!r} already {self.state}")
        problems = self.limit_problems()
        if problems:
            raise UserError(f"mission {self.mission.name!r} exceeds the vehicle's setpoint "
                            f"limits: " + "; ".join(problems))
        self.state = "running"
        self._thread.start()
        return self

    def limit_problems(self) -> list[str]:
        """Steps whose speeds or rates the vehicle's :class:`SetpointLimits` would refuse."""
        lim = self.ob.limits
        turn = self.avoid.config.turn_rate_deg_s
        out = []
        for i, s in enumerate(self.mission.steps):
            h = v = r = 0.0
            if isinstance(s, Velocity):
                h, v, r = math.hypot(s.vx, s.vy), abs(s.vz), abs(s.yaw_rate_deg_s)
            elif isinstance(s, ForwardUntilBlocked):
                h = s.speed_m_s
            elif isinstance(s, Explore):
                h, r = s.speed_m_s, turn
            elif isinstance(s, Turn):
                r = s.rate_deg_s
            elif isinstance(s, Takeoff):
                v = s.climb_m_s
            elif isinstance(s, Land):
                v = s.descend_m_s
            at = f"steps[{i}] ({s.type})"
            if h > lim.max_horizontal_m_s:
                out.append(f"{at}: {h:g} m/s > max_horizontal_m_s {lim.max_horizontal_m_s:g}")
            if v > lim.max_vertical_m_s:
                out.append(f"{at}: {v:g} m/s > max_vertical_m_s {lim.max_vertical_m_s:g}")
            if r > lim.max_yaw_rate_deg_s:
                out.append(f"{at}: {r:g} deg/s > max_yaw_rate_deg_s {lim.max_yaw_rate_deg_s:g}")
        return out

    def pause(self) -> None:
        if self.state == "running":
            self._paused.set()
            self.state = "paused"
            self._emit("paused", "hovering until resumed")

    def resume(self) -> None:
        if self.state == "paused":
            self._paused.clear()
            self.state = "running"
            self._emit("resumed", "")

    def abort(self, reason: str = "operator abort") -> None:
        self._abort_reason = reason
        self._abort.set()

    def wait(self, timeout_s: float | None = None) -> str:
        """Block until the mission ends (clock time); returns the final state."""
        if timeout_s is None:
            self._done.wait()
        else:
            self.clock.wait(self._done, timeout_s)
        return self.state

    # ---- internals ----------------------------------------------------------------------
    def _emit(self, kind: str, message: str) -> None:
        ev = MissionEvent(self.clock.now(), kind, self.step, message)
        self.events.append(ev)
        if self.on_event is not None:
            self.on_event(ev)

    def _tick(self, allow_hover: bool = True, landing: bool = False) -> bool:
        """Wait one control period; True when the step may progress (not paused/hovering).

        ``landing`` (the land step): only an abort or a lost PX4 link interrupts. A failsafe
        LAND is what the step does already, the flow rule is off (the radar is blind near
        the ground), and when PX4 takes the landing over (its own failsafe lands in
        AUTO.LAND) the step waits for PX4's touchdown like any other landing.
        """
        self.clock.sleep(1.0 / self.ob.rate_hz)
        if self._abort.is_set():
            raise _Land(self._abort_reason)
        action, why = self.fs.evaluate(landing=landing, taking_off=self._taking_off)
        if action != self._fs_action:
            self._fs_action = action
            self._emit("failsafe", f"{action.name}: {'; '.join(why) or 'cleared'}")
        if action == Action.STOP:
            raise _Stop("; ".join(why))
        s = self.tel.state
        if landing:
            px4_lands = s.main_mode != px4.MAIN_OFFBOARD and s.armed and not s.landed
            if px4_lands and not self._px4_landing:
                self._px4_landing = True
                self._emit("failsafe", f"PX4 finishes the landing in {s.mode_name}")
            return True
        if action == Action.LAND:
            raise _Land("; ".join(why))
        flying = self._in_offboard and not s.landed
        if flying and (s.main_mode != px4.MAIN_OFFBOARD or not s.armed):
            raise _Px4TookOver(f"PX4 left OFFBOARD (now {s.mode_name}, "
                               f"{'armed' if s.armed else 'disarmed'})")
        if (action == Action.HOVER or self._paused.is_set()) and allow_hover:
            self._hold_xy = None  # a pause or failsafe hover holds velocity, as PX4 does
            self.ob.hold()
            return False
        return True

    def _fly(self, sp: Setpoint) -> None:
        """Send ``sp`` with position held where it asks for none, and vertical motion held
        inside the mission's altitude limits.

        PX4 in OFFBOARD velocity control holds *velocity*, so its height drifts with its baro
        and estimate; a setpoint without vertical motion therefore holds the height above
        the ground reached last (the take-off height, or where a climb or descent ended):
        ``vz = HEIGHT_GAIN x (height - held)``, at most ``HEIGHT_HOLD_M_S``. Horizontally,
        see :meth:`_hold_position`.
        """
        sp = self._hold_position(sp)
        lim = self.mission.limits
        h = self.tel.state.height_m
        if sp.vz != 0.0 or not math.isfinite(self._hold_m):
            self._hold_m = h
        else:
            most = min(HEIGHT_HOLD_M_S, self.ob.limits.max_vertical_m_s, lim.max_vertical_m_s)
            vz = max(-most, min(most, HEIGHT_GAIN * (h - self._hold_m)))
            sp = Setpoint(sp.vx, sp.vy, vz, sp.yaw_rate)
        if (sp.vz < 0 and h >= lim.max_altitude_m) or (sp.vz > 0 and h <= lim.min_altitude_m):
            sp = Setpoint(sp.vx, sp.vy, 0.0, sp.yaw_rate)
        self.ob.set(sp)

    def _hold_position(self, sp: Setpoint) -> Setpoint:
        """A setpoint without horizontal motion holds PX4's local position where the vehicle
        comes to rest: the position when the motion stopped plus the estimated velocity x
        ``tuning.brake_tau_s`` (where PX4's velocity loop alone brings it to rest on an
        airframe without drag). ``v = tuning.position_gain x (held - position)``, at most
        ``POSITION_HOLD_M_S``, in the body frame of PX4's yaw; zero while that points along
        the motion (the vehicle is still braking toward the point).

        PX4's velocity loop carries a drag-compensating integral out of a cruise, and it
        unwinds with a time constant of about 7 s (MPC_XY_VEL_P/I_ACC 1.8 / 0.4 against
        SIH's drag of 1/s): a bare zero-velocity stop creeps on by half a metre, toward the
        obstacle that stopped it. Without a fresh valid estimate it sends ``sp`` as is.
        """
        s = self.tel.state
        if sp.vx != 0.0 or sp.vy != 0.0 or not (s.velocity_valid and self.tel.position_fresh()):
            self._hold_xy = None
            return sp
        tau, gain = self.tuning.brake_tau_s, self.tuning.position_gain
        if self._hold_xy is None:
            self._hold_xy = (s.x + s.vx * tau, s.y + s.vy * tau)
        vn = gain * (self._hold_xy[0] - s.x)
        ve = gain * (self._hold_xy[1] - s.y)
        if vn * s.vx + ve * s.vy > 0:  # still braking toward the point: PX4's own stop
            vn = ve = 0.0
        most = min(POSITION_HOLD_M_S, self.ob.limits.max_horizontal_m_s,
                   self.mission.limits.max_speed_m_s)
        scale = min(1.0, most / max(math.hypot(vn, ve), 1e-12))
        c, si = math.cos(s.yaw), math.sin(s.yaw)
        return Setpoint(scale * (c * vn + si * ve), scale * (-si * vn + c * ve), sp.vz,
                        sp.yaw_rate)

    def _progress(self, done: float, total: float) -> None:
        now = self.clock.now()
        if now - self._last_progress >= 1.0:
            self._last_progress = now
            self._emit("progress", f"{done:.1f}/{total:.1f}")

    def _run(self) -> None:
        try:
            self._emit("started", f"{self.mission.name}: {len(self.mission.steps)} steps")
            if not self.tel.wait_for(lambda s: s.link_up and s.velocity_valid,
                                     self.ready_timeout_s):
                raise UserError(
                    f"PX4 not ready within {self.ready_timeout_s:g} s: link "
                    f"{'up' if self.tel.state.link_up else 'down'}, velocity estimate "
                    f"{'valid' if self.tel.state.velocity_valid else 'invalid'}"
                )
            self.ob.guard = self.avoid.gate
            self.ob.start_stream()
            for i, step in enumerate(self.mission.steps):
                self.step = i
                self._emit("step", step.type)
                self._run_step(step)
            self.state = "finished"
            self._emit("finished", "landed and disarmed")
        except _Land as exc:
            self._land_now(str(exc))
        except _Px4TookOver as exc:
            self.state = "failed"
            self._emit("failed", f"{exc}: mission stopped, PX4 is in control")
            self.tel.wait_for(lambda s: (s.landed and not s.armed) or not s.link_up, 120.0)
        except _Stop as exc:
            self.ob.stop_stream()
            self.state = "failed"
            self._emit("failed", f"stopped commanding: {exc}")
        except UserError as exc:
            self.state = "failed"
            self._emit("failed", str(exc))
            if self.tel.state.in_air and self.fs.link.up:
                self._land_now(f"error: {exc}", final="failed")
        except Exception as exc:  # a bug: report it as a failed mission, never a silent thread
            log.exception("mission %s crashed", self.mission.name)
            self.state = "failed"
            self._emit("failed", f"internal error: {exc!r}")
        finally:
            self._done.set()

    def _land_now(self, reason: str, final: str = "aborted") -> None:
        self._emit("aborted" if final == "aborted" else "failsafe", f"landing: {reason}")
        self.ob.hold()
        if self.tel.state.in_air:
            self.state = "landing"
            self.ob.land_px4()
            self.tel.wait_for(lambda s: (s.landed and not s.armed) or not s.link_up, 120.0)
        self.state = final

    def _run_step(self, step: object) -> None:
        if isinstance(step, Takeoff):
            self.ob.enter_offboard()
            self.ob.arm()
            self._in_offboard = True
            self._taking_off = True
            try:
                self.ob.takeoff(step.altitude_m, step.climb_m_s, tick=self._tick,
                                timeout_s=30.0 + 3.0 * step.altitude_m / step.climb_m_s)
            finally:
                self._taking_off = False
            self._hold_m = step.altitude_m
        elif isinstance(step, Hover | Velocity | Explore):
            sp = Setpoint()
            if isinstance(step, Velocity):
                sp = Setpoint(step.vx, step.vy, step.vz, math.radians(step.yaw_rate_deg_s))
            self._timed(step.duration_s, lambda: sp if not isinstance(step, Explore)
                        else self.avoid.decide(step.speed_m_s).setpoint)
        elif isinstance(step, Turn):
            self._turn(step)
        elif isinstance(step, ForwardUntilBlocked):
            done = 0.0
            while done < step.timeout_s:
                if self.avoid.blocked[1]:
                    self._emit("blocked", f"center blocked after {done:.1f} s")
                    break
                if self._tick():
                    done += 1.0 / self.ob.rate_hz
                    self._fly(Setpoint(vx=step.speed_m_s))
            self.ob.hold()
        elif isinstance(step, Land):
            self.ob.land(step.descend_m_s, tick=lambda: self._tick(landing=True),
                         timeout_s=30.0 + 3.0 * self.tel.state.height_m / step.descend_m_s)
            self._in_offboard = False

    def _timed(self, duration_s: float, setpoint: Callable[[], Setpoint]) -> None:
        done = 0.0
        while done < duration_s:
            if self._tick():
                done += 1.0 / self.ob.rate_hz
                self._fly(setpoint())
                self._progress(done, duration_s)
        self.ob.hold()

    def _turn(self, step: Turn) -> None:
        sign = 1.0 if step.angle_deg > 0 else -1.0
        target = math.radians(abs(step.angle_deg))
        turned, last = 0.0, self.tel.state.yaw
        limit = 2.0 * abs(step.angle_deg) / step.rate_deg_s + 2.0
        elapsed = 0.0
        while elapsed < limit:
            active = self._tick()
            yaw = self.tel.state.yaw
            turned += sign * math.remainder(yaw - last, math.tau)
            last = yaw
            left = target - turned
            if left <= math.radians(1.0):
                break
            if active:
                elapsed += 1.0 / self.ob.rate_hz
                rate = min(math.radians(step.rate_deg_s), max(math.radians(5.0), 2.0 * left))
                self._fly(Setpoint(yaw_rate=sign * rate))
        self.ob.hold()
