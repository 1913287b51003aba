"""Turns pydantic validation errors into one line per problem: field path, value, what is allowed."""
from __future__ import annotations

import difflib
import re
import types
import typing

from pydantic import BaseModel, ValidationError

from .schema import Scene


def _unwrap(annotation):
    """Strip Annotated[...] and Optional[...] down to the type that holds the fields."""
    while True:
        origin = typing.get_origin(annotation)
        if origin is typing.Annotated:
            annotation = typing.get_args(annotation)[0]
        elif origin in (typing.Union, types.UnionType):
            members = [a for a in typing.get_args(annotation) if a is not type(None)]
            if len(members) != 1:
                return annotation
            annotation = members[0]
        else:
            return annotation


def _union_member(annotation, tag: str):
    for member in typing.get_args(annotation):
        if isinstance(member, type) and issubclass(member, BaseModel):
            shape = member.model_fields.get("shape")
            if shape is not None and tag in typing.get_args(shape.annotation):
                return member
    return None


def _resolve(loc: tuple) -> tuple[str, type | None]:
    """The user-facing path for a pydantic loc (``bodies[1].radius``) and the model class it ends in.

    pydantic puts the discriminator tag of a body into the loc (bodies, 1, 'sphere', radius); the user
    never wrote that level, so it is dropped."""
    path, current = "", Scene
    for item in loc:
        current = _unwrap(current) if current is not None else None
        if isinstance(item, int):
            path += f"[{item}]"
            current = typing.get_args(current)[0] if typing.get_origin(current) is list else None
            continue
        member = _union_member(current, item) if typing.get_origin(current) in (typing.Union, types.UnionType) else None
        if member is not None:
            current = member
            continue
        path += f".{item}" if path else str(item)
        if isinstance(current, type) and issubclass(current, BaseModel) and item in current.model_fields:
            current = current.model_fields[item].annotation
        else:
            current = None
    current = _unwrap(current) if current is not None else None
    return path, current if isinstance(current, type) and issubclass(current, BaseModel) else None


def _describe(value) -> str:
    return f"{value!r} ({type(value).__name__})"


def _unknown_key(loc: tuple, value) -> str:
    path, _ = _resolve(loc)
    _, parent = _resolve(loc[:-1])
    key = str(loc[-1])
    if parent is None:
        return f"{path}: unknown key"
    allowed = [name for name in parent.model_fields]
    close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
    hint = f"did you mean `{close[0]}`? " if close else ""
    return f"{path}: unknown key; {hint}allowed keys: {', '.join(allowed)}"


def format_error(error: dict) -> str:
    loc, kind, value = tuple(error["loc"]), error["type"], error.get("input")
    if kind == "extra_forbidden":
        return _unknown_key(loc, value)
    path, _ = _resolve(loc)
    if kind == "missing":
        return f"{path}: required field is missing"
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        shape = value.get("shape") if isinstance(value, dict) else None
        got = "is missing" if shape is None else f"= {shape!r} is not a known shape"
        return f"{path}.shape {got}; allowed: 'box', 'sphere', 'cylinder', 'mesh'"
    if kind == "literal_error" and isinstance(value, str):
        allowed = re.findall(r"'([^']*)'", error["ctx"]["expected"])
        close = difflib.get_close_matches(value, allowed, n=1, cutoff=0.6)
        hint = f"did you mean {close[0]!r}? " if close else ""
        return f"{path} = {value!r}: {hint}allowed: {', '.join(map(repr, allowed))}"
    if kind == "value_error":
        # A model-level rule (see the validators in schema.py); its message already says what is allowed.
        message = error["msg"].removeprefix("Value error, ")
        return f"{path}: {message}" if path else message  # a scene-level rule names its fields itself
    return f"{path} = {_describe(value)}: {error['msg']}"


def format_validation_error(err: ValidationError) -> list[str]:
    return [format_error(e) for e in err.errors(include_url=False)]
