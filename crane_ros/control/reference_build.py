"""Build the :class:`~crane_ros.control.interface.Reference` a law gets, once per step, cheaply.

The frozen dataclasses of :mod:`crane_ros.control.interface` set each field through
``object.__setattr__`` in their generated ``__init__`` (about 2 us a reference with its swing
on a loaded 2-core machine, a fifth of the SIL's own share of a step). These builders fill
the instance's ``__dict__`` directly: the objects are the same (equal, hashable, frozen
against assignment, the same ``repr``), built in a third of the time.
"""

from __future__ import annotations

from crane_ros.control.interface import Reference, SwingReference

__all__ = ['make_reference', 'make_swing']

Vec3 = tuple[float, float, float]
_new = object.__new__


def make_reference(target: Vec3, pos: Vec3, vel: Vec3, acc: Vec3,
                   swing: SwingReference | None, dt: float) -> Reference:
    """``Reference(target=target, pos=pos, vel=vel, acc=acc, swing=swing, dt=dt)``."""
    ref = _new(Reference)
    d = ref.__dict__
    d['target'] = target
    d['pos'] = pos
    d['vel'] = vel
    d['acc'] = acc
    d['swing'] = swing
    d['dt'] = dt
    return ref


def make_swing(pos: Vec3, vel: Vec3, acc: Vec3) -> SwingReference:
    """``SwingReference(pos=pos, vel=vel, acc=acc)``."""
    swing = _new(SwingReference)
    d = swing.__dict__
    d['pos'] = pos
    d['vel'] = vel
    d['acc'] = acc
    return swing
