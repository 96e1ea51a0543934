"""Compile CasADi functions to C once and reuse the shared library.

The MPC's QP data function is evaluated 20-40 times a second; CasADi's virtual machine
runs it several times slower than compiled C. The library is cached under
$ROLLRACE_CACHE (default ~/.cache/rollrace/codegen) by a hash of the function itself, so
any change of parameters or model yields a new build and a stale one is never loaded. Each
library has a sidecar `<name>.so.sha256` written after a successful build; a library whose
checksum does not match (truncated, altered, from an older version without one), or that is
not a whole ELF file (a truncated one whose checksum was written over too), is rebuilt.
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


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _sidecar(so: Path) -> Path:
    return so.with_name(so.name + ".sha256")


def _intact(so: Path) -> bool:
    """Whether the cached library is the one that was built: its SHA-256 is the one its
    sidecar recorded right after the build (a truncated or altered file, or one without a
    sidecar, is not loaded), and it is whole as an ELF file (`elf_problem`)."""
    try:
        return so.is_file() and _sidecar(so).read_text().strip() == _sha256(so) and elf_problem(so) is None
    except OSError:
        return False


def elf_problem(path: Path) -> str | None:
    """Why a shared library is not a whole ELF file (None: it is, or it is not ELF at all).

    A truncated library whose checksum was written over too passes the hash; dlopen then maps
    segments past the end of the file and the first touch is SIGBUS, which no `except` catches.
    Every loadable segment and the section table must lie inside the file."""
    import struct

    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(64)
        if head[:4] != b"\x7fELF":
            return None  # not ELF (another platform's format): the loader's own checks apply
        if len(head) < 64 or head[4] != 2:
            return "not a 64-bit ELF file"
        end = "<" if head[5] == 1 else ">"
        phoff, shoff = struct.unpack_from(end + "QQ", head, 32)
        phentsize, phnum, shentsize, shnum = struct.unpack_from(end + "HHHH", head, 54)
        if phoff + phnum * phentsize > size or shoff + shnum * shentsize > size:
            return f"its headers reach past its {size} bytes"
        f.seek(phoff)
        table = f.read(phnum * phentsize)
    for k in range(phnum):
        p_type, _, p_offset, _, _, p_filesz = struct.unpack_from(end + "IIQQQQ", table, k * phentsize)
        if p_type == 1 and p_offset + p_filesz > size:  # PT_LOAD
            return f"a loadable segment ends at byte {p_offset + p_filesz}, past its {size} bytes"
    return None


def _discard(so: Path) -> None:
    for path in (so, _sidecar(so)):
        try:
            path.unlink()
        except OSError:
            pass


def _build(fun: ca.Function, cc: str, flags: tuple[str, ...], so: Path) -> str | None:
    """Compile `fun` to `so` (and its sidecar); None on success, else why it failed."""
    name = fun.name()
    so.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=so.parent) as tmp:
        c_file = f"{so.stem}.c"
        cg = ca.CodeGenerator(c_file, {"with_header": False})
        cg.add(fun)
        cg.generate(tmp + os.sep)
        tmp_so = Path(tmp) / so.name
        cmd = [cc, *flags, "-fPIC", "-shared", str(Path(tmp) / c_file), "-o", str(tmp_so), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            return f"compiling {name} failed: {proc.stderr[:300]}"
        tmp_sum = Path(tmp) / _sidecar(so).name
        tmp_sum.write_text(_sha256(tmp_so) + "\n")
        # Atomic renames, sidecar first: a reader sees a library only with its checksum (a
        # concurrent reader that sees the new sidecar with an old file rebuilds too).
        os.replace(tmp_sum, _sidecar(so))
        os.replace(tmp_so, so)
    return None


def compiled(fun: ca.Function, flags: tuple[str, ...] = ("-O2",)) -> ca.Function:
    """A compiled equivalent of `fun`, built on first use and cached; `fun` itself on failure.

    A cached library is loaded only if its checksum matches (else it is rebuilt), and one
    that fails to load is rebuilt once: a damaged cache costs a build, never the process."""
    cc = _compiler()
    if cc is None:
        warnings.warn("no C compiler found: using CasADi's interpreter (slower)", RuntimeWarning, stacklevel=2)
        return fun
    key = hashlib.sha256((fun.serialize() + " ".join(flags) + ca.__version__).encode()).hexdigest()[:16]
    name = fun.name()
    so = cache_dir() / f"{name}_{key}.so"
    problem = "unknown"
    for attempt in (1, 2):
        try:
            if not _intact(so):
                _discard(so)
                failed = _build(fun, cc, flags, so)
                if failed is not None:
                    warnings.warn(f"{failed}; using the interpreter", RuntimeWarning, stacklevel=2)
                    return fun
            return ca.external(name, str(so))
        except Exception as exc:  # noqa: BLE001 - a broken cache or build never takes the caller down
            problem = f"{type(exc).__name__}: {str(exc)[:300]}"
            _discard(so)  # rebuilt on the next attempt
    warnings.warn(f"loading the compiled {name} failed ({problem}); using the interpreter", RuntimeWarning,
                  stacklevel=2)
    return fun
