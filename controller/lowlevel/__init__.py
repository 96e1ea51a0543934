"""The low level (50 Hz): the command it takes (command), the pass-through for body-level plants
(direct) and the model-based Go2-W controller (model_based)."""
