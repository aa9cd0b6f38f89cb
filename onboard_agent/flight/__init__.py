"""Flight: the MAVLink link to PX4, flow output, telemetry, offboard control, avoidance,
velocity missions and failsafes.

Seams other packages use (each documented in its module):

- :class:`onboard_agent.flight.flow.FlowSender` ``.send(t_us, vx, vy, altitude_m, quality,
  integration_us)`` — array-frame velocity in, OPTICAL_FLOW_RAD + DISTANCE_SENSOR out.
- :class:`onboard_agent.flight.avoidance.Avoidance` ``.update(ObstacleReading(t, pl, pc, pr))``
  and ``.decide(speed)`` — body-frame velocity + yaw-rate setpoints.
- :func:`onboard_agent.flight.mission.load_mission(path, profile_v_max_m_s)` and
  :class:`onboard_agent.flight.executor.MissionExecutor`.
- :class:`onboard_agent.flight.telemetry.VehicleState` — typed PX4 state for the agent and
  the ground station.
- :class:`onboard_agent.flight.stack.FlightStack` — all of the above over one link.
"""
