"""The Foxglove layout for rollrace's MCAP files and live stream, built with foxglove-sdk's layout
types (foxglove.layouts) and shipped as foxglove_layout.json beside this module.

The 3D view follows the robot's heading frame (track, raceline, driven path, robot, MPC horizon);
plots of speed, both LTRs, roll against theta*, a_y, the commands and the MPC solve time, and the
laps. The shipped file is this function's output (tests/test_mcap_export.py holds them equal);
after changing the layout, `python -m server.reports.foxglove_layout` writes the file again.
"""

from __future__ import annotations

import json
from pathlib import Path

from server.reports import foxglove_msgs as fx

LAYOUT_FILE = Path(__file__).with_name("foxglove_layout.json")

# (panel title, ((message path, legend label), ...)); colours as the reports draw them
PLOTS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    ("speed v [m/s]", (("/vehicle.v", "v"),)),
    ("LTR [-]", (("/ltr.telemetry", "telemetry"), ("/ltr.formula", "formula"), ("/ltr.contact", "contact"))),
    ("roll [deg]", (("/vehicle.roll_deg", "roll theta"), ("/vehicle.theta_star_deg", "theta*"))),
    ("a_y [m/s^2]", (("/vehicle.a_y", "a_y"),)),
    ("commands", (("/command.a_x", "a_x [m/s^2]"), ("/command.m_psi", "M_psi [N m]"),
                  ("/command.m_theta", "M_theta [N m]"))),
    ("MPC solve [ms]", (("/mpc.solve_ms", "solve time"),)),
)


def layout():
    """The layout as a foxglove.layouts.Layout."""
    import foxglove.layouts as fl

    scene_topics = (fx.TRACK_TOPIC, fx.ROBOT_TOPIC, fx.HORIZON_TOPIC)
    three_d = fl.ThreeDeePanel(title="track and robot", config=fl.ThreeDeeConfig(
        follow_tf="heading", follow_mode="follow-position",
        topics={t: fl.BaseRendererSceneUpdateTopicSettings(visible=True) for t in scene_topics}))
    plots = [fl.SplitItem(proportion=1, content=fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=path, label=label, enabled=True) for path, label in series])))
        for title, series in PLOTS]
    laps = fl.RawMessagesPanel(title="laps", config=fl.RawMessagesConfig(topic_path=fx.LAPS_TOPIC))
    left = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=4, content=three_d), fl.SplitItem(proportion=1, content=laps)])
    right = fl.SplitContainer(direction="column", items=plots)
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=left), fl.SplitItem(proportion=2, content=right)]))


def layout_text() -> str:
    """The layout's JSON, as the shipped file has it (indented, one trailing newline)."""
    return json.dumps(json.loads(layout().to_json()), indent=2) + "\n"


def shipped_layout() -> bytes:
    """The shipped layout file's bytes."""
    return LAYOUT_FILE.read_bytes()


if __name__ == "__main__":
    LAYOUT_FILE.write_text(layout_text())
    print(f"wrote {LAYOUT_FILE}")
