"""Code generation of CasADi Functions to C, compiled once and cached on disk.

The machinery behind every ``compiled=True`` in the package (the fused control step,
:mod:`planner.step`, and the describing function's cold and warm Functions,
:mod:`planner.describing`): :func:`compile_functions` writes the Functions into one C file,
compiles it with the system's C compiler into a shared library in :func:`cache_dir` and
loads it back with ``casadi.external``; :func:`library_key` names a library before any code is
generated, so that a later process finds it with :func:`load_library` without building the
CasADi expressions. A first compile costs seconds, which is why every caller makes it opt-in.
"""

from __future__ import annotations

import hashlib
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

import casadi as ca
import numpy as np

from planner.errors import PlannerError

__all__ = ["cache_dir", "compile_functions", "library_key", "load_library"]


def cache_dir() -> Path:
    """The folder of compiled step libraries: ``$PLANNER_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/planner/compiled``, else ``~/.cache/planner/compiled``.

    Created private (0700). Libraries in it are loaded and run, so a folder that another
    user owns or may write is refused (a shared /tmp folder would let anyone plant code).
    """
    root = os.environ.get("PLANNER_CACHE_DIR")
    if root:
        folder = Path(root)
    else:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        folder = Path(base) / "planner" / "compiled"
    try:
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
        info = folder.stat()
    except OSError:
        if root:  # the user's explicit choice fails: say so
            raise PlannerError(f"compiled step cache {str(folder)!r} (PLANNER_CACHE_DIR) "
                               "cannot be created or read") from None
        return _private_fallback()  # no writable home: compile per process, still private
    if hasattr(os, "getuid") and (info.st_uid != os.getuid() or info.st_mode & 0o022):
        raise PlannerError(f"compiled step cache {str(folder)!r} is not private (another user "
                           "owns it or may write it); set PLANNER_CACHE_DIR to a folder of "
                           "your own")
    return folder


_FALLBACK: list[Path] = []


def _private_fallback() -> Path:
    """A private folder of this process (mkdtemp: 0700, ours), made once."""
    if not _FALLBACK:
        _FALLBACK.append(Path(tempfile.mkdtemp(prefix="planner-compiled-")))
    return _FALLBACK[0]


def library_key(*parts: str) -> str:
    """A name for a compiled library that is known before any code is generated: a hash of
    this package's sources, the versions that shape the generated code, and ``parts`` (the
    caller's description of what is compiled, e.g. a problem's repr). A hit skips building
    the CasADi expressions and generating the code (~0.15 s a run of the CLI)."""
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).resolve().parent.rglob("*.py")):
        digest.update(path.read_bytes())
    digest.update(f"{ca.__version__} {np.__version__} {sys.version_info[:2]} "
                  f"{platform.machine()} {platform.system()}".encode())
    for part in parts:
        digest.update(b"\0" + part.encode())
    return "k" + digest.hexdigest()[:20]


def load_library(key: str, names: tuple[str, ...]) -> list[ca.Function] | None:
    """The Functions ``names`` from the cached library ``key``, or None if there is none."""
    lib = cache_dir() / f"step_{key}.so"
    if not lib.exists():
        return None
    try:
        return [ca.external(name, str(lib)) for name in names]
    except RuntimeError:  # unreadable or without those Functions: build it again
        return None


def compile_functions(functions: list[ca.Function], key: str | None = None, *,
                      include_dirs: Sequence[str] = (), link: Sequence[str] = (),
                      patch: Callable[[str], str] | None = None, optimize: str = "-O1"
                      ) -> list[ca.Function]:
    """Code-generate ``functions`` into one C file, compile it and load it back.

    The library is cached in :func:`cache_dir` under ``key`` (see :func:`library_key`) or,
    without one, a hash of the generated code, so a second rollout of the same problem does
    not compile again (in any process). ``include_dirs`` and ``link`` (libraries or archives)
    are passed to the compiler for generated code that calls a native solver (CasADi's daqp);
    ``patch`` rewrites the generated source before it is compiled; ``optimize`` is the
    compiler's optimisation flag: -O1, not -O2, because on the generated code of a sample
    (one long straight-line function) it compiled five-link-two-obstacles' horizon in 8.9 s
    CPU instead of 20.6 s, and the rollout ran in 0.089 s instead of 0.117 s (Fig. 4: 4.0 /
    5.4 s, 0.053 s both).
    """
    compiler = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if compiler is None:
        raise PlannerError("compiled=True needs a C compiler (cc or gcc, or $CC); "
                           "use the default engine instead")
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator("planner_step.c", {"with_header": False})
        for f in functions:
            gen.add(f)
        source = Path(gen.generate(tmp + os.sep))
        text = inline_helpers(source.read_text())
        source.write_text(patch(text) if patch is not None else text)
        name = key or hashlib.sha256(source.read_bytes()).hexdigest()[:16]
        lib = cache_dir() / f"step_{name}.so"
        if not lib.exists():
            part = lib.with_suffix(f".{os.getpid()}.tmp")
            cmd = [compiler, optimize, "-fPIC", "-shared", *(f"-I{d}" for d in include_dirs),
                   str(source), "-o", str(part), *link, "-lm"]
            res = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if res.returncode != 0:
                raise PlannerError(f"compiling the step failed: {res.stderr.strip()[:400]}")
            os.replace(part, lib)
            _evict(lib.parent, keep=lib)
    return [ca.external(f.name(), str(lib)) for f in functions]


# CasADi defines its scalar helpers (casadi_fmax, casadi_sq, ...) with external linkage, and
# casadi_fmax / casadi_fmin call C99's fmax / fmin in libm: at -O1 every max of the generated
# code was two calls (14% of the Panda's compiled control step's instructions, callgrind).
_HELPER = re.compile(r"^casadi_real (casadi_\w+)\(", re.MULTILINE)
_C99_MINMAX = re.compile(
    r"(casadi_real casadi_f(max|min)\(casadi_real x, casadi_real y\) \{)\n"
    r"/\* Pre-c99 compatibility \*/\n#if __STDC_VERSION__ < 199901L\n.*?\n#else\n"
    r"  return f(?:max|min)\(x, y\);\n#endif\n\}", re.DOTALL)


def inline_helpers(source: str) -> str:
    """The generated C with its scalar helpers ``static inline``, and fmax / fmin written
    out with C99's meaning (the other argument where one is NaN; equal arguments give y,
    which C99 leaves open for signed zeros), so that the compiler inlines them."""
    def minmax(m: re.Match) -> str:
        op = ">" if m.group(2) == "max" else "<"
        return f"{m.group(1)}\n  return (x {op} y || y != y) ? x : y;\n}}"

    return _HELPER.sub(r"static inline casadi_real \1(", _C99_MINMAX.sub(minmax, source))


_CACHE_FILES = 64  # libraries kept: one per problem and source version, 0.1-0.3 MB each


def _evict(folder: Path, keep: Path) -> None:
    """Remove the least recently modified libraries beyond :data:`_CACHE_FILES`."""
    libs = sorted(folder.glob("step_*.so"), key=lambda f: f.stat().st_mtime, reverse=True)
    for old in libs[_CACHE_FILES:]:
        if old != keep:
            old.unlink(missing_ok=True)
