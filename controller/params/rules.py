"""The parameters' rules: one error type, the word choices, and the checks the dataclasses'
`__post_init__` use. A broken rule names its parameter by its dotted path (mpc.bounds.v_max)."""

from __future__ import annotations

from dataclasses import fields
from typing import Any


class ParamsError(ValueError):
    """A parameter file or override that cannot be applied."""


TOML_MAX_BYTES = 2**20  # our TOML files (parameters, specs, configs) are a few kB


def check_size(path, max_bytes: int, what: str, hint: str = "") -> None:
    """ParamsError when the file is larger than `max_bytes`, checked before anything reads it
    (a 2 GB file is refused at once, not after reading it whole)."""
    from pathlib import Path

    size = Path(path).stat().st_size
    if size > max_bytes:
        raise ParamsError(f"{path}: {size / 2**20:.0f} MiB is too large for {what} (at most "
                          f"{max_bytes // 2**20} MiB{hint})")


def read_toml(path, what: str) -> dict[str, Any]:
    """A TOML file's table; a missing, unreadable or invalid file is one ParamsError line naming
    it ("{what} not found: ..." or "...: not a readable TOML {what} (...)")."""
    import tomllib
    from pathlib import Path

    p = Path(path)
    if not p.is_file():
        raise ParamsError(f"{what} not found: {p}")
    check_size(p, TOML_MAX_BYTES, f"a TOML {what}")
    try:
        return tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, OSError) as exc:
        raise ParamsError(f"{p}: not a readable TOML {what} ({str(exc).splitlines()[0]})") from None
    except RecursionError:
        raise ParamsError(f"{p}: not a readable TOML {what} (nested too deep)") from None


class RuleError(ParamsError):
    """A dataclass's own rule broken; `template` has "{at}" where the dotted prefix goes.

    A dataclass does not know where it sits in Params (mpc.bounds, plant.suspension), so it
    leaves the place open and `with_overrides` fills it in: one message names the full path.
    """

    def __init__(self, template: str):
        self.template = template
        super().__init__(template.replace("{at}", ""))


# Parameters that take one of a few words: anything else is refused when the dataclass is built
# (the modules that use them take their lists from here).
CHOICES: dict[str, tuple[str, ...]] = {
    "plant.roll_model": ("suspension", "paper"),
    "plant.lean_source": ("predicted", "theta_star"),
    "plant.targets": ("interpolated", "step"),
    "plant.solve_time_model": ("none", "measured", "fixed"),
    "mpc.scheme.name": ("exp-rk4", "rk4"),
    "mpc.solver.hpipm_mode": ("speed", "balance", "robust"),
    "lowlevel.kind": ("model", "policy"),
    "laps.start": ("flying", "standing"),
}


def positive(obj: Any, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        if not v > 0:  # NaN fails too
            raise RuleError(f"{{at}}{n} ({v!r}) must be positive")


def non_negative(obj: Any, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        if not v >= 0:
            raise RuleError(f"{{at}}{n} ({v!r}) must be zero or positive")


def at_least_one(obj: Any, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        if not v >= 1:
            raise RuleError(f"{{at}}{n} ({v!r}) must be at least 1")


def choice(obj: Any, section: str, name: str) -> None:
    allowed = CHOICES[f"{section}.{name}"]
    v = getattr(obj, name)
    if v not in allowed:
        raise RuleError(f"parameter '{{at}}{name}' must be one of {', '.join(allowed)}, got {v!r}")


def number_field_names(obj: Any) -> tuple[str, ...]:
    """The names of a dataclass's float and int fields."""
    return tuple(f.name for f in fields(obj) if f.type in ("float", "int"))


