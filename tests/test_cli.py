"""baselines.cli: dataclass arguments, provenance, atomic writes, resumable logs."""

from __future__ import annotations

import json
import os
import subprocess
from dataclasses import dataclass, field
from typing import Literal

import pytest
from tyro.conf import UseAppendAction

from baselines import cli


@dataclass
class Demo:
    """Arguments of a demo script."""

    out: str = "results"
    """output folder"""
    seeds: int = 5
    """number of seeds"""
    scale: float = 0.5
    """a scale [V]"""
    names: list[str] = field(default_factory=lambda: ["a", "b"])
    """names to run"""
    workers: int | None = None
    """worker processes (default: all cores)"""
    backend: Literal["serial", "process"] = "serial"
    """where jobs run"""
    agent: UseAppendAction[list[str]] = field(default_factory=list)
    """extra checkpoint (repeatable)"""
    quick: bool = False
    """smoke run"""
    progress: bool = True
    """show a progress bar"""


def test_parse_fills_every_type():
    a = cli.Parser(Demo).parse([
        "--seeds", "3", "--scale", "2.5", "--names", "x", "y", "z",
        "--workers", "2", "--backend", "process", "--agent", "p1",
        "--agent", "p2", "--quick", "--no-progress",
    ])  # fmt: skip
    assert a == Demo(
        out="results",
        seeds=3,
        scale=2.5,
        names=["x", "y", "z"],
        workers=2,
        backend="process",
        agent=["p1", "p2"],
        quick=True,
        progress=False,
    )
    assert cli.Parser(Demo).parse([]) == Demo()


def test_help_gives_every_option_its_text(capsys):
    with pytest.raises(SystemExit):
        cli.Parser(Demo).parse(["--help"])
    text = " ".join(capsys.readouterr().out.replace("│", " ").split())
    for phrase in (
        "output folder (default: results)",
        "number of seeds (default: 5)",
        "a scale [V] (default: 0.5)",
        "worker processes (default: all cores)",
        "where jobs run (default: serial)",
        "extra checkpoint (repeatable)",
        "smoke run",
        "show a progress bar",
        "--no-progress",
    ):
        assert phrase in text, phrase


def test_bad_choice_and_bad_type_name_the_value(capsys):
    with pytest.raises(SystemExit):
        cli.Parser(Demo).parse(["--backend", "gpu"])
    err = capsys.readouterr().err
    assert "gpu" in err and "serial" in err and "process" in err
    with pytest.raises(SystemExit):
        cli.Parser(Demo).parse(["--seeds", "many"])
    assert "many" in capsys.readouterr().err


def test_parser_error_names_the_script(capsys):
    parser = cli.Parser(Demo, prog="demo.py")
    with pytest.raises(SystemExit) as exit_:
        parser.error("--seeds must be >= 1, got 0")
    assert exit_.value.code == 2
    assert capsys.readouterr().err == "demo.py: error: --seeds must be >= 1, got 0\n"
    with pytest.raises(TypeError, match="needs a dataclass"):
        cli.Parser(dict)


def test_json_object_arg(tmp_path):
    assert cli.json_object_arg(None, "x") == {}
    assert cli.json_object_arg('{"a": 1}', "x") == {"a": 1}
    p = tmp_path / "h.json"
    p.write_text('{"b": 2}')
    assert cli.json_object_arg(str(p), "x") == {"b": 2}
    with pytest.raises(ValueError, match="--x must be a JSON object, got '\\[1\\]'"):
        cli.json_object_arg("[1]", "x")
    with pytest.raises(ValueError, match="--x must be a JSON object or a JSON file"):
        cli.json_object_arg("nope", "x")


def test_git_commit_marks_a_dirty_tree(tmp_path):
    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "f.txt").write_text("1")
    git("add", "f.txt")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c")
    sha = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=tmp_path, capture_output=True, text=True
    ).stdout.strip()
    assert cli.git_commit(tmp_path) == sha
    (tmp_path / "f.txt").write_text("2")
    assert cli.git_commit(tmp_path) == sha + "-dirty"
    (tmp_path / "untracked.txt").write_text("x")  # untracked files do not count
    (tmp_path / "f.txt").write_text("1")
    assert cli.git_commit(tmp_path) == sha
    assert cli.git_commit(tmp_path / "missing") is None  # no such folder


def test_provenance_fields():
    p = cli.provenance(["scripts/x.py", "--out", "a b"])
    assert p["command"] == "python scripts/x.py --out 'a b'"
    assert set(p) == {"command", "commit", "versions", "created", "machine"}
    assert p["versions"]["python"].count(".") == 2
    assert p["versions"]["numpy"] is not None
    assert p["created"].endswith("+00:00")
    assert f"{os.cpu_count()} cores" in p["machine"]


def test_atomic_writes_leave_the_old_file_on_a_crash(tmp_path):
    path = tmp_path / "a.json"
    cli.atomic_write_json(path, {"x": 1})
    assert json.loads(path.read_text()) == {"x": 1}
    with pytest.raises(RuntimeError), cli.atomic_open(path) as f:
        f.write('{"x": ')
        raise RuntimeError("crash mid-write")
    assert json.loads(path.read_text()) == {"x": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]
    cli.atomic_write_text(path, "done")
    assert path.read_text() == "done"


def test_jsonl_log_resume(tmp_path):
    log = tmp_path / "r.jsonl"

    def key(r):
        return (r["k"],)

    assert cli.load_done(log, key) == {}
    with log.open("a") as f:
        cli.append_jsonl(f, {"k": 1, "v": 1.0})
        cli.append_jsonl(f, {"k": 2, "error": "boom"})
        cli.append_jsonl(f, {"k": 3, "v": 3.0})
        f.write('{"k": 4, "v"')  # cut by a crash
    done = cli.load_done(log, key)
    assert set(done) == {(1,), (3,)}
    cli.rewrite_jsonl(log, done.values())
    with log.open("a") as f:
        cli.append_jsonl(f, {"k": 4, "v": 4.0})
    assert [json.loads(x)["k"] for x in log.read_text().splitlines()] == [1, 3, 4]


def test_require_writable_dir(tmp_path):
    assert cli.require_writable_dir(tmp_path / "new").is_dir()
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(SystemExit, match="output folder .*file.* is not writable"):
        cli.require_writable_dir(blocker / "sub")


def test_progress_counts_and_can_be_off(capsys):
    with cli.progress(3, enabled=False) as bar:
        bar.update(3)
    assert capsys.readouterr().err == ""
    with cli.progress(3) as bar:
        for _ in range(3):
            bar.update(1)
    assert "3/3" in capsys.readouterr().err


@dataclass
class DemoChild(Demo):
    """A subclass: inherits the fields (and help) of Demo, adds one."""

    extra: int = 1
    """one more option"""


def test_inherited_fields_parse():
    assert cli.Parser(DemoChild).parse(["--extra", "2", "--seeds", "1"]).extra == 2
