"""``vpq path`` and ``vpq smooth``: files written, their contents, one-line errors."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import vpq_jax as vq
from vpq_jax._cli._common import load
from vpq_jax._cli._main import main
from vpq_jax._path._terms import mean_squared_second_difference as msd

FAST = ["--max-steps", "30", "--resolution", "64", "--video-size", "48", "--quiet"]


def _one_line_error(capsys, pattern: str) -> None:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vpq: error: "), lines
    assert re.search(pattern, lines[0]), lines[0]


@pytest.fixture(scope="module")
def path_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("path") / "out"
    argv = ["path", "demo:mug", "--frames", "24", "--views", "3", "--video", "gif"]
    assert main([*argv, *FAST, "--out", str(out)]) == 0
    return out


def test_path_writes_its_files(path_run: Path) -> None:
    names = sorted(p.name for p in path_run.iterdir())
    assert names == ["path.gif", "path.json", "path.png", "quality.png"]
    rec = json.loads((path_run / "path.json").read_text())
    eyes = np.array(rec["eyes"])
    mesh = load("demo:mug")
    assert eyes.shape == (24, 3) and rec["frames"] == 24 and rec["closed"]
    assert (np.linalg.norm(eyes - mesh.center, axis=1) > mesh.radius).all()
    assert len(rec["exact"]["kl"]) == 24 and len(rec["coverage"]) == 24
    assert rec["mean_squared_second_difference"] == pytest.approx(msd(eyes, True))
    with Image.open(path_run / "path.gif") as gif:
        assert gif.n_frames == 24 and gif.size == (48, 48)


def test_smooth_reads_a_path_json(path_run: Path, tmp_path: Path, capsys) -> None:
    src = json.loads((path_run / "path.json").read_text())
    out = tmp_path / "smooth"
    argv = ["smooth", "demo:mug", str(path_run / "path.json"), "--closed", "--video", "none"]
    assert main([*argv, *FAST, "--out", str(out), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out.strip().splitlines()[0])
    assert sorted(p.name for p in out.iterdir()) == ["path.json", "path.png", "quality.png"]
    np.testing.assert_allclose(rec["initial_eyes"], src["eyes"], rtol=1e-6, atol=1e-6)
    assert rec["frames"] == 24 and rec["status"] in ("successful", "max_steps")


@pytest.mark.parametrize(
    "argv, content, pattern",
    [
        (["path", "demo:mug", "--frames", "2"], None, r"--frames must be an integer >= 3"),
        (["path", "demo:mug", "--views", "1"], None, r"--views must be an integer >= 2"),
        (
            ["path", "demo:mug", "--keyframes", "{f}"],
            "0 0 0\n5 0 0\n0 5 0\n",
            r"keyframes\[0\].*inside the bounding sphere",
        ),
        (["path", "demo:mug", "--keyframes", "{f}"], "[[1, 2]]", r"shape \(T, 3\)"),
        (["smooth", "demo:mug", "{f}"], "not numbers at all", r"neither JSON nor rows"),
        (["smooth", "demo:mug", "{missing}"], None, r"cannot read"),
        (["path", "demo:mug", "--video", "mp4"], None, r"--video mp4 needs ffmpeg"),
        (["path", "demo:mug", "--fps", "0"], None, r"--fps must be a positive number"),
    ],
)
def test_bad_arguments(tmp_path: Path, capsys, argv, content, pattern) -> None:
    f = tmp_path / "eyes.txt"
    if content is not None:
        f.write_text(content)
    if "--video" in argv and __import__("shutil").which("ffmpeg"):
        pytest.skip("ffmpeg is installed: --video mp4 is valid here")
    args = [a.format(f=f, missing=tmp_path / "nope.json") for a in argv]
    out = tmp_path / "out"
    assert main([*args, "--out", str(out), "--quiet"]) == 2
    _one_line_error(capsys, pattern)
    assert not out.exists()


def test_api_rejects_keyframe_inside() -> None:
    mesh = load("demo:mug")
    kf = np.array([mesh.center, mesh.center + 3 * mesh.radius * np.eye(3)[0]])
    with pytest.raises(vq.CameraError, match="inside the bounding sphere"):
        vq.camera_path(mesh, keyframes=kf)


@pytest.mark.parametrize(
    "content, pattern",
    [
        (bytes(range(256)) * 4, r"eyes\.bin is not UTF-8 text"),
        (b"", r"eyes\.bin is empty"),
        (b"  \n\n", r"eyes\.bin is empty"),
        (b"# a comment and no eyes\n", r"eyes\.bin holds no eyes"),
        (b'{"frames": 3}', r"eyes\.bin: eyes must be a list .*needs an 'eyes' entry"),
    ],
    ids=["binary", "empty", "blank", "comment-only", "object-without-eyes"],
)
def test_garbage_path_file_is_named(tmp_path: Path, capsys, content: bytes, pattern: str):
    """A garbage PATH file: one line naming the file (binary bytes gave a bare
    UnicodeDecodeError; an empty file a numpy warning line as well)."""
    f = tmp_path / "eyes.bin"
    f.write_bytes(content)
    out = tmp_path / "out"
    assert main(["smooth", "demo:mug", str(f), "--out", str(out), "--quiet"]) == 2
    _one_line_error(capsys, pattern)
    assert not out.exists()


@pytest.mark.parametrize(
    "before, after, text",
    [
        (0.0, 0.0, "unchanged"),  # a stationary path: was "0 -> 0 (0.0x lower)"
        (2.0, 2.0, "unchanged"),
        (3.0, 0.0, "now 0"),
        (0.0, 3.0, "was 0"),
        (6.0, 2.0, "3.0x lower"),
        (2.0, 3.0, "1.5x higher"),  # was "0.7x lower"
    ],
)
def test_change_in_words(before: float, after: float, text: str) -> None:
    from vpq_jax._cli._path import change

    assert change(before, after) == text


@pytest.mark.parametrize("count", [1, 4])
def test_keyframes_must_be_distinct(count: int, tmp_path: Path, capsys) -> None:
    """One keyframe was rejected, four identical ones accepted (a stationary "path")."""
    mesh = load("demo:mug")
    eye = mesh.center + 3 * mesh.radius * np.array([1.0, 0.0, 0.0])
    pattern = r"a path needs at least 2 distinct keyframes; .* at \["
    with pytest.raises(vq.VPQError, match=pattern):
        vq.camera_path(mesh, keyframes=np.tile(eye, (count, 1)), frames=8)
    f = tmp_path / "keys.txt"
    f.write_text("\n".join(" ".join(map(str, eye)) for _ in range(count)) + "\n")
    out = tmp_path / "out"
    argv = ["path", "demo:mug", "--keyframes", str(f), "--frames", "8", "--video", "none"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 2
    _one_line_error(capsys, pattern)
    assert not out.exists()


def test_views_bounded_before_any_work(tmp_path: Path, monkeypatch, capsys) -> None:
    """`vpq path --views 10000` selected views for ever (issue 14 item 11): refused first."""
    import vpq_jax._cli._common

    def no_work(spec):
        raise RuntimeError("work started before --views was checked")

    monkeypatch.setattr(vpq_jax._cli._common, "load", no_work)
    out = tmp_path / "out"
    assert main(["path", "demo:mug", "--views", "10000", "--out", str(out), "--quiet"]) == 2
    _one_line_error(capsys, r"--views must be at most 64 \(as vpq select\), got 10000")
    assert not out.exists()
