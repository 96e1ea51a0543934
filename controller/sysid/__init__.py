"""System identification of the MPC's vehicle model: excitation maneuvers (maneuver) and the
grey-box fit of the model's parameters to what a plant did (fit)."""
