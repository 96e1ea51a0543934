"""Policy networks out of torch: the paper's actor MLP, and export to ONNX or TorchScript with
the spec TOML beside the file (the runner, controller/policy/files.py, reads both)."""

from __future__ import annotations

import warnings
from pathlib import Path

import torch

from controller.params import ParamsError
from controller.policy.spec import ACTION_DIM, OBS_DIM, PolicySpec, dump_spec, spec_for_policy

_ACTIVATIONS = {"elu": torch.nn.ELU, "relu": torch.nn.ReLU, "tanh": torch.nn.Tanh}
INPUT_NAME, OUTPUT_NAME = "obs", "actions"


def mlp_actor(hidden=(512, 256, 128), activation: str = "elu", obs_dim: int = OBS_DIM,
              action_dim: int = ACTION_DIM, seed: int = 0) -> torch.nn.Module:
    """The paper's actor (sec. Policy Architecture): MLP obs -> action, `hidden` widths, ELU;
    weights initialised from `seed` alone (torch's global generator is left as it was)."""
    if activation not in _ACTIVATIONS:
        raise ParamsError(f"unknown activation {activation!r} (use {', '.join(_ACTIVATIONS)})")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        layers: list[torch.nn.Module] = []
        width = obs_dim
        for h in hidden:
            layers += [torch.nn.Linear(width, int(h)), _ACTIVATIONS[activation]()]
            width = int(h)
        layers.append(torch.nn.Linear(width, action_dim))
        return torch.nn.Sequential(*layers)


def _checked(actor: torch.nn.Module, spec: PolicySpec) -> tuple[torch.nn.Module, torch.Tensor]:
    """The actor in eval mode on the CPU and an example input; refuses a network whose sizes
    are not the spec's (a file that would only fail later, on the robot)."""
    actor = actor.cpu().eval()
    x = torch.zeros(1, spec.obs_dim)
    try:
        with torch.no_grad():
            y = actor(x)
    except RuntimeError as exc:
        raise ParamsError(f"the network does not take a ({spec.obs_dim},) observation: {str(exc).splitlines()[0]}") from None
    if tuple(y.shape) != (1, spec.action_dim):
        raise ParamsError(f"the network outputs shape {tuple(y.shape)[1:]}, the spec says ({spec.action_dim},)")
    return actor, x


def export_onnx(actor: torch.nn.Module, spec: PolicySpec, path) -> Path:
    """Write the actor as ONNX (input "obs" (B, 53) float32, output "actions" (B, 16)) and the
    spec as the TOML beside it; returns the ONNX path."""
    path = Path(path)
    actor, x = _checked(actor, spec)
    path.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        # torch's TorchScript-based exporter: one self-contained file in ~10 ms; the newer
        # torch.export one takes seconds and splits the weights into a second file.
        warnings.simplefilter("ignore")
        with torch.no_grad():
            torch.onnx.export(actor, (x,), str(path), input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
                              dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}}, dynamo=False)
    dump_spec(spec, spec_for_policy(path))
    return path


def export_torchscript(actor: torch.nn.Module, spec: PolicySpec, path) -> Path:
    """Write the actor as TorchScript (traced) and the spec TOML beside it; returns the path."""
    path = Path(path)
    actor, x = _checked(actor, spec)
    path.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.jit is deprecated upstream but loads everywhere
        with torch.no_grad():
            torch.jit.trace(actor, x).save(str(path))
    dump_spec(spec, spec_for_policy(path))
    return path


_ONNX_ACTIVATIONS = {"Elu": "elu", "Relu": "relu", "Tanh": "tanh"}


def read_onnx_mlp(path) -> tuple[list[tuple[torch.Tensor, torch.Tensor]], str]:
    """([(W (out, in), b (out,)) per layer], activation) of an ONNX MLP as export_onnx writes it
    (Gemm / activation / ... / Gemm, any normalization folded into the first layer), so that a
    policy can be trained further from its file. Anything else is one ParamsError line."""
    import onnx
    from onnx import numpy_helper

    path = Path(path)
    try:
        model = onnx.load(str(path))
    except Exception as exc:  # onnx raises DecodeError and others for a file that is not ONNX
        raise ParamsError(f"{path}: not an ONNX file ({' '.join(str(exc).split()) or type(exc).__name__})") from None
    weights = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    layers, acts = [], set()
    for node in model.graph.node:
        if node.op_type == "Gemm":
            attrs = {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}
            if attrs.get("transB", 0) != 1 or attrs.get("transA", 0) != 0 or len(node.input) != 3 \
                    or attrs.get("alpha", 1.0) != 1.0 or attrs.get("beta", 1.0) != 1.0:
                raise ParamsError(f"{path}: a Gemm node that is not a plain linear layer (x W^T + b)")
            try:
                w, b = weights[node.input[1]], weights[node.input[2]]
            except KeyError:
                raise ParamsError(f"{path}: a Gemm node whose weights are not constants") from None
            layers.append((torch.as_tensor(w.copy(), dtype=torch.float32), torch.as_tensor(b.copy(), dtype=torch.float32)))
        elif node.op_type in _ONNX_ACTIVATIONS:
            acts.add(_ONNX_ACTIVATIONS[node.op_type])
        else:
            raise ParamsError(f"{path}: node {node.op_type} is not part of a plain MLP (Gemm and {'/'.join(_ONNX_ACTIVATIONS)})")
    if not layers or len(acts) > 1 or (len(layers) > 1 and not acts):
        raise ParamsError(f"{path}: not a plain MLP ({len(layers)} linear layers, activations {sorted(acts) or 'none'})")
    for (w0, _), (w1, _) in zip(layers, layers[1:]):
        if w1.shape[1] != w0.shape[0]:
            raise ParamsError(f"{path}: layer widths do not chain ({tuple(w0.shape)} then {tuple(w1.shape)})")
    return layers, acts.pop() if acts else "elu"
