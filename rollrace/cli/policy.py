"""`rollrace policy`: train the RL low level, export a checkpoint, evaluate a policy."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from controller.jsonsafe import clean
from rollrace.cli.common import fail, print_json

policy_app = typer.Typer(
    help="The paper's RL low level: train (behaviour cloning + PPO), export to ONNX, evaluate it.",
    no_args_is_help=True,
)


def register(app: typer.Typer) -> None:
    app.add_typer(policy_app, name="policy")


def _params(params_file: Optional[Path]):
    from controller.params import ParamsError, load_params

    try:
        return load_params(params_file)
    except ParamsError as exc:
        fail(str(exc))


@policy_app.command("train")
def train_cmd(
    config: str = typer.Argument(..., help="Train config TOML (tables env, bc, ppo; controller/rl/train_config.py), "
                                           "or a shipped config's name: 'default' (DAgger then PPO) or 'finetune' (PPO from go2w_rl)."),
    out: Path = typer.Option(..., "--out", "-o", help="Run folder: checkpoints, metrics.csv, tensorboard logs, "
                                                      "curve.png, policy.onnx + policy.toml, meta.json."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its newest checkpoint "
                                                        "(same config; bc.iterations and ppo.max_iterations may grow)."),
    device: Optional[str] = typer.Option(None, "--device", help="cpu or cuda for the networks (default: the config's)."),
    params_file: Optional[Path] = typer.Option(None, "--params", help="TOML/JSON parameter overrides (robot, rewards...)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
) -> None:
    """Clone the model-based low level (DAgger), fine-tune with PPO (rsl-rl), export the policy.

    The default config took 10 minutes on 2 (shared) CPU cores; budget 25.
    rsl-rl's console log goes to OUT/rsl_rl.log, its tensorboard files to
    OUT/ppo."""
    from dataclasses import replace

    from controller.params import ParamsError
    from controller.rl.train_config import resolve_train_config

    if device is not None and device not in ("cpu", "cuda"):
        fail(f"--device must be cpu or cuda, got {device!r}")
    params = _params(params_file)
    try:
        cfg = resolve_train_config(config)
        if device is not None:
            cfg = replace(cfg, device=device)
        from controller.rl.train import train

        meta = train(cfg, out, resume=resume, progress=not quiet, params=params)
    except ParamsError as exc:
        fail(str(exc))
    typer.echo(f"trained in {meta['wall_s'] / 60:.1f} min, {meta['env_steps']} env steps; policy: {out / 'policy.onnx'}")


@policy_app.command("dagger")
def dagger_cmd(
    out: Path = typer.Option(..., "--out", "-o", help="Folder: policy.onnx + policy.toml, rounds.json, dagger.toml, curve.png."),
    track: Path = typer.Option(Path("tracks/l_track.json"), "--track", "-t", help="Track the laps are driven on."),
    iterations: int = typer.Option(12, "--iterations", help="Rounds after the teacher's own laps (beta decays to 0)."),
    beta_start: float = typer.Option(0.7, "--beta-start", help="Teacher share of the first policy round."),
    beta_decay: float = typer.Option(0.75, "--beta-decay", help="Teacher share factor per round."),
    candidates: int = typer.Option(4, "--candidates", help="The last rounds' policies driven alone; the best is kept."),
    laps: int = typer.Option(2, "--laps", help="Laps per run; each round drives roll ON and OFF at every v_max."),
    v_max: str = typer.Option("3.0", "--v-max", help="Speed limits of the rounds' runs in m/s, comma separated."),
    starts: str = typer.Option("flying,standing", "--starts", help="Starts of the rounds' runs, comma separated: flying, standing "
                                                          "(every v_max from each)."),
    epochs: int = typer.Option(40, "--epochs", help="Fit epochs per round."),
    robot_model: Optional[Path] = typer.Option(None, "--robot-model", help="Go2-W MJCF (default: ours)."),
    params_file: Optional[Path] = typer.Option(None, "--params", help="TOML/JSON parameter overrides."),
    seed: int = typer.Option(0, "--seed", help="Seed of the runs and the fit."),
) -> None:
    """Closed-loop DAgger on MPC laps (MuJoCo): the policy learns the model-based low level.

    The policy learns the model-based low level's targets on the states of real
    laps, roll ON and OFF (controller/rl/loop_dagger.py). About 20 s of driving
    and up to a minute of fitting per round on 2 CPU cores with the defaults
    (9 min in all).
    """
    import time

    import tomli_w

    from controller.params import ParamsError, with_v_max
    from controller.policy.spec import default_spec
    from controller.raceline.cache import cached_raceline
    from controller.raceline.solve import RacelineError
    from controller.rl.loop_dagger import LoopDaggerConfig, export_loop_policy, loop_dagger, pick_best, plot_rounds
    from controller.robot.go2w_model import ModelError
    from rollrace.cli.setup import load_track_checked

    params = _params(params_file)
    try:
        speeds = tuple(float(x) for x in v_max.split(","))
    except ValueError:
        fail(f"--v-max must be numbers separated by commas, got {v_max!r}")
    try:
        cfg = LoopDaggerConfig(iterations=iterations, laps=laps, v_max=speeds, epochs=epochs, seed=seed,
                               starts=tuple(x.strip() for x in starts.split(",") if x.strip()),
                               beta_start=beta_start, beta_decay=beta_decay, candidates=candidates)
        for v in speeds:
            with_v_max(params, v)
    except ParamsError as exc:
        fail(str(exc))
    if robot_model is not None and not robot_model.is_file():
        fail(f"robot model not found: {robot_model}")
    trk = load_track_checked(track, params)
    racelines: dict[float, object] = {}

    def raceline_for(v: float):
        if v not in racelines:
            racelines[v] = cached_raceline(trk, with_v_max(params, v))
        return racelines[v]

    t0 = time.perf_counter()
    try:
        for v in speeds:
            raceline_for(v)
        spec = default_spec(params)
        import copy

        model = str(robot_model) if robot_model else None
        kept: dict[int, object] = {}

        def keep(k, actor, _res):
            if k > cfg.iterations - cfg.candidates:
                kept[k] = copy.deepcopy(actor)
                export_loop_policy(actor, spec, out / "rounds" / f"{k}" / "policy.onnx")

        _, rounds = loop_dagger(trk, raceline_for, params, spec, cfg, log=typer.echo, model_path=model, on_round=keep)
        best, scores = pick_best(trk, raceline_for, params, spec, cfg, kept, log=typer.echo, model_path=model)
    except (ParamsError, RacelineError, ModelError) as exc:
        fail(str(exc))
    out.mkdir(parents=True, exist_ok=True)
    path = export_loop_policy(kept[best], spec, out / "policy.onnx")
    plot_rounds(rounds, out / "curve.png")
    wall = time.perf_counter() - t0
    samples = sum(r.samples for r in rounds)
    (out / "rounds.json").write_text(json.dumps(clean({"wall_s": wall, "samples": samples, "selected_round": best,
                                                        "candidates": scores,
                                                        "rounds": [r.__dict__ for r in rounds]}), indent=2))
    (out / "dagger.toml").write_text("# rollrace policy dagger (controller/rl/loop_dagger.py)\n" + tomli_w.dumps(
        {"track": str(track), "iterations": iterations, "laps": laps, "v_max": list(speeds),
         "starts": list(cfg.starts), "epochs": epochs,
         "beta_start": beta_start, "beta_decay": beta_decay, "candidates": candidates, "seed": seed}))
    typer.echo(f"{len(rounds)} rounds, {samples} samples (50 Hz steps) in {wall / 60:.1f} min; "
               f"policy of round {best}: {path}")


@policy_app.command("delivery")
def delivery_cmd(
    runs: list[Path] = typer.Argument(..., help="Run files (rollrace run -o, experiment paper-table -o)."),
    params_file: Optional[Path] = typer.Option(None, "--params", help="TOML/JSON parameter overrides (the model)."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Delivered vs commanded a_x, M_psi and M_theta over each run's laps: delay and gain.

    The paper's identification (sec. MPC Gain Tuning): the delay by
    cross-correlation, the gain through the origin, per run. rollrace identify
    adds confidence intervals."""
    from controller.sysid.delivery import delivery_of_samples
    from rollrace.cli.identify import run_samples

    params = _params(params_file)
    rows = {}
    for path in runs:
        samples = run_samples(path)
        rows[str(path)] = delivery_of_samples(samples, params)
    if as_json:
        print_json(clean(rows))
        return
    paper = params.delivery
    typer.echo("| run | a_x gain / delay | M_psi gain / delay | M_theta gain / delay |\n|---|---|---|---|")
    for name, r in rows.items():
        cells = [f"{r[k]['gain']:.2f} / {r[k]['delay_s']:.2f} s" if r[k]["gain"] == r[k]["gain"] else "-"
                 for k in ("a_x", "m_psi", "m_theta")]
        typer.echo(f"| {name} | " + " | ".join(cells) + " |")
    typer.echo(f"| paper (hardware) | {paper.a_x:.2f} | {paper.m_psi:.2f} | {paper.m_theta:.2f} |")


@policy_app.command("export")
def export_cmd(
    checkpoint: Path = typer.Argument(..., help="A training checkpoint: OUT/ppo/model_<it>.pt (rsl-rl) or OUT/bc.pt."),
    out: Path = typer.Option(..., "--out", "-o", help="The ONNX file to write (its spec, .toml, goes beside it)."),
) -> None:
    """Export a checkpoint's actor to ONNX with its policy spec (from the run folder, else ours)."""
    from controller.params import ParamsError

    if out.suffix.lower() != ".onnx":
        fail(f"--out must name an .onnx file, got {out}")
    try:
        from controller.rl.actor import export_checkpoint

        path = export_checkpoint(checkpoint, out)
    except ParamsError as exc:
        fail(str(exc))
    typer.echo(f"wrote {path} and {path.with_suffix('.toml')}")


@policy_app.command("eval")
def eval_cmd(
    policy: str = typer.Argument("go2w_rl", help="A shipped policy's name (controller/policy/shipped/) or a policy file."),
    lowlevel: str = typer.Option("model", "--lowlevel", help="Baseline beside the policy: model (the model-based "
                                                             "low level) or none."),
    plant: str = typer.Option("mujoco", "--plant", help="Plant of the sweep: mujoco (the joint-level simulator)."),
    speeds: Optional[str] = typer.Option(None, "--speeds", help="Start speeds in m/s, comma separated (default 0.75,1.5,2.25)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Folder for eval.md and eval.json."),
    params_file: Optional[Path] = typer.Option(None, "--params", help="TOML/JSON parameter overrides."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of the markdown table."),
) -> None:
    """Step sweep of each input while driving: delay, delivery gain and RMSE vs the paper's gains."""
    from dataclasses import replace

    from controller.params import ParamsError
    from controller.rl.evaluate import SweepConfig, evaluate, markdown_table
    from controller.policy.files import check_policy_file, resolve_policy
    from controller.robot.go2w_model import ModelError

    if lowlevel not in ("model", "none"):
        fail(f"--lowlevel must be model or none, got {lowlevel!r}")
    if plant != "mujoco":
        fail(f"--plant {plant!r}: the sweep runs on the joint-level simulator only (use mujoco)")
    sweep = SweepConfig()
    if speeds is not None:
        try:
            values = tuple(float(s) for s in speeds.split(","))
        except ValueError:
            fail(f"--speeds must be numbers separated by commas, got {speeds!r}")
        if not values or any(not v > 0 for v in values):
            fail(f"--speeds must be positive, got {speeds!r}")
        sweep = replace(sweep, speeds=values)
    params = _params(params_file)
    try:
        path = resolve_policy(policy)
        check_policy_file(path)
        result = evaluate(path, params, sweep, baseline=lowlevel)
    except (ParamsError, ModelError) as exc:
        fail(str(exc))
    table = markdown_table(result)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "eval.md").write_text(f"# Delivered command of {path}\n\n" + table)
        (out / "eval.json").write_text(json.dumps(clean(result), indent=2, allow_nan=False))
    print_json(clean(result)) if as_json else typer.echo(table)
