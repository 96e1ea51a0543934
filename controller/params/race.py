"""What the paper does not give about the race itself: the offline raceline's settings, and how a
run starts, which laps are timed and how the lap metrics bin."""

from __future__ import annotations

from dataclasses import dataclass

from controller.params.rules import RuleError, at_least_one, choice, positive


@dataclass(frozen=True)
class RacelineParams:
    """Offline minimum-time raceline settings (not in the paper)."""

    ds: float = 0.1  # spatial discretization [m]
    max_iter: int = 500
    tol: float = 1e-6

    def __post_init__(self) -> None:
        positive(self, "ds", "tol")
        at_least_one(self, "max_iter")


@dataclass(frozen=True)
class LapParams:
    """How a run starts, which laps are timed, lap metrics settings."""

    # "flying": on the raceline's first point at its speed, slip and yaw rate (the body as the
    # low level would hold it); "standing": there at rest and level. A real robot always
    # starts where it stands (its plant says so, whatever this is).
    start: str = "flying"
    # An untimed out-lap before the `laps` timed ones: the paper's metrics are taken over the
    # timed laps only, so the start transient (a flying start's first 0.1 s, a standing start's
    # acceleration) never enters a peak or a mean.
    out_lap: bool = False
    ltr_bin_width: float = 0.2  # |a_y| bin width [m/s^2]
    ltr_bin_min_samples: int = 20

    def __post_init__(self) -> None:
        choice(self, "laps", "start")
        if not isinstance(self.out_lap, bool):
            raise RuleError(f"parameter '{{at}}out_lap' must be true or false, got {self.out_lap!r}")
        positive(self, "ltr_bin_width")
        at_least_one(self, "ltr_bin_min_samples")

    @property
    def out_laps(self) -> int:
        return int(self.out_lap)
