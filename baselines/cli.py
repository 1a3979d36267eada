"""What every command-line script shares: arguments, provenance, safe writes, progress.

A script declares its options as a dataclass, one field per option, each field followed
by its help text as an attribute docstring (the cleanrl style) or carrying it in
``field(metadata={"help": ...})``; :func:`build_parser` turns the dataclass into an
:class:`argparse.ArgumentParser` (``--snake-case`` flags, defaults printed once) and
:func:`parse` returns a filled-in instance:

>>> from dataclasses import dataclass
>>> @dataclass
... class Args:
...     seeds: int = 5
...     '''number of seeds'''
...     quick: bool = False
...     '''smoke run'''
>>> parse(Args, ["--seeds", "3"])
Args(seeds=3, quick=False)

Results come with :func:`provenance` (command line, git commit, package versions, time,
machine) and are written with :func:`atomic_write_text` / :func:`atomic_write_json`
(a crash never leaves a half-written file). Long runs append one JSON row per finished
job to a ``.jsonl`` log (:func:`append_jsonl`) that :func:`load_done` reads back to
resume; :func:`progress` is a tqdm bar when tqdm is installed and a no-op otherwise.

Only the standard library is imported here (no numpy, no gymnasium), so a script's
``--help`` is instant.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import datetime as _dt
import inspect
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import textwrap
import typing
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path
from typing import IO, Any, TypeVar

__all__ = [
    "PACKAGES",
    "append_jsonl",
    "atomic_open",
    "atomic_write_json",
    "atomic_write_text",
    "build_parser",
    "field_help",
    "git_commit",
    "json_object_arg",
    "load_done",
    "parse",
    "progress",
    "provenance",
    "require_writable_dir",
    "rewrite_jsonl",
    "versions",
]

T = TypeVar("T")

#: The distributions whose versions shape the numbers (recorded by :func:`versions`).
PACKAGES = (
    "eha-gym",
    "gymnasium",
    "numpy",
    "scipy",
    "stable-baselines3",
    "sb3-contrib",
    "torch",
    "osqp",
    "clarabel",
    "matplotlib",
    "ray",
)

_ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ arguments
def _attribute_docstrings(cls: type) -> dict[str, str]:
    """The string literal after each annotated field in the class body of ``cls``."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):  # defined in a REPL or a doctest: no source file
        return {}
    docs: dict[str, str] = {}
    body = ast.parse(source).body[0].body  # type: ignore[attr-defined]
    for node, nxt in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def field_help(cls: type) -> dict[str, str]:
    """The help text of each field of a dataclass.

    Parameters
    ----------
    cls : type
        A dataclass.

    Returns
    -------
    dict of str to str
        Field name to help: ``field(metadata={"help": ...})`` if given, else the
        string literal right after the field (an attribute docstring), joined into
        one line; fields inherited from a dataclass base keep the base's text.
        Fields with neither are absent.
    """
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):  # a subclass's text wins over its base's
        if dataclasses.is_dataclass(klass):
            docs.update(_attribute_docstrings(klass))
    for f in dataclasses.fields(cls):
        if "help" in f.metadata:
            docs[f.name] = str(f.metadata["help"])
    return docs


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None if f.default is dataclasses.MISSING else f.default


def _with_default(help_: str, default: Any) -> str:
    """``help_`` with the default appended once (unless it already names one)."""
    if "default" in help_.lower() or default is None or default is False:
        return help_
    if isinstance(default, list | tuple):
        shown = " ".join(str(v) for v in default) or "none"
    else:
        shown = "%(default)s"
    return f"{help_} (default: {shown})".strip()


def _add_field(
    parser: argparse.ArgumentParser,
    f: dataclasses.Field[Any],
    kind: Any,
    help_: str,
) -> None:
    flag = "--" + f.name.replace("_", "-")
    default = _default(f)
    kwargs: dict[str, Any] = {"default": default, "dest": f.name}
    if kind is bool and default is True:
        # "--x / --no-x"; the "%(default)s" keeps argparse from appending it again.
        kwargs.update(action=argparse.BooleanOptionalAction)
        kwargs["help"] = (help_ + " (default: %(default)s)").strip()
    elif kind is bool:
        kwargs.update(action="store_true", help=help_)
    else:
        base = kind
        args = [t for t in typing.get_args(kind) if t is not type(None)]
        if typing.get_origin(kind) is list:
            kwargs["nargs"] = "+"
            base = typing.get_args(kind)[0]
        elif args:  # X | None
            base = args[0]
            if typing.get_origin(base) is list:
                kwargs["nargs"] = "+"
                base = typing.get_args(base)[0]
        kwargs.update(type=base, help=_with_default(help_, default))
        if "choices" in f.metadata:
            kwargs["choices"] = tuple(f.metadata["choices"])
    kwargs.update(f.metadata.get("argparse", {}))
    parser.add_argument(flag, **kwargs)


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the description's layout (usage examples) and wraps option help."""


def build_parser(
    cls: type,
    *,
    prog: str | None = None,
    description: str | None = None,
    epilog: str | None = None,
) -> argparse.ArgumentParser:
    """An argparse parser with one ``--option`` per field of the dataclass ``cls``.

    Parameters
    ----------
    cls : type
        A dataclass whose fields all have defaults. Types: ``bool`` (a flag;
        ``--x/--no-x`` when the default is True), ``int``, ``float``, ``str``,
        ``list[T]`` (``nargs="+"``) and ``T | None``. ``field(metadata=...)`` may give
        ``"help"``, ``"choices"`` (a sequence) and ``"argparse"`` (a dict of extra
        keyword arguments of ``add_argument``, e.g. ``{"action": "append"}``).
    prog, description, epilog : str, optional
        As for :class:`argparse.ArgumentParser` (the description keeps its line
        breaks: put the usage examples there).

    Returns
    -------
    argparse.ArgumentParser
        Each option's help ends with its default, printed once (not for flags that
        default to off or for options whose help already names the default).
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"build_parser needs a dataclass, got {cls!r}")
    parser = argparse.ArgumentParser(
        prog=prog, description=description, epilog=epilog, formatter_class=_Formatter
    )
    docs = field_help(cls)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        _add_field(parser, f, hints[f.name], docs.get(f.name, ""))
    return parser


def parse(
    cls: type[T],
    argv: Sequence[str] | None = None,
    parser: argparse.ArgumentParser | None = None,
) -> T:
    """Parse ``argv`` (default ``sys.argv[1:]``) into an instance of dataclass ``cls``.

    ``parser`` defaults to ``build_parser(cls)``; pass one to keep it for
    ``parser.error`` in the script's own checks.
    """
    p = parser if parser is not None else build_parser(cls)
    ns = p.parse_args(None if argv is None else list(argv))
    return cls(**vars(ns))


def json_object_arg(text: str | None, what: str) -> dict[str, Any]:
    """Parse a command-line JSON object given inline or as the path of a JSON file.

    Parameters
    ----------
    text : str or None
        The option's value (None: the option was not given, an empty dict).
    what : str
        The option's name without the dashes, for the error message.

    Raises
    ------
    ValueError
        If the text is neither a JSON object nor a file holding one.
    """
    if text is None:
        return {}
    source = text
    if not text.lstrip().startswith("{") and Path(text).is_file():
        source = Path(text).read_text()
    try:
        value = json.loads(source)
    except ValueError as e:
        raise ValueError(
            f"--{what} must be a JSON object or a JSON file, got {text!r}: {e}"
        ) from e
    if not isinstance(value, dict):
        raise ValueError(f"--{what} must be a JSON object, got {text!r}")
    return value


# ------------------------------------------------------------------ provenance
def git_commit(root: str | os.PathLike[str] | None = None) -> str | None:
    """The HEAD commit at ``root``, with ``'-dirty'`` if tracked files changed.

    ``root`` defaults to this package's repository. Returns None outside a git
    checkout or without git.
    """
    cwd = Path(root) if root is not None else _ROOT

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", *args], cwd=cwd, capture_output=True, text=True, check=True
        ).stdout.strip()

    try:
        sha = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.CalledProcessError):
        return None
    return sha + ("-dirty" if dirty else "")


def versions(packages: Sequence[str] = PACKAGES) -> dict[str, str | None]:
    """Python's version and the installed version of each package (None if absent)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in packages:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def provenance(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Where a result comes from.

    Parameters
    ----------
    argv : sequence of str, optional
        The command line (default ``sys.argv``: script path and arguments).

    Returns
    -------
    dict
        ``command`` (``python <argv>``, shell-quoted), ``commit`` (see
        :func:`git_commit`), ``versions`` (see :func:`versions`), ``created`` (UTC,
        ISO 8601, seconds) and ``machine`` (architecture and core count).
    """
    args = list(sys.argv if argv is None else argv)
    return {
        "command": "python " + shlex.join(args),
        "commit": git_commit(),
        "versions": versions(),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()} {os.cpu_count()} cores",
    }


# ------------------------------------------------------------------ files
def require_writable_dir(path: str | os.PathLike[str]) -> Path:
    """Create the folder ``path`` if needed and check that files can be written in it.

    Raises
    ------
    SystemExit
        With a message naming the folder, before any work is done.
    """
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=p, prefix=".write-test-"):
            pass
    except OSError as e:
        raise SystemExit(
            f"error: output folder {str(p)!r} is not writable: {e.strerror or e}"
        ) from e
    return p


@contextmanager
def _atomic(path: Path) -> Iterator[IO[str]]:
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with tmp.open("w", newline="") as f:
            yield f
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and :func:`os.replace`.

    A crash leaves either the old file or the new one, never half of one.
    """
    with _atomic(Path(path)) as f:
        f.write(text)


def atomic_write_json(path: str | os.PathLike[str], obj: Any, **kwargs: Any) -> None:
    """:func:`atomic_write_text` of ``json.dumps(obj, **kwargs)`` plus a newline."""
    atomic_write_text(path, json.dumps(obj, **kwargs) + "\n")


@contextmanager
def atomic_open(path: str | os.PathLike[str]) -> Iterator[IO[str]]:
    """A text file for writing that replaces ``path`` only when closed cleanly."""
    with _atomic(Path(path)) as f:
        yield f


def load_done(
    path: str | os.PathLike[str], key: Callable[[dict[str, Any]], tuple[Any, ...]]
) -> dict[tuple[Any, ...], dict[str, Any]]:
    """The finished rows of a JSON-lines log, by ``key(row)``.

    Lines cut by a crash (not valid JSON) and rows with a true ``"error"`` are left
    out: those jobs run again on resume. A missing file gives an empty dict; a later
    row replaces an earlier one with the same key.
    """
    done: dict[tuple[Any, ...], dict[str, Any]] = {}
    p = Path(path)
    if not p.exists():
        return done
    for line in p.read_text().splitlines():
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(row, dict) and not row.get("error"):
            done[key(row)] = row
    return done


def rewrite_jsonl(
    path: str | os.PathLike[str], rows: typing.Iterable[Mapping[str, Any]]
) -> None:
    """Replace the log at ``path`` with ``rows``, one JSON object a line (atomically).

    Done before appending on resume: a line cut by a crash must not swallow the first
    row appended after it.
    """
    atomic_write_text(path, "".join(json.dumps(r, default=str) + "\n" for r in rows))


def append_jsonl(f: IO[str], row: Mapping[str, Any]) -> None:
    """Append ``row`` as one JSON line to the open file ``f`` and flush it."""
    f.write(json.dumps(row, default=str) + "\n")
    f.flush()


# ------------------------------------------------------------------ progress
class _NoBar:
    def update(self, n: int = 1) -> None:
        """Do nothing (no tqdm, or progress turned off)."""

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        """Do nothing."""

    def close(self) -> None:
        """Do nothing."""


@contextmanager
def progress(
    total: int,
    *,
    enabled: bool = True,
    unit: str = "job",
    desc: str | None = None,
    bar_format: str | None = None,
) -> Iterator[Any]:
    """A progress bar on stderr with ``update(n)``: tqdm if installed, else a no-op.

    Parameters
    ----------
    total : int
        Number of steps.
    enabled : bool
        False gives the no-op bar (``--no-progress``).
    unit, desc : str
        tqdm's unit and description.
    bar_format : str, optional
        tqdm's ``bar_format`` (e.g. without its rate-based time left).
    """
    bar: Any = _NoBar()
    if enabled:
        try:
            from tqdm import tqdm

            bar = tqdm(
                total=total, unit=unit, desc=desc, file=sys.stderr,
                bar_format=bar_format,
            )  # fmt: skip
        except ImportError:
            pass
    try:
        yield bar
    finally:
        bar.close()
