"""One browser's track editor panel (Viser GUI on `client.gui`): its handles and callbacks.

Every control calls an `EditSession` action; results and errors go to the message line
under the control. The operator token field is masked (`webui.secret_field`) and checked
against the server's token as it is typed. Narrow windows (under NARROW_PX) get the small
panel, and the camera is framed so the track lies left of it.
"""

from __future__ import annotations

import logging

from controller.track.geometry import TrackError
from server.errors import ServiceError
from server.reports.draw import SPEED_STOPS, esc, legend_html
from webui.secret_field import SecretField
from webui.track_design import EditorError, slug

log = logging.getLogger("rollrace.webui")

NARROW_PX = 1000  # a window narrower than this gets the small control panel
TOKEN_REFUSAL = "operator token"  # in each refusal of webui.editor.TrackEditor.require_token
NONE = "(none)"


class EditorPanel:
    def __init__(self, session, client):
        self.session, self.client = session, client
        gui = client.gui
        self._labels: dict[str, int] = {}
        self._narrow: bool | None = None
        gui.configure_theme(control_width="medium", show_logo=False, show_share_button=False)
        # Viser pages sit at /viser/editor/: ../../ is the dashboard, ../ the live view
        self.links = gui.add_markdown("**rollrace track editor** · [← dashboard](../../) · [live view](../)  \n"
                                      "<small>click the ground: add a point (into the nearest segment) · "
                                      "drag a point: move it · shift+click a point: delete it</small>")
        with gui.add_folder("Track"):
            self.stored = gui.add_dropdown("Stored tracks", [NONE], initial_value=NONE)
            self.load_btn = gui.add_button("Load selected track")
            self.new_btn = gui.add_button("New (empty)")
            self.name = gui.add_text("Name", session.name)
            self.width = gui.add_slider("Width [m]", min=0.3, max=3.0, step=0.05, initial_value=session.width_m)
            self.append = gui.add_checkbox("Click appends at the end", False,
                                           hint="off: a click goes into the nearest segment of the loop")
            self.delete_btn = gui.add_button("Delete selected point", disabled=True)
            self.selected_md = gui.add_markdown("_no point selected_")
            self.valid_md = gui.add_markdown("")
        with gui.add_folder("Save"):
            self.token = SecretField(gui, "Operator token", "saving and raceline jobs need the operator token",
                                     on_change=self._token_changed)
            self.token_md = gui.add_markdown(self._token_hint(None))
            self.save_btn = gui.add_button("Save to database", color="green")
            self.save_new_btn = gui.add_button("Save as a new track")
            self.save_md = gui.add_markdown("_not saved_")
        with gui.add_folder("Raceline"):
            self.rl_btn = gui.add_button("Compute raceline", disabled=True)
            self.progress = gui.add_progress_bar(0.0, animated=False)
            self.rl_md = gui.add_markdown("_save the track, then compute its raceline_")
            self.legend = gui.add_html(legend_html("raceline speed", SPEED_STOPS, 0.0, 3.0, "m/s"), visible=False)
        with gui.add_folder("Import / export", expand_by_default=False):
            self.json = gui.add_text("Track JSON", "", multiline=True)
            self.import_btn = gui.add_button("Import from the text")
            self.upload = gui.add_upload_button("Import a file", mime_type="application/json")
            self.export_btn = gui.add_button("Export to the text")
            self.download_btn = gui.add_button("Download JSON")
            self.io_md = gui.add_markdown("")
        self.refresh_stored()

        def report(target_md, action):
            def cb(event) -> None:
                try:
                    msg = action(event)
                    if msg:
                        target_md.content = esc(msg)
                except (EditorError, TrackError, ServiceError, ValueError) as exc:
                    target_md.content = f"**{esc(str(exc))}**"
                except Exception as exc:  # noqa: BLE001 - store errors (conflict, unavailable) shown as text
                    log.exception("track editor action failed")
                    target_md.content = f"**error: {esc(str(exc))}**"
            return cb

        s = session
        self.load_btn.on_click(report(self.io_md, lambda e: s.load_track(self._labels[self.stored.value])
                                      if self.stored.value in self._labels else "no stored track selected"))
        self.new_btn.on_click(report(self.io_md, lambda e: s.new()))
        self.delete_btn.on_click(report(self.selected_md, lambda e: s.delete_point(s.selected)
                                        if s.selected is not None else "no point selected"))
        self.save_btn.on_click(report(self.save_md, lambda e: self.saved_msg(s.save())))
        self.save_new_btn.on_click(report(self.save_md, lambda e: self.saved_msg(s.save(as_new=True))))
        self.rl_btn.on_click(report(self.rl_md, lambda e: f"job {s.compute_raceline()} queued"))
        self.import_btn.on_click(report(self.io_md, lambda e: s.import_json(self.json.value)))
        self.export_btn.on_click(report(self.io_md, lambda e: self._export_to_text()))
        self.download_btn.on_click(report(self.io_md, lambda e: self._download()))

        @self.upload.on_upload
        def _(_event) -> None:
            f = self.upload.value
            try:
                self.io_md.content = esc(s.import_json(f.content.decode("utf-8"), default_name=f.name))
            except Exception as exc:  # noqa: BLE001
                self.io_md.content = f"**{esc(str(exc))}**"

        @self.width.on_update
        def _(_event) -> None:
            if abs(float(self.width.value) - s.width_m) > 1e-9:
                s.set_width(float(self.width.value))

        @self.name.on_update
        def _(_event) -> None:
            s.name = self.name.value.strip() or s.name
            self.show_analysis()

        @self.append.on_update
        def _(_event) -> None:
            s.append = bool(self.append.value)

        @client.camera.on_update
        def _(_camera) -> None:
            self._fit_layout()

    # --- layout ---------------------------------------------------------------------------------

    def _fit_layout(self) -> None:
        """Once the browser reports its size: the small panel in a narrow window, and the
        camera on the track, left of the panel."""
        try:
            narrow = self.client.camera.image_width < NARROW_PX
        except Exception:  # noqa: BLE001 - no size yet
            return
        if narrow == self._narrow:
            return
        first, self._narrow = self._narrow is None, narrow
        if narrow:
            self.client.gui.configure_theme(control_width="small", show_logo=False, show_share_button=False)
        if narrow or not first:
            self.session.frame_camera()

    @property
    def narrow(self) -> bool:
        return bool(self._narrow)

    # --- what the session shows -------------------------------------------------------------------

    def _token_hint(self, ok: bool | None) -> str:
        editor = self.session.editor
        if not editor.operator_token:
            return "_this server has no operator token: saving is disabled_"
        where = editor.token_source
        if ok is None:
            return f"<small>the operator token is {esc(where)}</small>"
        if ok:
            return "token accepted"
        return f"**wrong token**: the operator token is {esc(where)}"

    def _token_changed(self, value: str) -> None:
        ok = self.session.editor.check_token(value) if value else None
        self.token_md.content = self._token_hint(ok)
        if ok:
            # A refusal for want of the token is answered now: it must not stay up until the next
            # save, as if the right token had been refused too.
            for md, now in ((self.save_md, "_not saved yet: token accepted, press Save_"),
                            (self.rl_md, "_token accepted: compute the raceline_")):
                if TOKEN_REFUSAL in md.content:
                    md.content = now
        self.show_analysis()

    def show_name(self, name: str) -> None:
        self.name.value = name

    def show_width(self, width: float) -> None:
        if abs(float(self.width.value) - width) > 1e-9:
            self.width.value = min(max(width, 0.3), 3.0)

    def show_selection(self) -> None:
        s = self.session
        k = s.selected
        if k is None or not 0 <= k < len(s.points):
            self.selected_md.content = f"_{len(s.points)} points, none selected_"
            self.delete_btn.disabled = True
        else:
            x, y = s.points[k]
            self.selected_md.content = f"point {k} of {len(s.points)}: ({x:.2f}, {y:.2f}) m"
            self.delete_btn.disabled = False

    def show_analysis(self) -> None:
        """Validity, selection and what may be done now: a raceline only for the track as saved."""
        s = self.session
        a = s.analysis
        self.valid_md.content = ("**valid** · " + esc(a.message.removeprefix("valid: ")) if a.ok
                                 else "**not valid:** " + esc(a.message))
        self.show_selection()
        saved = s.track_id is not None and not s.dirty
        self.rl_btn.disabled = s.editor.jobs is None or not a.ok or not saved

    def show_saved(self, row: dict) -> None:
        self.save_md.content = esc(self.saved_msg(row))
        self.refresh_stored()
        self.select_stored(row["id"])
        self.show_analysis()
        if self.rl_btn.disabled is False:
            self.rl_md.content = "_saved: compute its raceline_"

    def saved_msg(self, row: dict) -> str:
        if row.get("parent_id") is not None and row.get("new_version"):
            return (f"saved as a new version, '{row['name']}' (#{row['id']}): track #{row['parent_id']} has runs, "
                    "which keep the geometry they ran on")
        return f"saved as '{row['name']}' (#{row['id']})"

    def show_progress(self, percent: float | None, animated: bool, message: str | None = None) -> None:
        if percent is not None:
            self.progress.value = percent
        self.progress.animated = animated
        if message is not None:
            self.rl_md.content = esc(message)

    def show_rl_message(self, text: str, markdown: bool = False, bold: bool = False) -> None:
        body = text if markdown else esc(text)
        self.rl_md.content = f"**{body}**" if bold else body

    def show_legend(self, html: str | None) -> None:
        if html is not None:
            self.legend.content = html
        self.legend.visible = html is not None

    def refresh_stored(self) -> None:
        rows = self.session.editor.reads.list_tracks()
        self._labels = {f"{r['name']} (#{r['id']})": r["id"] for r in rows}
        opts = list(self._labels) or [NONE]
        value = self.stored.value if self.stored.value in opts else opts[0]
        self.stored.options = opts
        self.stored.value = value

    def select_stored(self, track_id: int) -> None:
        label = next((lbl for lbl, tid in self._labels.items() if tid == track_id), None)
        if label is None:
            self.refresh_stored()
            label = next((lbl for lbl, tid in self._labels.items() if tid == track_id), None)
        if label is not None:
            self.stored.value = label

    def _export_to_text(self) -> str:
        self.json.value = self.session.export_json()
        return "exported to the text area"

    def _download(self) -> str:
        name = slug(self.session.name)
        self.client.send_file_download(f"{name}.json", self.session.export_json().encode("utf-8"))
        return f"sent {name}.json"
