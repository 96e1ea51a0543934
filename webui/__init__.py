"""rollrace web UI: dashboard pages, the Viser live view and track editor, and the relay that
serves Viser under /viser/. It uses the server's services, never its database."""
