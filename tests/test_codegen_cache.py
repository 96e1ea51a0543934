"""The MPC's compiled-C cache (controller.mpc.codegen): a damaged library is rebuilt, never loaded
and never fatal."""

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import casadi as ca
import pytest

from controller.mpc import codegen

pytestmark = pytest.mark.skipif(codegen._compiler() is None, reason="no C compiler")


def fun() -> ca.Function:
    x = ca.SX.sym("x", 2)
    return ca.Function("cachetest", [x], [ca.vertcat(x[0] * x[1] + 1.0, ca.sin(x[0]))])


def libs(root):
    return sorted((root / "codegen").glob("cachetest_*.so"))


def check(f: ca.Function) -> None:
    out = f([0.5, 2.0]).full().ravel()
    assert out == pytest.approx([2.0, 0.479425538604203])


def build_elsewhere(root) -> None:
    """Fill the cache from another process (this one then loads the library fresh)."""
    code = "import tests.test_codegen_cache as t, controller.mpc.codegen as c; c.compiled(t.fun())"
    subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "ROLLRACE_CACHE": str(root)},
                   cwd=str(Path(__file__).resolve().parents[1]))


def test_a_build_writes_its_checksum(tmp_path, monkeypatch):
    monkeypatch.setenv("ROLLRACE_CACHE", str(tmp_path))
    f = codegen.compiled(fun())
    check(f)
    (so,) = libs(tmp_path)
    assert (so.parent / (so.name + ".sha256")).read_text().strip() == hashlib.sha256(so.read_bytes()).hexdigest()


def test_a_truncated_library_is_rebuilt_not_loaded(tmp_path, monkeypatch):
    build_elsewhere(tmp_path)
    (so,) = libs(tmp_path)
    good = so.read_bytes()
    so.write_bytes(good[: len(good) // 3])  # a crash or a full disk mid-copy
    monkeypatch.setenv("ROLLRACE_CACHE", str(tmp_path))
    f = codegen.compiled(fun())
    check(f)
    assert codegen._intact(so) and so.stat().st_size > len(good) // 3


def test_a_library_that_will_not_load_is_rebuilt(tmp_path, monkeypatch):
    """Even a damaged file whose checksum matches (written over both) costs a build, not the process."""
    build_elsewhere(tmp_path)
    (so,) = libs(tmp_path)
    junk = b"\x7fELF" + b"\0" * 64
    so.write_bytes(junk)
    (so.parent / (so.name + ".sha256")).write_text(hashlib.sha256(junk).hexdigest())
    monkeypatch.setenv("ROLLRACE_CACHE", str(tmp_path))
    f = codegen.compiled(fun())
    check(f)
    assert so.read_bytes() != junk and codegen._intact(so)


def test_a_truncated_library_with_a_matching_checksum_is_rebuilt_not_a_sigbus(tmp_path):
    """Truncated and its checksum written over too: dlopen mapped past the end of the file and the
    run died of SIGBUS. The ELF check refuses it first (in a child process: a SIGBUS here would
    take pytest with it)."""
    build_elsewhere(tmp_path)
    (so,) = libs(tmp_path)
    good = so.read_bytes()
    assert codegen.elf_problem(so) is None
    for cut in (len(good) // 3, 2 * len(good) // 3, len(good) - 1):
        so.write_bytes(good[:cut])
        assert codegen.elf_problem(so), cut  # every cut shows
    so.write_bytes(good[: 2 * len(good) // 3])
    (so.parent / (so.name + ".sha256")).write_text(hashlib.sha256(so.read_bytes()).hexdigest())
    code = ("import tests.test_codegen_cache as t, controller.mpc.codegen as c\n"
            "f = c.compiled(t.fun()); t.check(f); print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "ROLLRACE_CACHE": str(tmp_path)}, cwd=str(Path(__file__).resolve().parents[1]))
    assert out.returncode == 0 and out.stdout.strip() == "ok", (out.returncode, out.stderr[-500:])
    assert so.stat().st_size == len(good) and codegen._intact(so)  # built again


def test_a_library_without_checksum_is_rebuilt(tmp_path, monkeypatch):
    build_elsewhere(tmp_path)
    (so,) = libs(tmp_path)
    (so.parent / (so.name + ".sha256")).unlink()
    monkeypatch.setenv("ROLLRACE_CACHE", str(tmp_path))
    check(codegen.compiled(fun()))
    assert codegen._intact(so)


def test_no_working_build_falls_back_to_the_interpreter(tmp_path, monkeypatch):
    build_elsewhere(tmp_path)
    (so,) = libs(tmp_path)
    so.write_bytes(b"truncated")
    monkeypatch.setenv("ROLLRACE_CACHE", str(tmp_path))
    fake_cc = tmp_path / "bin" / "cc-broken"
    fake_cc.parent.mkdir()
    fake_cc.write_text("#!/bin/sh\necho broken compiler >&2\nexit 1\n")
    fake_cc.chmod(0o755)
    monkeypatch.setenv("CC", str(fake_cc))
    with pytest.warns(RuntimeWarning, match="interpreter"):
        f = codegen.compiled(fun())
    check(f)  # CasADi's own function: same numbers
    assert not so.exists()  # the damaged file is gone, not left to be loaded later
    assert shutil.which(str(fake_cc))
