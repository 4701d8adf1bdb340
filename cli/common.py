"""What every command group shares: the one error translator (`PawsGroup`, `error_message`), the
run-status check, progress bars, output and list-valued options.

A user error ends a command with one line, `error: ...`, on stderr and exit status 2, whether it
is a usage error click finds, an exception of the store or the trainer that says what is wrong
with the input (`USER_ERRORS`), a pydantic ValidationError (each error as `--option value:
message`), a number too large, or an optional extra that is not installed."""

from __future__ import annotations

import functools
import inspect
import json
import math
import re
import sys
from collections.abc import Callable, Sequence
from typing import Any, Optional

import typer
from pydantic import ValidationError
from tqdm import tqdm
from typer.core import TyperGroup

from storage.arrays import CorruptDataError
from storage.datasets import DatasetNotFound
from storage.db import MAX_INTEGER
from storage.faults import FULL, FULL_TEXT, UNREACHABLE, store_fault
from storage.labels import NotFound


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


# Exceptions whose message says what is wrong with the input (the store's and the trainer's
# checks raise ValueError or one of these).
USER_ERRORS: tuple[type[BaseException], ...] = (CliError, ValueError, FileExistsError, CorruptDataError,
                                                DatasetNotFound, NotFound)

# The optional extras a command may need: the module that is missing -> the extra that installs it.
EXTRAS = {"minari": "minari", "h5py": "minari", "ray": "cluster", "matplotlib": "bench"}

# Where a model's field has another name on the command line.
OPTION_NAMES = {"n_pairs": "pairs", "dataset_id": "dataset", "fmt": "format"}


def _validation_message(e: ValidationError) -> str:
    parts = []
    for err in e.errors():
        msg = str(err["msg"]).removeprefix("Value error, ")
        loc = [str(x) for x in err["loc"]]
        if loc and err["type"] != "value_error":  # a bound or a type: name the option and its value
            name = OPTION_NAMES.get(loc[0], loc[0]).replace("_", "-")
            msg = f"--{'.'.join([name, *loc[1:]])} {err.get('input')!r}: {msg}"
        parts.append(msg)
    return "; ".join(parts)


def error_message(e: BaseException) -> Optional[str]:
    """The one line a user error prints after `error: `; None for an exception that is a bug."""
    if isinstance(e, ValidationError):
        return _validation_message(e)
    if isinstance(e, ModuleNotFoundError):
        top = (e.name or "").partition(".")[0]
        if top in EXTRAS:
            return f"this needs {top}, which is not installed: pip install \"paws-studio[{EXTRAS[top]}]\""
        return None
    if isinstance(e, FileNotFoundError):
        return f"no such file: {e.filename}" if e.filename else str(e)
    if isinstance(e, OverflowError):
        return f"a number is too large ({e}); integers are at most {MAX_INTEGER}"
    if isinstance(e, USER_ERRORS):
        return str(e)
    if isinstance(e, typer.TyperException):  # a usage error click found: unknown command, bad value
        return e.format_message() if hasattr(e, "format_message") else str(e)
    found = store_fault(e)  # a full disk, or the store not reachable: as the server tells them apart
    if found == FULL:
        name = getattr(e, "filename", None)
        return FULL_TEXT + (f" ({name})" if name else "")
    if found == UNREACHABLE:
        why = str(getattr(e, "orig", None) or e).strip().splitlines()
        return f"the label store cannot be reached ({why[0] if why else type(e).__name__}); run it again once it is back"
    return None


def finite_floats(command: Any) -> None:
    """Make `command` and its subcommands refuse nan and inf for every float option, which the
    option parser lets through (nan compares false with every bound): one error line naming it."""
    if command.callback is not None:
        command.callback = _refusing_nonfinite(command.callback)
    for sub in getattr(command, "commands", {}).values():
        finite_floats(sub)


def _refusing_nonfinite(callback: Callable[..., Any]) -> Callable[..., Any]:
    @functools.wraps(callback)
    def call(*args: Any, **kw: Any) -> Any:
        for name, value in kw.items():
            for v in value if isinstance(value, (list, tuple)) else (value,):
                if isinstance(v, float) and not math.isfinite(v):
                    raise CliError(f"--{name.replace('_', '-')} {v}: not a finite number")
        return callback(*args, **kw)
    return call


def reflow_help(command: Any) -> None:
    """Reflow the help of `command`'s subcommands (at every depth) for `--help`: each paragraph's
    line breaks joined (but before a "- " item), and the first paragraph as the summary of the
    command lists. Rich help keeps a docstring's line breaks, which break lines mid-sentence."""
    for sub in getattr(command, "commands", {}).values():
        if sub.help:
            paragraphs = [re.sub(r"\n(?!- )", " ", p) for p in inspect.cleandoc(sub.help).split("\n\n")]
            sub.help = "\n\n".join(paragraphs)
            if sub.short_help is None:
                sub.short_help = " ".join(paragraphs[0].split())
        reflow_help(sub)


class PawsGroup(TyperGroup):
    """The `paws` command group: runs a command and turns every user error into one line and exit
    status 2 (in `paws` itself and under `typer.testing.CliRunner` alike). No float option takes
    nan or inf (`finite_floats`); `--help` wraps its text at the terminal's edge only
    (`reflow_help`)."""

    def __init__(self, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        finite_floats(self)
        reflow_help(self)

    def main(self, args: Optional[Sequence[str]] = None, prog_name: Optional[str] = None,
             complete_var: Optional[str] = None, standalone_mode: bool = True,
             windows_expand_args: bool = True, **extra: Any) -> Any:
        try:
            rv = super().main(args=args, prog_name=prog_name, complete_var=complete_var, standalone_mode=False,
                              windows_expand_args=windows_expand_args, **extra)
            code = rv if isinstance(rv, int) else 0
            if code == 130:  # Ctrl-C inside a command click ran
                typer.echo("interrupted", err=True)
        except typer.Exit as e:
            code = e.exit_code
        except (typer.Abort, KeyboardInterrupt):
            typer.echo("aborted", err=True)
            code = 130
        except Exception as e:
            message = error_message(e)
            if message is None:
                raise
            if message:  # (a group called with no command has printed its help: nothing to add)
                typer.echo(f"error: {message}", err=True)
            code = 2
        if standalone_mode:
            sys.exit(code)
        return code


def check_run(row: dict[str, Any]) -> None:
    """A run that did not succeed ends the command as a user error naming its state and error."""
    if row["status"] != "succeeded":
        raise CliError(f"run {row['id']} {row['status']}: {row.get('error') or ''}")


class Progress:
    """A progress bar that appears with the first unit of work, so input rejected before any work
    starts prints its one error line and nothing else."""

    def __init__(self, total: int, desc: str, unit: str = "ep"):
        self.total, self.desc, self.unit = total, desc, unit
        self.bar: Optional[tqdm] = None

    def update(self, n: int) -> None:
        self._bar().update(n)

    def set(self, done: int, total: int) -> None:
        """For work that reports (done, total) as it goes."""
        bar = self._bar()
        bar.total, bar.n = total, done
        bar.refresh()

    def _bar(self) -> tqdm:
        if self.bar is None:
            self.bar = tqdm(total=self.total, desc=self.desc, unit=self.unit, file=sys.stderr, dynamic_ncols=True)
        return self.bar

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.close()


def progress(total: int, desc: str) -> tuple[Progress, Callable[[int], None]]:
    bar = Progress(total, desc)
    return bar, bar.update


def emit(obj: Any, as_json: bool, text: str) -> None:
    typer.echo(json.dumps(obj, indent=2, default=str) if as_json else text)


def names(values: Optional[list[str]]) -> list[str]:
    """Repeated or comma-separated option values: `--tasks a,b --tasks c` is a, b, c."""
    return [v for item in values or [] for v in item.split(",") if v]


def integers(values: Optional[list[str]], option: str, low: int, high: int = MAX_INTEGER) -> list[int]:
    """Integers from repeated or comma-separated option values ("1,2" "3"), each in [low, high]."""
    out = []
    for part in (p.strip() for p in names(values)):
        if not part.isdigit() or not low <= int(part) <= high:
            raise CliError(f"{option} takes integers from {low} to {high}, got {part!r}")
        out.append(int(part))
    return out
