"""Shared CLI plumbing: JSON output, error-to-exit-code mapping, common options, output dirs.

Conventions: with ``--json`` exactly one JSON document goes to stdout; progress, logs and
warnings go to stderr. Exit 0 on success, 2 on bad input, 1 on failure.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import math
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import typer
from rich.console import Console

from artmuscle.errors import ConfigError, InputError

#: Console for humans: always stderr, so stdout stays clean for ``--json``.
err_console = Console(stderr=True)
#: Console for tables printed when ``--json`` is not given.
out_console = Console()

RobotOption = typer.Option(
    "thesis_arm_2dof", "--robot", help="Embedded robot name or path to a robot TOML file."
)
JsonOption = typer.Option(False, "--json", help="Print one JSON document on stdout.")
OutOption = typer.Option(None, "--out", help="Output directory for files and plots.")


def to_jsonable(obj: Any) -> Any:
    """Convert numpy/JAX scalars and arrays (nested in dicts/lists) to plain JSON types.

    Non-finite floats become ``None`` (JSON has no NaN).
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "shape") and hasattr(obj, "tolist"):
        return to_jsonable(np.asarray(obj).tolist())
    if isinstance(obj, float | np.floating):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def emit_json(doc: dict[str, Any]) -> None:
    """Write exactly one JSON document to stdout."""
    sys.stdout.write(json.dumps(to_jsonable(doc), indent=2) + "\n")
    sys.stdout.flush()


def parse_floats(name: str, text: str | None, n: int | None = None) -> list[float] | None:
    """Parse ``"1,2.5,3"`` into floats; ``n`` fixes the count. Raises InputError naming ``name``."""
    if text is None:
        return None
    try:
        vals = [float(s) for s in text.replace(" ", "").split(",") if s != ""]
    except ValueError:
        raise InputError(f"{name} expects comma-separated numbers, got {text!r}") from None
    if not vals or any(not math.isfinite(v) for v in vals):
        raise InputError(f"{name} expects finite comma-separated numbers, got {text!r}")
    if n is not None and len(vals) != n:
        raise InputError(f"{name} expects {n} comma-separated values, got {len(vals)} ({text!r})")
    return vals


def prepare_out(out: Path | None) -> Path | None:
    """Create the output directory if given; raise InputError if it cannot be created."""
    if out is None:
        return None
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"--out {out}: cannot create directory ({e.strerror})") from None
    return out


@contextlib.contextmanager
def cli_errors() -> Iterator[None]:
    """Map errors to the CLI's exit codes: bad input -> 2, any other failure -> 1."""
    try:
        yield
    except (InputError, ConfigError) as e:
        err_console.print(f"[bold red]error:[/] {e}", highlight=False)
        raise typer.Exit(2) from None
    except typer.Exit:
        raise
    except KeyboardInterrupt:
        err_console.print("[bold red]interrupted[/]")
        raise typer.Exit(1) from None
    except Exception as e:  # a failure, not bad input
        err_console.print(f"[bold red]failed:[/] {type(e).__name__}: {e}", highlight=False)
        raise typer.Exit(1) from None


#: Options whose values name output paths: left out of a command's key for the program
#: prefetch (the same solve written elsewhere uses the same programs).
_OUTPUT_OPTIONS = ("--out", "--log")


def command_key(argv: list[str]) -> str:
    """What a command line computes, for :func:`artmuscle.program_store.prefetch_programs`:
    its arguments without the values of :data:`_OUTPUT_OPTIONS`."""
    kept, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg in _OUTPUT_OPTIONS:
            skip = True
        elif not arg.startswith(tuple(f"{o}=" for o in _OUTPUT_OPTIONS)):
            kept.append(arg)
    return " ".join(kept)


#: Imports started by :func:`import_in_background`, joined when the command ends.
_BACKGROUND_IMPORTS: list[threading.Thread] = []


def import_in_background(module: str) -> None:
    """Start importing ``module`` on a thread. For a module the command needs only at its
    end (matplotlib for the plots, 0.6-1.0 s): the import then runs while the main thread
    waits on XLA (loading or running a compiled program releases the GIL), and the command's
    own ``import`` later finds it done (or waits on the import lock). :func:`run_command`
    waits for it before it returns, so that no import is cut off by the interpreter's exit."""
    thread = threading.Thread(target=importlib.import_module, args=(module,),
                              name=f"import-{module}", daemon=True)
    _BACKGROUND_IMPORTS.append(thread)
    thread.start()


def run_command(fn: Callable[[], None]) -> None:
    """Set up JAX (x64, compilation cache) and run ``fn`` with the CLI's error mapping.

    The stored programs the command used are remembered under its :func:`command_key`, and
    the next run of the same command loads them in the background while it imports and
    builds (:mod:`artmuscle.program_store`)."""
    import artmuscle
    from artmuscle import program_store

    key = command_key(sys.argv[1:])
    with cli_errors():
        artmuscle.setup()
        program_store.prefetch_programs(key)
        try:
            fn()
        finally:
            program_store.stop_prefetch()
            while _BACKGROUND_IMPORTS:
                _BACKGROUND_IMPORTS.pop().join()
        program_store.remember_programs(key)
