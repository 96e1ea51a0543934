"""Run control in the live view: start, stop and e-stop, unlocked per browser by the operator token.

`RunControl` holds the actions (each checks the token, then calls the run manager) and builds
each browser's panel (token field, plant, roll ON/OFF, laps, v_max, real time, low level and
policy, Start, Stop, E-stop, a message line). The scene that owns it says which track is shown, which run is
followed, and what to do when a run starts (follow it).
"""

from __future__ import annotations

from typing import Callable

from controller.registry import PLANTS, lowlevel_choices
from controller.run_inputs import RUN_LIMITS, ui_v_max_range
from server.errors import InvalidInput
from server.reports.draw import esc
from server.services.estop import estop_everything
from server.services.operator_token import token_matches
from webui.secret_field import SecretField

# The panel's fields: the run-input limits every entry checks (controller.run_inputs), with the
# first v_max step above v_min (v_min itself is refused), and a short default run.
LAPS_FIELD = {"min": RUN_LIMITS["laps"]["min"], "max": RUN_LIMITS["laps"]["max"], "step": 1, "initial": 3}
V_MAX_FIELD = dict(zip(("min", "max", "step"), ui_v_max_range()))
DEFAULT_POLICY_OPTION = "default"  # the policy dropdown's entry for params.lowlevel.policy "" (the default policy)


class ControlError(Exception):
    """A control request refused (wrong token, nothing to stop...); the message says why."""


class RunControl:
    def __init__(self, manager, operator_token: str | None, default_v_max: float, *,
                 shown_track: Callable[[], int | None], followed_run: Callable[[], int | None],
                 on_started: Callable[[dict], None], token_source: str = "printed on the server's console at start-up",
                 estop_requires_token: bool = False, studies=None):
        self.manager = manager
        self.operator_token = operator_token
        self.estop_requires_token = estop_requires_token  # else E-stop works in a fresh browser
        self.studies = studies  # its estop() stops the studies driving (as POST /api/estop does)
        self.token_source = token_source
        self.default_v_max = default_v_max
        self._shown_track, self._followed_run, self._on_started = shown_track, followed_run, on_started
        self.controls: dict[int, dict] = {}  # client id -> that browser's panel handles
        self.stopped_studies: list[int] = []  # the last e-stop's

    # --- actions ------------------------------------------------------------------------------

    def check_token(self, given: str | None) -> bool:
        return token_matches(given, token=self.operator_token)

    def _require(self, token: str | None) -> None:
        if not self.operator_token:
            raise ControlError("this server has no operator token: control is disabled")
        if not self.check_token(token):
            raise ControlError(f"operator token {'wrong' if token else 'missing'} (it is {self.token_source})")

    def start_run(self, token: str | None, plant: str, roll: bool, laps: int, v_max: float | None = None,
                  realtime: bool = True, track_id: int | None = None, *, lowlevel: str | None = None,
                  policy: str | None = None) -> dict:
        """Start a run on the shown track (RunManager.start); the owner follows it.

        lowlevel, policy: as the API's; the manager checks them with the rest of the request
        (controller.run_build), and a request it refuses is refused here with its words."""
        self._require(token)
        tid = track_id if track_id is not None else self._shown_track()
        if tid is None:
            raise ControlError("no track selected")
        try:
            run = self.manager.start(tid, plant, bool(roll), int(laps), v_max=v_max, realtime=bool(realtime),
                                     lowlevel=lowlevel, policy=policy, notes="started from the live view")
        except InvalidInput as exc:
            raise ControlError(str(exc)) from None
        self._on_started(run)
        return run

    def stop_run(self, token: str | None, run_id: int | None = None) -> dict:
        """Stop the followed run (or `run_id`, or the newest active one)."""
        self._require(token)
        active = self.manager.active_ids()
        followed = self._followed_run()
        rid = run_id if run_id is not None else followed if followed in active else max(active, default=None)
        if rid is None:
            raise ControlError("no live run to stop")
        return self.manager.stop(rid)

    def estop(self, token: str | None) -> list[int]:
        """Every run stopped (the manager signals first, waits for nothing); no token needed
        unless the server was started with ROLLRACE_ESTOP_REQUIRES_TOKEN=1."""
        if self.estop_requires_token:
            self._require(token)
        out = estop_everything(self.manager, self.studies, "the live view")
        self.stopped_studies = out["studies"]
        return out["stopped"]

    # --- the panel ------------------------------------------------------------------------------

    def add_panel(self, client, folder) -> dict:
        """This browser's control panel inside `folder`; locked until its token field holds the token."""
        choices = lowlevel_choices()  # what GET /api/limits serves the dashboard
        with folder:
            g = client.gui
            # masked: the browser holds dots, the token stays here (webui.secret_field)
            token = SecretField(g, "Operator token", "unlocks Start and Stop in this browser (E-stop needs none "
                                                     "unless the server says so)")
            c = {
                "token": token,
                "plant": g.add_dropdown("Plant", list(PLANTS), initial_value="bicycle"),
                "roll": g.add_checkbox("Roll control ON", True),
                "laps": g.add_number("Laps", LAPS_FIELD["initial"], min=LAPS_FIELD["min"], max=LAPS_FIELD["max"],
                                     step=LAPS_FIELD["step"]),
                "v_max": g.add_number("v_max [m/s]", round(self.default_v_max, 2), min=V_MAX_FIELD["min"],
                                      max=V_MAX_FIELD["max"], step=V_MAX_FIELD["step"]),
                "realtime": g.add_checkbox("Real time (wall clock)", True),
                "lowlevel": g.add_dropdown("Low level", choices["lowlevel"]["choices"],
                                           initial_value=choices["lowlevel"]["default"],
                                           hint="mujoco and go2w plants: model-based or the RL policy"),
                "policy": g.add_dropdown("Policy", [DEFAULT_POLICY_OPTION, *choices["policies"]],
                                         initial_value=DEFAULT_POLICY_OPTION, disabled=True,
                                         hint=f"default: {choices['lowlevel']['default_policy'] or 'none shipped'}"),
                "start": g.add_button("Start", disabled=True, color="green", icon=None),
                "stop": g.add_button("Stop", disabled=True),
                "estop": g.add_button("E-stop", disabled=self.estop_requires_token, color="red"),
                "msg": g.add_markdown("_locked: type the operator token_"),
            }
        self.controls[client.client_id] = c

        def on_token(value: str) -> None:
            ok = self.check_token(value)
            for k in ("start", "stop", "estop") if self.estop_requires_token else ("start", "stop"):
                c[k].disabled = not ok
            c["msg"].content = ("unlocked" if ok else "_locked: type the operator token_" if not value
                                else f"**wrong token** (it is {esc(self.token_source)})")

        token.on_change = on_token

        @c["lowlevel"].on_update
        def _(_event) -> None:
            c["policy"].disabled = c["lowlevel"].value != "policy"

        def guarded(action):
            def cb(_event) -> None:
                try:
                    c["msg"].content = esc(action())
                except ControlError as exc:
                    c["msg"].content = f"**refused:** {esc(str(exc))}"
                except Exception as exc:  # noqa: BLE001 - a ServiceError or store error, shown to the operator
                    c["msg"].content = f"**error:** {esc(str(exc))}"
            return cb

        def do_start() -> str:
            kind = c["lowlevel"].value
            policy = c["policy"].value if kind == "policy" and c["policy"].value != DEFAULT_POLICY_OPTION else None
            run = self.start_run(c["token"].value, c["plant"].value, c["roll"].value, int(c["laps"].value),
                                 float(c["v_max"].value), realtime=c["realtime"].value, lowlevel=kind,
                                 policy=policy)
            return f"started run #{run['id']} ({run['plant']}, roll {'ON' if run['roll'] else 'OFF'})"

        def do_stop() -> str:
            run = self.stop_run(c["token"].value)
            return f"run #{run['id']}: {run['status']}"

        def do_estop() -> str:
            ids = self.estop(c["token"].value)
            studies = f"; studies {', '.join('#' + str(i) for i in self.stopped_studies)}" if self.stopped_studies else ""
            return f"e-stop: stopped {', '.join('#' + str(i) for i in ids) or 'nothing (no live run)'}{studies}"

        c["start"].on_click(guarded(do_start))
        c["stop"].on_click(guarded(do_stop))
        c["estop"].on_click(guarded(do_estop))
        return c

    def forget(self, client_id: int) -> None:
        self.controls.pop(client_id, None)
