"""The Go2-W over DDS: our unitree_go message types (msgs), the participant helpers (dds), the
robot plant (plant) and a MuJoCo robot behind the same topics (sim)."""
