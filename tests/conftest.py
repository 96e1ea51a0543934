import math

import numpy as np
import pytest

from controller.reference import RacelineReference


def circle_reference(radius=1.2, speed=1.2, n=400) -> RacelineReference:
    """A counter-clockwise circle driven at constant speed, starting at the origin heading +x."""
    length = 2 * math.pi * radius
    s = np.linspace(0, length, n, endpoint=False)
    th = s / radius
    return RacelineReference(s, radius * np.sin(th), radius * (1 - np.cos(th)), th, np.full(n, speed),
                             s / speed, length, length / speed)


@pytest.fixture(scope="session")
def circle_ref():
    return circle_reference()


@pytest.fixture(scope="session")
def l_track():
    from controller.track import load_track

    return load_track("tracks/l_track.json")


@pytest.fixture(scope="session")
def l_raceline(l_track, tmp_path_factory):
    from controller.params import Params
    from controller.raceline_io import cached_raceline

    return cached_raceline(l_track, Params(), cache_dir=tmp_path_factory.mktemp("racelines"))
