"""The compiled kernel of the ARX vector step (optional, numba).

(The physical rig's physics is compiled as it is written:
:mod:`eha_gym.core.hydraulic_physics`, :mod:`eha_gym.core.jit`.)

The ARX vector env: :func:`arx_vector_kernel` compiles the row loop of
:class:`~eha_gym.vector_env.EHAVectorEnv`'s step (``vector_env._fused_rows``: the
plant, the cost and reward, the measurement, the observation row), its calls of
:func:`~eha_gym.core.dynamics.arx_output` and of :mod:`eha_gym.core.task`'s
functions bound to compiled copies of their float paths (the batch branches folded
by :func:`specialise`), so that the vector env's arithmetic is one loop instead of
~45 numpy calls, with the numpy calls' results bit for bit.

Arithmetic: the compiled functions call the C library as Python's ``math`` and
float operators do, with no fast-math and no fused multiply-add. Division by zero
and overflow give inf/nan as in numpy (``error_model="numpy"``).

Use: :func:`enabled` says whether the kernel is used. It is when numba is
importable (``pip install eha-gym[fast]``) unless the environment variable
``EHA_GYM_NUMBA`` is ``0`` (read at every call: tests and benchmarks switch it
at run time); otherwise the numpy path runs. The kernel is compiled on first use
(once per process; numba's on-disk cache is not used, see :func:`_jit`).
"""

from __future__ import annotations

import ast
import contextlib
import inspect
import os
import textwrap
import types
from collections.abc import Callable, Iterator, Mapping
from functools import cache
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "ENV_VAR",
    "RewardTuple",
    "arx_vector_kernel",
    "available",
    "enabled",
    "kernels",
    "rebind",
    "reward_tuple",
    "specialise",
]

ENV_VAR = "EHA_GYM_NUMBA"
"""``EHA_GYM_NUMBA=0`` forces the numpy kernels even where numba is installed."""


@cache
def available() -> bool:
    """Whether numba can be imported (checked once per process)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def enabled() -> bool:
    """Whether the compiled kernels are used.

    numba importable and ``EHA_GYM_NUMBA`` not ``"0"`` (read at every call).
    """
    return os.environ.get(ENV_VAR, "1").strip() != "0" and available()


@contextlib.contextmanager
def kernels(on: bool) -> Iterator[None]:
    """Within the block the compiled kernels are on (where numba is) or off.

    ``EHA_GYM_NUMBA`` set to ``"1"`` or ``"0"`` for the block and restored after it
    (unset again if it was unset). Off: the numpy kernels and, for the single
    plants, Python floats.

    >>> with kernels(False):
    ...     enabled()
    False
    """
    if not isinstance(on, (bool, np.bool_)):
        raise ValueError(f"kernels(on) takes True or False, got {on!r}")
    before = os.environ.get(ENV_VAR)
    os.environ[ENV_VAR] = "1" if on else "0"
    try:
        yield
    finally:
        if before is None:
            del os.environ[ENV_VAR]
        else:
            os.environ[ENV_VAR] = before


# ------------------------------------------------------------------ specialiser


class _Fold(ast.NodeTransformer):
    """Replace ``if FLAG:`` / ``if not FLAG:`` / ``if <test>:`` by the branch taken."""

    def __init__(self, flags: Mapping[str, bool], tests: Mapping[str, bool]) -> None:
        self.flags = dict(flags)
        self.tests = dict(tests)
        self.folded: set[str] = set()

    def _value(self, test: ast.expr) -> bool | None:
        if isinstance(test, ast.Name) and test.id in self.flags:
            self.folded.add(test.id)
            return self.flags[test.id]
        if (
            isinstance(test, ast.UnaryOp)
            and isinstance(test.op, ast.Not)
            and isinstance(test.operand, ast.Name)
            and test.operand.id in self.flags
        ):
            self.folded.add(test.operand.id)
            return not self.flags[test.operand.id]
        text = ast.unparse(test)
        if text in self.tests:
            self.folded.add(text)
            return self.tests[text]
        return None

    def visit_BinOp(self, node: ast.BinOp) -> Any:
        # CPython computes float ** int as pow(x, float(n)); numba turns a constant
        # integer exponent into multiplications (~1 ulp apart): make it a float
        self.generic_visit(node)
        r = node.right
        if (
            isinstance(node.op, ast.Pow)
            and isinstance(r, ast.Constant)
            and type(r.value) is int
        ):
            node.right = ast.copy_location(ast.Constant(float(r.value)), r)
        return node

    def visit_If(self, node: ast.If) -> Any:
        self.generic_visit(node)
        value = self._value(node.test)
        if value is None:
            return node
        return (node.body if value else node.orelse) or [ast.Pass()]


def _cut_after_return(body: list[ast.stmt]) -> None:
    """Drop the statements after a ``return`` (dead once an ``if`` is folded)."""
    for i, stmt in enumerate(body):
        if isinstance(stmt, ast.Return):
            del body[i + 1 :]
            return
        for field in ("body", "orelse", "finalbody"):
            inner = getattr(stmt, field, None)
            if isinstance(inner, list) and inner and isinstance(inner[0], ast.stmt):
                _cut_after_return(inner)


def specialise(
    fn: Callable[..., Any],
    flags: Mapping[str, bool] | None = None,
    tests: Mapping[str, bool] | None = None,
    namespace: Mapping[str, Any] | None = None,
) -> types.FunctionType:
    """``fn`` with the ``if`` statements on constant conditions folded away.

    A mechanical edit of ``fn``'s source (its AST). One more edit, always: a
    constant integer exponent ``x ** 5`` becomes ``x ** 5.0``, which is what
    CPython computes for a float ``x`` (``pow(x, 5.0)``), where numba would
    multiply (a different rounding). The physics' bases are floats.

    Parameters
    ----------
    fn : function
        A plain module-level function (no closure).
    flags : mapping of str to bool
        Names (usually arguments) taken as constants: ``if name:`` and
        ``if not name:`` keep only the branch taken.
    tests : mapping of str to bool
        Whole ``if`` tests, as :func:`ast.unparse` writes them (e.g.
        ``"isinstance(enter, np.ndarray) and enter.ndim"``), taken as constants.
    namespace : mapping, optional
        The globals of the new function (default: ``fn``'s).

    Returns
    -------
    function
        Same name, signature (annotations dropped) and defaults; its code keeps
        ``fn``'s file and line numbers. Statements after a ``return`` that became
        unconditional are dropped.

    Raises
    ------
    ValueError
        If a flag or a test given does not occur as an ``if`` test of ``fn``
        (the source changed: the edit would be silently incomplete).

    Examples
    --------
    >>> def f(x, jac):
    ...     if not jac:
    ...         return x
    ...     return x, 2 * x
    >>> specialise(f, {"jac": False})(3, True)
    3
    """
    flags, tests = dict(flags or {}), dict(tests or {})
    if fn.__closure__:
        raise ValueError(f"{fn.__name__} is a closure; only plain functions")
    tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    fdef = tree.body[0]
    if not isinstance(fdef, ast.FunctionDef):
        raise ValueError(f"{fn!r} is not a function definition")
    fdef.decorator_list = []
    fdef.returns = None
    for a in (*fdef.args.posonlyargs, *fdef.args.args, *fdef.args.kwonlyargs):
        a.annotation = None
    fold = _Fold(flags, tests)
    fold.visit(fdef)
    missing = (set(flags) | set(tests)) - fold.folded
    if missing:
        raise ValueError(
            f"{fn.__name__} has no if statement on {sorted(missing)} "
            f"(flags {sorted(flags)}, tests {sorted(tests)})"
        )
    _cut_after_return(fdef.body)
    ast.fix_missing_locations(tree)
    ast.increment_lineno(tree, fn.__code__.co_firstlineno - 1)
    code = compile(tree, inspect.getsourcefile(fn) or "<specialised>", "exec")
    ns = dict(fn.__globals__ if namespace is None else namespace)
    exec(code, ns)  # noqa: S102 (the function's own source, edited)
    new = ns[fdef.name]
    new.__defaults__ = fn.__defaults__
    new.__qualname__ = fn.__qualname__
    assert isinstance(new, types.FunctionType)
    return new


def rebind(fn: Callable[..., Any], overrides: Mapping[str, Any]) -> types.FunctionType:
    """:func:`specialise` ``fn`` with no flags, its globals ``overrides`` on top."""
    return specialise(fn, namespace={**fn.__globals__, **overrides})


# ------------------------------------------------------------------ numba


def _jit(fn: Callable[..., Any]) -> Any:
    """``numba.njit`` with inf/nan instead of ZeroDivisionError.

    Not ``cache=True``: the functions compiled here are copies with rebound
    globals or edited source under the original's name and file, which numba's
    cache would key alike (the two ``_rates`` copies of :func:`by_flag` have the
    same name, line and signature) and whose generated row loops have no file.
    """
    import numba

    return numba.njit(error_model="numpy")(fn)


def _maximum(a: Any, b: Any) -> Any:
    return b if b > a else a  # Python's max(a, b): a unless b is greater


def _minimum(a: Any, b: Any) -> Any:
    return b if b < a else a  # Python's min(a, b)


# ------------------------------------------------------------------ ARX vector step


class RewardTuple(NamedTuple):
    """:class:`~eha_gym.core.task.RewardWeights`' fields, as numba takes them."""

    error_scale: float
    error_weight: float
    action_weight: float
    action_rate_weight: float


def reward_tuple(w: Any) -> RewardTuple:
    """The fields of a ``RewardWeights`` as a :class:`RewardTuple`."""
    return RewardTuple(
        float(w.error_scale),
        float(w.error_weight),
        float(w.action_weight),
        float(w.action_rate_weight),
    )


@cache
def arx_vector_kernel(rows: Callable[..., Any]) -> Any:
    """``rows`` compiled, with the plant's and the task's functions compiled in.

    ``rows`` is the row loop of :class:`~eha_gym.vector_env.EHAVectorEnv`'s step
    (``vector_env._fused_rows``, at na = nb = 3), a plain Python function whose
    globals ``arx_output``, ``stage_cost``, ``scaled_reward``, ``cost_position``,
    ``termination_cost``, ``min`` and ``max`` are rebound to compiled copies of
    the same functions: :func:`~eha_gym.core.dynamics.arx_output`'s float path
    (its batch branch folded away, the unrolled third-order expression kept),
    :mod:`eha_gym.core.task`'s float paths (the ``isinstance`` branches folded),
    and Python's two-argument ``min``/``max``. Compiled on first use (~1 s; once
    per dtype of the observation and of the actions).
    """
    from eha_gym.core import dynamics, task

    batch = "isinstance(y_past, np.ndarray) and y_past.ndim == 2 and (len(a) > 0)"
    arx = specialise(
        dynamics.arx_output, tests={batch: False, "len(a) == 3 and len(b) == 3": True}
    )
    mini, maxi = _jit(_minimum), _jit(_maximum)
    bound = _jit(rebind(task.cost_position_bound, {}))
    step_cost = _jit(rebind(task.termination_step_cost, {}))
    position = specialise(
        task.cost_position,
        tests={"isinstance(y, np.ndarray)": False},
        namespace={
            **task.cost_position.__globals__,
            "min": mini,
            "cost_position_bound": bound,
        },
    )
    reward = specialise(task.scaled_reward, tests={"isinstance(stage, float)": True})
    ns = {
        "arx_output": _jit(arx),
        "stage_cost": _jit(rebind(task.stage_cost, {})),
        "scaled_reward": _jit(reward),
        "cost_position": _jit(position),
        "termination_cost": _jit(
            rebind(task.termination_cost, {"termination_step_cost": step_cost})
        ),
        "min": mini,
        "max": maxi,
    }
    return _jit(rebind(rows, ns))
