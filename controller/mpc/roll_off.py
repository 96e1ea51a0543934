"""The roll-OFF MPC: the paper's baseline, and a fair one.

paper: the paper's own (M_theta bounded to 0, every cost as roll ON has it). Its theta* term
w_theta* (v psi_dot + g theta)^2 asks the body to lean to the LTR-zero angle; with the roll
unactuated the MPC cannot lean, so the term is a penalty on lateral acceleration (the body's
theta hardly moves) that roll ON cancels by leaning: part of roll ON's gain is that cost,
not the lean.

fair: roll OFF without the terms that only mean something with an actuated roll, and with the
job the theta* term did for it done by a term that means the same for both: a soft bound on
the model's |LTR| (eq. ltr of the predicted state, mpc.ltr_bound) at the weight of the
theta bound. Without any bound the MuJoCo robot, cornering at up to 4.7 m/s^2, lifted wheels
and stalled (3 of 10 laps). FAIR_LTR_MAX = 0.5 is half of wheel lift-off: the MPC's LTR uses
the paper's table (2h/w 1.45), the Go2-W's own geometry gives ~1.78, and corners are
transients. The theta soft bound stays (the body does not lean, it never binds). Roll ON
keeps the paper's costs; the LTR bound is inert there while the body leans (its LTR stays ~0
up to a_y = g tan(theta_max)), so the fair pair differs only in the lean.
"""

from __future__ import annotations

from controller.params import Params, ParamsError, with_overrides

BASELINES = ("paper", "fair")
FAIR_LTR_MAX = 0.5


def roll_off_params(params: Params, baseline: str) -> Params:
    """The parameters the roll-OFF run of `baseline` drives with (roll ON always takes `params`)."""
    if baseline not in BASELINES:
        raise ParamsError(f"baseline must be one of {', '.join(BASELINES)}, got {baseline!r}")
    if baseline == "paper":
        return params
    ltr_max = params.mpc.ltr_bound.ltr_max or FAIR_LTR_MAX  # a bound set in the params file wins
    return with_overrides(params, {"mpc": {"weights": {"theta_star": 0.0}, "ltr_bound": {"ltr_max": ltr_max}}})
