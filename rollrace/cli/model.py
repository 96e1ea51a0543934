"""`rollrace model export|info`: write our Go2-W MJCF, summarize ours or any Go2-W MJCF."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from rollrace.cli.common import fail, print_json

JsonOpt = Annotated[bool, typer.Option("--json", help="Machine-readable output.")]
ParamsOpt = Annotated[Optional[Path], typer.Option("--params", help="TOML/JSON parameter overrides (the go2w table).")]


def _go2w_params(params_file: Path | None):
    from controller.params import ParamsError, load_params

    try:
        return load_params(params_file).go2w
    except ParamsError as exc:
        fail(str(exc))


def export(output: Annotated[Path, typer.Option("-o", "--output", help="MJCF file to write.")],
           scene: Annotated[bool, typer.Option("--scene/--no-scene", help="Include a flat floor and a light.")] = False,
           params_file: ParamsOpt = None) -> None:
    """Write our Go2-W model (MJCF, primitives only, Unitree SDK names) to OUTPUT."""
    from controller.robot.go2w_model import ModelError, load_model, write_model

    p = _go2w_params(params_file)
    try:
        load_model(None, p)  # refuse to write a model that does not compile
        write_model(output, p, scene=scene)
    except ModelError as exc:
        fail(str(exc))
    except OSError as exc:
        fail(f"cannot write {output}: {exc.strerror}")
    typer.echo(f"wrote {output} ({'scene with floor and light' if scene else 'robot only'})")


def info(path: Annotated[Optional[Path], typer.Argument(
            help="An MJCF file (e.g. ../shared/models/unitree_go2w/scene_flat.xml); default: ours.")] = None,
         params_file: ParamsOpt = None, json: JsonOpt = False) -> None:
    """Mass, the 16 SDK actuators with their torque limits, and the standing height at the stance."""
    from controller.robot import go2w_model as g
    from controller.robot.stance import standing_height

    p = _go2w_params(params_file)
    try:
        model = g.load_model(path, p)
        act = g.actuator_ids(model)
        g.joint_qpos_ids(model)
        g.free_joint_qpos_id(model)
        g.wheel_geom_ids(model)
    except g.ModelError as exc:
        fail(str(exc))
    height = standing_height(model, stance=p.stance)
    doc = {
        "model": str(path) if path is not None else "rollrace Go2-W (generated)",
        "mass_kg": g.total_mass(model),
        "nq": int(model.nq), "nv": int(model.nv), "nu": int(model.nu),
        "actuators": [
            {"name": name, "ctrl_min": float(model.actuator_ctrlrange[a, 0]), "ctrl_max": float(model.actuator_ctrlrange[a, 1]),
             "limited": bool(model.actuator_ctrllimited[a])}
            for name, a in zip(g.ACTUATOR_NAMES, act)
        ],
        "stance": list(p.stance),
        "standing_height_m": height,
    }
    if json:
        print_json(doc)
        return
    typer.echo(f"{doc['model']}: mass {doc['mass_kg']:.3f} kg, nq {model.nq}, nv {model.nv}, nu {model.nu}")
    for a in doc["actuators"]:
        lim = f"[{a['ctrl_min']:+.2f}, {a['ctrl_max']:+.2f}] N m" if a["limited"] else "unlimited"
        typer.echo(f"  {a['name']:<9} {lim}")
    stance = ", ".join(f"{q:g}" for q in p.stance)
    if height is None:
        typer.echo(f"standing height at stance ({stance}): n/a (not on all four wheels; no floor?)")
    else:
        typer.echo(f"standing height at stance ({stance}): {height:.3f} m")


def register(app: typer.Typer) -> None:
    sub = typer.Typer(help="Our Go2-W MuJoCo model: export and inspect.", no_args_is_help=True)
    sub.command("export")(export)
    sub.command("info")(info)
    app.add_typer(sub, name="model")
