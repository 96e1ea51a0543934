"""System identification of the MPC's vehicle model: excitation maneuvers (maneuver), the grey-box
fit of the model's parameters to what a plant did (fit), and the delivery of its command: what
the model needed to produce the measured motion (delivered), and its delay and gain against the
command (delivery)."""
