"""`rollrace bench`: speed benchmarks, each against a baseline measured in the same run."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rollrace.cli.common import print_json
from rollrace.cli.setup import load_inputs

bench_app = typer.Typer(help="Benchmarks (speed goals live here, not in tests).", no_args_is_help=True)


def register(app: typer.Typer) -> None:
    app.add_typer(bench_app, name="bench")


def _starting(as_json: bool, what: str) -> None:
    """One line on stderr before a benchmark that runs for a while (none under --json)."""
    if not as_json:
        typer.echo(f"bench: {what} ...", err=True)


def _mpc(track: Path, raceline: Optional[Path], laps: int) -> dict:
    from rollrace.bench.mpc import bench_mpc

    params, trk, rl = load_inputs(track, None, None, raceline, quiet=True)
    return bench_mpc(trk, rl, params, laps=laps)


def _print_mpc(r: dict) -> None:
    typer.echo(
        f"MPC closed loop: {r['solves']} solves, median {r['median_ms']:.2f} ms, p90 {r['p90_ms']:.2f} ms, "
        f"p99 {r['p99_ms']:.2f} ms, max {r['max_ms']:.2f} ms, deadline misses {r['deadline_misses']}, "
        f"failures {r['solve_failures']}\n"
        f"IPOPT baseline (same problem, same run): median {r['baseline_median_ms']:.2f} ms over "
        f"{r['baseline_solves']} solves -> speedup x{r['speedup']:.1f} (goals: median <= 5 ms, p99 <= 25 ms, x3)"
    )


@bench_app.command("mpc")
def bench_mpc_cmd(
    raceline: Optional[Path] = typer.Option(None, "--raceline", help="Raceline JSON (default: L-track, cached)."),
    track: Path = typer.Option(Path("tracks/l_track.json"), "--track", help="Track the raceline belongs to."),
    laps: int = typer.Option(2, "--laps", min=1, help="Closed-loop laps with our solver."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Closed-loop MPC solve times on the raceline vs a plain IPOPT build of the same problem."""
    _starting(as_json, f"MPC: {laps} closed-loop laps with our solver, then the IPOPT baseline")
    r = _mpc(track, raceline, laps)
    print_json(r) if as_json else _print_mpc(r)


@bench_app.command("raceline")
def bench_raceline_cmd(
    track: Path = typer.Option(Path("tracks/l_track.json"), "--track", help="Track file."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Cold raceline solve time vs the same NLP from a naive initial guess."""
    from rollrace.bench.raceline import bench_raceline

    _starting(as_json, "raceline: a cold solve and one from a naive initial guess")
    r = bench_raceline(str(track))
    if as_json:
        print_json(r)
    else:
        typer.echo(" ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()))


def _plants(robot_model: Optional[Path], laps: int) -> dict:
    from rollrace.bench.plants import bench_plants

    params, trk, rl = load_inputs(Path("tracks/l_track.json"), None, None, None, quiet=True)
    return bench_plants(trk, rl, params, laps=laps, robot_model=str(robot_model) if robot_model else None)


def _print_plants(r: dict) -> None:
    for name, row in r.items():
        if "error" in row:
            typer.echo(f"{name}: not available ({row['error']})")
            continue
        goal = f" (goal >= {row['goal']:.0f}x)" if row.get("goal") else ""
        rel = f", {row['vs_bicycle']:.2f}x the bicycle plant's" if "vs_bicycle" in row else ""
        typer.echo(f"{name}: real-time factor {row['real_time_factor']:.1f}x{goal}{rel}; "
                   f"{row['sim_time_s']:.1f} s simulated in {row['wall_time_s']:.1f} s, {row['status']}")


@bench_app.command("plants")
def bench_plants_cmd(
    robot_model: Optional[Path] = typer.Option(None, "--robot-model", help="Go2-W MJCF for the mujoco plant."),
    laps: int = typer.Option(1, "--laps", min=1, help="Laps per plant."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Closed-loop real-time factor of each plant (MPC + low level + physics) on the L-track."""
    _starting(as_json, f"plants: {laps} lap(s) on each plant")
    r = _plants(robot_model, laps)
    print_json(r) if as_json else _print_plants(r)


def _server() -> dict:
    import os

    from rollrace.bench.server import bench_ingest_all, bench_laps_latency
    from rollrace.bench.server_load import bench_server_load

    pg = os.environ.get("ROLLRACE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test")
    return {"load": bench_server_load(), "latency": bench_laps_latency(), "ingest": bench_ingest_all(pg)}


def _print_server(r: dict) -> None:
    from rollrace.bench.server_load import format_server_load

    typer.echo(format_server_load(r["load"]))
    lat, ing = r["latency"], r["ingest"]
    typer.echo(f"GET /api/runs/{{id}}/laps, {lat['clients']} concurrent clients: p50 {lat['laps']['p50_ms']:.1f} ms, "
               f"p99 {lat['laps']['p99_ms']:.1f} ms over {lat['laps']['requests']} requests "
               f"(GET /api/health in the same run: p99 {lat['health_baseline']['p99_ms']:.1f} ms, "
               f"ratio x{lat['p99_vs_health']:.2f})")
    pg = ing.get("postgresql_samples_per_s")
    typer.echo(f"sample ingest: SQLite {ing['sqlite_samples_per_s']:.0f} samples/s"
               + (f", PostgreSQL {pg:.0f} samples/s (x{ing['postgresql_vs_sqlite']:.2f})" if pg
                  else f", PostgreSQL not measured ({ing.get('postgresql_error', 'no URL')})"))


@bench_app.command("server")
def bench_server_cmd(as_json: bool = typer.Option(False, "--json", help="Print JSON.")) -> None:
    """The API while a run is live: wrk's load, GET laps' p99 and sample ingest per database.

    wrk's load with the read cache on vs off (the goal: 1500 req/s at p99 <= 50
    ms), the p99 of GET laps under 50 Python clients (vs /api/health), and
    sample ingest into SQLite and PostgreSQL."""
    _starting(as_json, "server: laps reads and sample ingest while a run is live")
    r = _server()
    print_json(r) if as_json else _print_server(r)


def _live(seconds: float) -> dict:
    from rollrace.bench.live import bench_live

    return bench_live(seconds=seconds)


def _print_live(r: dict) -> None:
    from rollrace.bench.live import format_live

    typer.echo(f"live view: not measured ({r['error']})" if "error" in r else format_live(r))


@bench_app.command("live")
def bench_live_cmd(
    seconds: float = typer.Option(10.0, "--seconds", min=1.0, help="Measuring window per browser count."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Live view updates per second in 1 and 2 real browsers during a real-time run, vs the pose rate."""
    r = _live(seconds)
    print_json(r) if as_json else _print_live(r)


def _latency(name: str, **kw) -> dict:
    from rollrace.bench import latency

    return getattr(latency, f"bench_{name}")(**kw)


def _print_latency(name: str, r: dict) -> None:
    from rollrace.bench import latency

    typer.echo(f"{name}: not measured ({r['error']})" if "error" in r else getattr(latency, f"format_{name}")(r))


@bench_app.command("stop")
def bench_stop_cmd(
    repeats: int = typer.Option(3, "--repeats", min=1, help="Stops and e-stops measured."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Run manager: stop / e-stop to a stored terminal status (goal 200 ms), vs a store status write."""
    r = _latency("stop", repeats=repeats)
    print_json(r) if as_json else _print_latency("stop", r)


@bench_app.command("estop-locked")
def bench_estop_locked_cmd(
    repeats: int = typer.Option(2, "--repeats", min=1, help="E-stops measured with the lock (and without)."),
    lock_s: float = typer.Option(10.0, "--lock-s", min=1.0, help="How long the other process holds the lock."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """E-stop with the SQLite write lock held by another process: to every run process gone (goal 200 ms)."""
    r = _latency("estop_locked", repeats=repeats, lock_s=lock_s)
    print_json(r) if as_json else _print_latency("estop_locked", r)


@bench_app.command("estop-load")
def bench_estop_load_cmd(
    rounds: int = typer.Option(20, "--rounds", min=1, help="E-stops per scenario (each ends two fresh live runs)."),
    baseline: Optional[str] = typer.Option(None, "--baseline", help="A git revision of the old design, measured "
                                           "the same way in the same run (a temporary worktree)."),
    baseline_rounds: Optional[int] = typer.Option(None, "--baseline-rounds", min=1, help="E-stops per scenario for "
                                                  "the baseline (default: --rounds; its stops under load take up "
                                                  "to a minute each)."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """E-stop of 2 live real-time runs under load, with the SQLite lock held, and on PostgreSQL.

    The scenarios: no load, 40 heavy reads, those with the SQLite write lock
    held, and a private PostgreSQL cluster stopped mid-round."""
    from rollrace.bench.estop_load import bench_estop_load, format_estop_load

    _starting(as_json, f"estop-load: {rounds} e-stops per scenario" + (f", and the baseline {baseline}" if baseline else ""))
    r = bench_estop_load(rounds=rounds, baseline=baseline, baseline_rounds=baseline_rounds)
    print_json(r) if as_json else typer.echo(format_estop_load(r))


@bench_app.command("scene")
def bench_scene_cmd(
    seconds: float = typer.Option(5.0, "--seconds", min=1.0, help="Measuring window of the real-time run."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Live scene (server side): sample-to-pose delay, and pose updates/s (goal 20) vs samples/s."""
    r = _latency("scene", seconds=seconds)
    print_json(r) if as_json else _print_latency("scene", r)


@bench_app.command("dds")
def bench_dds_cmd(
    seconds: float = typer.Option(3.0, "--seconds", min=0.5, help="LowState gaps measured over this long."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Go2-W DDS link on loopback: LowState gaps vs the sim's period and the link time-out; command -> sim."""
    r = _latency("dds", seconds=seconds)
    print_json(r) if as_json else _print_latency("dds", r)


@bench_app.command("micro")
def bench_micro_cmd(as_json: bool = typer.Option(False, "--json", help="Print JSON.")) -> None:
    """Per-call costs: four-wheel vs bicycle step, track check vs build, LiveHub publish past a slow reader."""
    r = _latency("micro")
    print_json(r) if as_json else _print_latency("micro", r)


def _control(connections: int = 50, nice: int = 10) -> dict:
    from rollrace.bench.control import bench_control

    return bench_control(connections=connections, client_nice=nice)


def _print_control(r: dict) -> None:
    from rollrace.bench.control import format_control

    typer.echo(f"control: not measured ({r['error']})" if "error" in r else format_control(r))


@bench_app.command("control")
def bench_control_cmd(
    connections: int = typer.Option(50, "--connections", min=1, help="wrk connections reading the API."),
    nice: int = typer.Option(10, "--nice", min=0, max=19,
                             help="Nice value of wrk and Chromium (they stand for remote clients; 0: as they are)."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """A real-time MuJoCo run under API load (wrk) and one live-view browser, thread vs process executor.

    Measures the MPC's solve times, deadline misses and lateness, and the API's p99."""
    r = _control(connections, nice)
    print_json(r) if as_json else _print_control(r)


def _policy(calls: int = 2000, num_envs: int = 256, seconds: float = 5.0) -> dict:
    from rollrace.bench.policy import bench_policy

    return bench_policy(calls=calls, num_envs=num_envs, seconds=seconds)


def _print_policy(r: dict) -> None:
    from rollrace.bench.policy import format_policy

    typer.echo(f"policy: not measured ({r['error']})" if "error" in r else format_policy(r))


@bench_app.command("policy")
def bench_policy_cmd(
    calls: int = typer.Option(2000, "--calls", min=100, help="Timed inference and low-level calls."),
    num_envs: int = typer.Option(256, "--num-envs", min=1, help="Training envs stepped together."),
    seconds: float = typer.Option(5.0, "--seconds", min=0.5, help="Measuring window per env variant."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """RL low level: ONNX inference per 50 Hz step vs the model-based update, and training speed.

    Training speed: the training env's steps/s, and each shipped policy's training (wall time
    and env steps, from its meta.json)."""
    r = _policy(calls, num_envs, seconds)
    print_json(r) if as_json else _print_policy(r)


def _print_study(r: dict) -> None:
    if "error" in r:
        typer.echo(f"study: not available ({r['error']})")
        return
    for mode in ("sequential", "pool", "ray"):
        m = r[mode]
        if "error" in m:
            typer.echo(f"study {mode}: not available ({m['error']})")
            continue
        extra = f", start-up {m['startup_s']:.1f} s not included ({m['network']})" if mode == "ray" else ""
        vs = f", x{m['speedup_vs_sequential']:.2f} the sequential rate" if "speedup_vs_sequential" in m else ""
        typer.echo(f"study {mode}: {m['runs']} runs in {m['wall_s']:.1f} s = {m['runs_per_min']:.1f} runs/min"
                   f"{vs} (drive {m['drive_s_mean']:.2f} s/run){extra}")
    if "ray_overhead_per_run_s" in r:
        typer.echo(f"study: Ray vs the process pool {r['ray_overhead_per_run_s'] * 1000:+.0f} ms per run "
                   f"(wall time / runs); an empty task costs {r['ray']['dispatch_ms']:.2f} ms on Ray, "
                   f"{r['pool']['dispatch_ms']:.2f} ms on the pool; {r['ray_cpu_s_per_run']:.2f} CPU-s per run "
                   f"on Ray, {r['pool_cpu_s_per_run']:.2f} on the pool")
    ing = r["ingest"]
    for db in ("sqlite", "postgresql"):
        if db in ing:
            d = ing[db]
            typer.echo(f"study ingest {db}: " + (f"not available ({d['error']})" if "error" in d else
                       f"{d['runs_per_s']:.1f} runs/s ({d['samples_per_s']:.0f} samples/s, "
                       f"{ing['samples_per_run']} samples per run)"))


def _study(pg: Optional[str]) -> dict:
    from rollrace.bench.study import bench_study

    return bench_study(pg)


@bench_app.command("study")
def bench_study_cmd(
    pg: Optional[str] = typer.Option("postgresql://postgres@127.0.0.1:5432/test", "--pg",
                                     help="PostgreSQL URL for the ingest figure (skipped if unreachable)."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """A 16-run study sequential, on a process pool of 2 and on local Ray with 2 CPUs; study-run ingest."""
    _starting(as_json, "study: 16 runs sequential, on a process pool and on local Ray")
    r = _study(pg)
    print_json(r) if as_json else _print_study(r)


@bench_app.command("all")
def bench_all(as_json: bool = typer.Option(False, "--json", help="Print JSON.")) -> None:
    """Every benchmark (what `make bench` runs)."""
    from rollrace.bench.raceline import bench_raceline
    from rollrace.cli.progress import Progress

    def guarded(fn):
        # e.g. no cyclonedds, onnxruntime, Chromium, wrk or Ray here: the other numbers still count
        def run():
            try:
                return fn()
            except Exception as exc:  # noqa: BLE001
                return {"error": f"{type(exc).__name__}: {exc}"}
        return run

    stages = [("raceline", lambda: bench_raceline("tracks/l_track.json")),
              ("mpc", lambda: _mpc(Path("tracks/l_track.json"), None, 2)), ("plants", lambda: _plants(None, 1)),
              ("server", _server)]
    stages += [(name, guarded(lambda name=name: _latency(name))) for name in ("stop", "scene", "dds", "micro")]
    stages += [("policy", guarded(_policy)), ("live", guarded(lambda: _live(10.0))), ("control", guarded(_control)),
               ("study", guarded(lambda: _study("postgresql://postgres@127.0.0.1:5432/test")))]
    r = {}
    # plain lines, never the bar: its refresh thread would take CPU from what is being timed
    with Progress("bench", len(stages), "benchmarks", quiet=as_json, tty=False, eta=False) as bar:
        for name, fn in stages:
            bar.note(f"{name} ...")
            r[name] = fn()
            bar.step(f"{name} done" + (" (not measured)" if isinstance(r[name], dict) and "error" in r[name] else ""))
    if as_json:
        print_json(r)
        return
    typer.echo("raceline: " + " ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in r["raceline"].items()))
    _print_mpc(r["mpc"])
    _print_plants(r["plants"])
    _print_server(r["server"])
    for name in ("stop", "scene", "dds", "micro"):
        _print_latency(name, r[name])
    _print_policy(r["policy"])
    _print_live(r["live"])
    _print_control(r["control"])
    _print_study(r["study"])
