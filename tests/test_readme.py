"""The README's Python example runs as written and does what it says."""

import re
from pathlib import Path

import imageio.v3 as iio
import numpy as np

README = Path(__file__).resolve().parent.parent / "README.md"


def python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def walkthrough_commands(text: str) -> list[str]:
    """The commands of the README's walkthrough: every line of its ``sh`` blocks, comments cut."""
    section = text.split("## From your own data to a movie")[1].split("\n## ")[0]
    blocks = re.findall(r"```sh\n(.*?)```", section, flags=re.S)
    return [line.split("  #")[0].strip() for block in blocks for line in block.splitlines() if line.strip()]


def test_the_walkthrough_runs_from_file_to_movie(tmp_path):
    """The README's real-format example, command by command, as a user types it."""
    import shlex
    import subprocess
    import sys

    commands = walkthrough_commands(README.read_text())
    assert [c.split()[0] for c in commands] == ["python", "tspvol", "tspvol", "tspvol", "tspvol"]
    bindir = Path(sys.executable).parent
    for command in commands:
        argv = shlex.split(command)
        argv[0] = sys.executable if argv[0] == "python" else str(bindir / argv[0])
        if argv[1:2] == ["animate"]:
            argv += ["--width", "160", "--height", "120", "--steps", "0:6"]  # short, as CI is
        proc = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, f"{command}: {proc.stderr}"
    assert "degC" in subprocess.run([str(bindir / "tspvol"), "info", "ocean.tsp"], cwd=tmp_path,
                                    capture_output=True, text=True).stdout
    frame = iio.imread(tmp_path / "ocean.png")
    assert frame.shape == (512, 512, 3) and (frame.max(axis=-1) > 30).mean() > 0.05
    movie = list(iio.imiter(tmp_path / "ocean.mp4", plugin="FFMPEG"))
    assert len(movie) == 6 and movie[0].shape == (120, 160, 3)


def test_readme_example_runs_and_renders_the_last_step(tmp_path, monkeypatch, capsys):
    blocks = python_blocks(README.read_text())
    assert blocks, "the README shows Python code"
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, str(README), "exec"), namespace)
    frame, exact = namespace["frame"], namespace["exact"]
    tree = namespace["tree"]
    # The loop printed one line per step, and the last frame is the last step.
    assert len(capsys.readouterr().out.strip().splitlines()) == tree.steps
    assert frame.t == exact.t == tree.steps - 1
    saved = iio.imread(tmp_path / "last.png")
    assert saved.shape == (300, 300, 3)
    assert np.array_equal(saved, frame.to_uint8())
    # At temporal tolerance 0.01 the last frame is close to the exact one (over the background;
    # straight colour is ill-defined where alpha is nearly 0).
    assert np.abs(frame.rgb() - exact.rgb()).mean() < 0.01
    assert np.abs(frame.rgb() - exact.rgb()).max() < 0.2
