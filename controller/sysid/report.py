"""What an identification gives a user: the run file of a maneuver, the params TOML of a fit, and
the table of prior, identified and MJCF values with the prediction errors of each."""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import asdict
from typing import Mapping

from controller.jsonsafe import clean
from controller.params import Params, to_dict
from controller.sysid.fit import CHANNELS, FIT_NAMES, FitResult, combinations
from controller.sysid.maneuver import Maneuver

LABELS = {"m": "m [kg]", "i_z": "I_z [kg m^2]", "i_x": "I_x [kg m^2]", "h": "h [m]", "w": "w [m]",
          "l_f": "L_f [m]", "l_r": "L_r [m]", "c_af": "C_af [N/rad]", "c_ar": "C_ar [N/rad]"}
UNITS = {"psi_dot": "rad/s", "beta": "rad", "theta": "rad", "a_y": "m/s^2"}


def maneuver_document(result: Mapping, *, plant: str, params: Params, maneuver: Maneuver, roll: bool) -> dict:
    """A run file (controller.runfile's layout) for a maneuver: no track, no laps."""
    meta = {"label": f"maneuver {maneuver.kind} roll {'ON' if roll else 'OFF'} ({plant})", "track": None,
            "plant": plant, "roll": roll, "seed": maneuver.seed, "clock": "lockstep", "maneuver": asdict(maneuver),
            "params": to_dict(params), "status": result["status"],
            "created_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
    return clean({"meta": meta, "laps": [], "summary": {"status": result["status"]},
                  "samples": dict(result["samples"]), "events": list(result["events"])})


def params_overrides(fit: FitResult) -> dict:
    """The identified model as a --params file's table: all nine fields, the held ones too (a
    prior that is not the paper's table, the MJCF's, must travel with the fitted values)."""
    return {"vehicle": {n: round(float(getattr(fit.vehicle, n)), 6) for n in FIT_NAMES}}


def _num(x, d=3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{d}g}" if abs(x) >= 100 else f"{x:.{d}f}"


def format_fit(fit: FitResult, mjcf: Mapping[str, float] | None = None) -> str:
    """Markdown: per parameter prior, identified, data share, MJCF; then the determined combinations."""
    head = "| parameter | prior | identified | data share | MJCF |"
    lines = [head, "|---|---|---|---|---|"]
    for n in FIT_NAMES:
        prior = getattr(fit.prior, n)
        if n in fit.names:
            share = fit.data_share[n]
            note = (" *" if n in fit.held_by_prior else "") + (" (bound)" if n in fit.at_bound else "")
            ident, sh = _num(getattr(fit.vehicle, n)) + note, f"{share:.2f}"
        else:
            ident, sh = "held", "-"
        mj = (mjcf or {}).get("i_x_floor" if n == "i_x" else n)
        lines.append(f"| {LABELS[n]} | {_num(prior)} | {ident} | {sh} | {_num(mj)} |")
    lines += ["", "| determined combination | prior | identified |", "|---|---|---|"]
    ci, cp = combinations(fit.vehicle), combinations(fit.prior)
    for k in ci:
        lines.append(f"| {k} | {_num(cp[k])} | {_num(ci[k])} |")
    if mjcf and "i_x_floor" in mjcf:
        lines.append(f"\nMJCF I_x is about the floor line, the roll equation's pivot ({mjcf['i_x']:.3f} kg m^2 about the CG).")
    lines.append("\n*: the data determine it only together with others (data share < 0.5): the equations fix the "
                 "combinations below, not every parameter. (bound): the fit stopped at --bound-factor.")
    lines.append(f"\nFit cost {fit.cost_prior:.4g} at the prior -> {fit.cost:.4g} ({fit.nfev} evaluations).")
    return "\n".join(lines)


def format_errors(errors: Mapping[str, Mapping[str, Mapping[float, Mapping[str, float]]]]) -> str:
    """Markdown: RMSE per run, model and horizon of each channel. errors[run][model][horizon][channel]."""
    cols = " | ".join(f"{c} [{UNITS[c]}]" for c in CHANNELS)
    lines = [f"| run | model | horizon [s] | {cols} |", "|---|---|---|" + "---|" * len(CHANNELS)]
    for run, models in errors.items():
        for model, by_h in models.items():
            for h, row in by_h.items():
                lines.append(f"| {run} | {model} | {h:g} | " + " | ".join(_num(row[c], 3) for c in CHANNELS) + " |")
    return "\n".join(lines)
