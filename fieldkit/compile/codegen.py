"""Translate a casadi ``SX`` function into plain Python source.

The vessel model is defined once, symbolically, in casadi. Calling a casadi
function from Python spends far more on argument conversion than on the
arithmetic of one RK4 step, so the simulator and the identification run the
same expression graph translated into straight-line Python: with the ``math``
backend it evaluates scalars (one plant step), with the ``numpy``
backend the very same code evaluates whole arrays element-wise (a batch of
boats, or every sample of a recording, in one call).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["to_python"]

_BINARY = {
    "OP_ADD": "{0} + {1}", "OP_SUB": "{0} - {1}", "OP_MUL": "{0} * {1}", "OP_DIV": "{0} / {1}",
    "OP_POW": "{0} ** {1}", "OP_CONSTPOW": "{0} ** {1}",
    "OP_LT": "({0} < {1})", "OP_LE": "({0} <= {1})", "OP_EQ": "({0} == {1})", "OP_NE": "({0} != {1})",
    "OP_IF_ELSE_ZERO": "({1} if {0} else 0.0)",
}
_UNARY = {
    "OP_NEG": "-{0}", "OP_SQ": "{0} * {0}", "OP_TWICE": "2.0 * {0}", "OP_INV": "1.0 / {0}",
    "OP_ASSIGN": "{0}",
}
_FUNCS = {  # op -> (math name, numpy name)
    "OP_SIN": ("math.sin", "np.sin"), "OP_COS": ("math.cos", "np.cos"), "OP_TAN": ("math.tan", "np.tan"),
    "OP_SQRT": ("math.sqrt", "np.sqrt"), "OP_EXP": ("math.exp", "np.exp"), "OP_LOG": ("math.log", "np.log"),
    "OP_FABS": ("abs", "np.abs"), "OP_TANH": ("math.tanh", "np.tanh"), "OP_ATAN": ("math.atan", "np.arctan"),
    "OP_ASIN": ("math.asin", "np.arcsin"), "OP_ACOS": ("math.acos", "np.arccos"),
    "OP_FLOOR": ("math.floor", "np.floor"), "OP_CEIL": ("math.ceil", "np.ceil"),
    "OP_SIGN": ("_sign", "np.sign"),
}
_FUNCS2 = {
    "OP_ATAN2": ("math.atan2", "np.arctan2"), "OP_FMIN": ("min", "np.minimum"),
    "OP_FMAX": ("max", "np.maximum"), "OP_FMOD": ("math.fmod", "np.fmod"),
    "OP_HYPOT": ("math.hypot", "np.hypot"), "OP_COPYSIGN": ("math.copysign", "np.copysign"),
}


def _sign(a: float) -> float:
    return (a > 0) - (a < 0)


def to_python(fn: Any, backend: str = "math") -> Callable[..., Any]:
    """Return a Python callable evaluating the casadi ``SX`` function ``fn``.

    The callable takes one sequence per casadi input (dense, column-major
    non-zeros) and returns a tuple with one list per output. With
    ``backend="numpy"`` every input entry may be an array and all entries are
    broadcast together. If-else branches of ``OP_IF_ELSE_ZERO`` need the math
    backend (scalars).
    """
    import casadi as ca

    if backend not in ("math", "numpy"):
        raise ValueError(f"unknown backend {backend!r}")
    col = 0 if backend == "math" else 1
    names = {getattr(ca, k): k for k in dir(ca) if k.startswith("OP_")}
    n_out = fn.n_out()
    lines = [f"def {fn.name()}_py({', '.join(f'a{i}' for i in range(fn.n_in()))}):"]
    lines += [f"    o{i} = [0.0] * {fn.nnz_out(i)}" for i in range(n_out)]
    for k in range(fn.n_instructions()):
        op = names.get(fn.instruction_id(k))
        ins = fn.instruction_input(k)
        outs = fn.instruction_output(k)
        w = [f"w{i}" for i in ins]
        if op == "OP_INPUT":
            lines.append(f"    w{outs[0]} = a{ins[0]}[{ins[1]}]")
        elif op == "OP_OUTPUT":
            lines.append(f"    o{outs[0]}[{outs[1]}] = w{ins[0]}")
        elif op == "OP_CONST":
            lines.append(f"    w{outs[0]} = {float(fn.instruction_constant(k))!r}")
        elif op in _BINARY:
            if op == "OP_IF_ELSE_ZERO" and backend == "numpy":
                lines.append(f"    w{outs[0]} = np.where({w[0]}, {w[1]}, 0.0)")
            else:
                lines.append(f"    w{outs[0]} = " + _BINARY[op].format(*w))
        elif op in _UNARY:
            lines.append(f"    w{outs[0]} = " + _UNARY[op].format(*w))
        elif op in _FUNCS:
            lines.append(f"    w{outs[0]} = {_FUNCS[op][col]}({w[0]})")
        elif op in _FUNCS2:
            lines.append(f"    w{outs[0]} = {_FUNCS2[op][col]}({w[0]}, {w[1]})")
        else:
            raise NotImplementedError(f"casadi operation {op} is not supported by the Python translator")
    lines.append(f"    return ({', '.join(f'o{i}' for i in range(n_out))},)")
    namespace: dict[str, Any] = {"math": math, "np": np, "_sign": _sign}
    exec(compile("\n".join(lines), f"<casadi {fn.name()}>", "exec"), namespace)  # noqa: S102 - generated from our own graph
    out: Callable[..., Any] = namespace[f"{fn.name()}_py"]
    return out
