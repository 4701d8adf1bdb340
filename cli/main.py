"""The `paws` command line: builds the app and registers one module per command group. Every
command that creates something prints its id last; every user error prints one `error: ...` line
and exits 2 (`cli.common.PawsGroup`).

The trainer's own modules are imported inside the commands that use them: they pull in torch and
MuJoCo, which `paws serve` must not load (the server process stays free of them) and which
`main()` must configure (MUJOCO_GL) before their first import."""

from __future__ import annotations

import logging
import os
import signal

import typer

from cli import annotator, behaviour, compare, dataset, inspect, label, serve, sweep, train, transfer
from cli.common import PawsGroup

app = typer.Typer(cls=PawsGroup, help="PAWS Studio: preference data, labels and PAWS training.",
                  no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)
for group in (dataset, behaviour, label, transfer, train, sweep, compare, annotator, serve):
    group.register(app)
app.add_typer(inspect.inspect_app, name="inspect")


def _interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def main() -> None:
    # Off-screen rendering: the backend must be chosen before anything imports mujoco.
    os.environ.setdefault("MUJOCO_GL", "egl")

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    # SIGTERM (docker stop, a service manager) stops as Ctrl-C does: jobs are released, not lost.
    signal.signal(signal.SIGTERM, _interrupt)
    app()


if __name__ == "__main__":
    main()
