"""Parameter-record helpers: one field declaration carries a default, a help line and its choices.

Every frozen parameter record (:class:`~evgrid.detector.DetectorParams`,
:class:`~evgrid.pipeline.PipelineParams`, ...) declares its fields with :func:`option`, so that the
front ends (``evgrid run``, ``evgrid batch``, ``evgrid-ros``) build their options from
``dataclasses.fields`` and hold no default, help text or check of their own. ``Literal[...]``
choices are checked once, in ``__post_init__``, by :func:`check_choices`.

Examples
--------
>>> from dataclasses import dataclass
>>> from typing import Literal
>>> @dataclass(frozen=True)
... class P:
...     mode: Literal["a", "b"] = option("a", help="how to do it")
...     def __post_init__(self):
...         check_choices(self)
>>> P().mode
'a'
>>> choices_of(P, "mode")
('a', 'b')
>>> help_of(P, "mode")
'how to do it'
>>> P(mode="c")
Traceback (most recent call last):
...
evgrid.errors.ParameterError: mode must be one of 'a', 'b'; got 'c'
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, Literal, get_args, get_origin

from evgrid.errors import ParameterError

__all__ = ["option", "check_choices", "choices_of", "help_of", "literal_choices"]


def option(default: Any = dataclasses.MISSING, *, help: str, **metadata: Any) -> Any:
    """A dataclass field with its help line (and any front-end metadata) beside its default.

    Parameters
    ----------
    default : object
        The field's default; the one place it is written.
    help : str
        One line for ``--help`` and the node's parameter description.
    **metadata
        Extra front-end hints, for example ``metavar="M"`` or ``cli=False`` (not a CLI option).
    """
    return dataclasses.field(default=default, metadata={"help": help, **metadata})


def literal_choices(annotation: Any) -> tuple[Any, ...] | None:
    """The values of a ``Literal[...]`` annotation (also inside ``X | None``), else ``None``."""
    if get_origin(annotation) is Literal:
        return tuple(get_args(annotation))
    for arg in get_args(annotation):
        found = literal_choices(arg)
        if found is not None:
            return found
    return None


def _hints(cls: type) -> dict[str, Any]:
    import sys

    module = sys.modules.get(cls.__module__)
    return typing.get_type_hints(cls, globalns=vars(module) if module else None)


def choices_of(cls: type, name: str) -> tuple[Any, ...] | None:
    """The allowed values of field ``name`` of record ``cls`` (``None``: not a choice)."""
    return literal_choices(_hints(cls)[name])


def help_of(cls: type, name: str) -> str:
    """The help line declared with :func:`option` for field ``name`` of ``cls``."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            return str(f.metadata.get("help", ""))
    raise KeyError(name)


def check_choices(record: Any) -> None:
    """Check every ``Literal``-typed field of a dataclass instance against its choices.

    Raises
    ------
    ParameterError
        Naming the field, the allowed values and what was given.
    """
    hints = _hints(type(record))
    for f in dataclasses.fields(record):
        allowed = literal_choices(hints[f.name])
        if allowed is None:
            continue
        value = getattr(record, f.name)
        optional = type(None) in get_args(hints[f.name])
        if value is None and optional:
            continue
        if value not in allowed:
            listed = ", ".join(repr(a) for a in allowed)
            raise ParameterError(f"{f.name} must be one of {listed}; got {value!r}")
