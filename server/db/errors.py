"""Store errors, one line each; the API layer maps them to HTTP statuses."""


class StoreError(Exception):
    """A request the store refuses (bad input, 400/422) or a database failure."""


class NotFound(StoreError):
    """No such track, raceline or run (404)."""


class StoreConflict(StoreError):
    """The request conflicts with stored state (409): duplicate name, track in use, ..."""


class StoreUnavailable(StoreError):
    """The database cannot be reached or failed (503)."""
