"""Reading a config file: YAML, validated by a schema, one clear error per bad field.

``load_config(path, Schema)`` returns a validated schema instance or raises
:class:`~biorob_ocp.common.errors.ConfigError` naming the file, the field and the fix.
"""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from biorob_ocp.common.config.base import FieldProblem
from biorob_ocp.common.errors import ConfigError

S = TypeVar("S", bound=BaseModel)

_FIXES = {
    "missing": "add it",
    "greater_than": "use a positive value",
    "greater_than_equal": "use a value that is not negative",
    "float_parsing": "use a number",
    "float_type": "use a number",
    "string_type": "write it as text",
    "bool_type": "use true or false",
    "bool_parsing": "use true or false",
    "int_parsing": "use a whole number",
    "int_type": "use a whole number",
    "int_parsing_size": "use a whole number of sensible size",
    "int_from_float": "use a whole number",
    "too_short": "give more entries",
    "too_long": "give fewer entries",
    "finite_number": "use a finite number",
    "less_than": "use a smaller value",
    "less_than_equal": "use a smaller value",
    "model_type": "write it as a mapping (key: value)",
    "model_attributes_type": "write it as a mapping (key: value)",
    "dict_type": "write it as a mapping (key: value)",
    "list_type": "write it as a list [a, b, ...]",
    "tuple_type": "write it as a list [a, b, ...]",
    "enum": "use one of the values listed",
    "literal_error": "use one of the values listed",
}


def _field_path(loc: tuple) -> str:
    path = ""
    for part in loc:
        if isinstance(part, int):
            path += f"[{part}]"
        elif "[" in str(part):  # pydantic's name of a validator or union member
            continue
        else:
            path += f".{part}" if path else str(part)
    return path


def _known_fields(schema: type[BaseModel], loc: tuple) -> list[str]:
    """The field names valid at ``loc`` (its parent), for spelling suggestions."""
    model = schema
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        field = model.model_fields.get(part)
        if field is None:
            return []
        ann = field.annotation
        candidates = [a for a in getattr(ann, "__args__", (ann,)) if isinstance(a, type)]
        nested = [a for a in candidates if issubclass(a, BaseModel)]
        if not nested:
            return []
        model = nested[0]
    return list(model.model_fields)


def config_error(path: Path, schema: type[BaseModel], err: ValidationError) -> ConfigError:
    errors = err.errors()
    # Union members report the same problem twice; prefer errors about extra or missing keys.
    first = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
    loc = tuple(first["loc"])
    field = _field_path(loc) or "<top level>"
    if first["type"] == "extra_forbidden":
        known = _known_fields(schema, loc)
        close = difflib.get_close_matches(str(loc[-1]), known, n=1)
        fix = f"did you mean '{close[0]}'?" if close else f"known fields: {', '.join(known)}"
        return ConfigError(str(path), field, "unknown field", fix)
    cause = first.get("ctx", {}).get("error")
    if isinstance(cause, FieldProblem):
        field = f"{field}.{cause.field}" if loc else cause.field
    message = first["msg"].removeprefix("Value error, ")
    bound = {
        "greater_than": "above",
        "greater_than_equal": "at least",
        "less_than": "below",
        "less_than_equal": "at most",
    }.get(first["type"])
    limit = next(iter(first.get("ctx", {}).values()), None) if bound else None
    fix = f"use a value {bound} {limit}" if limit is not None else _FIXES.get(first["type"], "")
    if "; " in message:  # a validator's "what is wrong; how to fix it"
        message, _, fix = message.rpartition("; ")
    return ConfigError(str(path), field, message, fix or "see configs/ for a valid example")


def load_config(path: str | Path, schema: type[S]) -> S:
    """Read the YAML file at ``path`` and validate it against ``schema``.

    Raises
    ------
    ~biorob_ocp.ConfigError
        The file is missing, is not YAML, or a field is missing, misspelt or unphysical.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except UnicodeDecodeError:
        raise ConfigError(str(path), "<file>", "not a text file", "give the YAML config file") from None
    except FileNotFoundError:
        raise ConfigError(str(path), "<file>", "no such file", "check the path") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark else "<file>"
        raise ConfigError(str(path), where, "not valid YAML", "fix the syntax") from None
    if not isinstance(data, dict):
        raise ConfigError(str(path), "<top level>", "expected a mapping of fields", "see configs/")
    try:
        return schema.model_validate(data)
    except ValidationError as err:
        raise config_error(path, schema, err) from None
