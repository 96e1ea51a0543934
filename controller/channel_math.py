"""Channel math: an expression over telemetry channels (`ltr * a_y`, `deg(theta)`, `v**2 / 9.81`)
evaluated on NumPy columns, safely.

The text is parsed with Python's `ast` and walked here; nothing is ever passed to eval or
compile, and only these nodes are accepted: numbers, channel names, + - * / **, unary minus
and plus, parentheses (implicit in the tree) and calls of the functions in FUNCTIONS with
positional arguments. Anything else (attributes, subscripts, lambdas, comprehensions,
strings, keywords, comparisons) is refused by name, so `__import__('os')` is just an unknown
function. Pure: arrays in, one array out; every error is one line (ChannelMathError).
"""

from __future__ import annotations

import ast
import math
from typing import Callable, Mapping

import numpy as np

MAX_LENGTH = 200  # characters of one expression
MAX_NODES = 100  # nodes of its tree: a bound on the work per sample
MAX_EXPONENT = 16.0  # |b| of a ** b with a constant b; larger only overflows or underflows


class ChannelMathError(ValueError):
    """An expression that cannot be evaluated; the message is one line for the person who typed it."""


# name -> (function, number of arguments: (min, max))
FUNCTIONS: dict[str, tuple[Callable, tuple[int, int]]] = {
    "abs": (np.abs, (1, 1)),
    "sqrt": (np.sqrt, (1, 1)),
    "sin": (np.sin, (1, 1)),
    "cos": (np.cos, (1, 1)),
    "tan": (np.tan, (1, 1)),
    "exp": (np.exp, (1, 1)),
    "log": (np.log, (1, 1)),
    "sign": (np.sign, (1, 1)),
    "deg": (np.degrees, (1, 1)),  # roll in degrees for people: deg(theta)
    "rad": (np.radians, (1, 1)),
    "min": (np.minimum, (2, 2)),  # elementwise, of two channels or a channel and a number
    "max": (np.maximum, (2, 2)),
    "clip": (np.clip, (3, 3)),
}
CONSTANTS = {"pi": math.pi, "g": 9.81}

_BINARY = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide, ast.Pow: np.power}
_SYMBOL = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}


def _describe(node: ast.AST) -> str:
    names = {ast.Attribute: "attribute access", ast.Subscript: "indexing", ast.Lambda: "lambda",
             ast.ListComp: "a comprehension", ast.SetComp: "a comprehension", ast.DictComp: "a comprehension",
             ast.GeneratorExp: "a comprehension", ast.Compare: "a comparison", ast.BoolOp: "and/or",
             ast.IfExp: "if/else", ast.NamedExpr: ":=", ast.Starred: "*args", ast.List: "a list", ast.Tuple: "a tuple",
             ast.Dict: "a dict", ast.Set: "a set", ast.JoinedStr: "a string", ast.Await: "await"}
    for kind, text in names.items():
        if isinstance(node, kind):
            return text
    if isinstance(node, ast.Constant):
        return f"the constant {node.value!r}"[:60]
    return type(node).__name__


def parse(expr: str) -> ast.Expression:
    """The checked tree of `expr` (ChannelMathError when it is not an allowed expression)."""
    if not isinstance(expr, str):
        raise ChannelMathError("expression must be text")
    text = expr.strip()
    if not text:
        raise ChannelMathError("expression is empty")
    if len(text) > MAX_LENGTH:
        raise ChannelMathError(f"expression too long ({len(text)} characters, at most {MAX_LENGTH})")
    lead = len(expr) - len(expr.lstrip())  # columns count in the text as typed
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ChannelMathError(f"bad syntax at column {_column(exc, text) + lead}: {_syntax_msg(exc, text)}") from None
    except (ValueError, RecursionError, MemoryError):
        raise ChannelMathError("bad syntax") from None
    count = sum(1 for _ in ast.walk(tree))
    if count > MAX_NODES:
        raise ChannelMathError(f"expression too complex ({count} terms, at most {MAX_NODES})")
    _check(tree.body)
    return tree


def _column(exc: SyntaxError, text: str) -> int:
    """The 1-based column of a syntax error in `text`. Python gives none (or one past the end)
    for an expression cut short (`v +`): the error is then at its end, one past its last character."""
    if exc.lineno not in (None, 1):  # a line break in the text: count the lines before
        lines = text.split("\n")
        return sum(len(x) + 1 for x in lines[: exc.lineno - 1]) + min(exc.offset or 1, len(lines[exc.lineno - 1]) + 1)
    return exc.offset if exc.offset and 0 < exc.offset <= len(text) else len(text) + 1


def _syntax_msg(exc: SyntaxError, text: str) -> str:
    at_end = not exc.offset or exc.offset > len(text)
    return "the expression ends too early" if at_end and exc.msg == "invalid syntax" else exc.msg


def _check(node: ast.AST) -> None:
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
            raise ChannelMathError(f"only numbers and channel names are allowed, not {_describe(node)}")
    elif isinstance(node, ast.Name):
        pass  # checked against the channels when evaluated
    elif isinstance(node, ast.UnaryOp):
        if not isinstance(node.op, (ast.USub, ast.UAdd)):
            raise ChannelMathError(f"operator '{type(node.op).__name__}' is not allowed (use + - * / **)")
        _check(node.operand)
    elif isinstance(node, ast.BinOp):
        if type(node.op) not in _BINARY:
            raise ChannelMathError(f"operator '{type(node.op).__name__}' is not allowed (use + - * / **)")
        if isinstance(node.op, ast.Pow):
            _check_exponent(node.right)
        _check(node.left)
        _check(node.right)
    elif isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name):
            raise ChannelMathError(f"only the functions {', '.join(FUNCTIONS)} can be called, not {_describe(node.func)}")
        name = node.func.id
        if name not in FUNCTIONS:
            raise ChannelMathError(f"unknown function '{name}' (allowed: {', '.join(FUNCTIONS)})")
        if node.keywords:
            raise ChannelMathError(f"{name}(): keyword arguments are not allowed")
        lo, hi = FUNCTIONS[name][1]
        if not lo <= len(node.args) <= hi:
            want = str(lo) if lo == hi else f"{lo} to {hi}"
            raise ChannelMathError(f"{name}() takes {want} argument{'s' if hi > 1 else ''}, got {len(node.args)}")
        for a in node.args:
            _check(a)
    else:
        raise ChannelMathError(f"{_describe(node)} is not allowed in channel math")


def _check_exponent(node: ast.AST) -> None:
    # A constant exponent is bounded here; a channel as exponent is bounded when evaluated.
    value = _constant(node)
    if value is not None and abs(value) > MAX_EXPONENT:
        raise ChannelMathError(f"exponent {value:g} too large (at most {MAX_EXPONENT:g})")


def _constant(node: ast.AST) -> float | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return float(node.value)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        v = _constant(node.operand)
        return None if v is None else (-v if isinstance(node.op, ast.USub) else v)
    return None


def names(expr: str) -> set[str]:
    """The channel names `expr` reads (constants and functions left out)."""
    tree = parse(expr)
    called = {id(n.func) for n in ast.walk(tree) if isinstance(n, ast.Call)}
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and id(n) not in called and n.id not in CONSTANTS}


def evaluate(expr: str, channels: Mapping[str, np.ndarray]) -> np.ndarray:
    """`expr` over the equal-length 1-D columns `channels`: a float array of their length
    (a constant expression is broadcast). Undefined values (sqrt of a negative, 0/0) are NaN."""
    tree = parse(expr)
    lengths = {len(np.asarray(v)) for v in channels.values()}
    if len(lengths) > 1:
        raise ChannelMathError("channels have unequal lengths")
    n = lengths.pop() if lengths else 0
    with np.errstate(all="ignore"):
        out = np.asarray(_eval(tree.body, channels), dtype=float)
    out = np.broadcast_to(out, (n,)).copy() if out.ndim == 0 else out
    out[~np.isfinite(out)] = np.nan  # inf from overflow or x/0: not a value to plot
    return out


def _eval(node: ast.AST, channels: Mapping[str, np.ndarray]):
    if isinstance(node, ast.Constant):
        return float(node.value)
    if isinstance(node, ast.Name):
        if node.id in channels:
            return np.asarray(channels[node.id], dtype=float)
        if node.id in CONSTANTS:
            return CONSTANTS[node.id]
        known = ", ".join(channels) or "none"  # in the caller's order: the list its page shows
        raise ChannelMathError(f"unknown channel '{node.id}' (channels: {known})")
    if isinstance(node, ast.UnaryOp):
        v = _eval(node.operand, channels)
        return -v if isinstance(node.op, ast.USub) else v
    if isinstance(node, ast.BinOp):
        left, right = _eval(node.left, channels), _eval(node.right, channels)
        if isinstance(node.op, ast.Pow):
            e = np.asarray(right, dtype=float)
            if np.any(np.abs(e[np.isfinite(e)]) > MAX_EXPONENT):
                raise ChannelMathError(f"exponent too large (at most {MAX_EXPONENT:g})")
            return np.power(np.asarray(left, dtype=float), e)
        return _BINARY[type(node.op)](left, right)
    if isinstance(node, ast.Call):
        fn = FUNCTIONS[node.func.id][0]
        return fn(*(_eval(a, channels) for a in node.args))
    raise ChannelMathError(f"{_describe(node)} is not allowed in channel math")  # _check let nothing else through
