"""In-tree controllers; importing this package registers them."""

from . import eof, integrator, lqg, pets, po4ao, theoretical  # noqa: F401
from .base import Controller, Observation, Transition, get_controller, register, registry

__all__ = ["Controller", "Observation", "Transition", "get_controller", "register", "registry"]
