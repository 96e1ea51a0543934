"""The server's errors, one hierarchy for the store and the services: each carries one line
for the user and the HTTP status the API answers with."""

from __future__ import annotations


class ServiceError(Exception):
    """A request the server cannot carry out; `message` is one line for the user; `retry_after`:
    seconds after which asking again may succeed (the Retry-After header), None when it won't."""

    status_code = 400

    def __init__(self, message: str, status_code: int | None = None, retry_after: int | None = None):
        super().__init__(message)
        self.message = message
        self.retry_after = retry_after
        if status_code is not None:
            self.status_code = status_code

    def __str__(self) -> str:
        return self.message


class InvalidInput(ServiceError):
    """Bad input: a track, run request or parameter the server refuses (422)."""

    status_code = 422


class NotFound(ServiceError):
    """No such track, raceline, run or job (404)."""

    status_code = 404


class Conflict(ServiceError):
    """The request conflicts with stored state (409): duplicate name, track in use, ..."""

    status_code = 409


class Unavailable(ServiceError):
    """The database cannot be reached or failed (503)."""

    status_code = 503


class TooBusy(ServiceError):
    """The server has as much queued work as it takes (429): try again later (`retry_after`
    seconds: the Retry-After header)."""

    status_code = 429

    def __init__(self, message: str, retry_after: int | None = None):
        super().__init__(message, retry_after=retry_after)


class FailureLog:
    """A loop's repeating failure logged once per change of state, not once per turn: the
    first failure of a kind as one line (with its traceback only when it is not a
    ServiceError, i.e. a bug rather than a database away), then nothing while the same one
    repeats; when another comes, or the loop recovers, one line with the count. A PostgreSQL
    outage wrote the live scene's traceback 20 times a second (8 MB in 45 s) before this."""

    def __init__(self, log, what: str):
        self.log, self.what = log, what
        self.current: str | None = None  # "Type: first line" of the failure going on, or None
        self.count = 0  # how many times in a row

    @staticmethod
    def _key(exc: BaseException) -> str:
        text = str(exc).strip()
        return f"{type(exc).__name__}: {text.splitlines()[0] if text else ''}".rstrip(": ")

    def failed(self, exc: BaseException) -> None:
        key = self._key(exc)
        if key == self.current:
            self.count += 1
            return
        self._close("then failed otherwise")
        self.current, self.count = key, 1
        if isinstance(exc, ServiceError):
            self.log.warning("%s failed: %s", self.what, key)
        else:
            self.log.error("%s failed: %s", self.what, key, exc_info=exc)

    def ok(self) -> None:
        self._close("recovered")

    def _close(self, how: str) -> None:
        if self.current is not None:
            self.log.warning("%s %s after %d failure%s in a row (%s)", self.what, how, self.count,
                             "" if self.count == 1 else "s", self.current)
        self.current, self.count = None, 0
