"""Typed, validated parameter objects: the one base every parameter dataclass derives from.

A parameter object is a frozen dataclass whose ``__post_init__`` checks every field
(:meth:`Params.check`), so an invalid value never reaches the code that uses it. It is
built from keyword arguments (:meth:`Params.from_kwargs`: an unknown name is an
:class:`~dancegraph.errors.InputError` naming it and the nearest valid one) or from the
command line's ``--param NAME=VALUE`` strings (:meth:`Params.from_strings`). The same
object serves the API, the CLI (its ``--help`` defaults) and the web app, as madmom's
processors serve ``__init__`` and ``add_arguments`` from one set of defaults.

Examples
--------
>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class Knobs(Params):
...     kind = "knob"
...     speed: float = 1.0
...     def __post_init__(self):
...         self.number("speed", 0, lo_open=True)
>>> Knobs.from_kwargs(speed=2).speed
2.0
>>> Knobs.from_kwargs(sped=2)
Traceback (most recent call last):
    ...
dancegraph.errors.InputError: unknown knob parameter 'sped' (did you mean 'speed'?)
>>> Knobs(speed=0)
Traceback (most recent call last):
    ...
dancegraph.errors.InputError: knob parameter speed=0.0: must be > 0
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any, ClassVar, Self

from .errors import InputError

__all__ = ["Params", "unknown_name_error"]


def unknown_name_error(kind: str, name: str, valid: Iterable[str]) -> InputError:
    """The error for an unknown parameter ``name``, suggesting the nearest valid one.

    Parameters
    ----------
    kind : str
        What the parameters are (``"search"``, ``"build"``...), for the message.
    name : str
        The unknown name.
    valid : iterable of str
        The valid names.

    Returns
    -------
    InputError

    Examples
    --------
    >>> str(unknown_name_error("search", "w_beats", ["w_beat", "beam"]))
    "unknown search parameter 'w_beats' (did you mean 'w_beat'?)"
    """
    valid = sorted(valid)
    near = difflib.get_close_matches(name, valid, n=1, cutoff=0.6)
    hint = f" (did you mean {near[0]!r}?)" if near else \
        f" (valid: {', '.join(valid)})" if valid else " (it takes none)"
    return InputError(f"unknown {kind} parameter {name!r}{hint}")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class Params:
    """Base of the frozen parameter dataclasses (mixin: subclasses are dataclasses).

    Subclasses set the class attribute ``kind`` (used in messages) and check their
    fields in ``__post_init__`` with :meth:`check`. Numbers given as ints where the
    field is a float are stored as floats, so equal parameters compare equal.
    """

    kind: ClassVar[str] = "parameter"

    # -- construction --------------------------------------------------------------
    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The parameter names, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))  # type: ignore[arg-type]

    @classmethod
    def check_names(cls, names: Iterable[str]) -> None:
        """Raise the :func:`unknown_name_error` of the first name that is no field."""
        valid = cls.names()
        for n in names:
            if n not in valid:
                raise unknown_name_error(cls.kind, n, valid)

    @classmethod
    def from_kwargs(cls, params: Self | Mapping[str, Any] | None = None, /,
                    **kwargs: Any) -> Self:
        """Build from an existing object or mapping (or the defaults) and overrides.

        Parameters
        ----------
        params : Params or mapping, optional
            The starting point (default: the class defaults).
        **kwargs
            Fields to override; an unknown name is an :class:`InputError`.

        Returns
        -------
        Params
        """
        if params is None:
            base: dict[str, Any] = {}
        elif isinstance(params, cls):
            base = params.as_dict()
        elif isinstance(params, Mapping):
            base = dict(params)
        else:
            raise InputError(f"{cls.kind} parameters must be a {cls.__name__} or a mapping, "
                             f"got {type(params).__name__}")
        base.update(kwargs)
        cls.check_names(base)
        return cls(**base)

    @classmethod
    def from_strings(cls, pairs: Iterable[str], base: Self | None = None) -> Self:
        """Build from ``NAME=VALUE`` strings (the CLI's repeatable ``--param``).

        Values are parsed by the field's type: numbers, ``true``/``false``, ``none``
        where the field may be None, and comma-separated tuples.
        """
        kw: dict[str, Any] = {}
        for pair in pairs:
            name, sep, text = pair.partition("=")
            name = name.strip()
            if not sep or not name:
                raise InputError(f"--param {pair!r}: expected NAME=VALUE")
            cls.check_names([name])
            kw[name] = cls._parse(name, text.strip())
        return cls.from_kwargs(base, **kw)

    @classmethod
    def _parse(cls, name: str, text: str) -> Any:
        hint = typing.get_type_hints(cls)[name]
        args = typing.get_args(hint)
        optional = type(None) in args or hint is type(None)
        if optional and text.lower() in ("none", "null", ""):
            return None
        core = [a for a in args if a is not type(None)] if isinstance(
            hint, types.UnionType) or typing.get_origin(hint) is typing.Union else [hint]
        t = core[0] if core else hint
        try:
            if typing.get_origin(t) is tuple:
                inner = typing.get_args(t)[0]
                return tuple(inner(v) for v in text.split(",") if v.strip())
            if t is bool:
                low = text.lower()
                if low in ("1", "true", "yes", "on"):
                    return True
                if low in ("0", "false", "no", "off"):
                    return False
                raise ValueError(text)
            if t is int:
                return int(text)
            if t is float:
                return float(text)
            if t is str:
                return text
        except ValueError:
            pass
        else:
            return text
        raise InputError(f"{cls.kind} parameter {name}={text!r}: expected "
                         f"{getattr(t, '__name__', str(t))}")

    # -- use -------------------------------------------------------------------------
    def as_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (tuples stay tuples)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}  # type: ignore[arg-type]

    def replace(self, **changes: Any) -> Self:
        """A copy with ``changes`` applied (validated; unknown names refused)."""
        self.check_names(changes)
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    # -- validation helpers (for __post_init__) ------------------------------------
    def check(self, name: str, ok: bool, requirement: str) -> None:
        """Raise ``InputError("<kind> parameter NAME=VALUE: must be REQUIREMENT")`` unless ok."""
        if not ok:
            raise InputError(f"{self.kind} parameter {name}={getattr(self, name)!r}: "
                             f"must be {requirement}")

    def number(self, name: str, lo: float | None = None, hi: float | None = None, *,
               lo_open: bool = False, hi_open: bool = False, integer: bool = False,
               optional: bool = False) -> None:
        """Check that field ``name`` is a finite number in the given range.

        Ints given for a float field are stored as floats (the object stays frozen).
        """
        v = getattr(self, name)
        if v is None and optional:
            return
        if integer:
            self.check(name, isinstance(v, int) and not isinstance(v, bool), "an integer")
        else:
            self.check(name, _is_number(v) and math.isfinite(v), "a finite number")
            object.__setattr__(self, name, float(v))
            v = float(v)
        if lo is not None:
            self.check(name, v > lo if lo_open else v >= lo, f"{'>' if lo_open else '>='} {lo}")
        if hi is not None:
            self.check(name, v < hi if hi_open else v <= hi, f"{'<' if hi_open else '<='} {hi}")

    def flag(self, name: str) -> None:
        """Check that field ``name`` is a bool (``0``/``1`` are not accepted)."""
        self.check(name, isinstance(getattr(self, name), bool), "true or false")

    def integers(self, name: str, lo: int | None = None, *, distinct: bool = False,
                 nonempty: bool = True) -> None:
        """Check that field ``name`` is a sequence of integers ``>= lo`` (stored as a tuple)."""
        v = getattr(self, name)
        ok = isinstance(v, (tuple, list)) and all(
            isinstance(k, int) and not isinstance(k, bool) for k in v)
        self.check(name, ok, "a sequence of integers")
        object.__setattr__(self, name, tuple(v))
        self.check(name, bool(v) or not nonempty, "non-empty")
        if lo is not None:
            self.check(name, all(k >= lo for k in v), f"integers >= {lo}")
        if distinct:
            self.check(name, len(set(v)) == len(v), "distinct")
