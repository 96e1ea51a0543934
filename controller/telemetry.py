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
# Each column's unit as stored: SI, angles in radians (the pages and the live view show degrees).
# "": dimensionless (LTR is a ratio). The CSV export names it in the header
# (server.reports.tables.csv_header); a column not listed here goes out as it is named.
UNITS = {
    "t": "s", "x": "m", "y": "m", "psi": "rad", "psi_dot": "rad/s", "theta": "rad", "theta_dot": "rad/s",
    "v": "m/s", "beta": "rad", "a_y": "m/s^2", "ltr": "", "theta_star": "rad", "progress_m": "m", "cte": "m",
    "a_x_cmd": "m/s^2", "m_psi_cmd": "N m", "m_theta_cmd": "N m", "lean_target": "rad", "solve_ms": "ms",
    "load_fr": "N", "load_fl": "N", "load_rr": "N", "load_rl": "N",
    "a_x_issued": "m/s^2", "m_psi_issued": "N m", "m_theta_issued": "N m",
    "lateness_ms": "ms", "plan_age_ms": "ms",
}
