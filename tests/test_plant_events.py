"""Plant events shared by the legged plants (controller.plants.base.LiftOffWatch)."""

from controller.plants.base import LiftOffWatch


def test_a_wheel_off_the_floor_long_enough_while_moving_is_one_lift_off():
    w = LiftOffWatch(min_load_n=1.0, hold_s=0.02, min_speed=0.3)
    loads = [40.0, 0.5, 40.0, 40.0]  # FL unloaded
    assert w.update(0.00, loads, 1.0) == []
    assert w.update(0.01, loads, 1.0) == []  # not yet held for 20 ms
    ev = w.update(0.02, loads, 1.0)
    assert [(e.kind, e.detail, e.t) for e in ev] == [("lift_off", "FL wheel", 0.02)]
    assert w.update(0.03, loads, 1.0) == []  # once per wheel and episode
    w.update(0.04, [40.0] * 4, 1.0)
    assert w.update(0.10, loads, 1.0) == [] and w.update(0.20, loads, 1.0) == []


def test_standing_still_or_a_brief_unloading_is_not_a_lift_off():
    w = LiftOffWatch(min_load_n=1.0, hold_s=0.02, min_speed=0.3)
    for k in range(10):
        assert w.update(0.01 * k, [0.0, 0.0, 0.0, 0.0], 0.1) == []  # below the speed: being lifted by hand
    w.reset()
    for k in range(10):  # unloaded every other 10 ms: never 20 ms in a row
        assert w.update(0.01 * k, [0.0 if k % 2 else 30.0] * 4, 1.0) == []
    assert w.update(1.0, None, 1.0) == []  # a robot that reports no loads
