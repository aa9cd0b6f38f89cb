"""The simulated PX4's commander: flight modes (what may run when armed), arming with its
preflight checks, the offboard-loss and blind-land failsafes and auto-disarm (before
take-off and after landing, following the land detector of :mod:`.land`)."""

from __future__ import annotations

from onboard_agent.flight import px4
from onboard_agent.sim.px4.state import ARMING_OK_MODES, KNOWN_MODES, VehicleState


class Modes(VehicleState):
    """Mode switching, arming and failsafes."""

    def _offboard_signal(self) -> bool:
        return self._t - self._t_sp < self.param("COM_OF_LOSS_T") and self.est.valid

    def _can_run(self, mode: px4.Px4Mode) -> tuple[bool, str]:
        if mode == px4.LAND:
            return True, ""
        if mode == px4.OFFBOARD:
            return self._offboard_signal(), "no offboard signal"
        if mode == px4.LOITER:
            return False, "no global position (Hold needs GPS)"
        if mode in (px4.POSCTL, px4.ALTCTL):
            return False, "manual control lost (no RC)"
        return False, "mode needs manual control"

    def _set_mode(self, mode: px4.Px4Mode) -> int:
        if mode not in KNOWN_MODES:
            self._text(3, f"Mode {mode.main}/{mode.sub} unsupported")
            return px4.RESULT_DENIED
        if self.armed:
            ok, why = self._can_run(mode)
            if not ok:
                self._text(3, f"Switching to {mode.name} denied: {why}")
                return px4.RESULT_TEMPORARILY_REJECTED
        self.mode = mode
        return px4.RESULT_ACCEPTED

    def _arm_disarm(self, p1: float, p2: int) -> int:
        if p1 == 1.0:
            if self.armed:
                return px4.RESULT_ACCEPTED
            why = self._arming_denied()
            if why:
                self._text(3, f"Arming denied: {why}")
                return px4.RESULT_TEMPORARILY_REJECTED
            self.armed, self._t_armed, self._took_off, self._ramp = True, self._t, False, 0.0
            return px4.RESULT_ACCEPTED
        if p1 == 0.0:
            if not self.armed:
                return px4.RESULT_ACCEPTED
            if not self.landed and p2 != px4.FORCE_DISARM_MAGIC:
                self._text(3, "Disarming denied: not landed")
                return px4.RESULT_TEMPORARILY_REJECTED
            self._disarm()
            return px4.RESULT_ACCEPTED
        return px4.RESULT_DENIED

    def _arming_denied(self) -> str:
        if self.param("SYS_HAS_NUM_DIST") >= 1 and self._t - self._t_dist_msg > 1.0:
            return "Preflight Fail: distance sensor 0 missing"
        if self.param("SYS_HAS_NUM_OF") >= 1 and self._t - self.est.t_flow_msg > 1.0:
            return "Preflight Fail: optical flow sensor missing"
        if not self.est.valid:
            return "horizontal velocity estimate invalid"
        if not self.landed:
            return "not landed"
        if self.mode.main not in ARMING_OK_MODES:
            return f"{self.mode.name} does not allow arming"
        ok, why = self._can_run(self.mode)
        if not ok:
            return why
        return ""

    def _disarm(self) -> None:
        self.armed = False
        if self.mode == px4.LAND:
            self.mode = px4.POSCTL

    def _timers(self, now: float) -> None:
        t = self._t
        if self.armed:
            if self.mode == px4.OFFBOARD and not self.landed and not self._offboard_signal():
                if not self.est.valid:
                    self._text(1, "Failsafe: no local position, blind land")
                else:
                    self._text(1, "Failsafe: offboard lost (setpoints stopped), landing")
                self.mode = px4.LAND
            if (not self._took_off
                    and t - self._t_armed > self.param("COM_DISARM_PRFLT")
                    + self.param("COM_SPOOLUP_TIME")):
                self._text(6, "Disarmed: no takeoff")
                self._disarm()
            elif (self._took_off and self.landed
                  and t - self._t_landed > self.param("COM_DISARM_LAND")):
                self._text(6, "Landing detected, disarmed")
                self._disarm()
