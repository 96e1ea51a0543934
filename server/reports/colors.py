"""The two run colours of the product, one source for reports, pages and live views.

A is the candidate (roll ON), B the baseline (roll OFF); every page, report and figure draws
them with these, so a reader who learnt blue = roll ON on one view reads every other view alike.
The web pages get them as CONFIG.colors (webui/pages/__init__.py).
"""

# defined once in the lowest layer, so the CLI's experiment figures (controller.plots) share them
from controller.plots import COLOR_A, COLOR_B  # A, roll ON: blue #1f6fb4; B, roll OFF: orange #e8780c

COLORS = {"a": COLOR_A, "b": COLOR_B, "roll_on": COLOR_A, "roll_off": COLOR_B}


def roll_color(roll) -> str:
    """The colour of a single run by its roll setting (roll OFF orange, anything else blue)."""
    return COLOR_B if roll is False else COLOR_A
