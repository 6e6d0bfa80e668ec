"""One line for a study config's first problem (:func:`format_validation_error`): where
(the key's dotted path), what, and what is allowed there — the message of
:class:`~mechppl.studies.config.ConfigError` for a pydantic ``ValidationError``."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ValidationError


def _model_at(loc: tuple, root, tags) -> type[BaseModel] | None:
    """The pydantic model a location's last key belongs to (for listing allowed keys)."""
    model: Any = root
    parts = list(loc[:-1])
    i = 0
    while i < len(parts):
        part = parts[i]
        if isinstance(part, int):
            i += 1
            continue
        if model is root and part == "filter":
            if i + 1 < len(parts) and parts[i + 1] in tags:
                model, i = tags[parts[i + 1]], i + 2
                continue
            return None
        field = model.model_fields.get(part)
        model = None if field is None else _first_model(field.annotation)
        if model is None:
            return None
        i += 1
    return model


def _first_model(ann):
    import typing

    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for a in typing.get_args(ann):
        m = _first_model(a)
        if m is not None:
            return m
    return None


def _where(loc: tuple, tags) -> str:
    parts = []
    for p in loc:
        if isinstance(p, int):
            parts.append(f"[{p}]")
        elif p in tags and parts and parts[-1] == "filter":
            continue  # the discriminator's tag
        else:
            parts.append(("." if parts else "") + str(p))
    return "".join(parts) or "(top level)"


def format_validation_error(
    err: ValidationError, source: str, *, root, tags: dict, builtin, registered
) -> str:
    """One line for the first problem of a pydantic error: where, what, what is allowed.
    ``root``: the config's model; ``tags``: the filter kinds' models by tag; ``builtin``,
    ``registered``: the built-in and every registered filter kind (for the messages)."""
    e = err.errors()[0]
    loc, kind, msg = tuple(e["loc"]), e["type"], e["msg"]
    where = _where(loc, tags)
    if kind == "extra_forbidden":
        model = _model_at(loc, root, tags)
        allowed = f"; allowed keys here: {', '.join(model.model_fields)}" if model else ""
        tag = loc[1] if len(loc) > 2 and loc[0] == "filter" and loc[1] in tags else None
        kind_note = f" for filter kind {tag!r}" if tag in builtin else ""
        text = f"unknown key {where!r}{kind_note}{allowed}"
    elif kind == "missing":
        text = f"missing key {where!r}"
    elif kind in ("union_tag_invalid", "union_tag_not_found"):
        names = [repr(n) for n in registered]
        text = (
            f"{where}.kind: must be one of {', '.join(names)}"
            if kind == "union_tag_invalid"
            else f"{where}: needs kind = {', '.join(names[:-1])} or {names[-1]}"
        )
    else:
        msg = msg.removeprefix("Value error, ")
        got = e.get("input")
        shown = repr(got)
        if len(shown) > 60:
            shown = shown[:56] + "...'"
        if isinstance(got, dict) and msg.startswith(f"{where}."):
            text = msg  # a table's own check: its message names the key
        elif "; got " in msg:
            text = f"{where}: {msg}"  # the check's own message shows the value
        else:
            text = f"{where}: {msg}; got {shown}"
    count = len(err.errors())
    more = f" (and {count - 1} more problem{'s' if count > 2 else ''})" if count > 1 else ""
    return f"{source}: {text}{more}"
