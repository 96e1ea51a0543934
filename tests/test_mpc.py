"""The MPC: the paper's cost terms, bounds, agreement with IPOPT, failure handling, worker."""

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

from controller.model import discrete_step
from controller.mpc.solver import MPC
from controller.mpc.baseline import IpoptMPC
from controller.mpc.problem import StageTerm, stage_cost_terms, stage_residuals, stage_terms
from controller.mpc.worker import MPCWorker, Plan, SolverCrashed
from controller.params import Params, StageWeights, with_overrides
from controller.mpc.reference import RacelineReference

P = Params()


@pytest.fixture(scope="module")
def mpc_on():
    return MPC(P, roll=True)


@pytest.fixture(scope="module")
def mpc_off():
    return MPC(P, roll=False)


def test_the_eight_stage_terms_in_the_papers_order():
    terms = stage_terms(P.mpc, P.vehicle)
    assert list(terms) == ["psi", "v", "p", "beta", "psi_dot", "tb", "theta_star", "theta"]
    assert list(terms) == [f.name for f in dataclasses.fields(StageWeights)]
    assert all(isinstance(t, StageTerm) for t in terms.values())
    assert {k: t.weight for k, t in terms.items()} == dataclasses.asdict(P.mpc.weights)
    heavier = with_overrides(P, {"mpc": {"weights": {"tb": 1.0}}})
    assert stage_terms(heavier.mpc, heavier.vehicle)["tb"].weight == 1.0


def _paper_residuals(z, zd, mpc, g, two_sided=True):
    """Eq. (stagecost) written out by hand: sqrt(w_j) * the residuals whose squares make row j."""
    x, y, psi, psi_dot, theta, _, v, beta = z
    xd, yd, psid, vd = zd
    w, s = mpc.weights, mpc.soft
    pos = lambda r: max(0.0, r)  # noqa: E731
    e = -math.sin(psid) * (x - xd) + math.cos(psid) * (y - yd)
    rows = [
        (w.psi, [math.sqrt(2.0) * math.sin(0.5 * (psi - psid))]),  # 1 - cos = 2 sin^2(d/2)
        (w.v, [v - vd]),
        (w.p, [x - xd, y - yd]),
        (w.beta, [pos(beta - s.beta_max), pos(-beta - s.beta_max)]),
        (w.psi_dot, [pos(psi_dot - s.psi_dot_max), pos(-psi_dot - s.psi_dot_max)]),
        (w.tb, [pos(e), pos(-e)] if two_sided else [pos(e)]),
        (w.theta_star, [v * psi_dot + g * theta]),
        (w.theta, [pos(theta - s.theta_max), pos(-theta - s.theta_max)]),
    ]
    return np.array([math.sqrt(wj) * r for wj, rs in rows for r in rs])


@pytest.mark.parametrize("one_sided", [False, True], ids=["tb_two_sided", "tb_one_sided"])
def test_stage_residuals_are_the_papers_formula_in_order(one_sided):
    """Same residuals, same order, same sqrt(w) scaling: the Gauss-Newton QP (and its cached C
    code) depends on all three."""
    p = with_overrides(P, {"mpc": {"tb_one_sided": one_sided}})
    z, zd = ca.SX.sym("z", 8), ca.SX.sym("zd", 4)
    f = ca.Function("r", [z, zd], [stage_residuals(z, zd, p.mpc, p.vehicle)])
    rng = np.random.default_rng(0)
    for _ in range(200):
        zi, zdi = rng.normal(size=8) * [2, 2, 3, 2, 1, 1, 2, 0.6], rng.normal(size=4) * [2, 2, 3, 2]
        want = _paper_residuals(zi, zdi, p.mpc, p.vehicle.g, two_sided=not one_sided)
        got = np.asarray(f(zi, zdi)).ravel()
        assert got.shape == want.shape
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12)
        terms = {k: float(v) for k, v in stage_cost_terms(ca.DM(zi), ca.DM(zdi), p.mpc, p.vehicle).items()}
        assert sum(terms.values()) == pytest.approx(float(np.sum(want**2)), rel=1e-12)


def test_stage_cost_terms_against_hand_values():
    z = ca.DM([0.3, 0.4, 0.2, 1.2, 0.6, 0.0, 2.0, -0.35])  # x y psi psi_dot theta theta_dot v beta
    zd = ca.DM([0.0, 0.0, 0.1, 1.5])  # x_d y_d psi_d v_d
    t = {k: float(v) for k, v in stage_cost_terms(z, zd, P.mpc, P.vehicle).items()}
    e_lat = -math.sin(0.1) * 0.3 + math.cos(0.1) * 0.4
    assert t["psi"] == pytest.approx(300 * (1 - math.cos(0.1)))
    assert t["v"] == pytest.approx(40 * 0.5**2)
    assert t["p"] == pytest.approx(2000 * (0.3**2 + 0.4**2))
    assert t["beta"] == pytest.approx(200 * 0.05**2)  # -beta - 0.3 = 0.05
    assert t["psi_dot"] == pytest.approx(2000 * (1.2 - math.pi / 3) ** 2)
    assert t["tb"] == pytest.approx(16000 * e_lat**2)
    assert t["theta_star"] == pytest.approx(50 * (2.0 * 1.2 + 9.81 * 0.6) ** 2)
    assert t["theta"] == pytest.approx(5000 * 0.1**2)
    # inside the soft thresholds the bound terms vanish
    z2 = ca.DM([0, 0, 0.1, 0.5, 0.1, 0, 1.5, 0.1])
    t2 = {k: float(v) for k, v in stage_cost_terms(z2, zd, P.mpc, P.vehicle).items()}
    assert t2["beta"] == t2["psi_dot"] == t2["theta"] == t2["tb"] == 0.0


def _closed_loop(solver, ref, steps, z0=None):
    z = np.array([0, 0.05, 0, 0, 0, 0, 1.0, 0]) if z0 is None else z0
    u_prev, s_hint, sols = np.zeros(3), None, []
    for _ in range(steps):
        s_hint, _ = ref.nearest(z[0], z[1], s_hint)
        sol = solver.solve(z, ref.horizon(s_hint, P.mpc.n, P.mpc.dt), u_prev)
        sols.append((z.copy(), sol))
        u_prev = sol.u0
        z = discrete_step(z, sol.u0, P.vehicle, P.mpc.dt)
    return z, sols


def test_mpc_agrees_with_ipopt_on_the_same_problem(mpc_on, circle_ref):
    mpc_on.reset()
    _, sols = _closed_loop(mpc_on, circle_ref, 15)
    z, u_prev = sols[-1][0], sols[-2][1].u0
    ref = circle_ref.horizon(circle_ref.nearest(z[0], z[1])[0], P.mpc.n, P.mpc.dt)
    for _ in range(4):  # iterate our SQP to convergence on this one problem
        a = mpc_on.solve(z, ref, u_prev, shift=False)
    b = IpoptMPC(P, roll=True).solve(z, ref, u_prev)
    assert a.ok and b.ok
    assert a.cost == pytest.approx(b.cost, rel=1e-3)
    assert np.allclose(a.u0, b.u0, atol=1e-2 * np.maximum(1.0, np.abs(b.u0)))
    assert np.allclose(a.Z, b.Z, atol=1e-3)


def test_closed_loop_tracks_the_circle_and_leans_to_theta_star(mpc_on, circle_ref):
    mpc_on.reset()
    z, sols = _closed_loop(mpc_on, circle_ref, 60)
    _, e = circle_ref.nearest(z[0], z[1])
    assert abs(e) < 0.03
    assert z[6] == pytest.approx(1.2, abs=0.05)
    theta_star = -math.atan(z[6] * z[3] / 9.81)
    assert z[4] == pytest.approx(theta_star, abs=0.02)
    assert all(s.ok for _, s in sols)


def test_bounds_hold_over_the_horizon(mpc_on, circle_ref):
    mpc_on.reset()
    # start slow and far off: pushes a_x and M_theta to their bounds
    z0 = np.array([0, -0.3, 0.5, 0, 0, 0, 0.4, 0])
    _, sols = _closed_loop(mpc_on, circle_ref, 10, z0)
    b = P.mpc.bounds
    for _, s in sols:
        assert np.all(s.U[:, 0] >= b.a_x_min - 1e-6) and np.all(s.U[:, 0] <= b.a_x_max + 1e-6)
        assert np.all(np.abs(s.U[:, 2]) <= b.m_theta_max + 1e-6)
        assert np.all(s.Z[1:, 6] >= b.v_min - 1e-3) and np.all(s.Z[1:, 6] <= b.v_max + 1e-3)
    assert max(s.U[0, 0] for _, s in sols) == pytest.approx(b.a_x_max, abs=1e-3)


def test_roll_off_fixes_m_theta_to_zero(mpc_off, circle_ref):
    mpc_off.reset()
    _, sols = _closed_loop(mpc_off, circle_ref, 10)
    assert all(s.ok for _, s in sols)
    assert max(np.abs(s.U[:, 2]).max() for _, s in sols) < 1e-8


def test_a_broken_state_fails_without_raising_and_keeps_the_last_plan(mpc_on, circle_ref):
    mpc_on.reset()
    _, sols = _closed_loop(mpc_on, circle_ref, 3)
    good = mpc_on._w.copy()
    bad = mpc_on.solve(np.full(8, np.nan), circle_ref.horizon(0.0, P.mpc.n, P.mpc.dt))
    assert not bad.ok
    assert np.array_equal(mpc_on._w, good)  # warm start not poisoned


def test_worker_publishes_last_valid_plan_and_counts_failures(circle_ref):
    mpc = MPC(P, roll=True)
    ref0 = circle_ref.horizon(0.0, P.mpc.n, P.mpc.dt)
    z = np.array([0, 0, 0, 1.0, -0.12, 0, 1.2, 0])
    with MPCWorker(mpc, deadline_s=0.1) as worker:
        seq = worker.submit(0.0, z, ref0, np.zeros(3))
        assert worker.wait(seq, timeout=30)
        first = worker.latest()
        assert first is not None and first.seq == seq
        seq2 = worker.submit(0.1, np.full(8, np.nan), ref0, np.zeros(3))
        assert worker.wait(seq2, timeout=30)
        assert worker.latest() is first  # the failed solve did not replace the plan
        assert worker.stats.failures == 1 and worker.stats.solves == 2
    # after a failure the publisher walks along the old plan: u_{k+1|k-1}
    u, z_next = first.command_at(0.1, 0.1)
    assert np.array_equal(u, first.U[1]) and np.array_equal(z_next, first.Z[2])
    assert np.array_equal(first.command_at(99.0, 0.1)[0], first.U[-1])


class _RaisingMPC:
    def __init__(self, exc):
        self.exc = exc

    def solve(self, *args):
        raise self.exc


def test_a_crashed_worker_thread_raises_on_wait_and_on_latest(circle_ref):
    ref0 = circle_ref.horizon(0.0, P.mpc.n, P.mpc.dt)
    with MPCWorker(_RaisingMPC(ZeroDivisionError("float division by zero\nsecond line")), 0.1) as worker:
        assert worker.latest() is None  # nothing solved yet, nothing wrong yet
        seq = worker.submit(0.0, np.zeros(8), ref0, np.zeros(3))
        with pytest.raises(SolverCrashed, match=r"^MPC thread crashed: ZeroDivisionError: float division by zero$"):
            worker.wait(seq, timeout=10)
        # the realtime loop never waits: latest() must say it too, every time it is asked
        for _ in range(2):
            with pytest.raises(SolverCrashed) as info:
                worker.latest()
        assert isinstance(info.value.__cause__, ZeroDivisionError)


def test_plan_indexing_uses_the_time_of_the_state():
    plan = Plan(t=1.0, U=np.arange(9.0).reshape(3, 3), Z=np.zeros((4, 8)), solve_ms=1.0, seq=1)
    assert plan.command_at(1.0, 0.1)[0][0] == 0.0
    assert plan.command_at(1.15, 0.1)[0][0] == 3.0
    assert plan.command_at(0.5, 0.1)[0][0] == 0.0


def test_plan_state_at_interpolates_between_the_nodes_and_holds_the_ends():
    Z = np.outer(np.arange(4.0), np.ones(8)) * np.arange(1.0, 9.0)  # node j: j * (1..8)
    plan = Plan(t=1.0, U=np.zeros((3, 3)), Z=Z, solve_ms=1.0, seq=1)
    assert np.allclose(plan.state_at(1.0, 0.1), Z[0])
    assert np.allclose(plan.state_at(1.125, 0.1), 1.25 * np.arange(1.0, 9.0))
    assert np.allclose(plan.state_at(1.3, 0.1), Z[3])
    assert np.allclose(plan.state_at(9.0, 0.1), Z[3]) and np.allclose(plan.state_at(0.0, 0.1), Z[0])


def test_mpcs_and_racelines_can_be_built_from_several_threads_at_once(l_track):
    """CasADi's symbolic core is not thread-safe; the server builds in worker threads."""
    import threading

    from controller.raceline.solve import optimize_raceline

    errors, built = [], []

    def build(kind):
        try:
            built.append(MPC(P, roll=kind == "on", compile=False) if kind != "rl" else optimize_raceline(l_track, P))
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=build, args=(k,)) for k in ("on", "off", "rl", "on")]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert not errors and len(built) == 4


def test_a_standing_start_is_solvable_and_accelerates_at_the_limit(l_raceline):
    """From rest the paper's v >= v_min at i >= 1 is unreachable; the eased bound keeps the QP
    feasible and the plan climbs to v_min as fast as a_x_max allows."""
    ref = RacelineReference.from_raceline(l_raceline)
    mpc = MPC(P, roll=True)
    z = np.array([l_raceline.x[0], l_raceline.y[0], l_raceline.psi[0], 0, 0, 0, 0.0, 0])
    sol = mpc.solve(z, ref.horizon(0.0, P.mpc.n, P.mpc.dt), np.zeros(3))
    assert sol.ok, sol.status
    assert sol.U[0, 0] == pytest.approx(P.mpc.bounds.a_x_max)
    assert np.all(sol.Z[1:, 6] >= np.minimum(P.mpc.bounds.v_min, 0.9 * 2.0 * 0.1 * np.arange(1, P.mpc.n + 1)) - 1e-6)
