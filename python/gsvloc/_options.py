"""The base class of gsvloc's Python option classes (simulator, localization).

Each option class is a frozen dataclass deriving from :class:`Options`. It is
built from keyword arguments or from a dict (:meth:`Options.from_dict`); an
unknown key raises ``TypeError`` naming the class, the key and the closest
field. :meth:`Options.check` validates the values and raises ``ValueError``
naming the field; the simulator calls it at every entry point, which also
checks its random generator with :func:`check_generator`.
"""

from __future__ import annotations

import copy
import difflib
import math
import numbers
from dataclasses import Field, fields, is_dataclass
from typing import Any, ClassVar, Mapping, TypeVar

import numpy as np

_OptionsT = TypeVar("_OptionsT", bound="Options")


class Options:
    """Mixin for frozen option dataclasses: strict construction, ``check()``, ``to_dict()``."""

    # Every subclass is a dataclass; this tells the type checker so (dataclasses.fields).
    __dataclass_fields__: ClassVar[dict[str, Field[Any]]]

    def __new__(cls, *args, **kwargs):
        names = [f.name for f in fields(cls)]
        for key in kwargs:
            if key not in names:
                closest = difflib.get_close_matches(key, names, n=1, cutoff=0.0)
                hint = f"; the closest field is {closest[0]!r}" if closest else ""
                raise TypeError(f"{cls.__name__}: unknown option {key!r}{hint}")
        return super().__new__(cls)

    @classmethod
    def coerce(cls: type[_OptionsT], value: object, owner: str) -> _OptionsT:
        """The options ``value`` stands for (None: the defaults; a mapping; an instance), checked.

        Raises:
            TypeError: ``value`` is of another type (named with ``owner``), or a key is unknown.
            ValueError: a field's value is invalid.
        """
        if value is None:
            options = cls()
        elif isinstance(value, Mapping):
            options = cls.from_dict(value)
        elif isinstance(value, cls):
            options = value
        else:
            raise TypeError(f"{owner}: options must be a {cls.__name__}, a dict or None (got {type(value).__name__})")
        options.check()
        return options

    @classmethod
    def from_dict(cls: type[_OptionsT], values: Mapping[str, Any]) -> _OptionsT:
        """Build the options from a mapping of field names to values (e.g. parsed JSON)."""
        return cls(**dict(values))

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain dict, ready for ``json.dumps`` (e.g. dataset.json's ``noise``).

        Nested options (Python or the core's classes) become dicts through their own ``to_dict``.
        """
        return {f.name: _plain(getattr(self, f.name)) for f in fields(self)}

    def check(self) -> None:
        """Raise ``ValueError`` naming the first field whose value is invalid."""
        raise NotImplementedError


def _plain(value):
    """``value`` with nested options and dataclasses turned into dicts (as ``dataclasses.asdict`` does)."""
    if hasattr(value, "to_dict"):
        return value.to_dict()
    if is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, (list, tuple)):
        return type(value)(_plain(v) for v in value)
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return copy.deepcopy(value)


def check_number(options: Options, name: str, *, low: float | None = None, high: float | None = None,
                 low_open: bool = False, high_open: bool = False, integer: bool = False) -> None:
    """Raise ``ValueError`` unless ``options.<name>`` is a finite number within the bounds.

    Args:
        options: the options object being checked.
        name: the field to check.
        low, high: bounds, ``None`` for none.
        low_open, high_open: exclude the bound itself.
        integer: require an integer (``bool`` is refused).
    """
    value = getattr(options, name)
    owner = type(options).__name__
    if integer:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ValueError(f"{owner}.{name} must be an integer (got {value!r})")
    elif isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{owner}.{name} must be a finite number (got {value!r})")
    if low is not None and (value <= low if low_open else value < low):
        raise ValueError(f"{owner}.{name} must be {'>' if low_open else '>='} {low} (got {value!r})")
    if high is not None and (value >= high if high_open else value > high):
        raise ValueError(f"{owner}.{name} must be {'<' if high_open else '<='} {high} (got {value!r})")


def fail(options: Options, name: str, message: str) -> None:
    """Raise ``ValueError`` for ``options.<name>`` with ``message`` (for rules across fields)."""
    raise ValueError(f"{type(options).__name__}.{name} {message} (got {getattr(options, name)!r})")


def check_generator(function: str, rng) -> None:
    """Raise ``TypeError`` unless ``rng`` is a ``numpy.random.Generator``."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"{function}: rng must be a numpy.random.Generator (got {type(rng).__name__})")
