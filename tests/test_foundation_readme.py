"""The README's two commands are what CI runs."""

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def readme_commands():
    text = (REPO / "README.md").read_text()
    setup = text.split("## Set-up on a fresh machine", 1)[1].split("\n## ", 1)[0]
    return [b.strip() for b in re.findall(r"```bash\n(.*?)```", setup, flags=re.S)]


def test_readme_has_exactly_two_commands():
    install, tests = readme_commands()
    assert install.startswith('pip install -e ".[test]" && rbcvision process sample_data/')
    assert tests == "python -m pytest"


def test_ci_runs_the_readme_commands_on_the_readme_sample():
    install, _ = readme_commands()
    sample = re.search(r"rbcvision process (\S+) --out", install).group(1)
    ci = (REPO / ".ci" / "run").read_text()
    assert 'pip install --quiet -e ".[test]" && rbcvision process "$SAMPLE"' in ci
    assert f'SAMPLE="{sample}"' in ci
    assert (REPO / sample).exists(), f"the README's sample {sample} is missing"
    assert "python -m pytest" in ci


def test_the_pandas_snippet_maps_frames_to_file_names(tmp_path, monkeypatch, capsys):
    import cv2
    import numpy as np

    from rbcvision.cli import main
    from rbcvision.render import SceneSpec, render_recording
    from rbcvision.render.scene import random_train

    text = (REPO / "README.md").read_text()
    own = text.split("## Your own recording", 1)[1].split("\n## ", 1)[0]
    snippet = re.findall(r"```python\n(.*?)```", own, flags=re.S)[0]
    rng = np.random.default_rng(3)
    groups = random_train(rng, view_length_um=120.0, duration_s=0.5, velocity_um_s=600.0,
                          mix={"single": 1.0})
    frames, _, _ = render_recording(SceneSpec(width_px=480, height_px=88, n_frames=15,
                                              groups=groups), seed=1)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "frames").mkdir()
    for i, f in enumerate(frames):   # numbered without zero padding: 2 sorts before 10
        cv2.imwrite(f"frames/img_{i}.png", f)
    assert main(["process", "frames", "--out", "results/rec", "-q"]) == 0
    capsys.readouterr()
    scope: dict = {}
    exec(compile(snippet, "README.md", "exec"), scope)
    cells = scope["cells"]
    assert (cells["file"] == [f"img_{f}.png" for f in cells["frame"]]).all()
    assert "count" in capsys.readouterr().out
