"""The paper's delivery identification (sec. MPC Gain Tuning) on a run's own telemetry
(controller.sysid.delivery.delivery_of_samples): delay by cross-correlation, gain through the origin."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.model import V, discrete_step
from controller.params import Params
from controller.sysid.delivery import (COMMAND_COLUMNS, STATE_COLUMNS, delivery_of_samples, undelivered_inputs,
                                       why_not_identifiable)

P = Params()


def _commands(n: int, dt: float) -> np.ndarray:
    """Random commands held 0.3 s each (seeded). Smooth sinusoids would not do: their broad
    autocorrelation lets the lag's argmax slide by steps. Each level change costs the gain a
    half-step edge (a sample is the mean of the two commands around it): at 0.3 s ~3 %."""
    rng = np.random.default_rng(3)
    hold = int(round(0.3 / dt))
    levels = rng.uniform(-1.0, 1.0, size=(n // hold + 1, 3)) * [0.4, 8.0, 6.0]
    return np.repeat(levels, hold, axis=0)[:n]


def _papers_model_run(gains, delay_steps: int, n: int) -> dict[str, np.ndarray]:
    """Telemetry (50 Hz, as the loop records it) of the paper's own model driven by a scaled,
    delayed copy of the commands."""
    dt = 1.0 / P.rates.policy_hz
    cmds = _commands(n, dt)
    z = np.zeros(8)
    z[V] = 2.0
    zs = [z]
    for k in range(n - 1):
        applied = np.asarray(gains) * (cmds[k - delay_steps] if k >= delay_steps else np.zeros(3))
        zs.append(np.asarray(discrete_step(zs[-1], applied, P.vehicle, dt, P.mpc.scheme), dtype=float))
    zs = np.array(zs)
    return {"t": np.arange(n) * dt, **{c: zs[:, i] for i, c in enumerate(STATE_COLUMNS)},
            **{c: cmds[:, i] for i, c in enumerate(COMMAND_COLUMNS)}}


@pytest.mark.parametrize("gains,delay_steps", [((0.95, 0.76, 1.05), 3), ((0.6, 1.2, 0.8), 6)])
def test_delay_and_gain_are_recovered_from_a_run_of_the_papers_model(gains, delay_steps):
    """The paper's own model driven by a scaled, delayed copy of the command, recorded at 50 Hz as
    the loop records it: the identification gives the delay and the gains back."""
    dt, n = 1.0 / P.rates.policy_hz, 1500
    samples = _papers_model_run(gains, delay_steps, n)
    assert samples["v"].min() > P.mpc.bounds.v_min  # every sample counts
    got = delivery_of_samples(samples, P)
    for name, g in zip(("a_x", "m_psi", "m_theta"), gains):
        # a sample is the motion over [t_k-1, t_k+1]: half a step after the command it holds
        assert got[name]["delay_s"] == pytest.approx((delay_steps + 0.5) * dt, abs=0.5 * dt + 1e-9), (name, got[name])
        assert got[name]["gain"] == pytest.approx(g, rel=0.06), (name, got[name])
        assert got[name]["identifiable"] and got[name]["why_not"] is None and got[name]["explained"] > 0.9
    # roll OFF: no M_theta commanded, nothing to fit
    samples["m_theta_cmd"] = np.zeros(n)
    off = delivery_of_samples(samples, P)["m_theta"]
    assert math.isnan(off["gain"]) and not off["identifiable"] and "never commanded" in off["why_not"]


def test_a_gain_the_run_cannot_identify_says_why():
    """Issue 23: a bicycle run's panel showed M_theta gain -0.34 (95 % -0.60 to -0.00) beside the
    paper's 1.05 with no word on why. The rule names the reason, plant first."""
    roll_free = undelivered_inputs("bicycle", "suspension")
    assert set(roll_free) == {"m_theta"} and "no roll joint" in roll_free["m_theta"]
    assert undelivered_inputs("bicycle", None) == roll_free  # suspension is the default roll model
    assert set(undelivered_inputs("fourwheel", "suspension")) == {"m_theta"}
    assert undelivered_inputs("bicycle", "paper") == {} and undelivered_inputs("mujoco", "suspension") == {}
    good = {"gain": 0.97, "gain_ci": [0.93, 1.01], "explained": 0.95}
    assert why_not_identifiable(good) is None
    assert why_not_identifiable(good, roll_free["m_theta"]) == roll_free["m_theta"]  # the plant's reason wins
    # the issue's numbers: an interval wider than the gain
    seen = why_not_identifiable({"gain": -0.34, "gain_ci": [-0.60, -0.004], "explained": 0.3})
    assert seen is not None and "wider than the gain -0.34" in seen and "-0.60 to -0.00" in seen
    assert "holds 0" in why_not_identifiable({"gain": 0.2, "gain_ci": [-0.1, 0.5], "explained": 0.5})
    weak = why_not_identifiable({"gain": 0.9, "gain_ci": [0.85, 0.95], "explained": 0.04})
    assert "too little excitation" in weak and "4 %" in weak
    assert "never commanded" in why_not_identifiable({"gain": math.nan})
    assert why_not_identifiable({"gain": 0.9, "explained": 0.5}) is None  # no interval asked for: not judged on one


def test_the_delivery_command_reads_run_files(tmp_path):
    import json

    from typer.testing import CliRunner

    from rollrace.cli import app

    dt, n = 1.0 / P.rates.policy_hz, 600
    cmds = _commands(n, dt)
    z = np.zeros(8)
    z[V] = 2.0
    zs = [z]
    for k in range(n - 1):
        applied = 0.8 * (cmds[k - 2] if k >= 2 else np.zeros(3))
        zs.append(np.asarray(discrete_step(zs[-1], applied, P.vehicle, dt, P.mpc.scheme), dtype=float))
    zs = np.array(zs)
    samples = {"t": (np.arange(n) * dt).tolist(), **{c: zs[:, i].tolist() for i, c in enumerate(STATE_COLUMNS)},
               **{c: cmds[:, i].tolist() for i, c in enumerate(COMMAND_COLUMNS)}}
    run = tmp_path / "run.json"
    run.write_text(json.dumps({"samples": samples}))
    out = CliRunner().invoke(app, ["policy", "delivery", str(run), "--json"])
    assert out.exit_code == 0, out.output
    got = json.loads(out.output)[str(run)]
    assert all(got[k]["gain"] == pytest.approx(0.8, rel=0.06) for k in ("a_x", "m_psi", "m_theta")), got
    (tmp_path / "bad.json").write_text("{}")
    bad = CliRunner().invoke(app, ["policy", "delivery", str(tmp_path / "bad.json")])
    assert bad.exit_code == 2 and "not a run file" in bad.output and "Traceback" not in bad.output


def test_the_bootstrap_intervals_hold_the_true_delay_and_gain():
    dt, delay_steps, gains = 1.0 / P.rates.policy_hz, 4, (0.95, 0.76, 1.05)
    got = delivery_of_samples(_papers_model_run(gains, delay_steps, 1500), P, resamples=300)
    for name, g in zip(("a_x", "m_psi", "m_theta"), gains):
        lo, hi = got[name]["gain_ci"]
        assert lo <= got[name]["gain"] <= hi and 0 < hi - lo < 0.1 * g, (name, got[name])
        assert abs(0.5 * (lo + hi) - g) < 0.06 * g, (name, got[name])  # the half-step edge bias, as above
        dlo, dhi = got[name]["delay_ci_s"]
        assert dlo <= (delay_steps + 0.5) * dt + 0.5 * dt + 1e-9 and dhi >= (delay_steps + 0.5) * dt - 0.5 * dt - 1e-9


def test_identify_gives_back_the_bicycle_plants_delivery_gains(l_track, l_raceline, tmp_path):
    """The bicycle plant with the paper's roll equation scales the command by params.delivery
    (0.95 / 0.76 / 1.05); `rollrace identify` on its run file recovers them within 5 %."""
    import json

    from typer.testing import CliRunner

    from controller.loop import run_laps
    from controller.plants.bicycle import BicyclePlant
    from controller.runfile import run_document, write_run
    from rollrace.cli import app

    res = run_laps(l_track, l_raceline, BicyclePlant(P, roll_model="paper"), P, roll=True, laps=2)
    doc = run_document(res, track=l_track, raceline=l_raceline, plant="bicycle", roll=True, seed=0, params=P,
                       clock="lockstep", roll_model="paper")
    path = tmp_path / "run.json"
    write_run(doc, path)
    out = CliRunner().invoke(app, ["identify", str(path), "--json", "--resamples", "100"])
    assert out.exit_code == 0, out.output
    got = json.loads(out.output)[str(path)]
    for name in ("a_x", "m_psi", "m_theta"):
        assert got[name]["gain"] == pytest.approx(getattr(P.delivery, name), rel=0.05), (name, got[name])
        assert got[name]["gain_ci"][0] <= got[name]["gain"] <= got[name]["gain_ci"][1]
        assert got[name]["identifiable"], (name, got[name])  # the paper's roll equation delivers M_theta
    assert got["command"] == "received"
    table = CliRunner().invoke(app, ["identify", str(path), "--resamples", "20"])
    assert table.exit_code == 0 and "| M_theta |" in table.output and "gain 95 %" in table.output
    assert "not identifiable" not in table.output
    # the same run file said to come from the suspension-roll bicycle: M_theta is named as not identifiable
    doc["meta"]["roll_model"] = "suspension"
    write_run(doc, path)
    susp = CliRunner().invoke(app, ["identify", str(path), "--resamples", "20"])
    assert susp.exit_code == 0 and "M_theta is not identifiable from this run: the bicycle plant has no roll joint" \
        in susp.output, susp.output
    doc["meta"]["roll_model"] = "paper"
    write_run(doc, path)
    # The MPC's command as issued (before the 50 ms latency) is in the run file too; against it the
    # delay is no shorter, and no longer than the latency: the time-indexed plan absorbs the rest.
    from controller.telemetry import ISSUED_COLUMNS

    assert all(len(doc["samples"][c]) == len(doc["samples"]["t"]) for c in ISSUED_COLUMNS)
    iss = CliRunner().invoke(app, ["identify", str(path), "--json", "--resamples", "0", "--command", "issued"])
    assert iss.exit_code == 0, iss.output
    issued = json.loads(iss.output)[str(path)]
    assert issued["command"] == "issued"
    for name in ("a_x", "m_psi", "m_theta"):
        assert got[name]["delay_s"] <= issued[name]["delay_s"] <= P.plant.latency_s + 1e-9, (name, issued[name])
    bad = CliRunner().invoke(app, ["identify", str(tmp_path / "missing.json")])
    assert bad.exit_code == 2 and "not a run file" in bad.output and "Traceback" not in bad.output
