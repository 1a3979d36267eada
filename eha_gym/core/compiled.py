"""Compiled kernels of the physical rigs and of the ARX vector step (optional, numba).

The physics of ``EHA-Physical-v1`` (:mod:`eha_gym.core.hydraulics`) is written
once, over a :class:`~eha_gym.core.rig.Backend` of elementwise functions:
on Python floats (``MATH``) for one plant, on
numpy arrays (``NUMPY``, one numpy call per float operation: their cost at N = 1024
is the calls') for batches. This module runs **the same Python functions** compiled
by numba, one row at a time on floats, in a compiled loop over the rows: the third
backend of the one physics. Where it is enabled the batch kernels and the single
plants (:class:`OneRow`: a loop of one row) step on
it, bit for bit the float path.

How the same source becomes compilable:

* :func:`backend` is a ``Backend`` of ``numba.njit`` functions with the semantics
  of ``MATH`` (Python's ``max``/``min`` for two arguments, ``rig.clip_scalar``,
  ``rig.where_scalar``), passed to the physics as its ``ops`` argument (built
  inside the compiled row loop).
* The physics functions are recompiled with their callees (module globals such as
  ``_rates``, ``inverse3``, or the module ``rig`` of ``rig.solve3``) bound to their
  compiled copies (:func:`rebind`).
* ``_rates(..., jac)`` returns 13 (v0) or 8 (v1) values when ``jac`` and 4
  otherwise: numba cannot type a function whose return type depends on a runtime
  bool, and does not prune ``if not jac:`` for a constant argument. The callers
  pass ``jac`` as the constant ``True`` or ``False``; :func:`by_flag` compiles two
  copies of ``_rates`` with the ``if`` on ``jac`` folded away (:func:`specialise`,
  a mechanical AST edit of the unchanged source) and picks one per call site from
  numba's literal type of the constant. (``numba.literally`` inside ``_rates``
  would put numba into the shared physics, which the core must run without.)
* ``hydraulics._period``'s batch-only branch (``isinstance(enter, np.ndarray) and
  enter.ndim``: refine the rows that enter a contact) is folded to its ``else``:
  on one row, the scalar refinement, which is exactly what the single plant runs.
* A constant integer exponent (``w ** 5``) is made a float (``w ** 5.0``): what
  CPython computes for a float base, where numba would multiply.

Arithmetic: the compiled functions call the C library's ``exp``, ``log``, ``tanh``
and ``pow`` as Python's ``math`` and float operators do, with no fast-math and
no fused multiply-add, so a row of the compiled kernel is its single plant bit
for bit (tested; the numpy kernel is not: numpy's SIMD ``tanh``, ``exp``, ...
differ by ~1 ulp). Division by zero and overflow give inf/nan as in numpy
(``error_model="numpy"``), where Python's floats would raise: a diverging row
comes out non-finite, for the caller's finite test, as from the numpy kernel.

The ARX vector env: :func:`arx_vector_kernel` compiles the row loop of
:class:`~eha_gym.vector_env.EHAVectorEnv`'s step (``vector_env._fused_rows``: the
plant, the cost and reward, the measurement, the observation row), its calls of
:func:`~eha_gym.core.dynamics.arx_output` and of :mod:`eha_gym.core.task`'s
functions bound to compiled copies of their float paths (the batch branches folded
by :func:`specialise`), so that the vector env's arithmetic is one loop instead of
~45 numpy calls, with the numpy calls' results bit for bit.

Use: :func:`enabled` says whether the kernels are used. They are when numba is
importable (``pip install eha-gym[fast]``) unless the environment variable
``EHA_GYM_NUMBA`` is ``0`` (read at every call: tests and benchmarks switch it
at run time); otherwise the numpy kernels run. The kernels are compiled on first
use (:func:`physical_kernel`, :func:`hydraulic_kernel`: ~2 s each on the project's
machine, once per process; numba's on-disk cache is not used, see :func:`_jit`).
"""

from __future__ import annotations

import ast
import contextlib
import inspect
import math
import os
import textwrap
import types
from collections.abc import Callable, Iterable, Iterator, Mapping
from functools import cache
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "ENV_VAR",
    "OneRow",
    "RewardTuple",
    "arx_vector_kernel",
    "available",
    "backend",
    "batch_step",
    "by_flag",
    "enabled",
    "hydraulic_kernel",
    "hydraulic_rows",
    "kernels",
    "rebind",
    "reward_tuple",
    "row_table",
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


# ------------------------------------------------------------------ backend


def _jit(fn: Callable[..., Any]) -> Any:
    """``numba.njit`` with inf/nan instead of ZeroDivisionError.

    Not ``cache=True``: the functions compiled here are copies with rebound
    globals or edited source under the original's name and file, which numba's
    cache would key alike (the two ``_rates`` copies of :func:`by_flag` have the
    same name, line and signature) and whose generated row loops have no file.
    """
    import numba

    return numba.njit(error_model="numpy")(fn)


def _exp(x: float) -> float:
    return math.exp(x)


def _log(x: float) -> float:
    return math.log(x)


def _sqrt(x: float) -> float:
    return math.sqrt(x)


def _tanh(x: float) -> float:
    return math.tanh(x)


def _maximum(a: Any, b: Any) -> Any:
    return b if b > a else a  # Python's max(a, b): a unless b is greater


def _minimum(a: Any, b: Any) -> Any:
    return b if b < a else a  # Python's min(a, b)


def _any(x: Any) -> bool:
    return bool(x)


@cache
def backend() -> Any:
    """The compiled ``Backend``: ``MATH``'s semantics, as numba functions."""
    from eha_gym.core import rig

    return rig.Backend(
        _jit(_exp),
        _jit(_log),
        _jit(_sqrt),
        _jit(_tanh),
        _jit(rig.clip_scalar),
        _jit(rig.where_scalar),
        _jit(_maximum),
        _jit(_minimum),
        _jit(_any),
    )


def by_flag(fn: Callable[..., Any], flag: str, overrides: Mapping[str, Any]) -> Any:
    """One compiled function for ``fn(..., flag)`` called with a constant flag.

    Two copies of ``fn`` are compiled, :func:`specialise`-d for ``flag`` True and
    False (globals ``overrides`` on top of ``fn``'s); a numba overload of a stub
    with ``fn``'s signature picks one per call site from the literal type numba
    gives the constant. A non-constant flag does not compile (TypingError).
    """
    import numba
    from numba.extending import overload

    ns = {**fn.__globals__, **overrides}
    impls = {v: _jit(specialise(fn, {flag: v}, namespace=ns)) for v in (True, False)}
    params = list(inspect.signature(fn).parameters)
    if flag not in params:
        raise ValueError(f"{fn.__name__} has no argument {flag!r}")
    pos = params.index(flag)
    arglist = ", ".join(params)
    scope: dict[str, Any] = {}
    exec(f"def stub({arglist}):\n    raise NotImplementedError", scope)  # noqa: S102
    stub = scope["stub"]
    stub.__name__ = stub.__qualname__ = f"{fn.__name__}__by_{flag}"

    def typer(*args: Any) -> Any:
        value = args[pos]
        if not isinstance(value, numba.types.BooleanLiteral):
            return None  # numba then retries with literal types
        impl_scope = {"impl": impls[bool(value.literal_value)]}
        src = f"def call({arglist}):\n    return impl({arglist})"
        exec(src, impl_scope)  # noqa: S102
        return impl_scope["call"]

    typer.__signature__ = inspect.signature(stub)  # type: ignore[attr-defined]
    overload(stub)(typer)
    return stub


def _rows_kernel(
    name: str,
    period: Any,
    consts: Iterable[tuple[str, Any]],
    nx: int,
    outputs: str,
    extra: Mapping[str, Any],
) -> Any:
    """A compiled loop over rows: each row's constants from its table row.

    ``consts`` names the NamedTuple classes whose fields fill a table row, in
    order; ``outputs`` is the loop body's code after ``res = period(...)``.
    """
    ops = backend()
    fns = [f"_ops_{f}" for f in ops._fields]
    lines = [
        f"def {name}(tab, key, x, u, n, h, out, *more):",
        # the backend built here from global dispatchers: as an argument, numba
        # would type the tuple of 9 dispatchers at every call (~0.1-1 ms)
        f"    ops = Backend({', '.join(fns)})",
        "    for j in range(x.shape[0]):",
        "        r = tab[key[j]]",
    ]
    args, col = [], 0
    for var, cls in consts:
        nf = len(cls._fields)
        fields = ", ".join(f"r[{col + i}]" for i in range(nf))
        lines.append(f"        {var} = {cls.__name__}({fields})")
        args.append(var)
        col += nf
    state = ", ".join(f"x[j, {i}]" for i in range(nx))
    lines.append(f"        st = ({state},)")
    lines.append(f"        res = _period({', '.join(args)}, ops, st, u[j], n, h)")
    lines.extend(textwrap.indent(textwrap.dedent(outputs), " " * 8).splitlines())
    ns: dict[str, Any] = {"_period": period, "Backend": type(ops), **extra}
    ns.update(zip(fns, ops, strict=True))
    ns.update({cls.__name__: cls for _, cls in consts})
    exec("\n".join(lines), ns)  # noqa: S102
    return _jit(ns[name])


@cache
def hydraulic_kernel() -> Any:
    """The compiled row loop of ``EHA-Physical-v1`` (compiled once, lazily).

    ``kernel(tab, key, x, u, n, h, out, impact, peak, press)``: as
    :func:`physical_kernel` with the fields of ``_C`` then ``_Valve`` per table
    row; also the row's impact speed, peak pressure and the end state's chamber
    pressures, as :func:`eha_gym.core.hydraulics.step_rows` returns them.
    """
    from eha_gym.core import hydraulics as hy
    from eha_gym.core import rig

    P = hy.KERNEL_PARTS

    jrig = types.ModuleType("rig_compiled")
    jrig.GAMMA = rig.GAMMA  # type: ignore[attr-defined]
    jrig.inverse3 = _jit(rebind(rig.inverse3, {}))  # type: ignore[attr-defined]
    jrig.solve3 = _jit(rebind(rig.solve3, {}))  # type: ignore[attr-defined]
    jrig.ros2_update = _jit(rebind(rig.ros2_update, {}))  # type: ignore[attr-defined]
    base = {"rig": jrig}
    rates = by_flag(P["_rates"], "jac", base)
    sub = _jit(rebind(P["_substep"], {**base, "_rates": rates}))
    spool = _jit(rebind(P["_spool_step"], {}))
    refine = _jit(rebind(P["_refine"], {"_spool_step": spool, "_substep": sub}))
    ns = {
        **P["_period"].__globals__,
        "_spool_step": spool,
        "_substep": sub,
        "_refine": refine,
    }
    batch_only = "isinstance(enter, np.ndarray) and enter.ndim"
    period = _jit(specialise(P["_period"], tests={batch_only: False}, namespace=ns))
    pressure = _jit(rebind(P["_pressure"], {}))
    outputs = """
        xs, imp, pk = res
        for i in range(7):
            out[j, i] = xs[i]
        impact, peak, press = more
        impact[j] = imp
        peak[j] = pk
        y1 = xs[0]
        press[j, 0] = _pressure(c, ops, xs[2], c.V0a + c.Aa * y1)[0]
        press[j, 1] = _pressure(c, ops, xs[3], c.V0b + c.Ab * (c.L - y1))[0]
    """
    consts = [("c", P["_C"]), ("vl", P["_Valve"])]
    return _rows_kernel(
        "hydraulic_rows_kernel",
        period,
        consts,
        hy.NX,
        outputs,
        {"_pressure": pressure},
    )


# ------------------------------------------------------------------ drivers


def row_table(
    consts: Iterable[Any], lead: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """The constants of the rows of a batch as ``(tab, key)``.

    ``consts`` are NamedTuples whose fields are floats (every row) or arrays that
    broadcast to the batch's leading shape ``lead``, as the numpy kernels take
    them; row ``j`` of the flattened batch has the constants ``tab[key[j]]``.
    """
    fields = [f for t in consts for f in t]
    n = math.prod(lead)
    if all(np.ndim(f) == 0 for f in fields):
        tab = np.array([fields], dtype=np.float64)
        return tab, np.zeros(n, dtype=np.intp)
    cols = [
        np.broadcast_to(np.asarray(f, dtype=np.float64), lead).reshape(n)
        for f in fields
    ]
    return np.ascontiguousarray(np.stack(cols, axis=1)), np.arange(n, dtype=np.intp)


def batch_step(
    rows: Callable[..., Any],
    consts: Iterable[Any],
    x: Any,
    u: Any,
    nx: int,
    dt: float,
    substeps: int,
) -> np.ndarray:
    """:func:`eha_gym.core.rig.batch_step` on a compiled kernel.

    The same checks and errors (:func:`~eha_gym.core.rig.batch_inputs`), then
    ``rows(tab, key, x, u, substeps, dt / substeps)`` (:func:`physical_rows` or
    :func:`hydraulic_rows`: its new states, or a tuple led by them) on the
    flattened batch, in the shape of ``x``.
    """
    from eha_gym.core import rig

    rig.check_substeps(dt, substeps)
    xa, ua = rig.batch_inputs(x, u, nx)
    lead = xa.shape[:-1]
    n = math.prod(lead)
    tab, key = row_table(consts, lead)
    flat = np.ascontiguousarray(xa.reshape(n, nx))
    uf = np.ascontiguousarray(ua.reshape(n))
    out = rows(tab, key, flat, uf, int(substeps), dt / substeps)
    if isinstance(out, tuple):
        out = out[0]
    return np.asarray(out.reshape(xa.shape), dtype=np.float64)


def hydraulic_rows(
    tab: np.ndarray, key: np.ndarray, x: np.ndarray, u: np.ndarray, n: int, h: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """v1: ``(x1, impact, peak, pressures)`` of the rows ``x`` (N, 7).

    As :func:`eha_gym.core.hydraulics.step_rows` returns them. ``tab`` (m, 36)
    holds per row the fields of ``hydraulics._C`` then ``hydraulics._Valve``;
    row ``j`` uses ``tab[key[j]]``. No checks.
    """
    N = x.shape[0]
    out, impact, peak = np.empty_like(x), np.empty(N), np.empty(N)
    press = np.empty((N, 2))
    hydraulic_kernel()(tab, key, x, u, n, h, out, impact, peak, press)
    return out, impact, peak, press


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


# ------------------------------------------------------------------ one row

_KEY0 = np.zeros(1, dtype=np.intp)


class OneRow:
    """One plant's period on a compiled row kernel, in buffers of its own.

    :class:`~eha_gym.core.physical.PhysicalPlant` and
    :class:`~eha_gym.core.hydraulics.HydraulicPlant` step on it where the kernels
    are :func:`enabled`: the same ``_period``, a loop of one row, bit for bit the
    float path. The buffers are reused at every period (one object per plant:
    not shared between threads); fresh arrays cost ~1 us of the ~3 us a period
    takes.

    Parameters
    ----------
    nx : int
        State size (6 for v0, 7 for v1).
    """

    def __init__(self, nx: int) -> None:
        self._x = np.empty((1, nx))
        self._u = np.empty(1)
        self._out = np.empty((1, nx))
        self._impact, self._peak = np.empty(1), np.empty(1)
        self._press = np.empty((1, 2))

    def hydraulic(
        self, tab: np.ndarray, state: tuple[float, ...], u: float, n: int, h: float
    ) -> tuple[tuple[float, ...], float, float]:
        """v1: ``(state, impact, peak)`` of ``hydraulics._period`` on floats, compiled.

        ``tab``: the one row of :func:`row_table` of ``(c, vl)``.
        """
        self._x[0] = state
        self._u[0] = u
        hydraulic_kernel()(
            tab, _KEY0, self._x, self._u, n, h,
            self._out, self._impact, self._peak, self._press,
        )  # fmt: skip
        return (
            tuple(self._out[0].tolist()),
            float(self._impact[0]),
            float(self._peak[0]),
        )
