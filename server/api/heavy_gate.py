"""Raw ASGI middleware: a heavy request (a report, a comparison, a delivery or a lap comparison
not in the read cache, a study's Parquet file) that finds every worker place taken is answered
429 here, before routing.

Under a storm of heavy requests most are refused; refusing each through the router cost ~1-2 ms
of the event loop, and 40 clients retrying at once kept the loop busy enough to delay
/api/health and the e-stop by a hundred milliseconds. Here a refusal costs a regex and one
response. The route refuses too (server.services.heavy.HeavyWork.run), for what gets past.

While the run manager's store probe says the database is away (PostgreSQL down), heavy requests
are answered 503 with Retry-After here as well: each would only fail in a worker a moment later,
and 40 clients retrying those failures as fast as they came back kept the event loop as busy as
the storm above did (/api/health p99 ~150-190 ms with PostgreSQL stopped).

A refusal is answered after REFUSAL_HOLD_S, not at once: the hold is a sleeping coroutine (no
CPU), and a client that retries without waiting for its Retry-After (40 `wrk` connections: 4400
refusals a second, the whole event loop) can then ask at most 1 / REFUSAL_HOLD_S times a
second per connection, so the loop stays free for the e-stop and /api/health. A user who asks
for a report while the workers are full waits a quarter second longer to hear so."""

from __future__ import annotations

import asyncio
import re

from server.api.deps import error_response
from server.errors import Unavailable
from server.services.heavy import RETRY_AFTER_S

REFUSAL_HOLD_S = 0.25
HEAVY_PATHS = re.compile(r"/api/(runs/\d+/(report\.\w+|delivery)|compare(/report\.\w+|/laps)?"
                         r"|studies/\d+/results\.parquet)")


class HeavyGate:
    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http" and scope["method"] == "GET" and HEAVY_PATHS.fullmatch(scope["path"]):
            state = getattr(getattr(scope.get("app"), "state", None), "rollrace", None)
            heavy = getattr(state, "heavy", None)
            refusal = None
            if heavy is not None and heavy.full():
                refusal = heavy.busy()
            else:
                manager = getattr(state, "manager", None)
                away = manager.database_away() if manager is not None else None
                refusal = database_away(away) if away is not None else None
            if refusal is not None:
                await asyncio.sleep(REFUSAL_HOLD_S)
                await error_response(refusal)(scope, receive, send)
                return
        await self.app(scope, receive, send)


def database_away(why: str) -> Unavailable:
    return Unavailable(f"the database is unavailable ({why}): reports, comparisons and deliveries are "
                       f"served again when it is back; try again in a few seconds", retry_after=RETRY_AFTER_S)
