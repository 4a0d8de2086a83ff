"""Components found by name: one :class:`Registry` per kind (planners, transforms, ...).

Each component declares its settings once, as a dataclass next to its code whose field
defaults are the component's defaults and whose ``__post_init__`` refuses impossible values
with a ``ValueError`` naming the setting. The component's constructor takes that dataclass
(``Component(params, settings)``), and one line in its package's registry makes it known by
name::

    PLANNERS.register("nearest_frontier", NearestFrontierPlanner, NearestFrontierSettings)

:mod:`explore.config` turns each registry into a config group (one node per name, typed by
its settings dataclass), so a new component is one new file plus one registry line.
"""

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, fields, is_dataclass
from typing import Any


@dataclass(frozen=True)
class Entry:
    """One registered component: its name, what builds it, and its settings dataclass."""

    name: str
    factory: Callable[..., Any]
    """``factory(*args, settings)`` builds the component (``args``: what its kind passes, e.g.
    the simulator's ``SimParams``)"""
    settings: type
    """a dataclass whose defaults are the component's defaults"""

    def make_settings(self, values: Mapping[str, Any] | None = None) -> Any:
        """The settings dataclass from ``values`` (missing keys keep their defaults).

        Raises:
            ValueError: an unknown key, or a value the settings refuse (their message).
        """
        values = dict(values or {})
        known = {f.name for f in fields(self.settings)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(
                f"{self.name} has no setting {', '.join(unknown)}; its settings: "
                f"{', '.join(sorted(known)) or 'none'}"
            )
        return self.settings(**values)


class Registry(Mapping[str, Entry]):
    """Named components of one kind, in registration order."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: dict[str, Entry] = {}

    def register(self, name: str, factory: Callable[..., Any], settings: type) -> None:
        """Make ``factory`` known as ``name`` with its ``settings`` dataclass.

        Raises:
            ValueError: ``name`` is taken or ``settings`` is not a dataclass.
        """
        if name in self._entries:
            raise ValueError(f"{self.kind} {name!r} is registered already")
        if not (isinstance(settings, type) and is_dataclass(settings)):
            raise ValueError(f"{self.kind} {name!r}: settings must be a dataclass type")
        self._entries[name] = Entry(name, factory, settings)

    def __getitem__(self, name: str) -> Entry:
        try:
            return self._entries[name]
        except KeyError:
            raise KeyError(self.unknown(name)) from None

    def unknown(self, name: str) -> str:
        """The message for a name this registry does not know."""
        return f"unknown {self.kind} {name!r}; known: {', '.join(self._entries)}"

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def build(self, name: str, *args: Any, settings: Any = None, **values: Any) -> Any:
        """The component ``name`` built from ``args`` and its settings: ``settings`` (an
        instance of its dataclass) or ``values`` over its defaults.

        Raises:
            ValueError: unknown ``name`` or setting, or a value its settings refuse.
        """
        if name not in self._entries:
            raise ValueError(self.unknown(name))
        entry = self._entries[name]
        if settings is None:
            settings = entry.make_settings(values)
        elif values:
            raise ValueError("pass either settings or values, not both")
        return entry.factory(*args, settings)
