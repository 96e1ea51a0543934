"""Seeds that mean something: a study whose seeds would drive identical runs is refused.

A run's seed draws only the noise its parameters ask for (`controller.registry.SEEDED_PARAMS`:
the motion-capture noise on every plant, the delivered command's on the bicycle), and all of it
is 0 by default. A spec with several seeds where that noise is 0 at every point would run each
point several times over to the same result (its heatmap rows all equal), so it is one
StudyError line that says which parameters would make the seeds matter.
"""

from __future__ import annotations

from typing import Any, Iterable

from controller.registry import SEEDED_PARAMS
from controller.study.spec import StudyError

# What the refusal suggests: 1 mm (and 1 mrad), the jitter our pose estimator assumes of the
# motion capture (controller.link.estimator.EstimatorParams.sigma_pos_m); OptiTrack's own figure
# is sub-millimetre (controller.params.limits, plant.mocap_noise_std).
SUGGESTED = "plant.mocap_noise_std = 0.001"


def _value(params: dict[str, Any], path: str) -> float:
    node: Any = params
    for part in path.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    return float(node) if isinstance(node, (int, float)) and not isinstance(node, bool) else 0.0


def seeds_vary(points: Iterable[Any]) -> bool:
    """Whether a seed changes anything at some point: a parameter it draws from is non-zero there.
    `points`: objects with `plant` and `params` (controller.params.to_dict), as study points."""
    return any(_value(pt.params, path) > 0 for pt in points for path in SEEDED_PARAMS.get(pt.plant, ()))


def check_seeds_vary(seeds: tuple[int, ...], plants: tuple[str, ...], points: list[Any]) -> None:
    """StudyError (one line) for more than one seed where no point has noise for them to draw."""
    if len(seeds) <= 1 or seeds_vary(points):
        return
    users: dict[str, list[str]] = {}
    for plant in plants:
        for path in SEEDED_PARAMS.get(plant, ()):
            users.setdefault(path, []).append(plant)
    which = ", ".join(f"{path} ({', '.join(names)})" for path, names in users.items()) or "none on these plants"
    raise StudyError(
        f"{len(seeds)} seeds would drive {len(seeds)} identical runs per point: the noise a seed draws is 0 at "
        f"every point ({which}); set one above 0 in [params] or as an axis (e.g. {SUGGESTED}, 1 mm of "
        f"motion-capture jitter), or give one seed")
