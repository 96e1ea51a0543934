"""The Ray run executor against a real Ray head on loopback, for tests/test_executor_ray.py: run
inside a network namespace that has nothing but loopback (the test starts it with
`unshare -n`), never on the host's network.

    python tests/ray_executor_driver.py WORKDIR REPORT.json

Starts a head with the `ray` CLI (--num-cpus 2, token auth off: only loopback exists here),
then drives runs through `RayExecutor` from this process: a 1-lap bicycle lockstep run (every
message, and an in-process reference run's samples), a realtime run stopped, realtime runs
e-stopped (timings as wall-clock stamps: the call's return, the actor's receipt, the plant's
end_run, the run's end; the same e-stops on local run processes as the baseline), a run whose
actor's worker is SIGKILLed, a run on a second node that is killed. Then `rollrace serve` with
ROLLRACE_EXECUTOR=ray on 127.0.0.1 drives a lap through the run manager (httpx), a run whose
actor is killed after its first lap, and a realtime run e-stopped with POST /api/estop. What
it saw goes to REPORT.json. Ray, the second node and the server are stopped whatever happens.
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

from study_cluster import BIN, kill_node
from study_cluster import env as ray_env

ROOT = Path(__file__).resolve().parents[1]
PORT = 6392
ADDRESS = f"127.0.0.1:{PORT}"
HTTP = 18765
TOKEN = "ray-executor-test"
ESTOPS = 3


def env() -> dict[str, str]:
    return {**ray_env(), "RR_PROBE_DIR": os.environ.get("RR_PROBE_DIR", "")}


def probe_mpc(params, roll=True):
    """mpc_factory for the runs here (runs on the actor): the MPC, and the bicycle plant's
    end_run stamped (time.time()) into RR_PROBE_DIR/end_run-PID, so the report shows it came."""
    from controller.mpc.solver import MPC
    from controller.plants.bicycle import BicyclePlant

    def end_run(self) -> None:
        Path(os.environ["RR_PROBE_DIR"], f"end_run-{os.getpid()}").write_text(repr(time.time()))

    BicyclePlant.end_run = end_run
    return MPC(params, roll=roll)


def spec(raceline: dict, run_id: int, **kw):
    from controller.params import Params, to_dict
    from controller.run_process import RunSpec

    track = json.loads((ROOT / "tracks" / "l_track.json").read_text())
    args = dict(run_id=run_id, track=track, track_name="L-track", raceline=raceline, params=to_dict(Params()),
                plant="bicycle", roll=True, laps=1, clock="lockstep", seed=3,
                mpc_factory="ray_executor_driver:probe_mpc")
    return RunSpec(**(args | kw))


def collect(h, timeout: float = 120.0, until=None) -> list[dict]:
    """Messages until EOF (or until `until(msgs)`)."""
    msgs, deadline = [], time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            msg = h.recv(0.1)
        except EOFError:
            return msgs
        if msg is not None:
            msgs.append(msg)
            if until is not None and until(msgs):
                return msgs
    raise RuntimeError(f"run {h.run_id}: no end within {timeout} s ({len(msgs)} messages)")


def driving(msgs: list[dict]) -> bool:
    return sum(len(m["rows"]) for m in msgs if m["type"] == "samples") >= 25  # 0.5 s driven


def end_run_at(probe: Path, pid: int) -> float | None:
    f = probe / f"end_run-{pid}"
    return float(f.read_text()) if f.exists() else None


def lockstep(ex, raceline: dict, reference) -> dict:
    from controller.telemetry import SAMPLE_COLUMNS

    h = ex.start(spec(raceline, 1))
    msgs = collect(h)
    out = {"joined": h.join(10), "exitcode": h.exitcode, "alive": h.is_alive(), "kinds": [m["type"] for m in msgs]}
    h.close()
    lap = next(m for m in msgs if m["type"] == "lap")
    tail = next((m for m in msgs if m["type"] == "tail"), {"samples": {c: [] for c in SAMPLE_COLUMNS}})
    live = [r["t"] for m in msgs if m["type"] == "samples" for r in m["rows"]]
    stored = {c: lap["samples"][c] + tail["samples"][c] for c in SAMPLE_COLUMNS}
    out.update(result=msgs[-1], lap_row=lap["lap"], live_t_is_stored_t=live == stored["t"],
               n_samples=len(stored["t"]),
               differs=[c for c in SAMPLE_COLUMNS if c != "solve_ms" and list(map(float, stored[c])) != reference[c]],
               ref_lap_time_s=reference["lap_time_s"])
    return out


def stopped(ex, raceline: dict, run_id: int, how: str, probe: Path) -> dict:
    h = ex.start(spec(raceline, run_id, laps=50, clock="realtime"))
    pid = h.where()["pid"] if hasattr(h, "where") else h.pid  # a Ray actor's worker, or a run process
    msgs = collect(h, 90, until=driving)
    t_call = time.time()
    getattr(h, how)()
    t_ret = time.time()
    msgs += collect(h, 30)
    out = {"how": how, "joined": h.join(10), "exitcode": h.exitcode, "alive": h.is_alive(), "result": msgs[-1],
           "call_ms": 1e3 * (t_ret - t_call), "seen_ms": 1e3 * (time.time() - t_call)}
    if getattr(h, "ended_at", None) is not None:  # the actor's stamps (a run process has none)
        out["end_ms"] = 1e3 * (h.ended_at - t_call)
    if getattr(h, "estop_at", None) is not None:
        out["reach_ms"] = 1e3 * (h.estop_at - t_call)
    e = end_run_at(probe, pid)
    out["end_run_ms"] = None if e is None else 1e3 * (e - t_call)
    h.close()
    return out


def killed(ex, raceline: dict) -> dict:
    h = ex.start(spec(raceline, 9, laps=50, clock="realtime"))
    pid = h.where()["pid"]
    msgs = collect(h, 90, until=driving)
    t0 = time.monotonic()
    os.kill(pid, signal.SIGKILL)  # the worker dies as a crash would
    more = collect(h, 60)
    out = {"seen_s": time.monotonic() - t0, "after": [m["type"] for m in more], "before": len(msgs),
           "joined": h.join(10), "exitcode": h.exitcode, "alive": h.is_alive(), "end_reason": h.end_reason}
    h.close()
    return out


def node_died(raceline: dict, report: dict) -> dict:
    """A second node (resource "node2": the actor runs there) killed as a machine dies."""
    from server.services.executor_ray import RayExecutor

    p = subprocess.Popen([str(BIN / "ray"), "start", "--address", ADDRESS, "--node-ip-address", "127.0.0.1",
                          "--num-cpus", "1", "--resources", '{"node2": 1}', "--disable-usage-stats"], env=env(),
                         start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    text, _ = p.communicate(timeout=120)
    if p.returncode != 0:
        raise RuntimeError(f"ray start (node 2) failed:\n{text}")
    report["node_sids"] = [p.pid]
    ex = RayExecutor(ADDRESS, actor_options={"resources": {"node2": 1}})
    h = ex.start(spec(raceline, 10, laps=50, clock="realtime"))
    where = h.where()
    msgs = collect(h, 90, until=driving)
    t0 = time.monotonic()
    kill_node(p.pid)  # raylet, agents and the actor's worker at once
    more = collect(h, 90)
    out = {"seen_s": time.monotonic() - t0, "after": [m["type"] for m in more], "before": len(msgs),
           "node_id": where["node_id"], "joined": h.join(10), "exitcode": h.exitcode, "alive": h.is_alive(),
           "end_reason": h.end_reason}
    h.close()
    return out


def actor_pids() -> list[int]:
    """The run actors' worker processes here (Ray titles them "ray::RunActor...")."""
    return [pid for pid, cmd in session_pids_all().items() if cmd.startswith("ray::RunActor")]


def session_pids_all() -> dict[int, str]:
    out = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                out[int(d.name)] = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
            except (ProcessLookupError, PermissionError, FileNotFoundError):
                continue
    return out


def reference_run(raceline_obj) -> dict:
    from controller.loop import run_laps
    from controller.params import Params
    from controller.plants.bicycle import BicyclePlant
    from controller.telemetry import SAMPLE_COLUMNS
    from controller.track.geometry import load_track

    ref = run_laps(load_track(ROOT / "tracks" / "l_track.json"), raceline_obj, BicyclePlant(Params(), seed=3),
                   Params(), roll=True, laps=1, seed=3)
    return {**{c: [float(v) for v in ref.samples[c]] for c in SAMPLE_COLUMNS}, "lap_time_s": ref.laps[0].time_s}


def through_server(work: Path) -> dict:
    import httpx

    db = work / "server.db"
    e = {**env(), "ROLLRACE_EXECUTOR": "ray", "RAY_ADDRESS": ADDRESS, "DATABASE_URL": f"sqlite:///{db}",
         "ROLLRACE_OPERATOR_TOKEN": TOKEN, "ROLLRACE_DATA_DIR": str(work / "data")}
    log = (work / "server.log").open("w")
    srv = subprocess.Popen([str(BIN / "rollrace"), "serve", "--host", "127.0.0.1", "--port", str(HTTP)], env=e,
                           cwd=work, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    out: dict = {}
    try:
        c = httpx.Client(base_url=f"http://127.0.0.1:{HTTP}", timeout=30)
        deadline = time.monotonic() + 90
        while True:
            try:
                if c.get("/api/health").status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline or srv.poll() is not None:
                raise RuntimeError("the server did not come up: " + (work / "server.log").read_text()[-2000:])
            time.sleep(0.2)
        tid = next(t["id"] for t in c.get("/api/tracks").json() if t["name"] == "L-track")
        auth = {"Authorization": f"Bearer {TOKEN}"}
        r = c.post("/api/runs", json={"track_id": tid, "plant": "bicycle", "roll": True, "laps": 1}, headers=auth)
        r.raise_for_status()
        rid = r.json()["id"]
        deadline = time.monotonic() + 120
        while (run := c.get(f"/api/runs/{rid}").json())["status"] in ("queued", "running"):
            if time.monotonic() > deadline:
                raise RuntimeError(f"run {rid} did not end: {run}")
            time.sleep(0.2)
        out["run"] = {k: run.get(k) for k in ("id", "status", "error", "laps_completed")}
        out["api_laps"] = [lap["lap"] for lap in c.get(f"/api/runs/{rid}/laps").json()]
        # A run whose actor dies after its first lap: failed with Ray's reason, the lap kept.
        r = c.post("/api/runs", json={"track_id": tid, "plant": "bicycle", "roll": True, "laps": 40}, headers=auth)
        r.raise_for_status()
        kid = r.json()["id"]
        deadline = time.monotonic() + 90
        while not c.get(f"/api/runs/{kid}/laps").json():
            if time.monotonic() > deadline:
                raise RuntimeError(f"run {kid} stored no lap")
            time.sleep(0.05)
        pids = actor_pids()
        for pid in pids:
            os.kill(pid, signal.SIGKILL)
        deadline = time.monotonic() + 60
        while (run := c.get(f"/api/runs/{kid}").json())["status"] in ("queued", "running"):
            if time.monotonic() > deadline:
                raise RuntimeError(f"run {kid} did not end after its actor was killed: {run}")
            time.sleep(0.1)
        out["killed_run"] = {"pids": pids, "status": run["status"], "error": run["error"],
                             "laps": [lap["lap"] for lap in c.get(f"/api/runs/{kid}/laps").json()]}
        # A realtime run e-stopped through the API: the run manager's e-stop on a Ray handle.
        r = c.post("/api/runs", json={"track_id": tid, "plant": "bicycle", "roll": True, "laps": 50,
                                      "realtime": True}, headers=auth)
        r.raise_for_status()
        rt = r.json()["id"]
        deadline = time.monotonic() + 90
        while c.get(f"/api/runs/{rt}").json().get("live", {}).get("sim_time_s", 0.0) < 0.5:
            if time.monotonic() > deadline:
                raise RuntimeError(f"realtime run {rt} did not drive")
            time.sleep(0.05)
        t0 = time.monotonic()
        stopped_ids = c.post("/api/estop", headers=auth).json()["stopped"]
        out["estop_response_ms"] = 1e3 * (time.monotonic() - t0)
        out["estop_stopped"] = stopped_ids
        deadline = time.monotonic() + 30  # the answer waits for nothing: the record follows
        while c.get(f"/api/runs/{rt}").json()["status"] == "running" and time.monotonic() < deadline:
            time.sleep(0.05)
        out["estop_run"] = {k: c.get(f"/api/runs/{rt}").json().get(k) for k in ("id", "status", "error")}
        out["health"] = c.get("/api/health").json()
    finally:
        srv.send_signal(signal.SIGTERM)
        try:
            srv.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(srv.pid, signal.SIGKILL)
            srv.wait()
        log.close()
    text = (work / "server.log").read_text()
    out["ray_connected"] = "Connected to Ray cluster" in text  # the runs went to the cluster
    con = sqlite3.connect(db, timeout=30)
    try:
        out["db_laps"] = [r[0] for r in con.execute("SELECT lap FROM laps WHERE run_id = ? ORDER BY lap", (rid,))]
        out["db_samples"] = con.execute("SELECT count(*) FROM samples WHERE run_id = ?", (rid,)).fetchone()[0]
    finally:
        con.close()
    return out


def scenarios(work: Path, temp_dir: str, report: dict) -> None:
    import ray

    from controller.params import Params
    from controller.raceline.cache import cached_raceline
    from controller.raceline.files import raceline_to_dict
    from controller.track.geometry import load_track
    from server.services.executor import LocalProcessExecutor
    from server.services.executor_ray import RayExecutor

    probe = Path(os.environ["RR_PROBE_DIR"])
    t0 = time.monotonic()
    out = subprocess.run([str(BIN / "ray"), "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(PORT),
                          "--num-cpus", "2", "--include-dashboard", "false", "--disable-usage-stats",
                          "--temp-dir", temp_dir], env=env(), capture_output=True, text=True, timeout=120)
    if out.returncode != 0:
        raise RuntimeError(f"ray start --head failed:\n{out.stdout}\n{out.stderr}")
    report["head_s"] = time.monotonic() - t0
    rl = cached_raceline(load_track(ROOT / "tracks" / "l_track.json"), Params(), cache_dir=work / "racelines")
    raceline = raceline_to_dict(rl)
    ex = RayExecutor(ADDRESS, init_kwargs={"log_to_driver": False})
    t = time.monotonic()
    report["lockstep"] = lockstep(ex, raceline, reference_run(rl))
    report["lockstep"]["wall_s"] = time.monotonic() - t
    report["stop"] = stopped(ex, raceline, 2, "stop", probe)
    report["estops"] = [stopped(ex, raceline, 3 + i, "estop", probe) for i in range(ESTOPS)]
    # The same e-stops on run processes, on this machine in this run: the baseline.
    report["local_estops"] = [stopped(LocalProcessExecutor(), raceline, 20 + i, "estop", probe) for i in range(ESTOPS)]
    report["kill"] = killed(ex, raceline)
    report["node"] = node_died(raceline, report)
    ray.shutdown()
    t = time.monotonic()
    report["server"] = through_server(work)
    report["server"]["wall_s"] = time.monotonic() - t


def main() -> int:
    work, report_path = Path(sys.argv[1]), Path(sys.argv[2])
    temp_dir = tempfile.mkdtemp(prefix="rr-rx-", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    os.environ["RR_PROBE_DIR"] = str(work / "probe")
    (work / "probe").mkdir(exist_ok=True)
    report: dict = {}
    try:
        scenarios(work, temp_dir, report)
    except Exception as exc:  # noqa: BLE001 - reported to the test, which fails with it
        import traceback

        report["error"] = f"{type(exc).__name__}: {exc}"
        report["traceback"] = traceback.format_exc()
    finally:
        subprocess.run([str(BIN / "ray"), "stop", "--force"], env=env(), capture_output=True, timeout=120)
        for sid in report.get("node_sids", []):
            kill_node(sid)
        report_path.write_text(json.dumps(report, indent=2, default=str))
        shutil.rmtree(temp_dir, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
