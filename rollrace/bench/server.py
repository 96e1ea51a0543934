"""Server benchmarks: read latency under concurrent clients, and telemetry ingest.

`bench_laps_latency` starts a real `rollrace serve` process on a temporary SQLite database,
drives one run so there are laps to read, then lets 50 clients hammer
GET /api/runs/{id}/laps; GET /api/health is measured the same way in the same run as the
baseline (same server, no database work beyond a ping).
"""

from __future__ import annotations

import asyncio
import tempfile
import time

import httpx
import numpy as np

from rollrace.bench.process import free_port, kill, start_server

TOKEN = "bench-token"


async def _hammer(url: str, clients: int, per_client: int) -> np.ndarray:
    lat: list[float] = []
    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
    async with httpx.AsyncClient(timeout=30, limits=limits) as http:
        async def one_client():
            for _ in range(per_client):
                t0 = time.perf_counter()
                r = await http.get(url)
                lat.append(time.perf_counter() - t0)
                r.raise_for_status()
        await asyncio.gather(*(one_client() for _ in range(clients)))
    return np.asarray(lat) * 1e3


def _stats(ms: np.ndarray) -> dict:
    return {"p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max()), "requests": int(ms.size)}


def bench_laps_latency(clients: int = 50, per_client: int = 20, laps: int = 10) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        port = free_port()
        base = f"http://127.0.0.1:{port}"
        proc = start_server(f"sqlite:///{tmp}/bench.db", port, TOKEN)
        try:
            tid = httpx.get(f"{base}/api/tracks").json()[0]["id"]
            rid = httpx.post(f"{base}/api/runs", json={"track_id": tid, "laps": laps},
                             headers={"Authorization": f"Bearer {TOKEN}"}, timeout=60).json()["id"]
            while httpx.get(f"{base}/api/runs/{rid}").json()["status"] in ("queued", "running"):
                time.sleep(0.2)
            laps_ms = asyncio.run(_hammer(f"{base}/api/runs/{rid}/laps", clients, per_client))
            health_ms = asyncio.run(_hammer(f"{base}/api/health", clients, per_client))
        finally:
            kill(proc)
    out = {"clients": clients, "laps": _stats(laps_ms), "health_baseline": _stats(health_ms)}
    out["p99_vs_health"] = out["laps"]["p99_ms"] / out["health_baseline"]["p99_ms"]
    return out


def bench_ingest_all(postgres_url: str | None, n_samples: int = 20000) -> dict:
    """Samples/s into SQLite and (when one answers) PostgreSQL, and the ratio between them."""
    from rollrace.bench.ingest import bench_ingest

    out = {"sqlite_samples_per_s": bench_ingest(None, n_samples)}
    if postgres_url:
        try:
            out["postgresql_samples_per_s"] = bench_ingest(postgres_url, n_samples)
            out["postgresql_vs_sqlite"] = out["postgresql_samples_per_s"] / out["sqlite_samples_per_s"]
        except Exception as exc:  # noqa: BLE001 - a missing server is a note, not a failure
            out["postgresql_error"] = str(exc).splitlines()[0]
    out["realtime_50hz_factor_sqlite"] = out["sqlite_samples_per_s"] / 50.0
    return out
