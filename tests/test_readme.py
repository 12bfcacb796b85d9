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
