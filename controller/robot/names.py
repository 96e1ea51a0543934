"""The Go2-W's joint and actuator names in Unitree's SDK order (no MuJoCo: the robot's own
computer needs them, controller.onboard)."""

LEGS = ("FR", "FL", "RR", "RL")  # Unitree SDK leg order
LEG_JOINTS = ("hip", "thigh", "calf")
ACTUATOR_NAMES = tuple(f"{leg}_{j}" for leg in LEGS for j in LEG_JOINTS) + tuple(f"{leg}_wheel" for leg in LEGS)
JOINT_NAMES = tuple(f"{name}_joint" for name in ACTUATOR_NAMES)
N_LEG_JOINTS = len(LEGS) * len(LEG_JOINTS)  # 12: the wheels follow them in SDK order
TRUNK_BODY = "base_link"
