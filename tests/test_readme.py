"""The README's Python example runs as written and does what it says."""

import re
from pathlib import Path

import imageio.v3 as iio
import numpy as np

README = Path(__file__).resolve().parent.parent / "README.md"


def python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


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
