"""The PX4 stand-in: a MAVLink peer that flies like PX4 (SimVehicle and its services), the
ideal flow and obstacle feeders, the flight harness and the SITL/HIL truth observer."""
