"""Compile CasADi functions to C once and reuse the shared library.

The MPC's QP data function is evaluated 20-40 times a second; CasADi's virtual machine
runs it several times slower than compiled C. The library is cached under
$ROLLRACE_CACHE (default ~/.cache/rollrace/codegen) by a hash of the function itself, so
any change of parameters or model yields a new build and a stale one is never loaded.
Without a C compiler the interpreted function is used (slower, same results).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca


def cache_dir() -> Path:
    root = os.environ.get("ROLLRACE_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "rollrace"
    )
    return Path(root) / "codegen"


def _compiler() -> str | None:
    for cc in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if cc and shutil.which(cc):
            return cc
    return None


def compiled(fun: ca.Function, flags: tuple[str, ...] = ("-O2",)) -> ca.Function:
    """A compiled equivalent of `fun`, built on first use and cached; `fun` itself on failure."""
    cc = _compiler()
    if cc is None:
        warnings.warn("no C compiler found: using CasADi's interpreter (slower)", RuntimeWarning, stacklevel=2)
        return fun
    key = hashlib.sha256((fun.serialize() + " ".join(flags) + ca.__version__).encode()).hexdigest()[:16]
    name = fun.name()
    out_dir = cache_dir()
    so = out_dir / f"{name}_{key}.so"
    if not so.exists():
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
            c_file = f"{name}_{key}.c"
            cg = ca.CodeGenerator(c_file, {"with_header": False})
            cg.add(fun)
            cg.generate(tmp + os.sep)
            tmp_so = Path(tmp) / so.name
            cmd = [cc, *flags, "-fPIC", "-shared", str(Path(tmp) / c_file), "-o", str(tmp_so), "-lm"]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                warnings.warn(f"compiling {name} failed, using the interpreter: {proc.stderr[:300]}", RuntimeWarning, stacklevel=2)
                return fun
            os.replace(tmp_so, so)  # atomic: concurrent builders never see a partial file
    return ca.external(name, str(so))
