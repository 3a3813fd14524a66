"""``evgrid run``'s options generated from the parameter records' fields.

Each field declared with :func:`evgrid._params.option` in :class:`~evgrid.streams.StreamParams`,
:class:`~evgrid.pipeline.PipelineParams` and :class:`~evgrid.DetectorParams` becomes one option,
with the field's default, help line and choices: the CLI holds none of its own.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from evgrid._params import FrontEndOption


def _shown(option: FrontEndOption) -> str:
    if option.per_sensor:
        return f"{option.sensor_default:g} for every sensor"
    if option.default is None or option.default == () or option.kind == "bool":
        return ""
    if option.kind == "pair":
        return ",".join(f"{v:g}" for v in option.default)
    return f"{option.default:g}" if option.kind == "float" else str(option.default)


def _argparse_type(option: FrontEndOption):
    """``option.parse_text`` as an argparse type: its one-line error becomes argparse's (argparse
    would otherwise print ``invalid parse_text value``, since the error is also a ValueError)."""

    def parse(text: str) -> Any:
        try:
            return option.parse_text(text)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None

    parse.__name__ = option.name
    return parse


def add_options(parser: argparse.ArgumentParser, options: Sequence[FrontEndOption]) -> None:
    """Add one command-line option per field, in the records' order."""
    for option in options:
        shown = _shown(option)
        help_text = option.help + (f" (default {shown})" if shown and "(default" not in option.help
                                   else "")
        kwargs: dict[str, Any] = {"dest": option.name, "help": help_text}
        if option.kind == "bool":
            # default False: --name; True or None (not set, the record decides): --name and
            # --no-name
            kwargs["action"] = (
                "store_true" if option.default is False else argparse.BooleanOptionalAction
            )
            kwargs["default"] = option.default
        elif option.kind == "strs":
            kwargs.update(action="append", default=None, metavar=option.metavar or "TEXT")
        else:
            kwargs.update(
                type=_argparse_type(option),
                default=None if option.per_sensor else option.default,
            )
            if option.choices is not None:
                kwargs["choices"] = option.choices
            elif option.metavar:
                kwargs["metavar"] = option.metavar
        parser.add_argument(*option.flags, **kwargs)


def option_values(args: argparse.Namespace, options: Sequence[FrontEndOption]) -> dict[str, Any]:
    """The parsed values by field name (``None`` for a per-sensor field left at its default,
    ``()`` for a list option not given)."""
    values = {}
    for option in options:
        value = getattr(args, option.name)
        if option.kind == "strs" and value is None:
            value = ()
        values[option.name] = tuple(value) if isinstance(value, list) else value
    return values
