"""The simulated PX4's MAVLink endpoint: messages in (commands, setpoints, flow, range,
parameters) and out (HEARTBEAT and the streams SET_MESSAGE_INTERVAL sets), with the
parameter protocol over :mod:`onboard_agent.sim.px4.params`."""

from __future__ import annotations

import math
import socket
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from onboard_agent.flight import px4
from onboard_agent.flight.params import decode_param, encode_param
from onboard_agent.sim.px4.modes import Modes
from onboard_agent.sim.px4.state import DEFAULT_STREAMS


class MavlinkEndpoint(Modes):
    """What the vehicle receives and sends (on the simulator thread)."""

    # ---- incoming ---------------------------------------------------------------------------
    def _drain(self, sock: socket.socket) -> None:
        while True:
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if not self._latched:
                self._peer, self._latched = addr, True
            self._receive(data)

    def _drain_wire(self) -> None:
        assert self.wire is not None
        while (data := self.wire.to_vehicle.take()) is not None:
            self._receive(data)

    def _receive(self, data: bytes) -> None:
        """Handle the messages of one datagram."""
        try:
            msgs = self._mav.parse_buffer(data) or []
        except mavlink2.MAVError:
            return
        for m in msgs:
            self._handle(m)

    def _handle(self, m: Any) -> None:
        t = m.get_type()
        if m.get_srcSystem() == self.config.sysid and m.get_srcComponent() == 1:
            return  # PX4 ignores commands from its own sys/comp id
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(m)
        elif t == "SET_MODE":
            mode = px4.Px4Mode.from_custom_mode(int(m.custom_mode))
            self._ack(m, 176, self._set_mode(mode))
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            self._setpoint(m)
        elif t == "OPTICAL_FLOW_RAD":
            self._flow(m)
        elif t == "DISTANCE_SENSOR":
            self._range(m)
        elif t in ("PARAM_SET", "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST"):
            self._param(m)

    def _ack(self, m: Any, command: int, result: int) -> None:
        self._send(self._mav.command_ack_encode(
            command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))

    def _command(self, m: Any) -> None:
        cmd = int(m.command)
        if m.target_system != self.config.sysid or m.target_component not in (0, 1):
            self._ack(m, cmd, px4.RESULT_FAILED)
            return
        if cmd == px4.CMD_DO_SET_MODE:
            if not int(m.param1) & px4.MODE_FLAG_CUSTOM:
                self._ack(m, cmd, px4.RESULT_DENIED)
                return
            mode = px4.Px4Mode(int(m.param2), int(m.param3))
            self._ack(m, cmd, self._set_mode(mode))
        elif cmd == px4.CMD_COMPONENT_ARM_DISARM:
            self._ack(m, cmd, self._arm_disarm(m.param1, int(m.param2)))
        elif cmd == px4.CMD_NAV_LAND:
            if self.armed and not self.landed:
                self.mode = px4.LAND
            self._ack(m, cmd, px4.RESULT_ACCEPTED)
        elif cmd == px4.CMD_SET_MESSAGE_INTERVAL:
            self._ack(m, cmd, self._interval(m))
        elif cmd == px4.CMD_PREFLIGHT_STORAGE:
            self._ack(m, cmd, self._storage(int(m.param1)))
        else:
            self._ack(m, cmd, px4.RESULT_UNSUPPORTED)

    def _storage(self, action: int) -> int:
        """MAV_CMD_PREFLIGHT_STORAGE as PX4's commander answers it: refused while armed; 0
        loads the stored parameters, 1 stores the current ones; others unsupported here."""
        if self.armed:
            return px4.RESULT_TEMPORARILY_REJECTED
        if action == 0:  # in place: the estimator and land detector read the same dict
            self.params.update(self.stored_params)
        elif action == 1:
            self.stored_params = dict(self.params)
        else:
            return px4.RESULT_UNSUPPORTED
        return px4.RESULT_ACCEPTED

    def _interval(self, m: Any) -> int:
        msg_id, interval = int(m.param1), float(m.param2)
        p7 = m.param7 if m.get_type() == "COMMAND_LONG" else m.z  # COMMAND_INT: z
        if msg_id == 0 or m.param3 or m.param4 or p7 or msg_id not in DEFAULT_STREAMS:
            return px4.RESULT_FAILED
        if interval < 0:
            self._streams[msg_id] = 0.0
        elif interval == 0:
            self._streams[msg_id] = DEFAULT_STREAMS[msg_id]
        else:
            self._streams[msg_id] = 1e6 / interval
        self._next_stream.pop(msg_id, None)
        return px4.RESULT_ACCEPTED

    def _setpoint(self, m: Any) -> None:
        if m.target_system not in (0, self.config.sysid) or m.target_component not in (0, 1):
            return
        if m.coordinate_frame not in (px4.FRAME_LOCAL_NED, px4.FRAME_BODY_NED):
            self._text(2, "SET_POSITION_TARGET: coordinate frame unsupported")
            return
        if int(m.type_mask) & px4.TYPEMASK_IGNORE_VX_VY_VZ:
            self._text(4, "SET_POSITION_TARGET: velocity ignored, setpoint invalid")
            return
        vals = (m.vx, m.vy, m.vz, m.yaw_rate if not int(m.type_mask) & 2048 else 0.0)
        if not all(math.isfinite(x) for x in vals):
            return
        vx, vy, vz, rate = vals
        if m.coordinate_frame == px4.FRAME_BODY_NED:  # rotated by PX4's estimated yaw
            c, s = math.cos(self.yaw + self.yaw_error), math.sin(self.yaw + self.yaw_error)
            vx, vy = c * vx - s * vy, s * vx + c * vy
        vmax = self.param("MPC_XY_VEL_MAX")
        h = math.hypot(vx, vy)
        if h > vmax:
            vx, vy = vx * vmax / h, vy * vmax / h
        self._sp = (vx, vy, vz, rate)
        self._t_sp = self._t

    def _flow(self, m: Any) -> None:
        self.flow_quality_counts[m.quality > 0] += 1
        taken = (self._t - int(m.integration_time_us) * 0.5e-6
                 - self.param("EKF2_OF_DELAY") * 1e-3)
        self.est.flow(m, self._t, self._attitude_at(taken), self.landed)

    def _range(self, m: Any) -> None:
        if m.orientation != px4.ORIENTATION_PITCH_270_DOWN:
            return
        self._t_dist_msg = self._t
        taken = self._t - self.param("EKF2_RNG_DELAY") * 1e-3
        self.est.range(m, self._t, self._attitude_at(taken))

    def _param(self, m: Any) -> None:
        if m.target_system != self.config.sysid:
            return
        t = m.get_type()
        if t == "PARAM_REQUEST_LIST":
            for i, name in enumerate(self.params):
                self._param_value(name, i)
            return
        name = m.param_id if isinstance(m.param_id, str) else bytes(m.param_id).decode()
        name = name.rstrip("\x00")
        names = list(self.params)
        if t == "PARAM_REQUEST_READ" and m.param_index >= 0:
            if m.param_index < len(names):
                self._param_value(names[m.param_index], m.param_index)
            return
        if name not in self.params:
            return  # PX4 stays silent about unknown names
        if t == "PARAM_SET":
            ptype = self.params[name][1]
            self.params[name] = (decode_param(m.param_value, ptype), ptype)
        self._param_value(name, names.index(name))

    def _param_value(self, name: str, index: int) -> None:
        value, ptype = self.params[name]
        self._send(self._mav.param_value_encode(
            name.encode(), encode_param(value, ptype), ptype, len(self.params), index))

    # ---- outgoing streams ---------------------------------------------------------------
    def _send_streams(self, now: float) -> None:
        if now >= self._next_hb:
            self._next_hb = now + 1.0
            self._heartbeat()
        for msg_id, rate in self._streams.items():
            if rate <= 0:
                continue
            due = self._next_stream.get(msg_id, now)
            if now >= due:
                self._next_stream[msg_id] = max(due + 1.0 / rate, now)
                self._stream(msg_id)

    def _heartbeat(self) -> None:
        base = px4.MODE_FLAG_CUSTOM | px4.MODE_FLAG_STABILIZE
        if self.armed:
            base |= px4.MODE_FLAG_ARMED
        if self.mode.main == px4.MAIN_AUTO:
            base |= px4.MODE_FLAG_AUTO | px4.MODE_FLAG_GUIDED
        if self.armed:
            status = px4.STATE_CRITICAL if self.mode == px4.LAND and self._failsafe() else \
                px4.STATE_ACTIVE
        else:
            status = px4.STATE_STANDBY if not self._arming_denied() else px4.STATE_UNINIT
        self._send(self._mav.heartbeat_encode(px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4,
                                              base, self.mode.custom_mode, status))

    def _failsafe(self) -> bool:
        return bool(self.statustexts) and self.statustexts[-1].startswith("Failsafe")

    def _stream(self, msg_id: int) -> None:
        tr, e = self._truth, self.est
        t_ms = int(self._t * 1000) & 0xFFFFFFFF
        if msg_id == 30:
            yaw = math.atan2(math.sin(tr.yaw + self.yaw_error), math.cos(tr.yaw + self.yaw_error))
            self._send(self._mav.attitude_encode(t_ms, tr.roll, tr.pitch, yaw, 0.0, 0.0,
                                                 self.yaw_rate))
        elif msg_id == 32:
            self._send(self._mav.local_position_ned_encode(t_ms, e.pn, e.pe, e.pd,
                                                           e.vn, e.ve, e.vd))
        elif msg_id == 230:
            flags = px4.EST_ATTITUDE | px4.EST_VELOCITY_VERT | px4.EST_POS_VERT_ABS
            if e.valid:
                flags |= px4.EST_VELOCITY_HORIZ | px4.EST_POS_HORIZ_REL
            if self._t - e.t_range < 1.0:
                flags |= px4.EST_POS_VERT_AGL
            if self._t - e.t_flow_fused < 1.0 and not self.landed:
                flags |= px4.EST_PRED_POS_HORIZ_REL
            sd = math.sqrt(e.p_var)
            self._send(self._mav.estimator_status_encode(
                int(self._t * 1e6), flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, sd, 0.1))
        elif msg_id == 245:
            if self.landed:
                landed = px4.LANDED_ON_GROUND
            elif self.mode == px4.LAND:
                landed = px4.LANDED_LANDING
            else:
                landed = px4.LANDED_IN_AIR
            self._send(self._mav.extended_sys_state_encode(0, landed))
        elif msg_id == 1:
            health = 0x10000000 if not self._arming_denied() else 0
            volts = int(1000 * (14.0 + 2.8 * self.battery_pct / 100.0))
            self._send(self._mav.sys_status_encode(0, 0, health, 300, volts, 500,
                                                   int(self.battery_pct), 0, 0, 0, 0, 0, 0))
        elif msg_id == 147:
            volts = int(1000 * (14.0 + 2.8 * self.battery_pct / 100.0))
            cells = [volts] + [65535] * 9
            self._send(self._mav.battery_status_encode(0, 0, 0, 2500, cells, 500, -1, -1,
                                                       int(self.battery_pct)))
