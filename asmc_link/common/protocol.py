"""Protocol constants every process agrees on: the flight states (HEARTBEAT custom_mode), the HIL_SENSOR
``fields_updated`` bits, the HIL flags and component ids. Pure constants: importing this pulls in nothing."""

from __future__ import annotations

import enum


class FlightState(enum.IntEnum):
    """The autopilot's flight state; its number is the HEARTBEAT custom_mode and MAV_CMD_DO_SET_MODE's custom mode."""

    DISARMED = 0
    ARMED = 1
    TAKEOFF = 2
    FLYING = 3
    MISSION = 4
    LANDING = 5
    FAILSAFE = 6


FLIGHT_STATE_NAMES: dict[int, str] = {int(s): s.name.lower() for s in FlightState}  # as the bus spells them

# HIL_SENSOR fields_updated bits (MAVLink HIL_SENSOR_UPDATED_FLAGS)
ACC_BITS = 0b111
GYRO_BITS = 0b111 << 3
MAG_BITS = 0b111 << 6
BARO_BIT = 1 << 9
HIL_SENSOR_RESET_BIT = 1 << 31

HIL_FLAG_LOCKSTEP = 1  # HIL_ACTUATOR_CONTROLS.flags bit 0: the controller runs in lockstep
SIM_COMPONENT_ID = 158  # MAV_COMP_ID_IMU: the simulator's frames come from this component
AUTOPILOT_COMPONENT_ID = 1  # MAV_COMP_ID_AUTOPILOT1
