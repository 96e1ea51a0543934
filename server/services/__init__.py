"""Services: the logic behind the API (routers stay thin). See run_manager.py and jobs.py."""

from server.errors import Conflict, InvalidInput, NotFound, ServiceError
from server.services.jobs import JobManager
from server.services.live import LiveHub, Subscription
from server.services.racelines import Racelines
from server.services.run_manager import RunManager

__all__ = ["Conflict", "InvalidInput", "JobManager", "LiveHub", "NotFound", "Racelines", "RunManager",
           "ServiceError", "Subscription"]
