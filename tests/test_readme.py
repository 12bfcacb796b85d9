"""The README's two set-up commands stay true: CI runs the README's test command verbatim."""

import re

from conftest import REPO


def _readme_commands() -> list[str]:
    text = (REPO / "README.md").read_text()
    return re.findall(r"```bash\n(.+?)\n```", text, flags=re.S)


def test_ci_runs_the_readme_test_command():
    ci = (REPO / ".ci" / "run").read_text().strip().splitlines()
    test_cmds = [c for c in _readme_commands() if "pytest" in c]
    assert test_cmds, "README has no test command"
    assert ci[-1].strip() == test_cmds[0].strip()


def test_readme_test_command_installs_cpu_torch_first():
    cmd = next(c for c in _readme_commands() if "pytest" in c)
    assert cmd.index("torch==2.13.0") < cmd.index("pip install -q -e")


def test_readme_first_command_extracts_the_shipped_example():
    first = _readme_commands()[0]
    assert "nerve-cad extract examples/scan.ply -o edges.step" in first
    assert "torch==2.13.0" in first
    assert (REPO / "examples" / "scan.ply").is_file()


def test_readme_python_api_example_runs(tmp_path):
    """The README's Python API block, run as written (in a folder holding the examples)."""
    import subprocess
    import sys

    block = re.findall(r"```python\n(.+?)\n```", (REPO / "README.md").read_text(), flags=re.S)
    assert block, "README has no Python example"
    (tmp_path / "examples").symlink_to(REPO / "examples")
    done = subprocess.run([sys.executable, "-c", block[0]], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "'Line'" in done.stdout
    assert (tmp_path / "edges.step").stat().st_size > 1000
