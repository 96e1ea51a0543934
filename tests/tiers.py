"""The suite's tiers: which tests drive a browser, start Ray or run on the wall clock.

Each such test carries its pytest marker (`browser`, `ray`, `realtime`; `slow` for other tests of
several seconds), so `make test-fast` can leave them out. The conftest checks every test before it
runs: one whose own code or fixtures use one of these without the marker fails, saying which, so
the fast tier cannot silently grow slow ones.
"""

from __future__ import annotations

import inspect
import re
from functools import lru_cache
from pathlib import Path

# Why each marker is there (registered in pyproject.toml's [tool.pytest.ini_options] too).
MARKERS = {
    "browser": "drives Chromium through Playwright",
    "ray": "starts a Ray cluster",
    "realtime": "runs on the wall clock (a realtime run, or a robot on its own clock over DDS or NatNet)",
    "slow": "takes several seconds for another reason (long runs, subprocess servers)",
}

# What in a test's source (or its fixtures') means it needs a marker.
NEEDS = {
    "browser": re.compile(r"\bchromium\("),
    "ray": re.compile(r"\brun_in_loopback_namespace\(|^\s*import ray\b|\bRayExecutor\(", re.M),
    # (a stored run's `realtime` column alone is not one; `robot-sim --help` neither)
    "realtime": re.compile(r"""clock\s*=\s*["']realtime["']|["']realtime["']\s*:\s*True"""
                           r"""|\bstart\w*\([^)]*\brealtime\s*=\s*True|["']--clock["']\s*,\s*["']realtime["']"""
                           r"""|["']robot-sim["']\s*,(?!\s*["']--help["'])|\bGo2WSimServer\("""),
}


def needs_of(source: str) -> set[str]:
    """The markers a piece of test code needs."""
    return {name for name, pattern in NEEDS.items() if pattern.search(source)}


TESTS = Path(__file__).resolve().parent


def _names(code) -> set[str]:
    """The global names a function's code uses, nested functions and lambdas included."""
    names = set(code.co_names)
    for const in code.co_consts:
        if inspect.iscode(const):
            names |= _names(const)
    return names


@lru_cache(maxsize=None)
def _needs_of_function(func) -> frozenset[str]:
    """What a function of the tests needs: its own source, and that of the helpers of the tests
    it calls (functions defined under tests/ or beside the test), followed down."""
    code = getattr(inspect.unwrap(func), "__code__", None) if func is not None else None
    if code is None:
        return frozenset()
    homes = (TESTS, Path(code.co_filename).resolve().parent)  # this suite's, or the test's own folder
    found, seen, todo = set(), set(), [func]
    while todo:
        f = inspect.unwrap(todo.pop())
        code = getattr(f, "__code__", None)
        if code is None or code in seen or not any(Path(code.co_filename).resolve().is_relative_to(h) for h in homes):
            continue
        seen.add(code)
        try:
            lines, _ = inspect.getsourcelines(f)
        except (OSError, TypeError):
            continue
        # the body only: a decorator's parameters (a list of sources, of clocks) are data
        start = next((i for i, ln in enumerate(lines) if re.match(r"\s*(async\s+)?def\b", ln)), 0)
        found |= needs_of("".join(lines[start:]))
        scope = getattr(f, "__globals__", {})
        todo += [scope[n] for n in _names(code) if inspect.isfunction(scope.get(n))]
    return frozenset(found)


def needs_of_item(item) -> set[str]:
    """What a collected test needs: its own function and every fixture it uses (transitively;
    pytest already lists the whole closure in `fixturenames`)."""
    found = set(_needs_of_function(getattr(item, "function", None)))
    defs = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {})
    for name in item.fixturenames:
        for fixturedef in defs.get(name, ()):
            found |= _needs_of_function(fixturedef.func)
    return found


def missing_markers(item) -> list[str]:
    """The markers this test needs and does not carry."""
    have = {mark.name for mark in item.iter_markers()}
    return sorted(needs_of_item(item) - have)


def check_item(item) -> None:
    """Fail a test that needs a tier's marker it lacks (called before each test runs)."""
    import pytest

    missing = missing_markers(item)
    if missing:
        why = " and ".join(MARKERS[m] for m in missing)
        pytest.fail(f"{item.nodeid} is not marked {' '.join('@pytest.mark.' + m for m in missing)} "
                    f"but it {why}: mark it so `make test-fast` leaves it out", pytrace=False)
