"""rollrace web UI (Viser scene, editor, dashboards): not built yet, see issue 5."""
