"""Devices: what pushes on the cervix. Chosen by the parameter ``device``, looked up here.

A device owns everything about itself: its parameters and their checks, its MJCF fragment
(added to the model's MjSpec), where its actuators and sensors are in a compiled model, its
per-step state (position, contact force, penetration), its end condition (expulsion), its
output columns and summary fields, and how it is drawn in a video and a recording. The
loop, the outputs, render.py and recording.py only call the methods below. To add one,
write a module with a :class:`Device` subclass and add one line to ``REGISTRY``.
"""

from __future__ import annotations

from cervixmj.devices import deformable_balloon, rigid_balloon, tip
from cervixmj.devices.base import Binding, Device
from cervixmj.parameter import Param, declared, lookup

__all__ = ["REGISTRY", "Binding", "Device", "get", "parameters"]

REGISTRY: dict[str, Device] = {
    "rigid_balloon": rigid_balloon.DEVICE,
    "deformable_balloon": deformable_balloon.DEVICE,
    "tip": tip.DEVICE,
}


def get(name: str) -> Device:
    return lookup(REGISTRY, "device", name)


def parameters() -> list[Param]:
    return declared(REGISTRY.values())
