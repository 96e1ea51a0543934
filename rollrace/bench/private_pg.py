"""A private PostgreSQL cluster for a benchmark: `initdb` in a temporary directory, served on a
free loopback port, stopped (`pg_ctl stop -m immediate`, as a crash) and started again at will,
and always stopped and removed at the end, also on an error or Ctrl-C.

Stopping the machine's own PostgreSQL would stop it for everything else that uses it; a cluster
of our own can be killed mid-round. The binaries are PostgreSQL's (`initdb` and `pg_ctl` on the
PATH, else Debian's `/usr/lib/postgresql/<version>/bin`, the newest). initdb
refuses to run as root: as root the cluster is run by the `postgres` user (`runuser`), in a
directory that user owns.
"""

from __future__ import annotations

import glob
import os
import pwd
import re
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

from rollrace.bench.process import free_port

TOOLS = ("initdb", "pg_ctl")
RUN_AS = "postgres"


def _bindir() -> Path | None:
    """Where initdb and pg_ctl are, side by side (a PATH entry may be a link into Debian's
    directory, and Debian's /usr/bin wrappers are no cluster tools)."""
    def version(d: str) -> tuple[int, ...]:
        return tuple(int(x) for x in re.findall(r"\d+", Path(d).parent.name)) or (0,)

    found = shutil.which(TOOLS[0])
    candidates = [str(Path(found).resolve().parent)] if found else []
    candidates += sorted(glob.glob("/usr/lib/postgresql/*/bin"), key=version, reverse=True)
    for d in candidates:
        if all((Path(d) / t).is_file() for t in TOOLS):
            return Path(d)
    return None


def unavailable() -> str | None:
    """Why no private cluster can run here, or None."""
    if _bindir() is None:
        return "no PostgreSQL binaries (initdb and pg_ctl; apt-get install postgresql)"
    if os.geteuid() == 0:
        try:
            pwd.getpwnam(RUN_AS)
        except KeyError:
            return f"running as root, and there is no '{RUN_AS}' user to run initdb as"
        if shutil.which("runuser") is None:
            return "running as root, and there is no runuser to run initdb as another user"
    return None


class PrivatePostgres:
    """`with PrivatePostgres() as pg:` a running cluster; `pg.url(pg.create_database("x"))`."""

    def __init__(self):
        why = unavailable()
        if why is not None:
            raise RuntimeError(why)
        self.bin = _bindir()
        self.port = free_port()
        self.dir: Path | None = None
        self.running = False
        self._as: list[str] = []
        self._owner: tuple[int, int] | None = None
        if os.geteuid() == 0:
            user = pwd.getpwnam(RUN_AS)
            self._as, self._owner = ["runuser", "-u", RUN_AS, "--"], (user.pw_uid, user.pw_gid)

    def _run(self, tool: str, *args: str, timeout: float = 120.0) -> None:
        # cwd in our directory: the cluster's user may not be able to enter the caller's
        done = subprocess.run([*self._as, str(self.bin / tool), *args], cwd=self.dir, capture_output=True, text=True,
                              timeout=timeout)
        if done.returncode != 0:
            raise RuntimeError(f"{tool} {' '.join(args[-1:])} failed ({done.returncode}): "
                               f"{(done.stderr or done.stdout).strip()[-400:]}")

    @property
    def data(self) -> Path:
        return self.dir / "data"

    def __enter__(self) -> "PrivatePostgres":
        # In /tmp itself (world-traversable), not in a caller's private temporary directory.
        self.dir = Path(tempfile.mkdtemp(prefix="rollrace-bench-pg-"))
        try:
            if self._owner is not None:
                os.chown(self.dir, *self._owner)
            self._run("initdb", "-D", str(self.data), "-U", "postgres", "-A", "trust", "-E", "UTF8", "--no-sync")
            self.start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def url(self, database: str = "postgres") -> str:
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{database}"

    def create_database(self, name: str) -> str:
        import psycopg

        with psycopg.connect(host="127.0.0.1", port=self.port, user="postgres", dbname="postgres",
                             autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return name

    def start(self) -> None:
        # Its socket in our directory too: nothing of the machine's own server is shared.
        opts = f"-p {self.port} -c listen_addresses=127.0.0.1 -c unix_socket_directories={self.dir}"
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.dir / "postgres.log"), "-w", "-t", "60", "-o", opts,
                  "start")
        self.running = True

    def stop(self) -> None:
        """Stopped at once, as by a crash: no checkpoint, every connection cut."""
        self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "-t", "60", "stop")
        self.running = False

    def close(self) -> None:
        if self.dir is None:
            return
        try:
            if self.running or (self.data / "postmaster.pid").exists():
                self.stop()
        except Exception:  # noqa: BLE001 - pg_ctl gone wrong: the postmaster is killed below
            pass
        pid_file = self.data / "postmaster.pid"
        if pid_file.exists():
            try:
                os.kill(int(pid_file.read_text().split()[0]), signal.SIGKILL)
            except (OSError, ValueError, IndexError):
                pass
        self.running = False
        shutil.rmtree(self.dir, ignore_errors=True)
        self.dir = None
