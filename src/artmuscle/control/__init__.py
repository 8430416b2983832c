"""Controllers: all implement :class:`artmuscle.controller.Controller`."""

from artmuscle.controller import Controller

__all__ = ["Controller"]
