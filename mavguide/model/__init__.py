"""The Earth-landing models of the paper, pure numerics: physics, gusts, frames, thrust bounds.

Layer 1: imports nothing of the project but :mod:`mavguide.defaults`. The perturbation
itself is :func:`mavguide.model.physics.perturbation` (numpy) over the compiled
:mod:`mavguide.model.perturbation` (the submodule keeps that name here).
"""
from mavguide.model.frames import control_to_setpoint_ned, enu_to_ned, ned_to_enu, setpoint_ned_to_thrust_enu
from mavguide.model.gusts import SCENARIOS, GustProfile, generate_gusts
from mavguide.model.perturbation import WIND_MODELS
from mavguide.model.physics import FALCON9, Environment, Vehicle, perturbation_jacobians, physics_params
from mavguide.model.thrust import bound_command

__all__ = ["FALCON9", "SCENARIOS", "WIND_MODELS", "Environment", "GustProfile", "Vehicle", "bound_command",
           "control_to_setpoint_ned",
           "enu_to_ned", "generate_gusts", "ned_to_enu", "perturbation_jacobians", "physics_params",
           "setpoint_ned_to_thrust_enu"]
