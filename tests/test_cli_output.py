"""The CLI's output directory: checked before any work (issue 14 item 4), and whole or absent
after SIGTERM (item 5).

Tests run as root in CI, where permission bits stop nothing: a read-only output is made in
ways that fail for root too (a path under a regular file, a folder in /proc), and the
permission check itself runs in a subprocess under an unprivileged user id."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
import trimesh

import vpq_jax._cli._common
import vpq_jax._cli._main
from vpq_jax._cli._common import check_out as _check_out
from vpq_jax._cli._main import main

ROOT = Path(__file__).resolve().parents[1]

# every command that writes an output directory, with small settings
COMMANDS = {
    "sphere": ["sphere", "{mesh}", "--views", "12", "--resolution", "16"],
    "verify": ["verify", "{mesh}", "--views", "12", "--resolution", "16"],
    "best-view": ["best-view", "{mesh}", "--starts", "1", "--resolution", "16"],
    "select": ["select", "{mesh}", "--n", "2", "--candidates", "12", "--resolution", "16"],
    "demo": ["demo", "--resolution", "16"],
    "path": ["path", "{mesh}", "--frames", "8", "--views", "2", "--video", "none"],
    "smooth": ["smooth", "{mesh}", "{eyes}", "--video", "none"],
}


@pytest.fixture
def inputs(tmp_path: Path) -> dict[str, str]:
    mesh = tmp_path / "box.obj"
    trimesh.creation.box().export(mesh)
    eyes = tmp_path / "eyes.txt"
    eyes.write_text("3 0 0\n0 3 0\n0 0 3\n")
    return {"mesh": str(mesh), "eyes": str(eyes)}


def _no_work(monkeypatch) -> None:
    """Make loading a mesh (the first piece of work of every command) fail loudly."""

    def load(spec):
        raise RuntimeError(f"work started (loading {spec}) before the output was checked")

    monkeypatch.setattr(vpq_jax._cli._common, "load", load)


def _one_error_line(err: str, pattern: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vpq: error: "), err
    assert re.search(pattern, lines[0]), lines[0]
    return lines[0]


def _bad_outs(tmp_path: Path) -> list[tuple[str, str]]:
    """(output path, expected message) pairs that no user, root included, can write."""
    plain = tmp_path / "file.txt"
    plain.write_text("a regular file\n")
    outs = [
        (
            str(plain / "sub"),
            r"cannot write to the output directory .*file\.txt/sub: .*"
            r"file\.txt is not a directory",
        ),
        (str(plain / "a" / "b"), r"file\.txt is not a directory"),
    ]
    if sys.platform.startswith("linux"):
        # a new folder in /proc, and files in an existing /proc folder: refused to root
        outs += [
            ("/proc/vpq-out", r"cannot write to the output directory /proc/vpq-out"),
            ("/proc/self/fdinfo", r"cannot write to the output directory /proc/self/fdinfo"),
        ]
    return outs


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_unwritable_output_fails_before_any_work(
    command: str, inputs, tmp_path: Path, monkeypatch, capsys
) -> None:
    _no_work(monkeypatch)
    for out, pattern in _bad_outs(tmp_path):
        before = sorted(p.name for p in tmp_path.rglob("*"))
        argv = [a.format(**inputs) for a in COMMANDS[command]]
        assert main([*argv, "--out", out, "--quiet"]) == 2, out
        _one_error_line(capsys.readouterr().err, pattern)
        assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing left


def test_check_leaves_no_folder_behind(tmp_path: Path) -> None:
    out = tmp_path / "a" / "b" / "c"
    _check_out(str(out))  # creatable: passes, and removes what it made to find out
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "kept").mkdir()
    _check_out(str(tmp_path / "kept"))
    assert [p.name for p in tmp_path.rglob("*")] == ["kept"]


def _main_as_nobody(argv: list[str]) -> tuple[int, str]:
    """Run `main(argv)` in a forked child under the 'nobody' user id (when running as root),
    for whom permission bits apply; return its exit code and stderr. Forked rather than
    started, so the child needs no access to this interpreter's files."""
    import io
    import json
    import select
    import warnings

    vpq_jax._cli._main._build_parser()  # the child then imports nothing (no import lock to share)
    read, write = os.pipe()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # fork in a multithreaded process (jax, 3.12+)
        pid = os.fork()
    if pid == 0:  # the child: never return into pytest
        code, err = 1, "child failed"
        try:
            if os.geteuid() == 0:
                os.setgid(65534)
                os.setuid(65534)
            sys.stderr = io.StringIO()
            code = main(argv)
            err = sys.stderr.getvalue()
        finally:
            os.write(write, json.dumps([code, err]).encode())
            os._exit(0)
    os.close(write)
    ready, _, _ = select.select([read], [], [], 60)
    if not ready:  # a forked child can deadlock on a lock another thread held: fail, not hang
        os.kill(pid, signal.SIGKILL)
    with os.fdopen(read) as fh:
        data = fh.read()
    os.waitpid(pid, 0)
    assert data, "the child did not answer within 60 s"
    code, err = json.loads(data)
    return code, err


@pytest.mark.skipif(not hasattr(os, "fork"), reason="POSIX permissions")
@pytest.mark.parametrize("sub", ["", "new/deeper"])
def test_read_only_directory_for_an_unprivileged_user(sub: str, monkeypatch) -> None:
    """The permission check (os.access) for a user that the permission bits do stop. The
    folders live outside pytest's private tmp_path so that the other user can reach them."""
    _no_work(monkeypatch)
    base = tempfile.mkdtemp(prefix="vpq-ro-")
    ro = os.path.join(base, "ro")
    try:
        os.chmod(base, 0o755)
        os.mkdir(ro)
        os.chmod(ro, 0o555)
        out = os.path.join(ro, sub) if sub else ro
        code, err = _main_as_nobody(["sphere", "box.obj", "--out", out, "--quiet"])
        assert code == 2, err
        line = _one_error_line(err, r"cannot write to the output directory")
        assert re.search(r"/ro(/new/deeper)?: .*/ro is not writable", line), line
        assert os.listdir(ro) == []
    finally:
        os.chmod(ro, 0o755)
        shutil.rmtree(base)


def test_sigterm_leaves_no_partial_output(tmp_path: Path) -> None:
    """`timeout` sends SIGTERM: the run must end as Ctrl-C does (exit 143, README), its
    staging folder removed and the output directory left as it was."""
    mesh = tmp_path / "box.obj"
    trimesh.creation.box().export(mesh)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("an earlier file\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "VPQ_COMPILATION_CACHE": "0"}
    # a selection far longer than the test waits: 64 views re-scored at 1024^2
    argv = ["select", str(mesh), "--n", "64", "--candidates", "162", "--resolution", "1024"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "vpq_jax._cli", *argv, "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        deadline = time.monotonic() + 180
        while not list(out.glob(".vpq-tmp-*")):  # the staged part of the work has begun
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the selection never started"
            time.sleep(0.05)
        time.sleep(0.5)
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert err.strip().splitlines() == ["vpq: terminated"], err
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


def test_sigterm_in_process_and_handler_restored(inputs, tmp_path: Path, monkeypatch, capsys):
    """In-process: SIGTERM during a command ends it with exit 143 and one line; the
    process's own SIGTERM handler is back in place afterwards."""

    def load(spec):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(30)  # the handler interrupts this
        raise AssertionError("SIGTERM did not interrupt the command")

    monkeypatch.setattr(vpq_jax._cli._common, "load", load)
    before = signal.getsignal(signal.SIGTERM)
    out = tmp_path / "out"
    argv = ["sphere", inputs["mesh"], "--views", "12", "--out", str(out), "--quiet"]
    assert main(argv) == 143
    assert capsys.readouterr().err.strip().splitlines() == ["vpq: terminated"]
    assert signal.getsignal(signal.SIGTERM) is before
    assert not out.exists()


def test_signal_while_files_move_into_place(inputs, tmp_path: Path, monkeypatch, capsys):
    """SIGTERM (or Ctrl-C) arriving while the finished files are being moved into the
    output directory waits until they all are: the output is whole, never a part of it."""
    real_replace = os.replace
    sent = []

    def replace(src, dst):
        real_replace(src, dst)
        if not sent:  # after the first file: the signal arrives between two moves
            sent.append(True)
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.2)  # time for the handler to run before the next move

    monkeypatch.setattr(os, "replace", replace)
    out = tmp_path / "out"
    argv = ["sphere", inputs["mesh"], "--views", "12", "--resolution", "16", "--out", str(out)]
    assert main([*argv, "--quiet"]) == 143
    assert sent and capsys.readouterr().err.strip().splitlines()[-1] == "vpq: terminated"
    names = sorted(p.name for p in out.iterdir())
    assert names == ["best.png", "sphere.json", "sphere.png", "worst.png"]


def test_ignored_signal_stays_ignored(inputs, tmp_path: Path, monkeypatch, capsys):
    """A process started with SIGTERM ignored (as nohup does for SIGHUP, or a shell for a
    background job's SIGINT) keeps ignoring it while vpq runs."""

    def load(spec):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.3)
        raise ValueError("SIGTERM stayed ignored")

    monkeypatch.setattr(vpq_jax._cli._common, "load", load)
    previous = signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        out = tmp_path / "out"
        assert main(["sphere", inputs["mesh"], "--out", str(out), "--quiet"]) == 2
        _one_error_line(capsys.readouterr().err, r"SIGTERM stayed ignored")
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGTERM, previous)
