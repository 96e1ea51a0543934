"""The PPO actor (rsl-rl's MLPModel): built from a train config, rebuilt from a checkpoint,
started from a policy file, exported to ONNX with its spec."""

from __future__ import annotations

import re
from pathlib import Path

import torch
from tensordict import TensorDict

from controller.params import Params, ParamsError
from controller.policy.spec import default_spec, load_spec
from controller.rl.train_config import TrainConfig, load_train_config, rsl_rl_cfg


def build_actor(obs: TensorDict, config: TrainConfig, num_actions: int):
    """rsl-rl's actor exactly as the PPO runner builds it from rsl_rl_cfg(config)."""
    from rsl_rl.models import MLPModel
    from rsl_rl.utils import resolve_class

    cfg = rsl_rl_cfg(config)
    cls, kw = resolve_class(cfg["actor"])
    assert cls is MLPModel
    return MLPModel(obs, {"actor": cfg["obs_groups"]["actor"], "critic": cfg["obs_groups"]["critic"]}, "actor",
                    num_actions, **kw)


def actor_from_state_dict(state: dict, activation: str = "elu", obs_normalization: bool | None = None):
    """An rsl-rl MLPModel actor rebuilt from its state dict alone (widths from the weights), for
    exporting a checkpoint without its run folder."""
    from rsl_rl.models import MLPModel

    layers = sorted({int(m.group(1)) for k in state if (m := re.fullmatch(r"mlp\.(\d+)\.weight", k))})
    if not layers:
        raise ParamsError("the checkpoint holds no actor MLP (no mlp.<i>.weight)")
    widths = [int(state[f"mlp.{i}.weight"].shape[0]) for i in layers]
    n_in = int(state[f"mlp.{layers[0]}.weight"].shape[1])
    norm = any(k.startswith("obs_normalizer.") for k in state) if obs_normalization is None else obs_normalization
    obs = TensorDict({"obs": torch.zeros(1, n_in)}, batch_size=[1])
    dist = {"class_name": "GaussianDistribution", "init_std": 1.0, "std_type": "scalar"} if "distribution.std_param" in state else None
    actor = MLPModel(obs, {"actor": ["obs"]}, "actor", widths[-1], hidden_dims=widths[:-1], activation=activation,
                     obs_normalization=norm, distribution_cfg=dist)
    try:
        actor.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise ParamsError(f"the checkpoint's actor does not load: {str(exc).splitlines()[0]}") from None
    return actor


def actor_from_policy(config: TrainConfig, obs: TensorDict, num_actions: int, spec) -> dict:
    """The state dict of the run's actor (build_actor) holding config.init_policy's weights."""
    from controller.policy.export import read_onnx_mlp
    from controller.policy.files import resolve_policy
    from controller.policy.spec import spec_for_policy

    path = resolve_policy(config.init_policy)
    if path.suffix.lower() != ".onnx":
        raise ParamsError(f"init_policy {config.init_policy!r}: PPO starts from ONNX files only, got {path.name}")
    if load_spec(spec_for_policy(path)) != spec:
        raise ParamsError(f"init_policy {config.init_policy!r}: its spec ({spec_for_policy(path).name}) is not the run's "
                          "(default_spec): its actions would mean other joints or scales here")
    layers, activation = read_onnx_mlp(path)
    actor = build_actor(obs, config, num_actions)
    linears = [m for m in actor.mlp if isinstance(m, torch.nn.Linear)]
    want = [tuple(m.weight.shape) for m in linears]
    got = [tuple(w.shape) for w, _ in layers]
    if want != got or activation != config.ppo.activation:
        raise ParamsError(f"init_policy {config.init_policy!r}: its network ({got}, {activation}) is not the config's "
                          f"actor ({want}, {config.ppo.activation}); set ppo.actor_hidden and ppo.activation to match")
    with torch.no_grad():
        for m, (w, b) in zip(linears, layers):
            m.weight.copy_(w)
            m.bias.copy_(b)
    return actor.state_dict()


def latent_obs(actor, obs: TensorDict) -> torch.Tensor:
    return torch.cat([obs[g] for g in actor.obs_groups], dim=-1)


def freeze(module: torch.nn.Module, frozen: bool) -> None:
    for p in module.parameters():
        p.requires_grad_(not frozen)


def export_actor(actor, spec, path: Path) -> Path:
    """The actor's deterministic output (rsl-rl's ONNX view: normalizer + MLP) as ONNX + spec."""
    from controller.policy.export import export_onnx

    return export_onnx(actor.as_onnx(), spec, path)


def export_checkpoint(checkpoint, out_file) -> Path:
    """A phase-1 (bc.pt) or rsl-rl (model_<it>.pt) checkpoint's actor as ONNX + spec. The spec and
    activation come from the run folder (spec.toml, train.toml) when the checkpoint is in one."""
    ck_path = Path(checkpoint)
    if not ck_path.is_file():
        raise ParamsError(f"checkpoint not found: {ck_path}")
    try:
        ck = torch.load(ck_path, weights_only=False, map_location="cpu")
    except Exception as exc:  # torch raises several types for a file that is not a checkpoint
        raise ParamsError(f"{ck_path}: not a torch checkpoint ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
    state = ck.get("actor_state_dict", ck.get("actor")) if isinstance(ck, dict) else None
    if not isinstance(state, dict):
        raise ParamsError(f"{ck_path}: no actor in this checkpoint (expected rsl-rl's actor_state_dict or bc.pt's actor)")
    run = next((d for d in (ck_path.parent, ck_path.parent.parent) if (d / "spec.toml").is_file()), None)
    spec = load_spec(run / "spec.toml") if run is not None else default_spec(Params())
    activation = load_train_config(run / "train.toml").ppo.activation if run is not None and (run / "train.toml").is_file() else Params().rl.network.activation
    actor = actor_from_state_dict(state, activation)
    if actor.obs_dim != spec.obs_dim:
        raise ParamsError(f"{ck_path}: the actor takes {actor.obs_dim} observations, the spec {spec.obs_dim}")
    return export_actor(actor, spec, Path(out_file))
