"""The telemetry sample's columns: what the loop records at 50 Hz, the store keeps and the
pages, reports and live view read. One list, so a new channel is added in one place."""

from __future__ import annotations

SAMPLE_COLUMNS = (
    "t", "x", "y", "psi", "psi_dot", "theta", "theta_dot", "v", "beta", "a_y", "ltr", "theta_star",
    "progress_m", "cte", "a_x_cmd", "m_psi_cmd", "m_theta_cmd", "lean_target", "solve_ms",
)
WHEEL_COLUMNS = ("load_fr", "load_fl", "load_rr", "load_rl")  # plants that measure wheel loads
# The command as the MPC issued it (its newest plan, before params.plant.latency_s), where the
# *_cmd columns are the command as the low level got it. Run files only (`rollrace run -o`,
# experiments): it is what the paper's delay identification cross-correlates against.
ISSUED_COLUMNS = ("a_x_issued", "m_psi_issued", "m_theta_issued")
