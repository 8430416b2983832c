"""Compiled programs that a new process loads instead of tracing them again.

JAX's persistent compilation cache keeps the XLA executable of a program, but every new
process still traces and lowers the Python function before it can look the executable up;
for the iLQR iteration with the second-order model that is about 5 s of a warm ``artmuscle
task`` run. :class:`StoredProgram` wraps a function of pytrees like ``eqx.filter_jit`` and,
when the compilation cache is on (:func:`artmuscle.setup`), stores the lowered program with
``jax.export`` the first time a problem structure is seen. A later process with the same
structure deserialises it (milliseconds) and the compilation cache serves its executable.

The key of a stored program is exact, never approximate: a hash of the source of the
``artmuscle`` package, the versions of jax, jaxlib and equinox, the float width, the backend
and ``XLA_FLAGS``, the static part of the arguments (their tree structure and static fields,
as ``repr``) and the shape, dtype and weak type of each array leaf. A static part that does
not print the same in every process (a plain function or object printed with its address)
is never stored: such calls run as ``eqx.filter_jit`` does, and so do calls inside a
trace (under ``grad``, ``vmap`` or ``jit``, the stored program is not differentiable or
batchable). The output's tree structure is
rebuilt from ``out_template`` (a cheap, trace-free instance of the output type), checked
against the real output when the program is stored.

**Prefetch.** Loading a large program's executable from JAX's cache takes about a second
(the iLQR chunk of ``task max-joint-speed``: one object file per XLA kernel to link) and
releases the GIL. :func:`remember_programs` writes, at the end of a command, which stored
programs it used; :func:`prefetch_programs` loads them on a background thread at the start
of the same command in a later process, while the main thread imports and builds. A
prefetched program is used only by the call whose exact key names its file; one the command
does not ask for again costs the background thread's time and nothing else.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from functools import cache
from pathlib import Path
from typing import Any

import jax

__all__ = ["LOAD_EVENT", "PreparationClock", "StoredProgram", "prefetch_programs", "program_dir",
           "remember_programs", "stop_prefetch"]

#: Suffix of the stored files; ``<dir>/<name>-<key>.jaxexport``.
SUFFIX = ".jaxexport"
#: Size of the folder above which storing a program deletes the least recently used ones
#: (a new version of the package keys every program anew), bytes.
MAX_STORE_BYTES = 512 * 2**20
_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")
#: Marks a key whose program jax.export refused or whose output the template misses.
_UNSTORABLE = object()
#: File names of the programs this process loaded or stored, in order of first use.
_USED: list[str] = []
#: Programs being loaded by the prefetch thread: file name -> future of the program (None
#: when it could not be loaded).
_PREFETCHED: dict[str, Future] = {}
_PREFETCH_STOP = threading.Event()
_PREFETCH_THREADS: list[threading.Thread] = []


def program_dir() -> Path | None:
    """Where stored programs live: ``programs/`` beside JAX's persistent compilation cache
    directory, or None when that cache is off (then nothing is stored or loaded)."""
    cache_dir = jax.config.jax_compilation_cache_dir
    if not cache_dir:
        return None
    return Path(cache_dir).parent / "programs"


@cache
def _code_fingerprint() -> str:
    """Hash of the artmuscle source and of the runtime that shapes a lowered program."""
    from importlib.metadata import version

    import jaxlib

    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    h.update(f"{jax.__version__} {jaxlib.__version__} {version('equinox')}".encode())
    return h.hexdigest()


def _runtime_key() -> str:
    return (f"{_code_fingerprint()} x64={jax.config.jax_enable_x64} "
            f"backend={jax.default_backend()} xla={os.environ.get('XLA_FLAGS', '')}")


def _aval(leaf: Any) -> jax.ShapeDtypeStruct:
    return jax.ShapeDtypeStruct(leaf.shape, leaf.dtype,
                                weak_type=bool(getattr(leaf, "weak_type", False)))


#: The duration event of a program's load or store by :class:`StoredProgram` (``jax.monitoring``).
LOAD_EVENT = "/artmuscle/program_store/load_duration"


class PreparationClock:
    """The wall time the entering thread spends preparing programs during a ``with`` block,
    s (:attr:`total_s`): the union of the spans of JAX's compile events (tracing, lowering,
    the backend, the persistent cache) and of :data:`LOAD_EVENT`, on that thread only.

    Other threads' events are not its time: the prefetch thread's loads overlap the work of
    the block, and counting them made a solve's own time read 0.
    """

    def __init__(self) -> None:
        self._thread: int | None = None  # set on entering
        self._spans: list[tuple[float, float]] = []

    def __call__(self, event: str, duration_s: float, **_: Any) -> None:
        if threading.get_ident() == self._thread and (
                event.startswith("/jax/core/compile/") or event == LOAD_EVENT):
            end = time.perf_counter()  # JAX reports a duration as it ends
            self._spans.append((end - duration_s, end))

    @property
    def total_s(self) -> float:
        total, reach = 0.0, -float("inf")
        for start, end in sorted(self._spans):
            if end > reach:
                total += end - max(start, reach)
                reach = end
        return total

    def __enter__(self) -> PreparationClock:
        self._thread = threading.get_ident()
        jax.monitoring.register_event_duration_secs_listener(self)
        return self

    def __exit__(self, *exc: object) -> None:
        jax.monitoring.unregister_event_duration_listener(self)


class StoredProgram:
    """``eqx.filter_jit(fn)`` whose lowered program is stored across processes.

    Args:
        fn: a pure function of pytrees (arrays are traced, everything else is static, as
            in ``eqx.filter_jit``).
        name: file-name prefix of the stored programs (with ``fn``'s qualified name, part
            of the key).
        out_template: ``() -> pytree`` of the output's type with any leaves (no tracing):
            its tree structure is the output's.
    """

    def __init__(self, fn: Callable[..., Any], name: str,
                 out_template: Callable[[], Any]) -> None:
        import equinox as eqx  # not at the top: the prefetch needs only jax (0.2 s sooner)

        self._fn = fn
        self._jit = eqx.filter_jit(fn)
        self._name = name
        self._qualname = f"{fn.__module__}.{fn.__qualname__}"
        self._out_template = out_template
        self._loaded: dict[str, Any] = {}
        self._lock = threading.Lock()
        self.stores = 0  # programs exported by this process (for tests)
        self.loads = 0  # programs deserialised from disk by this process
        self.prefetched = 0  # of those, loaded by the prefetch thread

    def __call__(self, *args: Any) -> Any:
        import equinox as eqx  # see __init__

        directory = program_dir()
        if directory is None:
            return self._jit(*args)
        dynamic, static = eqx.partition(args, eqx.is_array)
        leaves, dynamic_def = jax.tree.flatten(dynamic)
        if any(isinstance(leaf, jax.core.Tracer) for leaf in leaves):
            return self._jit(*args)  # inside a trace (grad, vmap, jit): the jit path
        static_text = f"{jax.tree.structure(static)!r} {jax.tree.leaves(static)!r}"
        if _ADDRESS.search(static_text):  # not the same in another process
            return self._jit(*args)
        avals = [_aval(leaf) for leaf in leaves]
        key = hashlib.sha256(f"{_runtime_key()}\n{self._qualname}\n{static_text}\n"
                             f"{dynamic_def!r}\n"
                             f"{[(a.shape, str(a.dtype), a.weak_type) for a in avals]}"
                             .encode()).hexdigest()[:32]
        program = self._loaded.get(key)
        if program is None:
            program = self._load_or_store(directory / f"{self._name}-{key}{SUFFIX}", key,
                                          static, dynamic_def, avals)
        if program is _UNSTORABLE:
            return self._jit(*args)
        out = program(*leaves)
        return jax.tree.unflatten(jax.tree.structure(self._out_template()), out)

    def _load_or_store(self, path: Path, key: str, static: Any, dynamic_def: Any,
                       avals: list[jax.ShapeDtypeStruct]) -> Any:
        t0 = time.perf_counter()
        try:
            return self._load_or_store_untimed(path, key, static, dynamic_def, avals)
        finally:  # the caller's wait for a prefetched program is its preparation too
            jax.monitoring.record_event_duration_secs(LOAD_EVENT, time.perf_counter() - t0)

    def _load_or_store_untimed(self, path: Path, key: str, static: Any, dynamic_def: Any,
                               avals: list[jax.ShapeDtypeStruct]) -> Any:
        from jax import export

        with self._lock:
            if key in self._loaded:
                return self._loaded[key]
            future = _PREFETCHED.pop(path.name, None)
            # not started by the prefetch thread: cancelled, loaded here instead of waited for
            program = None if future is None or future.cancel() else future.result()
            if program is None:
                try:
                    program = _compiled(export.deserialize(bytearray(path.read_bytes())))
                except Exception:  # absent, unreadable or corrupt: store it anew
                    exported = self._store(path, static, dynamic_def, avals)
                    # a refusal is remembered, so that the export is not traced again
                    program = _UNSTORABLE if exported is None else _compiled(exported)
                else:
                    self.loads += 1
            else:
                self.loads += 1
                self.prefetched += 1
            if program is not _UNSTORABLE:
                _touch(path)
                _USED.append(path.name)
            self._loaded[key] = program
            return program

    def _store(self, path: Path, static: Any, dynamic_def: Any,
               avals: list[jax.ShapeDtypeStruct]) -> Any:
        import equinox as eqx  # see __init__
        from jax import export

        out_def: list[Any] = []

        def flat(*leaves: Any) -> list[Any]:
            args = eqx.combine(jax.tree.unflatten(dynamic_def, leaves), static)
            out = self._fn(*args)
            out_def.append(jax.tree.structure(out))
            return jax.tree.leaves(out)

        try:
            exported = export.export(jax.jit(flat))(*avals)
            blob = exported.serialize()
        except Exception:  # no flatbuffers, or an op that jax.export refuses
            return None  # run as eqx.filter_jit does, without storing
        if out_def[0] != jax.tree.structure(self._out_template()):
            return None  # the template does not describe the output: never store
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_bytes(blob)
            tmp.replace(path)  # atomic: a concurrent reader sees all or nothing
            self.stores += 1
            prune(path.parent)
        except OSError:  # read-only cache: use it in this process only
            pass
        return exported


def _compiled(exported: Any) -> Any:
    """The executable of an exported program (from JAX's cache when it holds it); called
    with the flat array leaves."""
    return jax.jit(exported.call).lower(*exported.in_avals).compile()


def _command_file(command: str) -> Path | None:
    directory = program_dir()
    if directory is None:
        return None
    digest = hashlib.sha256(f"{_runtime_key()}\n{command}".encode()).hexdigest()[:32]
    return directory / "commands" / f"{digest}.txt"


def remember_programs(command: str) -> None:
    """Record the stored programs this process used, for :func:`prefetch_programs` of the
    same ``command`` (any string naming what was run) in a later process."""
    path = _command_file(command)
    names = list(dict.fromkeys(_USED))
    if path is None or not names:
        return
    text = "\n".join(names) + "\n"
    with contextlib.suppress(OSError):
        if path.exists() and path.read_text() == text:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(path)


def prefetch_programs(command: str) -> int:
    """Start loading, on a background thread, the programs ``command`` used the last time
    (:func:`remember_programs`); returns how many are queued. Call after
    :func:`artmuscle.setup` and pair with :func:`stop_prefetch`."""
    path = _command_file(command)
    if path is None:  # no cache
        return 0
    try:
        names = [n for n in path.read_text().split() if n.endswith(SUFFIX)]
    except OSError:  # never run before
        return 0
    directory = path.parent.parent
    sizes = {}
    for name in names:
        with contextlib.suppress(OSError):
            sizes[name] = (directory / name).stat().st_size
    # the largest first: the main thread loads a small one itself sooner than it would wait
    # (a program this process already has is never asked for from disk again)
    loaded = set(_USED)
    queued = [(name, Future()) for name in sorted(sizes, key=sizes.get, reverse=True)
              if name not in _PREFETCHED and name not in loaded]
    if not queued:
        return 0
    for name, future in queued:
        _PREFETCHED[name] = future

    def load_all() -> None:
        from jax import export

        for name, future in queued:
            if _PREFETCH_STOP.is_set() or not future.set_running_or_notify_cancel():
                continue  # stopping, or the main thread took it
            try:
                program = _compiled(export.deserialize(
                    bytearray((directory / name).read_bytes())))
            except Exception:  # gone or corrupt: the caller loads or stores it itself
                program = None
            future.set_result(program)

    thread = threading.Thread(target=load_all, name="artmuscle-prefetch", daemon=True)
    _PREFETCH_THREADS.append(thread)
    thread.start()
    return len(queued)


def stop_prefetch() -> None:
    """Let the prefetch thread skip what is left and wait for it (a thread still inside
    XLA when the interpreter exits could crash it); unused prefetched programs are
    dropped."""
    _PREFETCH_STOP.set()
    for thread in _PREFETCH_THREADS:
        thread.join()
    _PREFETCH_THREADS.clear()
    _PREFETCHED.clear()
    _PREFETCH_STOP.clear()


def _touch(path: Path) -> None:
    with contextlib.suppress(OSError):
        os.utime(path)  # "recently used", for prune


def prune(directory: Path, max_bytes: int = MAX_STORE_BYTES) -> int:
    """Delete the least recently used stored programs until ``directory`` holds at most
    ``max_bytes``; returns how many were deleted (absent or vanishing files are skipped)."""
    files = []
    for path in directory.glob(f"*{SUFFIX}"):
        try:
            st = path.stat()
        except OSError:
            continue
        files.append((st.st_mtime, st.st_size, path))
    total = sum(size for _, size, _ in files)
    deleted = 0
    for _, size, path in sorted(files):
        if total <= max_bytes:
            break
        try:
            path.unlink()
        except OSError:
            continue
        total -= size
        deleted += 1
    return deleted
