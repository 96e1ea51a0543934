"""POST /api/studies with the server's default launcher (the driver process on Ray), for
tests/test_studies_api.py: run inside a network namespace that has nothing but loopback (the
test starts it with `unshare -n`), where the driver's local Ray may listen.

    python tests/study_api_ray.py WORKDIR REPORT.json

Serves the API (TestClient) on a SQLite file in WORKDIR with `StudyLauncher(..., "ray",
num_cpus=2)`, posts a 2-point study (bicycle, 1 lap, v_max x 2) and follows it to its end;
what it saw goes to REPORT.json.
"""

from __future__ import annotations

import json
import os
import sys
import time
import traceback
from pathlib import Path


def main(work: Path, report: Path) -> None:
    os.environ.update(RAY_AUTH_MODE="disabled", RAY_USAGE_STATS_ENABLED="0")
    from fastapi.testclient import TestClient

    from rollrace.study_launcher import StudyLauncher
    from server.app import create_api
    from server.settings import Settings

    settings = Settings(database_url=f"sqlite:///{work / 'api.db'}", operator_token="t", data_dir=str(work / "data"))
    launcher = StudyLauncher(settings.database_url, settings.data_dir, "ray", num_cpus=2)
    spec = {"name": "on-ray", "track": "L-track", "roll": ["on"], "laps": 1, "axes": {"mpc.bounds.v_max": [2.5, 3.0]}}
    out: dict = {}
    with TestClient(create_api(settings, study_launcher=launcher)) as c:
        r = c.post("/api/studies", json=spec, headers={"Authorization": "Bearer t"})
        out["post"] = [r.status_code, r.json()]
        sid = r.json().get("id")
        t0 = time.monotonic()
        while sid and time.monotonic() - t0 < 240:
            st = c.get(f"/api/studies/{sid}").json()
            if st["status"] != "running" and not st["driver"]["alive"]:
                break
            time.sleep(0.5)
        out["study"] = c.get(f"/api/studies/{sid}").json() if sid else None
    log = work / "data" / "studies" / "logs"
    out["log"] = "".join(p.read_text()[-3000:] for p in log.glob("*.log")) if log.exists() else ""
    report.write_text(json.dumps(out))


if __name__ == "__main__":
    work, report = Path(sys.argv[1]), Path(sys.argv[2])
    try:
        main(work, report)
    except BaseException:  # noqa: BLE001 - the test reads the report, whatever happened
        report.write_text(json.dumps({"error": traceback.format_exc()[-3000:]}))
        raise
