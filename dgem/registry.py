"""Named descriptors, each concept listed once.

A :class:`Registry` maps names to frozen descriptors (contact laws,
integrators, engines, backends).  Code elsewhere looks a name up here and
reads the descriptor's fields; it never compares a name in a branch.  A
lookup of an unknown name raises :class:`UnknownName`, whose message names
the field and the allowed values (the package's one-line error form).
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from typing import Any


class UnknownName(ValueError):
    """A name that is not in a registry; the message lists the allowed ones."""


class Registry(Mapping):
    """An ordered, read-mostly mapping name -> descriptor.

    Parameters
    ----------
    what : the field the names fill (used in error messages, e.g. "scene.law").
    entries : descriptors with a ``name`` attribute, in display order.
    """

    def __init__(self, what: str, entries: Iterable[Any] = (), renamed: Mapping[str, str] | None = None):
        self.what = what
        #: old name -> new name: an old name is refused with the new one in the message
        self.renamed: dict[str, str] = dict(renamed or {})
        self._items: dict[str, Any] = {}
        for e in entries:
            self.register(e)

    def register(self, entry: Any) -> Any:
        """Add ``entry`` (its ``name`` must be new); returns it."""
        name = getattr(entry, "name")
        if name in self._items:
            raise ValueError(f"{self.what} = {name!r}: registered twice")
        self._items[name] = entry
        return entry

    def extended(self, *entries: Any) -> "Registry":
        """A copy with ``entries`` added (the original is unchanged)."""
        return Registry(self.what, [*self._items.values(), *entries], self.renamed)

    def unknown(self, name: object, what: str | None = None, allowed: Iterable[str] | None = None) -> str:
        """The one-line message for a name not here: the new name of a renamed
        one, else the allowed names (``allowed``: this registry's, unless given)."""
        what = what or self.what
        if isinstance(name, str) and name in self.renamed:
            return f"{what} = {name!r}: renamed, now {self.renamed[name]!r}"
        return f"{what} = {name!r}: unknown (allowed: {', '.join(allowed if allowed is not None else self._items)})"

    def get(self, name: str, default=None):  # type: ignore[override]
        return self._items.get(name, default)

    def __getitem__(self, name: str) -> Any:
        try:
            return self._items[name]
        except (KeyError, TypeError):
            raise UnknownName(self.unknown(name)) from None

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in self._items

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __repr__(self) -> str:
        return f"Registry({self.what!r}, {list(self._items)})"

