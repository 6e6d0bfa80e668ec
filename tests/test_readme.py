"""The README stays true: its tour runs, and its two set-up commands are what CI runs."""

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _block(marker):
    m = re.search(rf"<!-- {marker} -->\s*```\n(.*?)\n```\s*<!-- /{marker} -->", README, re.S)
    assert m, f"README has no {marker} block"
    return m.group(1).strip()


def test_readme_python_tour_runs():
    blocks = re.findall(r"```python\n(.*?)```", README, re.S)
    assert blocks, "README has no python tour"
    for code in blocks:
        exec(compile(code, "README.md", "exec"), {})


def test_readme_has_exactly_two_setup_commands_and_ci_runs_the_test_one():
    main, test = _block("main-command"), _block("test-command")
    assert "pip install" in main and "mechppl" in main
    assert "pytest" in test and "[dev]" in test
    # .ci/run extracts the test command from the README itself
    script = (ROOT / ".ci" / "run").read_text()
    assert "test-command" in script and "bash -euo pipefail -c" in script
    out = subprocess.run(
        ["bash", "-c", script.split("work=")[0].split('cd "$root"')[1] + '\necho "$cmd"'],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert out == test
