"""Simulated two-axis linear-motor control device (Masaki & Motoi 2020, section II-C/D).

Pure math (standard library + :mod:`daemon.params`): plant, encoder and velocity filter
(:mod:`.plant`), DOB/RFOB (:mod:`.observers`), force controller eq. 9-10 (:mod:`.force_control`),
velocity command generator eq. 7-8 (:mod:`.velocity_command`), operator hand (:mod:`.hand`),
and the combined :class:`HapticDevice` (:mod:`.device`).  Parameters: :mod:`.params`.
"""

from .device import DeviceOutput, HapticDevice
from .force_control import ForceController, saturate
from .hand import Hand, hand_force
from .observers import DisturbanceObserver, LowPass, ReactionForceObserver, lpf_alpha
from .params import DeviceParams, OperatorParams
from .plant import Encoder, LinearMotorAxis, PseudoDerivative, plant_friction
from .velocity_command import VelocityCommandGenerator

__all__ = [
    "DeviceOutput",
    "HapticDevice",
    "ForceController",
    "saturate",
    "Hand",
    "hand_force",
    "DisturbanceObserver",
    "LowPass",
    "ReactionForceObserver",
    "lpf_alpha",
    "DeviceParams",
    "OperatorParams",
    "Encoder",
    "LinearMotorAxis",
    "PseudoDerivative",
    "plant_friction",
    "VelocityCommandGenerator",
]
