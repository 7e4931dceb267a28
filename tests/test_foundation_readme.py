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
