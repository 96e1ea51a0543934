"""Policy files: load an exported network with its spec, check it, and find shipped policies.

A policy is `<stem>.onnx` (onnxruntime, CPU, one thread) or `<stem>.pt` (TorchScript) with
`<stem>.toml` (controller/policy/spec.py) beside it. Everything a user can get wrong (a missing
file, an unknown extension, a bad spec, a network of the wrong size) is one ParamsError line
that names the file.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from controller.params import ParamsError
from controller.params.rules import check_size
from controller.policy.spec import PolicySpec, load_spec, spec_for_policy

POLICY_DIR = Path(__file__).resolve().parent / "shipped"  # shipped/<name>/policy.onnx + policy.toml
DEFAULT_POLICY = "go2w_rl"
EXTENSIONS = (".onnx", ".pt")
POLICY_MAX_BYTES = 64 * 2**20  # the paper's MLP is ~0.8 MB; a file far past it is not a policy


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


class Policy:
    """A loaded network and its spec. act(obs (53,) or (B, 53)) -> action (16,) or (B, 16)."""

    def __init__(self, path: Path, spec: PolicySpec):
        self.path = path
        self.spec = spec

    def act(self, obs) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if obs.shape[-1:] != (self.spec.obs_dim,) or obs.ndim > 2:
            raise ValueError(f"{self.path.name}: the observation must be ({self.spec.obs_dim},) or (B, "
                             f"{self.spec.obs_dim}), got {obs.shape}")
        if obs.ndim == 1:
            return self._act_one(obs)
        return self._run(obs)

    def _act_one(self, obs: np.ndarray) -> np.ndarray:
        return self._run(obs[None])[0]

    def _run(self, obs: np.ndarray) -> np.ndarray:  # (B, obs_dim) float32 -> (B, action_dim)
        raise NotImplementedError


class OnnxPolicy(Policy):
    """onnxruntime on the CPU, one intra- and one inter-op thread (50 Hz, one observation: the
    thread pools cost more than the 0.2 M multiply-adds); the single observation goes through
    a pre-allocated input buffer."""

    def __init__(self, path: Path, spec: PolicySpec):
        super().__init__(path, spec)
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        opts.log_severity_level = 3  # a bad file is our one-line error, not the runtime's log
        try:
            self.session = ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own types for every kind of bad file
            raise ParamsError(f"{path}: not a loadable ONNX model ({_first_line(exc)})") from None
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        if len(inputs) != 1 or len(outputs) < 1:
            raise ParamsError(f"{path}: the network must have one input and an output, it has "
                              f"{len(inputs)} inputs and {len(outputs)} outputs")
        if inputs[0].type != "tensor(float)":
            raise ParamsError(f"{path}: the network's input is {inputs[0].type}, expected tensor(float) (float32)")
        _check_size(path, "input", inputs[0].shape, spec.obs_dim, "observation")
        _check_size(path, "output", outputs[0].shape, spec.action_dim, "action")
        self._input = inputs[0].name
        self._outputs = [outputs[0].name]
        self._one = np.zeros((1, spec.obs_dim), dtype=np.float32)
        out = self._run(self._one)  # a symbolic size is checked by running it once
        if out.shape != (1, spec.action_dim):
            raise ParamsError(f"{path}: the network outputs shape {out.shape[1:]}, the spec says ({spec.action_dim},)")

    def _act_one(self, obs: np.ndarray) -> np.ndarray:
        self._one[0] = obs
        return self.session.run(self._outputs, {self._input: self._one})[0][0]

    def _run(self, obs: np.ndarray) -> np.ndarray:
        try:
            return self.session.run(self._outputs, {self._input: np.ascontiguousarray(obs)})[0]
        except Exception as exc:
            raise ParamsError(f"{self.path}: the network failed on a ({obs.shape[-1]},) observation "
                              f"({_first_line(exc)})") from None


class TorchScriptPolicy(Policy):
    """torch.jit.load on the CPU, run under inference mode."""

    def __init__(self, path: Path, spec: PolicySpec):
        super().__init__(path, spec)
        import torch

        self._torch = torch
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit: deprecated upstream, still the portable format
                self.module = torch.jit.load(str(path), map_location="cpu").eval()
        except Exception as exc:  # torch raises RuntimeError or ValueError on a bad archive
            raise ParamsError(f"{path}: not a loadable TorchScript model ({_first_line(exc)})") from None
        out = self._run(np.zeros((1, spec.obs_dim), dtype=np.float32))
        if out.shape != (1, spec.action_dim):
            raise ParamsError(f"{path}: the network outputs shape {out.shape[1:]}, the spec says ({spec.action_dim},)")

    def _run(self, obs: np.ndarray) -> np.ndarray:
        torch = self._torch
        try:
            with torch.inference_mode():
                y = self.module(torch.from_numpy(np.ascontiguousarray(obs)))
        except Exception as exc:
            raise ParamsError(f"{self.path}: the network does not take a ({obs.shape[-1]},) observation "
                              f"({_first_line(exc)})") from None
        if isinstance(y, (tuple, list)):
            y = y[0]
        return y.detach().numpy()


def _check_size(path: Path, what: str, shape, expected: int, term: str) -> None:
    last = shape[-1] if shape else None
    if len(shape or ()) != 2:
        raise ParamsError(f"{path}: the network's {what} has shape {shape}, expected (batch, {expected})")
    if isinstance(last, int) and last != expected:
        raise ParamsError(f"{path}: the network's {what} has {last} entries, the spec's {term} has {expected}")


_LOADERS = {".onnx": OnnxPolicy, ".pt": TorchScriptPolicy}


def load_policy(path) -> Policy:
    """The policy file and its spec, checked; ParamsError (one line naming the file) otherwise."""
    path = Path(path)
    if not path.is_file():
        raise ParamsError(f"{path}: no such policy file")
    loader = _LOADERS.get(path.suffix.lower())
    if loader is None:
        raise ParamsError(f"{path}: unknown policy file type {path.suffix!r} (use {' or '.join(EXTENSIONS)})")
    check_size(path, POLICY_MAX_BYTES, "a policy network", "; the shipped ones are under 1 MiB")
    spec_path = spec_for_policy(path)
    if not spec_path.is_file():
        raise ParamsError(f"{path}: no spec beside it (expected {spec_path.name})")
    return loader(path, load_spec(spec_path))


def check_policy_file(path) -> PolicySpec:
    """Load and check a policy file (network and spec); returns its spec."""
    return load_policy(path).spec


def _shipped_file(folder: Path) -> Path | None:
    for ext in EXTENSIONS:
        f = folder / f"policy{ext}"
        if f.is_file() and spec_for_policy(f).is_file():
            return f
    return None


def available_policies(policy_dir: Path = POLICY_DIR) -> list[str]:
    """Names of the shipped policies whose network and spec are both there."""
    if not policy_dir.is_dir():
        return []
    return sorted(d.name for d in policy_dir.iterdir() if d.is_dir() and _shipped_file(d) is not None)


def resolve_policy(name_or_path: str | Path, policy_dir: Path = POLICY_DIR) -> Path:
    """A shipped policy's file by name ("" = DEFAULT_POLICY), or an existing policy file (or a
    folder holding policy.onnx / policy.pt); ParamsError (one line) when it is neither."""
    text = str(name_or_path).strip() or DEFAULT_POLICY
    if text in available_policies(policy_dir):
        return _shipped_file(policy_dir / text)
    p = Path(text).expanduser()
    if p.is_file():
        return p
    if p.is_dir() and _shipped_file(p) is not None:
        return _shipped_file(p)
    shipped = ", ".join(available_policies(policy_dir)) or "none"
    raise ParamsError(f"lowlevel.policy {text!r}: neither a shipped policy (available: {shipped}) nor an existing policy file")
