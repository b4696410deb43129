"""Delegated: an attribute one object shows and another keeps (a run's parts' state, a member view's storage)."""

from __future__ import annotations

from typing import Generic, TypeVar, overload

T = TypeVar("T")


class Delegated(Generic[T]):
    """An attribute an object shows but another one keeps, read (and, where ``writable``, written) through it: a
    run's ``active`` is its feedback schedule's, a member view's ``observations`` its storage's. No value is copied.

    :param part: the attribute of the object that holds the keeper (``"source"``, ``"schedule"``, ``"storage"``)
    :param doc: the attribute's docstring
    :param name: the keeper's attribute (default: the same name)
    :param writable: whether it may be set through the object (otherwise setting it raises ``AttributeError``)
    """

    def __init__(self, part: str, doc: str, name: str | None = None, writable: bool = False):
        self.part = part
        self.name = name
        self.writable = writable
        self.__doc__ = doc

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = self.name or name
        self.attribute = name

    @overload
    def __get__(self, instance: None, owner: type | None = None) -> Delegated[T]: ...

    @overload
    def __get__(self, instance: object, owner: type | None = None) -> T: ...

    def __get__(self, instance: object | None, owner: type | None = None) -> T | Delegated[T]:
        if instance is None:
            return self
        return getattr(getattr(instance, self.part), str(self.name))

    def __set__(self, instance: object, value: T) -> None:
        if not self.writable:
            raise AttributeError(f"{self.attribute} is the {self.part}'s: set it there")
        setattr(getattr(instance, self.part), str(self.name), value)


__all__ = ["Delegated"]
