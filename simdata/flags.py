"""Command-line flags for both commands (`simdata`, `driveguard`): argparse types that name a
bad value, a help formatter that shows each default, and flags made from config dataclasses,
so that each default is written once, in the dataclass."""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

from simdata.camera import parse_size


class HelpFormatter(argparse.HelpFormatter):
    """argparse's formatter, with each flag's default after its help unless the help states it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if not action.option_strings or default is None or default is False or default == []:
            return text
        if default is argparse.SUPPRESS or "default" in text:
            return text
        if isinstance(default, tuple):
            if isinstance(action.nargs, int):  # values typed one by one, as --channels 24 48 96 192
                sep = " "
            else:  # a WxH size of ints, else a LO,HI range
                sep = "x" if all(isinstance(v, int) for v in default) else ","
            default = sep.join(map(str, default))
        return f"{text} (default: {str(default).replace('%', '%%')})"


def with_defaults_shown(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """`parser` and each of its sub-commands formatted by HelpFormatter."""
    parser.formatter_class = HelpFormatter
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                with_defaults_shown(sub)
    return parser


def _bounded(text: str, convert, noun: str, bound: int, strict: bool):
    """`text` as a number above `bound` (or at least it), with errors that name the value."""
    relation = ">" if strict else ">="
    try:
        value = convert(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {noun} {relation} {bound}, got {text!r}") from None
    if not (value > bound if strict else value >= bound):
        raise argparse.ArgumentTypeError(f"must be {relation} {bound}, got {value}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _bounded(text, int, "a whole number", 1, strict=False)


def non_negative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _bounded(text, int, "a whole number", 0, strict=False)


def positive_float(text: str) -> float:
    """argparse type: a number > 0."""
    return _bounded(text, float, "a number", 0, strict=True)


def size_arg(text: str) -> tuple[int, int]:
    """argparse type: WxH, such as 512x256."""
    try:
        return parse_size(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def field_default(config_class: type, name: str) -> Any:
    """The default of field `name` of a dataclass (argparse.SUPPRESS-free: raises if it has none)."""
    for f in dataclasses.fields(config_class):
        if f.name == name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
            raise ValueError(f"{config_class.__name__}.{name} has no default")
    raise AttributeError(f"{config_class.__name__} has no field {name!r}")


NAMED = "named_flags"  # the namespace attribute of the config flags given


class _Store(argparse.Action):
    """argparse's "store", also noting in the namespace that the flag was given (named_flags)."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        setattr(namespace, NAMED, {*getattr(namespace, NAMED, ()), self.dest})


def named_flags(args: argparse.Namespace) -> frozenset[str]:
    """The fields whose config_flags flags the command line gave (not left at their default)."""
    return frozenset(getattr(args, NAMED, ()))


def config_flags(
    parser: argparse.ArgumentParser, config_class: type, flags: dict[str, dict[str, Any]]
) -> None:
    """One `--name` flag (underscores as dashes) per field of `config_class` named in `flags`,
    whose values are argparse's other keywords (help, type, metavar, choices). The default is
    the field's own; a field without one makes a required flag. Which flags were given is
    kept (named_flags)."""
    fields = {f.name: f for f in dataclasses.fields(config_class)}
    for name, options in flags.items():
        if name not in fields:
            raise AttributeError(f"{config_class.__name__} has no field {name!r}")
        f = fields[name]
        options = dict(options)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            options.setdefault("required", True)
        else:
            options["default"] = field_default(config_class, name)
        options.setdefault("action", _Store)
        parser.add_argument("--" + name.replace("_", "-"), **options)


def config_from_args(config_class: type, args: argparse.Namespace, **given: Any):
    """A config dataclass from the parsed flags of its fields' names (the others keep their
    defaults); `given` sets fields that no flag of that name holds."""
    for f in dataclasses.fields(config_class):
        if f.name not in given and hasattr(args, f.name):
            given[f.name] = getattr(args, f.name)
    return config_class(**given)
