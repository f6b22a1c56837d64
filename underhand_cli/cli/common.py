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

The command classes (:class:`Typer`, :class:`Group`, :class:`Command`) make the help and the
usage errors read the same way: a flag is shown without a value placeholder (``--force``,
not ``--force <bool>``), an argument by its upper-case metavar (``LOG``, not
``{log_file}``), and a usage error that typer finds while parsing (a missing argument or
option, an unknown option, a value of the wrong type) is one ``error: ...`` line with exit
code 2, plus ``{"error": {...}}`` on stdout when ``--json`` is among the arguments.
"""

from __future__ import annotations

import json
import shlex
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Annotated, Any, NoReturn

import rich.table
import typer
import typer.core
from rich import box
from rich.console import Console
from rich.markup import escape

from underhand_cli.batch import GATE_EXIT_CODE, failed_gates
from underhand_cli.errors import UnderhandError
from underhand_cli.model import CompileStart, compile_notice

__all__ = [
    "Command",
    "Ctx",
    "ForceOpt",
    "Group",
    "JsonOpt",
    "SeedOpt",
    "Table",
    "Typer",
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


class Table(rich.table.Table):
    """A rich table that stays readable at 80 columns: a rule under the header instead of
    boxes, two spaces between columns, and a cell too wide for its column folds onto the
    next line instead of being cut with an ellipsis (``finger_le…`` would hide which
    joint a row is)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("box", box.SIMPLE_HEAD)
        kwargs.setdefault("show_edge", False)
        kwargs.setdefault("padding", (0, 1, 0, 0))
        kwargs.setdefault("pad_edge", False)
        super().__init__(*args, **kwargs)

    def add_column(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("overflow", "fold")
        super().add_column(*args, **kwargs)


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


def _compiling(start: CompileStart) -> None:
    """The one line printed when numba compiles (a fresh install, or a new kernel)."""
    where = (
        f"a one-time cost: later runs load them from the cache in {start.cache_dir}"
        if start.cache_dir
        else "the disk cache is off, so every run compiles them"
    )
    console.print(
        f"numba is compiling the motion-model kernels to machine code on their first use ({where})",
        soft_wrap=True,
        markup=False,
    )


def run(ctx: Ctx, body: Callable[[], dict[str, Any]]) -> None:
    """Run a command body with the error policy of the module docstring.

    While it runs, the first compilation by numba prints one line on stderr (in a terminal
    or not, with ``--json`` too) so that the first run after an install is not silent.
    """
    try:
        with compile_notice(_compiling):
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


# ---------------------------------------------------------------------------------------
# Command classes: help that reads flags as flags, usage errors as one line
# ---------------------------------------------------------------------------------------

#: typer's parsing errors. Taken from the class hierarchy of ``typer.BadParameter`` (public
#: API), since typer >= 0.2x raises its own vendored copy of click's exceptions, not click's.
_PARSE_ERRORS = {c.__name__: c for c in typer.BadParameter.__mro__}
_ClickUsageError: type[Exception] = _PARSE_ERRORS["UsageError"]
_ClickException: type[Exception] = _PARSE_ERRORS["ClickException"]


def _tidy_params(params: Sequence[Any]) -> None:
    """No value placeholder for a flag, an upper-case metavar for an argument."""
    for param in params:
        if param.metavar is not None:
            continue
        if param.param_type_name == "option" and getattr(param, "is_flag", False):
            param.metavar = ""
        elif param.param_type_name == "argument":
            param.metavar = (param.name or "").upper()


def _usage_pieces(command: Any, ctx: Any) -> list[str]:
    """``[OPTIONS] LOG``: arguments by metavar, in brackets only when optional."""
    pieces = [command.options_metavar] if command.options_metavar else []
    for param in command.get_params(ctx):
        if param.param_type_name != "argument":
            pieces.extend(param.get_usage_pieces(ctx))
            continue
        piece = param.metavar + ("..." if param.nargs != 1 else "")
        pieces.append(piece if param.required else f"[{piece}]")
    return pieces


if TYPE_CHECKING:
    _TidyBase = typer.core.TyperCommand
else:
    _TidyBase = object


class _TidyHelp(_TidyBase):
    """Flags as flags, arguments by metavar (:func:`_tidy_params`), the help option too."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        _tidy_params(self.params)

    def get_help_option(self, ctx: Any) -> Any:
        option = super().get_help_option(ctx)
        if option is not None:
            _tidy_params([option])
        return option


class Command(_TidyHelp, typer.core.TyperCommand):
    """A command whose help shows flags as flags and arguments by metavar."""

    def collect_usage_pieces(self, ctx: Any) -> list[str]:
        return _usage_pieces(self, ctx)


class Group(_TidyHelp, typer.core.TyperGroup):
    """A command group like :class:`Command`; as the root, it prints usage errors as one
    ``error:`` line (exit 2, and the JSON error object with ``--json``)."""

    def main(  # type: ignore[override]
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        argv = list(sys.argv[1:] if args is None else args)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except _ClickUsageError as err:
            if type(err).__name__ == "NoArgsIsHelpError":  # bare `underhand`: the help
                err.show()  # type: ignore[attr-defined]
                sys.exit(2)
            _usage_error(err, argv)
        except _ClickException as err:
            _usage_error(err, argv, exit_code=int(getattr(err, "exit_code", 1)))
        except typer.Abort:
            console.print("[red]error:[/red] aborted")
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)


def _usage_error(err: Exception, argv: list[str], exit_code: int = 2) -> NoReturn:
    """Print a parsing error as ``error: MESSAGE; see 'underhand CMD --help'`` and exit."""
    text = err.format_message()  # type: ignore[attr-defined]
    message = (text[:1].lower() + text[1:]).rstrip(".")
    ctx = getattr(err, "ctx", None)
    hint = f"; see '{ctx.command_path} --help'" if ctx is not None else ""
    console.print(f"[red]error:[/red] {escape(message)}{escape(hint)}", soft_wrap=True)
    options = argv[: argv.index("--")] if "--" in argv else argv
    if "--json" in options:
        _emit_json(
            {
                "error": {
                    "type": "UsageError",
                    "message": message,
                    "path": None,
                    "exit_code": exit_code,
                }
            }
        )
    sys.exit(exit_code)


class Typer(typer.Typer):
    """``typer.Typer`` whose commands and groups are :class:`Command` and :class:`Group`."""

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("cls", Group)
        super().__init__(**kwargs)

    def command(self, name: str | None = None, *, cls: Any = None, **kwargs: Any) -> Any:
        return super().command(name, cls=cls or Command, **kwargs)
