"""A masked text field for the operator token in Viser's GUI, and where the token comes from.

Viser 1.1's text input has no password type, and a server-level GUI value is broadcast to
every browser. So the token field is always per client (`client.gui`), the browser only ever
holds dots, and the typed text is kept here, server-side: each update the browser sends is
read as "the dots it kept + what was typed" and the field is set back to dots.
"""

from __future__ import annotations

import threading
from typing import Callable

from server.settings import Settings

DOT = "\u2022"
TOKEN_ENV = "ROLLRACE_OPERATOR_TOKEN"  # server.settings: env_prefix "ROLLRACE_" + operator_token


def token_source(settings: Settings) -> str:
    """Where the operator finds the token: the environment variable when it was set, else the
    line the server printed at start-up (server.app makes one up then)."""
    if settings.operator_token:
        return f"set by the {TOKEN_ENV} environment variable"
    return "printed on the server's console at start-up"


def unmask(held: str, shown: str) -> str:
    """The secret after the browser sent `shown` for a field that showed dots for `held`: its
    leading dots stand for the first characters of `held`, the rest was typed (or pasted)."""
    keep = len(shown) - len(shown.lstrip(DOT))
    return held[:min(keep, len(held))] + shown[keep:].replace(DOT, "")


class SecretField:
    """A per-client text input showing dots; `value` is the secret. on_change(value) after each edit."""

    def __init__(self, gui, label: str, hint: str, on_change: Callable[[str], None] | None = None):
        self._lock = threading.RLock()  # setting the handle's value calls on_update back, in this thread
        self.value = ""
        self.on_change = on_change
        self.handle = gui.add_text(label, "", hint=hint)

        @self.handle.on_update
        def _(_event) -> None:
            with self._lock:
                shown = self.handle.value
                if shown == DOT * len(self.value):
                    return  # our own echo
                self.value = unmask(self.value, shown)
                self.handle.value = DOT * len(self.value)
                value = self.value
            if self.on_change is not None:
                self.on_change(value)

    def set(self, value: str) -> None:
        """Set the secret from the server side (scripts, tests)."""
        with self._lock:
            self.value = value
            self.handle.value = DOT * len(value)
        if self.on_change is not None:
            self.on_change(value)
