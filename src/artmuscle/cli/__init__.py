"""The ``artmuscle`` command line.

Each command group lives in its own module of this package and exposes
``register(app: typer.Typer) -> None``; modules are discovered here, so adding a group never
touches another group's file. (ARCHITECTURE.md names one ``cli.py``; it is a package so that
groups stay small and independent.) Helpers shared by all commands are in ``_common``.
"""

from __future__ import annotations

import atexit
import importlib
import os
import pkgutil
import sys
import threading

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
    """Console-script entry point (``artmuscle`` and ``python -m artmuscle``).

    A command that ends with an exit status ends the process without tearing the
    interpreter down (:func:`end_process`); an uncaught exception takes Python's normal way
    out, traceback included.
    """
    try:
        app()
    except SystemExit as exc:
        if exc.code is None or isinstance(exc.code, int):
            end_process(exc.code or 0)
        raise
    end_process(0)


def end_process(code: int) -> None:
    """Exit with ``code`` after the exit handlers and flushes a normal exit runs, without the
    interpreter's teardown: unloading XLA's compiled kernels and freeing every module took
    0.45 s of a 3.3 s warm ``artmuscle task``. The ``atexit`` handlers (logging's, coverage's,
    Ray's, multiprocessing's) run and both streams are flushed first; while a
    non-daemon thread still runs, the exit is the normal one (which waits for it)."""
    if any(t.is_alive() and not t.daemon for t in threading.enumerate()
           if t is not threading.main_thread()):
        sys.exit(code)
    atexit._run_exitfuncs()  # what a normal exit runs first (logging's flush among them)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (``| head``) or stream
            code = code or 1
    os._exit(code)
