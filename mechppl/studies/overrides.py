"""A config with overrides: how a dedicated study (``mechppl study thesis-3.6 --trials 2``)
becomes its bundled config with the options merged in, as TOML text that the folder keeps
(``config.toml``) and that :func:`mechppl.studies.config.parse_config` reads back."""

from __future__ import annotations

import json
import math
import tomllib

from mechppl.studies.config import StudyConfig, parse_config, resolve_config


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if isinstance(v, int) or math.isfinite(v) else str(v).lower()
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def dump_toml(data: dict, prefix: str = "") -> str:
    """TOML text of config data: scalars and lists first, then each table (``[a.b]``) and
    array of tables (``[[a.b]]``); ``None`` values are left out (a key left unset)."""
    lines, tables = [], []
    for k, v in data.items():
        name = f"{prefix}{k}"
        if v is None:
            continue
        if isinstance(v, dict) and prefix.count(".") < 1:
            tables.append(f"\n[{name}]\n" + dump_toml(v, name + "."))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                body = "\n".join(f"{a} = {_toml_value(b)}" for a, b in x.items() if b is not None)
                tables.append(f"\n[[{name}]]\n{body}\n")
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    return "".join(line + "\n" for line in lines) + "".join(tables)


def config_with(
    name_or_path, changes: dict, *, comment: str = "", text: str | None = None
) -> tuple[StudyConfig, str]:
    """(config, its TOML text): a config (a bundled one by its file name, or ``text``) with
    ``changes`` merged in, table by table (``{"run": {"trials": 2}}`` changes one key of
    ``[run]``); the text opens with ``comment`` as TOML comments."""
    path, text = (name_or_path, text) if text is not None else resolve_config(name_or_path)
    data = tomllib.loads(text)

    def merge(a: dict, b: dict) -> dict:
        out = dict(a)
        for k, v in b.items():
            out[k] = merge(a.get(k, {}), v) if isinstance(v, dict) and k != "explicit" else v
        return out

    body = dump_toml(merge(data, changes))
    text = "".join(f"# {line}".rstrip() + "\n" for line in comment.splitlines()) + body
    return parse_config(text, source=f"{path} with overrides"), text
