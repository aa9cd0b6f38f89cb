"""A simulated PX4 quadrotor: a MAVLink 2 peer on loopback UDP that behaves like PX4.

What it does (docs/px4.md lists the PX4 behaviours it copies):

- UDP like PX4 SITL's onboard link: binds ``127.0.0.1:listen_port`` (14580), sends to
  ``127.0.0.1:peer_port`` (14540) until a peer writes, then latches that peer; or, with
  ``wire``, the same bytes over an in-memory :class:`~onboard_agent.sim.px4.wire.MemoryWire`
  (lockstep flights).
- HEARTBEAT 1 Hz (sysid 1, compid 1, quadrotor, autopilot PX4, custom_mode main/sub,
  armed bit, system_status STANDBY/ACTIVE/CRITICAL); ATTITUDE, LOCAL_POSITION_NED,
  ESTIMATOR_STATUS, EXTENDED_SYS_STATE, SYS_STATUS, BATTERY_STATUS streams whose rates
  MAV_CMD_SET_MESSAGE_INTERVAL changes; STATUSTEXT on every rejection and failsafe.
- Commands with COMMAND_ACK: DO_SET_MODE/SET_MODE (armed: rejected unless the mode can run;
  LAND always), ARM_DISARM (preflight checks; force only for disarm; auto-disarm
  COM_DISARM_PRFLT + spool-up after arming without takeoff and COM_DISARM_LAND after
  landing), NAV_LAND, SET_MESSAGE_INTERVAL; target 0/other -> FAILED; unknown -> UNSUPPORTED.
  NAV_TAKEOFF is answered UNSUPPORTED (AUTO.TAKEOFF is not simulated; take off in offboard).
- OFFBOARD needs SET_POSITION_TARGET_LOCAL_NED (frame 1 or 8, velocity not ignored) newer
  than COM_OF_LOSS_T and a valid velocity estimate; when either is lost in the air it falls
  back to AUTO.LAND (COM_OBL_RC_ACT; Hold/Return need GPS, so every choice ends in Land).
- An estimator that fuses the OPTICAL_FLOW_RAD and DISTANCE_SENSOR it receives with EKF2's
  noise, gating and delay model, its height on a barometer whose origin is not the ground
  (:mod:`onboard_agent.sim.px4.estimator`). The controller flies the *estimate*, so
  biased or late flow makes the real vehicle drift. No fused flow for EKF2_NOAID_TOUT ->
  local position invalid -> in the air PX4's failsafe lands *blind* (level, no horizontal
  control: the vehicle keeps drifting with the velocity it had).
- PX4's land detector (ground contact -> maybe landed -> landed, 1 s, or 3 s while the range
  is invalid) on a PI vertical-velocity thrust loop (:mod:`onboard_agent.sim.px4.land`):
  on touchdown "in air" stays for seconds; EXTENDED_SYS_STATE, arming, disarming and
  COM_DISARM_LAND follow the detector, not the floor contact.
- Arming refused while a sensor that SYS_HAS_NUM_DIST / SYS_HAS_NUM_OF require has sent
  nothing for 1 s ("Preflight Fail: ... missing"), and while the estimate is invalid.
- PX4's smooth take-off: after COM_SPOOLUP_TIME, a climb command ramps the upward velocity
  limit from -g / MPC_Z_VEL_P_ACC to the commanded climb over MPC_TKO_RAMP_T (3 s), so the
  land detector says "in air" about 2.5 s before the vehicle leaves the ground.
- Quadrotor dynamics: PX4's horizontal velocity PID on the *estimate* (MPC_XY_VEL_P/I/D_ACC,
  limited to MPC_ACC_HOR), the thrust vector following the commanded acceleration with the
  attitude loop's time constant 1 / MC_ROLL_P (tilt from the thrust's lean), SIH's linear
  drag (``drag_per_s``, SIH_KDV / SIH_MASS), first-order yaw rate, a flat floor at z = 0
  (NED, z down), free fall when disarmed in air.
- PARAM_REQUEST_READ / PARAM_REQUEST_LIST / PARAM_SET over the table in
  :mod:`onboard_agent.sim.px4.params`; behaviour reads those values.

Ground truth for the radar simulator: :meth:`SimVehicle.truth` returns a :class:`TrueState`
(NED position/velocity, attitude, altitude above ground, body velocity) and
:meth:`SimVehicle.on_step` registers a callback run after every physics step.
Time comes from a :class:`~onboard_agent.flight.clock.Clock`: a ``ScaledClock`` runs it
faster than real time in tests; the physics integrates the clock's elapsed time in
``1 / physics_hz`` steps.
"""

from __future__ import annotations

import select
import socket
from collections.abc import Callable

from onboard_agent.sim.px4.dynamics import Dynamics
from onboard_agent.sim.px4.endpoint import MavlinkEndpoint
from onboard_agent.sim.px4.state import DEFAULT_STREAMS, LOOPBACK, SimVehicleConfig, TrueState

__all__ = ["SimVehicle", "SimVehicleConfig", "TrueState"]


class SimVehicle(MavlinkEndpoint, Dynamics):
    """The simulated PX4; ``start()`` opens the UDP port and runs it on its own thread.

    Its services: :class:`~.endpoint.MavlinkEndpoint` (messages, parameters, streams) on
    :class:`~.modes.Modes` (commander), :class:`~.dynamics.Dynamics` (controller, physics),
    all on :class:`~.state.VehicleState`.
    """

    # ---- public -------------------------------------------------------------------------
    @property
    def port(self) -> int:
        """The UDP port actually bound (useful with ``listen_port = 0``)."""
        if self._sock is None:
            raise RuntimeError("simulated PX4 not started")
        return int(self._sock.getsockname()[1])

    @property
    def stream_rates(self) -> dict[int, float]:
        """Current stream rate (Hz) per message id, as set by SET_MESSAGE_INTERVAL."""
        return dict(self._streams)

    def reset_streams(self) -> None:
        """Back to the default rates, as after a PX4 reboot."""
        self._streams = dict(DEFAULT_STREAMS)
        self._next_stream.clear()

    def truth(self) -> TrueState:
        """The latest ground truth (immutable snapshot, safe from any thread)."""
        return self._truth

    def on_step(self, handler: Callable[[TrueState], None]) -> None:
        """Call ``handler(truth)`` after every physics step (on the simulator thread)."""
        self._step_handlers.append(handler)

    def start(self) -> SimVehicle:
        if self._loop.running:
            return self
        if self.wire is None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind((LOOPBACK, self.config.listen_port))
            sock.setblocking(False)
            self._sock = sock
        self._t = self.clock.now()
        self._loop.start()
        return self

    def close(self) -> None:
        self._loop.stop()
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> SimVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- loop ---------------------------------------------------------------------------
    def _run(self) -> None:
        step = 1.0 / self.config.physics_hz
        wire = self.wire
        while not self._stop.is_set():
            if wire is not None:
                if self.clock.wait(wire.to_vehicle.ready, 0.002):
                    self._drain_wire()
            else:
                sock = self._sock
                if sock is None:
                    break
                ready, _, _ = select.select([sock], [], [], 0.002)
                if ready:
                    self._drain(sock)
            now = self.clock.now()
            elapsed = min(now - self._t, 0.1)
            while elapsed >= step:
                self._step(step)
                elapsed -= step
                self._t += step
            if now - self._t > 0.1:
                self._t = now - elapsed
            self._timers(now)
            self._send_streams(now)
