"""The one pattern of capsim's commands: arguments declared once, as a dataclass whose fields
carry docstrings; `build_parser` turns the fields into flags and the docstrings into help, and
`run_command` parses, builds the dataclass, runs the command and maps its errors to exit
status 2 with one line on stderr.

The field docstrings are read by docstring_parser (`parse_from_object`, the attribute
docstrings of a class). The flags are argparse's, so that a bad flag or value is argparse's one
line "PROG: error: ..." with status 2: tyro, which reads field docstrings too, reports them as a
framed block of several lines, and one line only through a private, unstable hook.

    @dataclass
    class Args:
        data: Path
        \"\"\"Dataset folder.\"\"\"              -> --data PATH (required: no default)
        epochs: int = 100
        \"\"\"Passes over the data.\"\"\"        -> --epochs N (default 100)
        quick: bool = False                   -> --quick (a switch)
        eval_data: tuple[Path, ...] = ()      -> --eval-data P [P ...]
        geometry: Literal["bare", "cloth"]    -> --geometry {bare,cloth}

    sys.exit(run_command(Args, run, argv, prog="python -m capsim.x", description="..."))

A field named in `positional` becomes a positional argument. Validation belongs in the
dataclass's ``__post_init__``, raising `capsim.errors.ConfigurationError`.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import types
import typing
from collections.abc import Callable, Sequence
from functools import lru_cache
from pathlib import Path

import docstring_parser

from capsim.errors import ConfigurationError

__all__ = ["Parser", "build_parser", "field_docs", "parse", "run_command"]


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors (unknown flag, malformed value) are one line on stderr and
    exit status 2, without the usage block."""

    def error(self, message: str) -> None:
        self.exit(2, f"{self.prog}: error: {message}\n")


@lru_cache(maxsize=None)
def field_docs(cls: type) -> dict[str, str]:
    """The docstring written under each field of a dataclass, whitespace collapsed."""
    fields = {f.name for f in dataclasses.fields(cls)}
    return {p.arg_name: " ".join(p.description.split()) for p in docstring_parser.parse_from_object(cls).params
            if p.arg_name in fields and p.description}


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _argument(kind) -> dict:
    """argparse keywords (type, nargs, choices, action) for a field's type."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin in (typing.Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1:
            return _argument(rest[0])
    if kind is bool:
        return {"action": argparse.BooleanOptionalAction}
    if origin is typing.Literal:
        return {"choices": args, "type": type(args[0])}
    if origin in (tuple, list, Sequence) and args:  # --flag A B and --flag A --flag B
        return {**_argument(args[0]), "nargs": "+", "action": "extend"}
    if kind in (int, float, str, Path):
        return {"type": kind}
    raise TypeError(f"no command-line form for a field of type {kind!r}")


def build_parser(cls: type, prog: str, description: str = "", positional: Sequence[str] = ()) -> Parser:
    """A parser with one flag per field of the dataclass `cls` (module docstring). A flag left
    out is absent from the namespace, so the dataclass's own default applies."""
    docs, hints = field_docs(cls), typing.get_type_hints(cls)
    parser = Parser(prog=prog, description=description)
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        keywords = _argument(hints[f.name])
        has_default = f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
        default = f.default if f.default is not dataclasses.MISSING else None
        help_text = docs.get(f.name, "")
        if has_default and not (default is None or default is False or default == ()) and "action" not in keywords:
            help_text += f" (default: {default})"
        if keywords.get("action") is argparse.BooleanOptionalAction:
            keywords = {"action": "store_true"} if not default else keywords
        if f.name in positional:
            parser.add_argument(f.name, help=help_text, **keywords)
        else:
            parser.add_argument(_flag(f.name), dest=f.name, help=help_text, default=argparse.SUPPRESS,
                                required=not has_default, **keywords)
    return parser


def parse(cls: type, argv: Sequence[str] | None, prog: str, description: str = "", positional: Sequence[str] = ()):
    """The dataclass `cls` built from command-line arguments (exits with status 2 on a parse error;
    the dataclass's own validation errors propagate)."""
    namespace = build_parser(cls, prog, description, positional).parse_args(argv)
    return cls(**vars(namespace))


def run_command(
    cls: type,
    run: Callable[[typing.Any], int | None],
    argv: Sequence[str] | None = None,
    *,
    prog: str,
    description: str = "",
    positional: Sequence[str] = (),
    errors: tuple[type[BaseException], ...] = (ConfigurationError,),
) -> int:
    """Parse `argv` into `cls`, call `run(args)` and return its exit status (0 for None); one of
    `errors` raised while building the arguments or running is one line on stderr, status 2."""
    try:
        args = parse(cls, argv, prog, description, positional)
        status = run(args)
    except errors as error:
        print(f"{prog}: error: {' '.join(str(error).split())}", file=sys.stderr)
        return 2
    return 0 if status is None else int(status)
