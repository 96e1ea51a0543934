"""Errors the services raise; the API maps `status_code` to the HTTP response."""

from __future__ import annotations


class ServiceError(Exception):
    """A request the service cannot carry out; `message` is one line for the user."""

    status_code = 400

    def __init__(self, message: str, status_code: int | None = None):
        super().__init__(message)
        self.message = message
        if status_code is not None:
            self.status_code = status_code

    def __str__(self) -> str:
        return self.message


class NotFound(ServiceError):
    status_code = 404


class InvalidInput(ServiceError):
    status_code = 422


class Conflict(ServiceError):
    status_code = 409
