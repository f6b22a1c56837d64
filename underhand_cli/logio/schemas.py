"""The JSON schemas that underhand writes into its MCAP files.

Each schema is a file ``underhand_cli/schemas/<name>.json``; its name is the file name
without ``.json`` (``foxglove.PoseInFrame``, ``underhand.Actuation``, ...). Adding a schema
is adding a file: :func:`schema_names` lists whatever files are there.
"""

from __future__ import annotations

import copy
import functools
import json
from importlib import resources
from typing import Any

from underhand_cli.errors import LogSchemaError

__all__ = ["load_schema", "schema_bytes", "schema_names"]

_PACKAGE = "underhand_cli"
_FOLDER = "schemas"
_SUFFIX = ".json"


@functools.cache
def _names() -> tuple[str, ...]:
    folder = resources.files(_PACKAGE).joinpath(_FOLDER)
    return tuple(
        sorted(
            entry.name.removesuffix(_SUFFIX)
            for entry in folder.iterdir()
            if entry.is_file() and entry.name.endswith(_SUFFIX)
        )
    )


def schema_names() -> list[str]:
    """Return the names of every schema shipped with underhand, sorted."""
    return list(_names())


@functools.cache
def _load(name: str) -> dict[str, Any]:
    if name not in _names():
        raise LogSchemaError(f"unknown schema {name!r}; known schemas: {', '.join(_names())}")
    text = resources.files(_PACKAGE).joinpath(_FOLDER, name + _SUFFIX).read_text("utf-8")
    schema = json.loads(text)
    if not isinstance(schema, dict) or schema.get("title") != name:
        raise LogSchemaError(f"schema file {name}{_SUFFIX} must be an object titled {name!r}")
    return schema


def load_schema(name: str) -> dict[str, Any]:
    """Return the JSON schema called ``name`` as a new dict (safe to modify).

    Raises:
        LogSchemaError: No schema of that name ships with underhand.
    """
    return copy.deepcopy(_load(name))


@functools.cache
def schema_bytes(name: str) -> bytes:
    """Return schema ``name`` as compact UTF-8 JSON, the form embedded in MCAP files.

    Raises:
        LogSchemaError: No schema of that name ships with underhand.
    """
    return json.dumps(_load(name), ensure_ascii=False, separators=(",", ":")).encode("utf-8")
