"""Every command's ``--json`` has a fixed key set, published in ``docs/json/``.

For every command of the typer application that has a ``--json`` option there must be a
schema ``docs/json/<command>.schema.json`` (spaces as dashes) and an example invocation in
``tools/json_examples.py``; every document the examples print is validated against its
command's schema (a failed command's ``{"error": ...}`` against ``error.schema.json``).
The schemas require every key and allow no other, so a key that comes and goes fails here.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import typer
from typer.testing import CliRunner

from underhand_cli.cli import app

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
from json_examples import examples, schema_name  # noqa: E402

SCHEMAS = ROOT / "docs" / "json"


def json_commands() -> list[str]:
    """The path of every command with a ``--json`` option (``"batch estimate"``)."""
    found: list[str] = []

    def walk(cmd: Any, path: list[str]) -> None:
        if hasattr(cmd, "commands"):  # a group (typer ships its own copy of click)
            for name, sub in cmd.commands.items():
                walk(sub, [*path, name])
        elif any("--json" in getattr(p, "opts", []) for p in cmd.params):
            found.append(" ".join(path))

    walk(typer.main.get_command(app), [])
    return found


def load(name: str) -> dict[str, Any]:
    path = SCHEMAS / f"{name}.schema.json"
    assert path.is_file(), f"no schema {path.relative_to(ROOT)}: run tools/make_json_schemas.py"
    schema = json.loads(path.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return schema


@pytest.fixture(scope="module")
def documents(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[dict[str, Any]]]:
    tmp = tmp_path_factory.mktemp("json")
    runner = CliRunner()
    out: dict[str, list[dict[str, Any]]] = {}
    for command, invocations in examples(tmp).items():
        out[command] = []
        for args in invocations:
            result = runner.invoke(app, [*args, "--json"])
            lines = result.stdout.strip().splitlines()
            assert lines, f"{command}: no JSON on stdout ({result.stderr})"
            out[command].append(json.loads(lines[-1]))
    return out


def test_the_schema_test_sees_every_command() -> None:
    commands = json_commands()
    assert {"estimate", "plan", "replay", "batch estimate", "ingest frames"} <= set(commands)


@pytest.mark.parametrize("command", json_commands())
def test_every_command_has_a_schema_and_its_json_matches(
    command: str, documents: dict[str, list[dict[str, Any]]]
) -> None:
    schema = load(schema_name(command))
    error = load("error")
    assert command in documents, f"add an example of {command!r} to tools/json_examples.py"
    for doc in documents[command]:
        if set(doc) == {"error"}:
            jsonschema.validate(doc, error)
        else:
            jsonschema.validate(doc, schema)
    assert any(set(doc) != {"error"} for doc in documents[command])


def test_a_key_that_goes_missing_fails_validation(
    documents: dict[str, list[dict[str, Any]]],
) -> None:
    doc = dict(documents["estimate"][0])
    doc.pop("warnings")
    with pytest.raises(jsonschema.ValidationError, match="'warnings' is a required property"):
        jsonschema.validate(doc, load("estimate"))
    doc = dict(documents["estimate"][0], extra=1)
    with pytest.raises(jsonschema.ValidationError, match="Additional properties"):
        jsonschema.validate(doc, load("estimate"))
