"""Shared plumbing of the command-line layer: the one place errors are caught and printed.

A command body is a function that returns a summary dict. :func:`run` calls it and

* prints the summary as one JSON object on stdout with ``--json`` (human output always
  goes to stderr, so stdout stays machine-readable);
* turns an :class:`~underhand_cli.errors.UnderhandError` into one red ``error: ...`` line on
  stderr (and ``{"error": {...}}`` on stdout with ``--json``) and its exit code: 2 for bad
  usage or input, 1 for a failed run; ``--debug`` shows the traceback too;
* exits with code 3 after the summary when a quality gate failed (a ``gates`` entry with
  ``passed`` false), printing one ``error: gate ... failed: ...`` line per failed gate;
* turns Ctrl-C into exit code 130 (outputs are written atomically, so nothing is left);
* lets any other exception through, so a bug shows its traceback.
"""

from __future__ import annotations

import json
import shlex
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape

from underhand_cli.batch import GATE_EXIT_CODE, failed_gates
from underhand_cli.errors import UnderhandError

__all__ = [
    "Ctx",
    "ForceOpt",
    "JsonOpt",
    "SeedOpt",
    "_command_line",
    "_ctx",
    "console",
    "run",
    "warn",
]

#: Options every command spells the same way.
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON summary on stdout.")]
ForceOpt = Annotated[bool, typer.Option("--force", help="Overwrite existing outputs.")]
SeedOpt = Annotated[int, typer.Option("--seed", help="Seed of the random generator.")]

#: Human output: stderr, so that stdout carries only the --json object. Written to a pipe or a
#: file (CI logs), tables get 160 columns instead of rich's 80, so names are not cut.
console = Console(
    stderr=True,
    highlight=False,
    soft_wrap=True,
    width=None if sys.stderr.isatty() else 160,
)


@dataclass
class Ctx:
    """Per-invocation options shared by every command."""

    debug: bool = False
    json: bool = False
    command: str = ""
    warnings: list[str] = field(default_factory=list)


def _command_line(ctx: typer.Context) -> str:
    """The invocation, rebuilt from the parsed parameters (defaults included)."""
    parts = ctx.command_path.split()  # "underhand ingest frames": one word each
    for param in ctx.command.params:
        value = ctx.params.get(param.name or "")
        if param.param_type_name == "argument":
            parts.append(str(value))
            continue
        opts = sorted(param.opts, key=len)
        flag = getattr(param, "is_flag", False)
        if flag:
            secondary = sorted(getattr(param, "secondary_opts", []), key=len)
            if value:
                parts.append(opts[-1])
            elif secondary:
                parts.append(secondary[-1])
        elif value is not None:
            parts.extend([opts[-1], str(value)])
    return shlex.join(parts)


def _ctx(ctx: typer.Context, json_mode: bool) -> Ctx:
    """The :class:`Ctx` of a command: ``--debug`` from the root, the rebuilt command line."""
    obj = ctx.find_root().obj
    debug = bool(obj.get("debug")) if isinstance(obj, dict) else False
    return Ctx(debug=debug, json=json_mode, command=_command_line(ctx))


def warn(ctx: Ctx, message: str) -> None:
    """Print a yellow warning line on stderr and keep it for the JSON summary."""
    ctx.warnings.append(message)
    console.print(f"[yellow]warning:[/yellow] {escape(message)}", soft_wrap=True)


def _emit_json(obj: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(obj, allow_nan=False) + "\n")
    sys.stdout.flush()


def run(ctx: Ctx, body: Callable[[], dict[str, Any]]) -> None:
    """Run a command body with the error policy of the module docstring."""
    try:
        summary = body()
    except UnderhandError as err:
        if ctx.debug:
            console.print_exception()
        console.print(f"[red]error:[/red] {escape(str(err))}", soft_wrap=True)
        if ctx.json:
            _emit_json(
                {
                    "error": {
                        "type": type(err).__name__,
                        "message": err.message,
                        "path": err.path,
                        "exit_code": err.exit_code,
                    }
                }
            )
        raise typer.Exit(err.exit_code) from None
    except KeyboardInterrupt:
        console.print("[red]error:[/red] interrupted; no output was written")
        if ctx.json:
            _emit_json({"error": {"type": "KeyboardInterrupt", "message": "interrupted"}})
        raise typer.Exit(130) from None
    summary.setdefault("warnings", list(ctx.warnings))
    if ctx.json:
        _emit_json(summary)
    failed = failed_gates(summary.get("gates") or [])
    for line in failed:
        console.print(f"[red]error:[/red] {escape(line)}", soft_wrap=True)
    if failed:
        raise typer.Exit(GATE_EXIT_CODE)
