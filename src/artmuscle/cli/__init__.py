"""The ``artmuscle`` command line.

Each command group lives in its own module of this package and exposes
``register(app: typer.Typer) -> None``; modules are discovered here, so adding a group never
touches another group's file. (ARCHITECTURE.md names one ``cli.py``; it is a package so that
groups stay small and independent.) Helpers shared by all commands are in ``_common``.
"""

from __future__ import annotations

import importlib
import pkgutil

import typer

app = typer.Typer(
    name="artmuscle",
    help="Model, simulate, optimise and control robots driven by artificial muscles.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _print_version(value: bool) -> None:
    if value:
        from artmuscle import __version__

        typer.echo(f"artmuscle {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_print_version,
                                       is_eager=True, help="Print the version and exit.")
          ) -> None:
    """Model, simulate, optimise and control robots driven by artificial muscles."""


for _mod in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
    if not _mod.name.startswith("_"):
        importlib.import_module(f"{__name__}.{_mod.name}").register(app)


def main() -> None:
    """Console-script entry point."""
    app()
