"""The Go2-W as our code knows it: our MJCF text (mjcf), the model as a file, compiled and its
names as indices (go2w_model), the stance and its measurements (stance), and the legs' geometry,
kinematics and joint PD (legs)."""
