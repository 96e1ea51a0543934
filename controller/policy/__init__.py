"""A policy as the 50 Hz runner sees it: its spec, the paper's 53-d observation, the 16-d action
map, body-frame sensing, policy files (ONNX, TorchScript) and the shipped policies."""
