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

__all__ = [
    "FrontEndOption",
    "check_choices",
    "choices_of",
    "front_end_options",
    "help_of",
    "literal_choices",
    "option",
]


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


# ---------------------------------------------------------------------------------------------
# front-end options generated from the fields
# ---------------------------------------------------------------------------------------------

#: how a field's values are written in a front end (see :class:`FrontEndOption`)
Kind = Literal["float", "int", "str", "bool", "choice", "floats", "pair", "strs"]


@dataclasses.dataclass(frozen=True)
class FrontEndOption:
    """One field of a parameter record as the front ends expose it.

    Attributes
    ----------
    name : str
        The field's name; ``--name-with-dashes`` on the command line, ``name`` on the node.
    owner : type
        The record that declares it.
    default : object
        The field's default (``None``: "not set", the record resolves it).
    help : str
        The field's help line.
    kind : {"float", "int", "str", "bool", "choice", "floats", "pair", "strs"}
        ``floats`` is one value per sensor (a single value applies to every sensor), ``pair``
        two numbers ``MIN,MAX``, ``strs`` a list of texts.
    choices : tuple, optional
        The ``Literal`` values of a ``choice``.
    optional : bool
        Whether ``None`` is allowed (``X | None``).
    aliases : tuple of str
        Further command-line spellings (``--alpha-sensor`` for ``alpha_sensors``).
    metavar : str, optional
    ros_name : str, optional
        The node's parameter name where it differs from the field's (:attr:`parameter`).
    per_sensor : bool
        A ``floats`` field with one value per sensor, all equal by default; the front ends take
        one value for every sensor or one per sensor (:meth:`for_sensors`).
    """

    name: str
    owner: type
    default: Any
    help: str
    kind: Kind
    choices: tuple[Any, ...] | None = None
    optional: bool = False
    aliases: tuple[str, ...] = ()
    metavar: str | None = None
    per_sensor: bool = False
    ros_name: str | None = None

    @property
    def parameter(self) -> str:
        """The node's parameter name: the field's, unless declared with ``ros_name=``."""
        return self.ros_name or self.name

    @property
    def flags(self) -> tuple[str, ...]:
        """The command-line spellings: ``--name`` first, then the aliases."""
        return ("--" + self.name.replace("_", "-"), *self.aliases)

    @property
    def sensor_default(self) -> Any:
        """A per-sensor field's default for one sensor (its default's common value)."""
        values = tuple(self.default)
        if not values or any(v != values[0] for v in values):
            raise TypeError(f"{self.name}: a per-sensor default must repeat one value")
        return values[0]

    def for_sensors(self, values: Any, n_sensors: int) -> tuple[Any, ...]:
        """A per-sensor value for ``n_sensors``: ``None`` (the default), one value for all, or
        one per sensor.

        Raises
        ------
        ParameterError
            Neither one value nor one per sensor.
        """
        if values is None:
            return (self.sensor_default,) * n_sensors
        values = tuple(values) if isinstance(values, (list, tuple)) else (values,)
        if len(values) == 1:
            return values * n_sensors
        if len(values) != n_sensors:
            raise ParameterError(
                f"{self.name} needs one value for every sensor or one per sensor ({n_sensors}), "
                f"got {len(values)}"
            )
        return values

    def parse_text(self, text: str) -> Any:
        """A command-line text as the field's value (``floats``, ``pair``: comma-separated).

        Raises
        ------
        ParameterError
            Naming the option and what it needs.
        """
        flag = self.flags[0]
        try:
            if self.kind == "float":
                return float(text)
            if self.kind == "int":
                return int(text)
            if self.kind in ("floats", "pair"):
                values = tuple(float(v) for v in str(text).split(","))
                if self.kind == "pair" and len(values) != 2:
                    raise ValueError
                return values
            if self.kind == "strs":
                return tuple(v for v in str(text).split(",") if v)
            if self.kind == "bool":
                lowered = str(text).lower()
                if lowered not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError
                return lowered in ("true", "1", "yes")
        except ValueError:
            what = {"float": "a number", "int": "an integer", "floats": "numbers A[,B...]",
                    "pair": "two numbers MIN,MAX", "bool": "true or false"}.get(self.kind, "")
            raise ParameterError(f"{flag} must be {what}, got {text!r}") from None
        if self.kind == "choice" and self.choices is not None:
            for choice in self.choices:
                if str(choice) == str(text):
                    return choice
        return str(text)


def _kind_of(annotation: Any) -> tuple[Kind, tuple[Any, ...] | None, bool]:
    args = get_args(annotation)
    optional = type(None) in args
    if optional:
        rest = [a for a in args if a is not type(None)]
        annotation = rest[0] if len(rest) == 1 else annotation
    choices = literal_choices(annotation)
    if choices is not None:
        return "choice", choices, optional
    if get_origin(annotation) is tuple:
        items = get_args(annotation)
        if items and items[-1] is Ellipsis:
            return ("strs" if items[0] is str else "floats"), None, optional
        return "pair", None, optional
    scalars: tuple[tuple[Kind, type], ...] = (
        ("bool", bool), ("int", int), ("float", float), ("str", str)
    )
    for kind, python in scalars:
        if annotation is python:
            return kind, None, optional
    raise TypeError(f"no front-end kind for annotation {annotation!r}")


def front_end_options(*classes: type) -> list[FrontEndOption]:
    """Every field of the records that a front end exposes, in declaration order.

    A field is exposed unless it was declared with ``option(..., front_end=False)`` (a value the
    front end derives, such as the sensors or a nested record). Every exposed field must carry a
    help line, so a field added later with :func:`option` appears in ``evgrid run`` and in the
    node's parameters with no further code.

    Raises
    ------
    TypeError
        A field declared without :func:`option` (no help line), or of a type with no front-end
        spelling.
    """
    out = []
    for cls in classes:
        hints = _hints(cls)
        for f in dataclasses.fields(cls):
            if not f.metadata.get("front_end", True):
                continue
            if "help" not in f.metadata:
                raise TypeError(f"{cls.__name__}.{f.name} is not declared with option(help=...)")
            kind, choices, optional = _kind_of(hints[f.name])
            default = f.default
            if default is dataclasses.MISSING:
                raise TypeError(f"{cls.__name__}.{f.name} needs a default to be a front-end option")
            out.append(FrontEndOption(
                name=f.name, owner=cls, default=default, help=str(f.metadata["help"]),
                kind=kind, choices=choices, optional=optional,
                aliases=tuple(f.metadata.get("aliases", ())), metavar=f.metadata.get("metavar"),
                per_sensor=bool(f.metadata.get("per_sensor", False)),
                ros_name=f.metadata.get("ros_name"),
            ))
    return out
