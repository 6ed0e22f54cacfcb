"""
Attributes of an object that live in one of its parts: one line each instead of a property.

A node binds plain classes that keep its rules and counters (the plant's command gate, the
controller's supervisor); ``Forward`` keeps the node's own attribute names for them, read and
written through to the part. ROS-free.
"""

from __future__ import annotations

from typing import cast, Generic, overload, TypeVar

T = TypeVar('T')


class Forward(Generic[T]):
    """
    A data descriptor for the attribute ``name`` of the instance's attribute ``part``.

    ``foreign_commands = Forward[int]('gate', 'foreign')`` in a class body makes
    ``obj.foreign_commands`` read and write ``obj.gate.foreign``.
    """

    def __init__(self, part: str, name: str) -> None:
        """Forward to ``getattr(getattr(instance, part), name)``."""
        self.part = part
        self.name = name

    @overload
    def __get__(self, obj: None, owner: type | None = None) -> Forward[T]: ...

    @overload
    def __get__(self, obj: object, owner: type | None = None) -> T: ...

    def __get__(self, obj: object | None, owner: type | None = None) -> Forward[T] | T:
        """Return the part's attribute (the descriptor itself on the class)."""
        if obj is None:
            return self
        return cast(T, getattr(getattr(obj, self.part), self.name))

    def __set__(self, obj: object, value: T) -> None:
        """Set the part's attribute."""
        setattr(getattr(obj, self.part), self.name, value)
