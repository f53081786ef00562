"""The plant's MAVLink microservices, one module each (like MAVSDK's plugins).

Each service is a :class:`~plant_sim.services.base.Service` over the
vehicle's state (:class:`~plant_sim.state.VehicleState`) and the vehicle's small interface
(``reply``, ``say``, ``advance``, ``state_changed``): it names the messages and
commands it handles, and the vehicle dispatches to it.

- :mod:`~plant_sim.services.command`: COMMAND_LONG/INT dispatch, one COMMAND_ACK each;
- :mod:`~plant_sim.services.action`: arm/disarm, SET_MODE and MAV_CMD_DO_SET_MODE;
- :mod:`~plant_sim.services.offboard`: acceleration setpoints, setpoint-loss failsafe;
- :mod:`~plant_sim.services.telemetry`: stream contents, message intervals, REQUEST_MESSAGE;
- :mod:`~plant_sim.services.param`: the parameter protocol;
- :mod:`~plant_sim.services.mission`: the mission protocol (no missions);
- :mod:`~plant_sim.services.ftp`: MAVLink FTP (no files);
- :mod:`~plant_sim.services.timesync`: TIMESYNC;
- :mod:`~plant_sim.services.heartbeat`: greeting new peers;
- :mod:`~plant_sim.services.failure`: MAV_CMD_INJECT_FAILURE and the scheduled faults.
"""
from plant_sim.services.action import ActionService
from plant_sim.services.base import Service
from plant_sim.services.command import CommandService
from plant_sim.services.failure import FailureService
from plant_sim.services.ftp import FtpService
from plant_sim.services.heartbeat import HeartbeatService
from plant_sim.services.mission import MissionService
from plant_sim.services.offboard import OffboardService
from plant_sim.services.param import ParamService
from plant_sim.services.telemetry import TelemetryService
from plant_sim.services.timesync import TimesyncService

__all__ = [
    "Service", "CommandService", "ActionService", "OffboardService", "TelemetryService", "ParamService",
    "MissionService", "FtpService", "TimesyncService", "HeartbeatService", "FailureService",
]
