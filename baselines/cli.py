"""What every command-line script shares: arguments, provenance, safe writes, progress.

A script declares its options as a dataclass, one field per option, each field followed
by its help text as an attribute docstring (the cleanrl style); :meth:`Parser.parse`
reads the command line into an instance with tyro, and :meth:`Parser.error` reports
the script's own checks.

Results come with :func:`provenance` (command line, git commit, package versions, time,
machine) and are written with :func:`atomic_write_text` / :func:`atomic_write_json`
(a crash never leaves a half-written file). Long runs append one JSON row per finished
job to a ``.jsonl`` log (:func:`append_jsonl`) that :func:`load_done` reads back to
resume; :func:`progress` is a tqdm bar when tqdm is installed and a no-op otherwise.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path
from typing import IO, Any, Literal, NoReturn, TypeVar

__all__ = [
    "PACKAGES",
    "append_jsonl",
    "atomic_open",
    "atomic_write_json",
    "atomic_write_text",
    "Parser",
    "git_commit",
    "json_object_arg",
    "load_done",
    "progress",
    "provenance",
    "replace_between",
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
    "clarabel",
    "matplotlib",
    "ray",
)

_ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ arguments
@dataclasses.dataclass
class BackendOptions:
    """Options of a script whose jobs run on a backend (``Parser.check_backend``)."""

    backend: Literal["serial", "process", "ray"] = "process"
    """Where jobs run: serial, process (a local pool) or ray."""
    workers: int | None = None
    """Jobs at once for process/ray (default: all cores)."""
    address: str | None = None
    """Ray cluster address for --backend ray (default: a local cluster)."""
    resume: bool = False
    """Keep the finished rows of OUT/results.jsonl and run only the missing jobs."""


class Parser:
    """The command line of a dataclass of options, parsed by tyro (as cleanrl does).

    Each field is a ``--snake-case`` option; its help is the attribute docstring
    after the field. ``Literal[...]`` types give choices, ``list[T]`` several
    values, ``tyro.conf.UseAppendAction[list[T]]`` a repeatable option.
    :meth:`error` reports a script's own checks as argparse does.

    >>> from dataclasses import dataclass
    >>> @dataclass
    ... class Args:
    ...     seeds: int = 5
    ...     quick: bool = False
    >>> Parser(Args).parse(["--seeds", "3", "--quick"])
    Args(seeds=3, quick=True)
    """

    def __init__(
        self, cls: type[Any], *, prog: str | None = None, description: str | None = None
    ) -> None:
        if not dataclasses.is_dataclass(cls):
            raise TypeError(f"Parser needs a dataclass, got {cls!r}")
        self.cls, self.prog, self.description = cls, prog, description

    def parse(self, argv: Sequence[str] | None = None) -> Any:
        """Parse ``argv`` (default ``sys.argv[1:]``) into an instance of the class."""
        import tyro

        return tyro.cli(
            self.cls,
            args=None if argv is None else list(argv),
            prog=self.prog,
            description=self.description,
            # One flag per bool: --x for a default False, --no-x for a default True.
            config=(tyro.conf.FlagCreatePairsOff,),
        )

    def check_backend(self, args: Any) -> None:
        """Exit with a message if ``args``' backend, workers and address don't fit.

        ``--address`` needs ``--backend ray``; Ray asked for without its extra, or a
        bad worker count, is named (:func:`baselines.common.backends.check_backend`).
        """
        from baselines.common.backends import check_backend

        if args.address is not None and args.backend != "ray":
            self.error(f"--address needs --backend ray, got --backend {args.backend}")
        try:  # before any work
            check_backend(args.backend, args.workers, args.address)
        except (ValueError, ImportError) as e:
            self.error(f"--backend {args.backend}: {e}")

    def check_at_least(self, args: Any, low: int, *names: str) -> None:
        """Exit naming the first option of ``names`` below ``low`` (None: not given)."""
        for name in names:
            if (value := getattr(args, name)) is not None and value < low:
                self.error(f"--{name.replace('_', '-')} must be >= {low}, got {value}")

    def check_names(
        self, flag: str, given: Sequence[str], known: Sequence[str]
    ) -> None:
        """Exit naming the values of ``--flag`` not in ``known`` (or none given)."""
        bad = [x for x in given if x not in known]
        if bad or not given:
            what = f"unknown {bad}" if bad else "names nothing"
            self.error(f"--{flag}: {what}; expected some of {known}")

    def error(self, message: str) -> NoReturn:
        """Print ``prog: error: message`` to stderr and exit with status 2."""
        prog = self.prog or Path(sys.argv[0]).name
        print(f"{prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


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


def versions() -> dict[str, str | None]:
    """Python's version and that of each of :data:`PACKAGES` (None if absent)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in PACKAGES:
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
def atomic_open(path: str | os.PathLike[str]) -> Iterator[IO[str]]:
    """A text file for writing that replaces ``path`` only when closed cleanly."""
    path = Path(path)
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
    with atomic_open(path) as f:
        f.write(text)


def atomic_write_json(path: str | os.PathLike[str], obj: Any, **kwargs: Any) -> None:
    """:func:`atomic_write_text` of ``json.dumps(obj, **kwargs)`` plus a newline."""
    atomic_write_text(path, json.dumps(obj, **kwargs) + "\n")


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


def pending(
    log: str | os.PathLike[str],
    jobs: Sequence[Any],
    key: Callable[[dict[str, Any]], tuple[Any, ...]],
    resume: bool,
) -> tuple[dict[tuple[Any, ...], dict[str, Any]], list[Any]]:
    """The finished rows of ``log`` and the ``jobs`` still to run (by ``job.key``).

    With ``resume`` the log keeps its finished rows (:func:`load_done`), else it
    starts empty; the count goes to stderr.
    """
    done = load_done(log, key) if resume else {}
    rewrite_jsonl(log, done.values())
    todo = [j for j in jobs if j.key not in done]
    print(f"{len(jobs)} jobs ({len(jobs) - len(todo)} already done)", file=sys.stderr)
    return done, todo


def rewrite_jsonl(
    path: str | os.PathLike[str], rows: Iterable[Mapping[str, Any]]
) -> None:
    """Replace the log at ``path`` with ``rows``, one JSON object a line (atomically).

    Done before appending on resume: a line cut by a crash must not swallow the first
    row appended after it. A log that already holds exactly ``rows`` is left as it
    is, so that a second run on the same log (an export beside a running sweep)
    does not cut off the first one's appends.
    """
    text = "".join(json.dumps(r, default=str) + "\n" for r in rows)
    p = Path(path)
    if not (p.exists() and p.read_text() == text):
        atomic_write_text(path, text)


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
    bar_format: str | None = None,
) -> Iterator[Any]:
    """A progress bar on stderr with ``update(n)``: tqdm if installed, else a no-op.

    Parameters
    ----------
    total : int
        Number of steps.
    enabled : bool
        False gives the no-op bar (``--no-progress``).
    bar_format : str, optional
        tqdm's ``bar_format`` (e.g. without its rate-based time left).
    """
    bar: Any = _NoBar()
    if enabled:
        try:
            from tqdm import tqdm

            bar = tqdm(
                total=total, unit="job", file=sys.stderr, bar_format=bar_format
            )  # fmt: skip
        except ImportError:
            pass
    try:
        yield bar
    finally:
        bar.close()


def replace_between(text: str, start: str, end: str, block: str) -> str:
    """``text`` with ``block`` between the marker lines ``start`` and ``end``.

    Raises ValueError naming the markers when they are missing or out of order.
    """
    i, j = text.find(start), text.find(end)
    if i < 0 or j < i:
        raise ValueError(
            f"the markers {start!r} ... {end!r} are missing or out of order"
        )
    return text[: i + len(start)] + "\n" + block + "\n" + text[j:]
