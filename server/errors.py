"""The server's errors, one hierarchy for the store and the services: each carries one line
for the user and the HTTP status the API answers with."""

from __future__ import annotations


class ServiceError(Exception):
    """A request the server cannot carry out; `message` is one line for the user."""

    status_code = 400

    def __init__(self, message: str, status_code: int | None = None):
        super().__init__(message)
        self.message = message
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
    """The server has as much queued work as it takes (429): try again later."""

    status_code = 429
