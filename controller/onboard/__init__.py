"""The paper's on-board side: the robot's computer runs the 50 Hz low level from the MPC's plans.

`msgs`: what the workstation and the robot say to each other (plans, run start and end, e-stop,
guard events); `guard`: when the robot may move; `runner`: `rollrace onboard`'s loop;
`workstation`: the go2w plant of the workstation's side (dds.onboard).
Imports stay small (numpy, cyclonedds, onnxruntime for the policy): no MuJoCo, CasADi, torch
or the server's packages, so `pip install 'rollrace[onboard]'` runs it on the robot.
"""
