"""One process-wide lock for building CasADi expressions.

CasADi's symbolic core (SX/MX node reference counts, derivative construction) is not
thread-safe: two threads building expressions at once crash the process (seen: a segfault
in `jacobian` while the server started two runs). Numerical evaluation of built functions
is safe. Builders (MPC, raceline, baselines) hold this lock; solvers do not need it.
"""

from __future__ import annotations

import threading

BUILD_LOCK = threading.RLock()
