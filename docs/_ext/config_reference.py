"""``config-reference``: the reference of a config schema, generated from its pydantic models.

One table per model (``task.optimal.robust`` and so on): every field with its type and bounds,
its default, its unit and its meaning. The meaning is the field's ``description``, else the
comment on its line in the source, else the first sentence of its model's docstring; the unit is
the first ``[...]`` of the meaning. A field without a meaning is a build warning (and so an error
under ``-W``).
"""

from __future__ import annotations

import enum
import inspect
import io
import re
import tokenize
import types
import typing
from importlib import import_module

from docutils import nodes
from pydantic import BaseModel
from pydantic_core import PydanticUndefined
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective

LOG = logging.getLogger(__name__)
UNIT = re.compile(r"\[([^\]]+)\]")


def line_comments(model: type[BaseModel]) -> dict[str, str]:
    """The comment on the line where each field of ``model`` is declared."""
    source = inspect.getsource(model)
    tokens = list(tokenize.generate_tokens(io.StringIO(source).readline))
    first_name: dict[int, str] = {}
    for tok in tokens:
        if tok.type == tokenize.NAME and tok.start[1] == 4 and tok.start[0] not in first_name:
            first_name[tok.start[0]] = tok.string
    out = {}
    for tok in tokens:
        if tok.type == tokenize.COMMENT and first_name.get(tok.start[0]) in model.model_fields:
            out[first_name[tok.start[0]]] = tok.string.lstrip("#").strip()
    return out


def nested_models(annotation) -> list[type[BaseModel]]:
    """The config models inside a field's type (``X | None``, ``list[X]``, ``dict[str, X]``)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in typing.get_args(annotation) for m in nested_models(arg)]


def type_name(annotation) -> str:
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return type_name(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        return " | ".join(type_name(a) for a in typing.get_args(annotation))
    if origin is typing.Literal:
        return " | ".join(repr(a) for a in typing.get_args(annotation))
    if origin is not None:
        args = ", ".join(type_name(a) for a in typing.get_args(annotation))
        return f"{getattr(origin, '__name__', str(origin))}[{args}]"
    if annotation is type(None):
        return "None"
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
        return " | ".join(repr(m.value) for m in annotation)
    return getattr(annotation, "__name__", str(annotation))


def bounds(field) -> str:
    marks = []
    for item in field.metadata:
        for attr, sign in (("gt", ">"), ("ge", "≥"), ("lt", "<"), ("le", "≤"), ("min_length", "length ≥")):
            value = getattr(item, attr, None)
            if value is not None:
                marks.append(f"{sign} {value:g}" if isinstance(value, float) else f"{sign} {value}")
    return ", ".join(marks)


def default_text(field) -> str:
    if field.default is PydanticUndefined and field.default_factory is None:
        return "required"
    value = field.default_factory() if field.default_factory is not None else field.default
    if isinstance(value, BaseModel):
        return "(the table below)"
    if isinstance(value, enum.Enum):
        return repr(value.value)
    return repr(value)


def first_sentence(text: str | None) -> str:
    text = " ".join((text or "").split())
    return text.split(". ")[0].rstrip(".") if text else ""


def entry(text: str, literal: bool = False) -> nodes.entry:
    """A table cell: plain text, or code."""
    cell = nodes.entry()
    if text:
        cell += nodes.paragraph("", "", nodes.literal(text, text) if literal else nodes.Text(text))
    return cell


def table(rows: list[list[str]]) -> nodes.table:
    """The field table: field, type, bounds, default, unit, meaning."""
    widths, code = (22, 18, 10, 14, 8, 28), (True, True, False, True, False, False)
    group = nodes.tgroup(cols=len(widths))
    group += [nodes.colspec(colwidth=w) for w in widths]
    head = nodes.thead()
    head += nodes.row("", *(entry(t) for t in ("field", "type", "bounds", "default", "unit", "meaning")))
    body = nodes.tbody()
    for row in rows:
        body += nodes.row("", *(entry(text, literal) for text, literal in zip(row, code)))
    group += [head, body]
    out = nodes.table()
    out += group
    return out


def schema_rows(model: type[BaseModel], prefix: str, seen: list, missing: list) -> list[tuple[str, list]]:
    """``(key, rows)`` for ``model`` and every model below it, depth first."""
    comments = line_comments(model)
    rows, below = [], []
    for name, field in model.model_fields.items():
        key = f"{prefix}.{name}" if prefix else name
        inner = nested_models(field.annotation)
        meaning = field.description or comments.get(name) or (first_sentence(inner[0].__doc__) if inner else "")
        if not meaning:
            missing.append(f"{model.__name__}.{name}")
        unit = UNIT.search(meaning)
        if unit and unit.start() == 0:  # "[kg] the mass": the unit has its own column
            meaning = meaning[unit.end() :].lstrip(" :")
        rows.append(
            [
                key,
                type_name(field.annotation),
                bounds(field),
                default_text(field),
                unit.group(1) if unit else "",
                meaning,
            ]
        )
        for sub in inner:
            if (sub, key) not in seen:
                seen.append((sub, key))
                below.append((sub, key + ("[]" if typing.get_origin(field.annotation) in (list,) else "")))
    out = [(prefix or model.__name__, rows)]
    for sub, key in below:
        out.extend(schema_rows(sub, key, seen, missing))
    return out


class ConfigReference(SphinxDirective):
    """``.. config-reference:: module.Model`` [``:prefix: task``]."""

    required_arguments = 1
    option_spec = {"prefix": str}

    def run(self) -> list[nodes.Node]:
        module, name = self.arguments[0].rsplit(".", 1)
        model = getattr(import_module(module), name)
        missing: list[str] = []
        out: list[nodes.Node] = []
        for key, rows in schema_rows(model, self.options.get("prefix", ""), [], missing):
            anchor = "config-" + key.replace("[]", "").replace(".", "-").lower()
            heading = nodes.rubric("", "", nodes.literal(key, key), ids=[anchor])
            out += [heading, table(rows)]
        for field in missing:
            LOG.warning(
                "config field %s has no description, no comment and no documented model",
                field,
                location=self.get_location(),
            )
        return out


def setup(app):
    app.add_directive("config-reference", ConfigReference)
    return {"parallel_read_safe": True, "version": "1"}
