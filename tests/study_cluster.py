"""A real two-node Ray cluster on loopback, for tests/test_study.py: run inside a network
namespace that has nothing but loopback (the test starts it with `unshare -n`), never on the
host's network.

    python tests/study_cluster.py WORKDIR REPORT.json

Starts a head and a second node with the `ray` CLI (each --num-cpus 1, token auth off: only
loopback exists here), then in WORKDIR runs three 2x2x2 studies (roll x v_max x seed, bicycle,
1 lap) with `rollrace study --address`: one plain; one with the second node killed mid-study;
one whose driver is killed mid-study and run again. What it saw goes to REPORT.json. The
cluster is stopped whatever happens (`ray stop --force`, then the node's process group).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent
PORT = 6390
ADDRESS = f"127.0.0.1:{PORT}"
SPEC = """name = "{name}"
track = "{track}"
plants = ["bicycle"]
roll = ["on", "off"]
laps = 1
seeds = [0, 1]
[params]
plant.mocap_noise_std = 0.001  # what the seeds draw: without it both seeds are one run
[axes]
"mpc.bounds.v_max" = [2.5, 3.0]
"""


def env() -> dict[str, str]:
    e = dict(os.environ)
    e.update(RAY_AUTH_MODE="disabled", RAY_USAGE_STATS_ENABLED="0", PYTHONUNBUFFERED="1",
             # a dead node is declared dead within ~2 s instead of ~15 s
             RAY_health_check_period_ms="500", RAY_health_check_timeout_ms="500",
             RAY_health_check_failure_threshold="3", RAY_health_check_initial_delay_ms="500")
    return e


def ray_cmd(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "ray"), *args], env=env(), capture_output=True, text=True, timeout=120, **kw)


def start_node(temp_dir: str) -> int:
    """The second node, in a session of its own (its processes keep it): the session id."""
    p = subprocess.Popen([str(BIN / "ray"), "start", "--address", ADDRESS, "--node-ip-address", "127.0.0.1",
                          "--num-cpus", "1", "--disable-usage-stats"], env=env(), start_new_session=True,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out, _ = p.communicate(timeout=120)
    if p.returncode != 0:
        raise RuntimeError(f"ray start (node 2) failed:\n{out}")
    return p.pid


def session_pids(sid: int) -> dict[int, str]:
    """pid -> command line of every process in a session: a node's raylet, agents and workers
    (Ray gives each worker a process group of its own, but they stay in the node's session;
    a worker busy with a point is titled "ray::_ray_point")."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            if os.getsid(int(d.name)) == sid:
                out[int(d.name)] = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
        except (ProcessLookupError, PermissionError, FileNotFoundError):
            continue
    return out


def kill_node(sid: int) -> None:
    """The node dies as a machine would: every process of its session at once (SIGKILL)."""
    for pid in session_pids(sid):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def count_runs(db: Path, name: str) -> int:
    if not db.exists():
        return 0
    con = sqlite3.connect(db, timeout=30)
    try:
        return con.execute("SELECT count(*) FROM runs JOIN studies ON studies.id = runs.study_id "
                           "WHERE studies.name = ?", (name,)).fetchone()[0]
    except sqlite3.OperationalError:  # not migrated yet
        return 0
    finally:
        con.close()


def runs_of(db: Path, name: str) -> list[dict]:
    con = sqlite3.connect(db, timeout=30)
    try:
        rows = con.execute("SELECT runs.id, runs.study_point, runs.status, runs.summary FROM runs JOIN studies "
                           "ON studies.id = runs.study_id WHERE studies.name = ? ORDER BY runs.id", (name,)).fetchall()
        laps = {r: n for r, n in con.execute("SELECT run_id, count(*) FROM laps WHERE lap >= 1 GROUP BY run_id")}
        samples = {r: n for r, n in con.execute("SELECT run_id, count(*) FROM samples GROUP BY run_id")}
    finally:
        con.close()
    return [{"id": i, "point": p, "status": s, "node": (json.loads(js) or {}).get("study", {}).get("ray_node"),
             "timed_laps": laps.get(i, 0), "samples": samples.get(i, 0)} for i, p, s, js in rows]


def study_cmd(work: Path, name: str) -> list[str]:
    spec = work / f"{name}.toml"
    spec.write_text(SPEC.format(name=name, track=Path(__file__).resolve().parents[1] / "tracks" / "l_track.json"))
    return [str(BIN / "rollrace"), "study", str(spec), "--address", ADDRESS, "--database-url",
            f"sqlite:///{work / 'study.db'}", "-o", str(work / f"{name}.parquet"), "--json"]


def run_driver(cmd: list[str], work: Path) -> dict:
    p = subprocess.run(cmd, env=env(), cwd=work, capture_output=True, text=True, timeout=300)
    try:
        return {"rc": p.returncode, **json.loads(p.stdout)}
    except json.JSONDecodeError:
        return {"rc": p.returncode, "stdout": p.stdout[-3000:], "stderr": p.stderr[-3000:]}


def wait_runs(db: Path, name: str, n: int, proc: subprocess.Popen, timeout: float = 120.0) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        k = count_runs(db, name)
        if k >= n:
            return k
        time.sleep(0.05)
    return count_runs(db, name)


def scenarios(work: Path, temp_dir: str, report: dict) -> None:
    db = work / "study.db"
    out = ray_cmd("start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(PORT), "--num-cpus", "1",
                  "--include-dashboard", "false", "--disable-usage-stats", "--temp-dir", temp_dir)
    if out.returncode != 0:
        raise RuntimeError(f"ray start --head failed:\n{out.stdout}\n{out.stderr}")
    node = start_node(temp_dir)
    report["node_sids"] = [node]

    report["plain"] = {"summary": run_driver(study_cmd(work, "plain"), work), "runs": runs_of(db, "plain")}

    cmd = study_cmd(work, "node-kill")
    proc = subprocess.Popen(cmd, env=env(), cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_runs(db, "node-kill", 2, proc)
    # Kill it while one of its workers drives a point (between two points it may be idle for a
    # moment: waiting for that, not asserting on a lucky instant, keeps the test off the clock).
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None and not any(
            cmd.startswith("ray::_ray_point") for cmd in session_pids(node).values()):
        time.sleep(0.01)
    report["node_kill"] = {"node_processes": sorted(session_pids(node).values())}
    kill_node(node)
    report["node_kill"]["runs_before_kill"] = count_runs(db, "node-kill")
    stdout, stderr = proc.communicate(timeout=300)
    try:
        summary = {"rc": proc.returncode, **json.loads(stdout)}
    except json.JSONDecodeError:
        summary = {"rc": proc.returncode, "stdout": stdout[-3000:], "stderr": stderr[-3000:]}
    report["node_kill"].update(summary=summary, runs=runs_of(db, "node-kill"))

    node = start_node(temp_dir)  # a fresh second node for the last study
    report["node_sids"].append(node)
    cmd = study_cmd(work, "resume")
    proc = subprocess.Popen(cmd, env=env(), cwd=work, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_runs(db, "resume", 3, proc)
    proc.kill()
    proc.wait()
    time.sleep(2.0)  # the dead driver's tasks are cancelled by Ray; one may still land its run
    before = runs_of(db, "resume")
    report["resume"] = {"runs_after_kill": before, "summary": run_driver(cmd, work), "runs": runs_of(db, "resume")}


def main() -> int:
    work, report_path = Path(sys.argv[1]), Path(sys.argv[2])
    temp_dir = tempfile.mkdtemp(prefix="rr-ray-", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    report: dict = {}
    try:
        scenarios(work, temp_dir, report)
    except Exception as exc:  # noqa: BLE001 - reported to the test, which fails with it
        report["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        ray_cmd("stop", "--force")
        for sid in report.get("node_sids", []):
            kill_node(sid)
        report_path.write_text(json.dumps(report, indent=2))
        shutil.rmtree(temp_dir, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
