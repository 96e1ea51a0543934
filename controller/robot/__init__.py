"""The Go2-W as our code knows it: our MJCF (go2w_model) and the legs' geometry, kinematics and
joint PD (legs)."""
