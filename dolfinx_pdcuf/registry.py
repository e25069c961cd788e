"""Named registries: the one place where an extension (a section expansion, a region shape)
is made known to every consumer that takes a name.

A :class:`Registry` maps names to items (factories, descriptions). Names are normalised by the
registry's ``normalise`` function (e.g. upper case for kinematics such as ``"TE4"``, lower
case for region shapes), so look-ups are case-insensitive where the registry says so. The
registries themselves live next to what they register
(:mod:`dolfinx_pdcuf.cuf.expansions`, :mod:`dolfinx_pdcuf.peridynamics.zone`); this module
only holds the bookkeeping and the error messages.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator

from dolfinx_pdcuf.errors import InputError

__all__ = ["Registry"]

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_.+-]*$")


class Registry[T]:
    """Items by name, in registration order.

    Args:
        what: what the items are, for messages (e.g. ``"section expansion"``).
        register_with: the public function that registers one, for messages (e.g.
            ``"dolfinx_pdcuf.cuf.expansions.register_expansion"``).
        normalise: maps a given name to its key (default: stripped, case kept).
    """

    def __init__(self, what: str, register_with: str,
                 normalise: Callable[[str], str] = str.strip) -> None:
        self.what = what
        self.register_with = register_with
        self._normalise = normalise
        self._items: dict[str, T] = {}

    def key(self, name: str) -> str:
        """The key of ``name``.

        Raises:
            InputError: If ``name`` is not a string.
        """
        if not isinstance(name, str):
            raise InputError(f"{self.what} name {name!r} must be a string, got {type(name).__name__}.")
        return self._normalise(name)

    def register(self, name: str, item: T, replace: bool = False) -> T:
        """Make ``item`` available as ``name``.

        Args:
            name: a letter followed by letters, digits or ``_ . + -``.
            item: what the name stands for.
            replace: allow replacing an item of the same name (built-ins included).

        Returns:
            The item.

        Raises:
            InputError: If the name is malformed, or taken and ``replace`` is false.
        """
        k = self.key(name)
        if not _NAME.match(k):
            raise InputError(
                f"{self.register_with}: name {name!r} is not usable; give a letter followed by letters, "
                "digits or '_', '.', '+', '-' (e.g. 'HL3', 'sphere').")
        if k in self._items and not replace:
            raise InputError(
                f"{self.register_with}: a {self.what} named {k!r} is registered already; pass replace=True "
                "to replace it, or choose another name.")
        self._items[k] = item
        return item

    def unregister(self, name: str) -> T | None:
        """Remove ``name`` (a built-in too); returns the item, or None if it was not registered."""
        return self._items.pop(self.key(name), None)

    def get(self, name: str) -> T:
        """The item registered as ``name``.

        Raises:
            InputError: If no item has that name (the message lists the registered ones).
        """
        k = self.key(name)
        try:
            return self._items[k]
        except KeyError:
            raise InputError(
                f"unknown {self.what} {name!r}; registered: {', '.join(map(repr, self._items)) or 'none'} "
                f"(register a new one with {self.register_with}).") from None

    def names(self) -> tuple[str, ...]:
        """The registered keys, in registration order (the built-ins first)."""
        return tuple(self._items)

    def items(self) -> Iterator[tuple[str, T]]:
        """(key, item) pairs, in registration order."""
        return iter(list(self._items.items()))

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and self._normalise(name) in self._items

    def __len__(self) -> int:
        return len(self._items)

    def __repr__(self) -> str:
        return f"Registry({self.what!r}, {list(self._items)})"
