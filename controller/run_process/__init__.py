"""controller.run_process: one run (plant, MPC, low level, loop) in its own OS process.

`RunSpec` is the run as plain, picklable data; `run_process(spec, conn, stop, estop)` is the
process's entry: it builds the plant and the MPC, drives `controller.loop.run_laps`, and sends
what happens to the supervisor over `conn` (see `run.py` for the messages). `LapBuffer` slices
the telemetry into laps (each lap's row and samples go out together, the moment it completes).
Nothing here knows about the server: the supervisor (server.services) is a layer up.
"""

from controller.run_process.book import LapBuffer
from controller.run_process.run import MESSAGE_TYPES, Outbox, RunSpec, process_main, run_process

__all__ = ["LapBuffer", "MESSAGE_TYPES", "Outbox", "RunSpec", "process_main", "run_process"]
