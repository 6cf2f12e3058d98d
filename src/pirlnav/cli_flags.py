"""Command-line flags made from config dataclasses.

A setting's name, type, default and help are written once, on its field (a docstring under
each one, `learn/configs.py`), and its flag is made from there: `--rollout-length` sets
`rollout_length`, `--amp / --no-amp` a bool. `FLAG_NAMES` lists the fields whose flag is
spelt otherwise on purpose. A flag sets its field only when given, so a config is its class's
defaults, then a `--config FILE`'s values, then the flags given (`config_from_args`).

Hand-written rather than a library's (simple-parsing, tyro, jsonargparse): those would be a
dependency for ~150 lines, and none keeps the command line's established spellings as easily.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
import sys
import textwrap
import tomllib
import types
import typing
from pathlib import Path

FLAG_NAMES = {
    "num_envs": "--envs",
    "total_steps": "--steps",
    "num_minibatches": "--minibatches",
    "init": "--from",
}
"""Fields whose flag differs from the field's name, on purpose: the short words a user types
(--envs, --steps, --minibatches), and --from for the checkpoint a run starts from."""

RUN_RECORD_KEYS = ("command", "from", "demos", "episodes")
"""Keys of a run's config.json that describe the run, not its config: `--config` skips them."""


def flag_of(name: str) -> str:
    """The flag that sets field `name`."""
    return FLAG_NAMES.get(name, "--" + name.replace("_", "-"))


def field_docs(cls) -> dict[str, str]:
    """{field: its docstring, on one line} of a dataclass and the dataclasses it extends."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        body = ast.parse(textwrap.dedent(inspect.getsource(klass))).body[0].body
        for node, after in zip(body, body[1:]):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def field_kinds(cls) -> dict[str, tuple[type, bool]]:
    """{field: (type, None allowed)} of a dataclass, from its annotations (`X | None` gives X)."""
    out = {}
    for name, hint in typing.get_type_hints(cls).items():
        args = typing.get_args(hint)
        if typing.get_origin(hint) in (typing.Union, types.UnionType):
            kinds = [a for a in args if a is not type(None)]
            if len(kinds) != 1:
                raise TypeError(f"{cls.__name__}.{name}: no flag for the union {hint}")
            out[name] = kinds[0], type(None) in args
        else:
            out[name] = hint, False
    return out


def _fits(value, kind: type, optional: bool) -> bool:
    """Whether a config file's value suits a field (an int for a float; no bool for a number)."""
    if value is None:
        return optional
    if isinstance(value, bool):
        return kind is bool
    return isinstance(value, kind) or (kind is float and isinstance(value, int))


def field_defaults(cls) -> dict:
    """{field: default} of a dataclass (default factories called)."""
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out


def _help(text: str, default) -> str:
    if default is not None and "default" not in text.lower():
        big = isinstance(default, int) and not isinstance(default, bool) and default >= 10_000
        shown = f"{default:,}" if big else default
        text = f"{text} (default {shown})"
    return text.replace("%", "%%")  # argparse %-formats help


def add_config_flags(
    parser: argparse.ArgumentParser,
    cls,
    *,
    exclude: tuple[str, ...] = (),
    choices: dict[str, typing.Sequence] | None = None,
    fixed: dict | None = None,
) -> None:
    """A flag for every field of `cls` but `exclude`, and `--config FILE`. `choices` limits a
    field's values; `fixed` are values the command sets, with no flag (e.g. `ppo`'s recipe)."""
    docs, defaults, kinds = field_docs(cls), field_defaults(cls), field_kinds(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.name not in exclude]
    group = parser.add_argument_group(f"settings ({cls.__name__} fields)")
    for name in names:
        kind, _ = kinds[name]
        text = _help(docs.get(name, ""), defaults.get(name))
        options = dict(dest=name, default=argparse.SUPPRESS, help=text)
        if kind is bool:
            options["action"] = argparse.BooleanOptionalAction
        elif kind in (int, float, str):
            options["type"] = kind
            options["metavar"] = {int: "N", float: "X", str: "TEXT"}[kind]
        else:
            raise TypeError(f"{cls.__name__}.{name}: no flag for a {kind.__name__} field")
        if choices and name in choices:
            options["choices"] = list(choices[name])
            options.pop("metavar", None)
        group.add_argument(flag_of(name), **options)
    group.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help=f"{cls.__name__} fields from a TOML file (.toml) or a JSON object (e.g. a run's "
        "config.json), read before the flags, which override it",
    )
    parser.set_defaults(config_class=cls, config_fields=tuple(names), config_fixed=fixed or {})


def read_config_file(cls, path: str | Path, command: str | None = None) -> dict:
    """The fields a config file sets, TOML (.toml) or JSON (anything else, e.g. a run's
    config.json): ValueError naming the file and the first bad key."""
    path = Path(path)
    text = path.read_text()
    try:
        data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not JSON ({err})") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: not TOML ({err})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object of {cls.__name__} fields")
    from pirlnav.learn.configs import RENAMED_FIELDS, upgrade_fields

    for old in RENAMED_FIELDS.keys() & data.keys():
        print(f"{path}: {old!r} is now {RENAMED_FIELDS[old]!r}", file=sys.stderr)
    data = upgrade_fields(data)
    run_record = "command" in data
    if run_record and command and data["command"] != command:
        raise ValueError(f"{path}: the config of a `{data['command']}` run, not of `{command}`")
    kinds = field_kinds(cls)
    out = {}
    for key, value in data.items():
        if key not in kinds:
            if run_record and key in RUN_RECORD_KEYS:
                continue
            raise ValueError(f"{path}: {key!r} is not a {cls.__name__} field")
        kind, optional = kinds[key]
        if not _fits(value, kind, optional):
            raise ValueError(
                f"{path}: {key} must be {'null or ' if optional else ''}a {kind.__name__}, "
                f"got {value!r}"
            )
        out[key] = value
    return out


def config_from_args(args: argparse.Namespace, **values):
    """The command's config: its class's defaults, then `--config`'s values, then the flags
    given, then the command's fixed values and `values` (what it computes, e.g. a path)."""
    cls = args.config_class
    fields = {}
    if args.config:
        fields.update(read_config_file(cls, args.config, getattr(args, "command", None)))
    fields.update({n: getattr(args, n) for n in args.config_fields if hasattr(args, n)})
    fields.update(args.config_fixed)
    fields.update(values)
    return cls(**fields)
