"""The command line as users meet it: help for every registered command, exit codes, one-line
errors, light start-up. Runs ``python -m nerve_cad`` in a subprocess and ``cli.main`` in-process.
"""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

from nerve_cad import cli

REPO = cli.__file__.rsplit("/nerve_cad/", 1)[0]


def nerve(*args, timeout=120):
    """Run ``python -m nerve_cad ARGS``; returns the CompletedProcess (text)."""
    return subprocess.run(
        [sys.executable, "-m", "nerve_cad", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
    )


def test_top_level_help_lists_every_command():
    res = nerve("--help")
    assert res.returncode == 0, res.stderr
    assert "usage: nerve-cad" in res.stdout
    for name in cli.COMMANDS:
        assert name in res.stdout


def test_version():
    res = nerve("--version")
    assert res.returncode == 0
    assert res.stdout.strip().startswith("nerve-cad ")


def test_no_command_prints_help_and_exits_2(capsys):
    assert cli.main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


def test_unknown_command_is_one_line_exit_2():
    res = nerve("no-such-command")
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "no-such-command" in lines[0]
    assert "Traceback" not in res.stderr


def test_commands_are_registered():
    assert "inspect" in cli.COMMANDS
    assert len(set(cli.COMMANDS.values())) == len(cli.COMMANDS)


@pytest.mark.parametrize("name", sorted(cli.COMMANDS))
def test_command_module_shape(name):
    mod = importlib.import_module(f"nerve_cad.commands.{cli.COMMANDS[name]}")
    assert isinstance(mod.HELP, str) and mod.HELP and "\n" not in mod.HELP
    assert callable(mod.add_arguments) and callable(mod.run)
    assert mod.__doc__ and "Examples:" in mod.__doc__
    # The examples use the command's own name.
    examples = mod.__doc__.split("Examples:", 1)[1]
    assert f"nerve-cad {name}" in examples


@pytest.mark.parametrize("name", sorted(cli.COMMANDS))
def test_command_help_in_process(name, capsys):
    with pytest.raises(SystemExit) as done:
        cli.main([name, "--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert f"usage: nerve-cad {name}" in out and "Examples" in out


def test_every_command_help_in_subprocess():
    # One subprocess per command would be slow; run them all in one interpreter.
    code = (
        "import contextlib, io, sys\n"
        "from nerve_cad import cli\n"
        "for name in cli.COMMANDS:\n"
        "    buf = io.StringIO()\n"
        "    with contextlib.redirect_stdout(buf):\n"
        "        try:\n"
        "            cli.main([name, '--help'])\n"
        "        except SystemExit as e:\n"
        "            code = e.code\n"
        "    ok = code == 0 and 'Examples' in buf.getvalue()\n"
        "    print(name, 'ok' if ok else f'FAIL code={code}')\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO
    )
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    got = dict(line.split(" ", 1) for line in res.stdout.splitlines())
    assert set(got) == set(cli.COMMANDS)
    assert all(v == "ok" for v in got.values()), got


def test_help_and_parser_do_not_import_heavy_modules():
    # Heavy imports belong inside run(): building the parser must stay light.
    code = (
        "import sys\n"
        "from nerve_cad import cli\n"
        "cli.build_parser()\n"
        "heavy = ('OCP', 'cadquery', 'torch', 'trimesh', 'yaml', 'scipy')\n"
        "print(' '.join(m for m in heavy if m in sys.modules))\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "", f"imported while building the parser: {res.stdout}"


def test_bad_option_is_one_line_exit_2():
    res = nerve("inspect", "--no-such-option", "x.ply")
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and "--no-such-option" in res.stderr
    assert "Traceback" not in res.stderr


def test_in_process_input_error_is_one_line(tmp_path, capsys):
    missing = tmp_path / "missing.step"
    assert cli.main(["inspect", str(missing)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"nerve-cad inspect: {missing}: no such file")


def test_output_into_a_closed_pipe_is_no_traceback():
    """`nerve-cad ... | head`: the reader leaves early; exit 0, no BrokenPipeError traceback."""
    import os
    from pathlib import Path

    part = Path(__file__).resolve().parents[1] / "examples" / "part.step"
    # `true` exits at once without reading, long before the command prints its first line.
    cmd = (f'"{sys.executable}" -m nerve_cad roundtrip "{part}" "{part}" | true; '
           'exit "${PIPESTATUS[0]}"')
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, env=env,
                          timeout=300)
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr
    assert proc.returncode == 0


def test_only_a_broken_stdout_is_a_quiet_exit(monkeypatch):
    """A BrokenPipeError is the quiet `| head` exit only when stdout's own reader is gone; a
    pipe to a dead helper process with stdout fine is a failure (exit 1, one line)."""
    import io
    import os

    read, write = os.pipe()
    with os.fdopen(write, "w") as out:
        monkeypatch.setattr(sys, "stdout", out)
        assert not cli._stdout_broken()  # its reader is still there
        os.close(read)
        assert cli._stdout_broken()
        monkeypatch.setattr(sys, "stdout", io.StringIO())
        assert not cli._stdout_broken()  # no descriptor: cannot be the broken pipe
    # a real broken pipe that is not stdout: the command's own pipe to a process that left
    read, write = os.pipe()
    os.close(read)

    def _run(args):
        os.write(write, b"x")

    monkeypatch.setattr(importlib.import_module("nerve_cad.commands.inspect"), "run", _run)
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    rc, _ = cli._dispatch(["inspect", "x.step"])
    os.close(write)
    assert rc == 1
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and "a pipe to another process broke" in lines[0], lines


def test_a_shadowing_converters_package_is_refused(tmp_path):
    """Another distribution's top-level ``converters`` found first: one line naming it, exit 2."""
    import os

    fake = tmp_path / "converters"
    fake.mkdir()
    (fake / "__init__.py").write_text('"""someone else\'s converters"""\n')
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{REPO}"}
    proc = subprocess.run([sys.executable, "-m", "nerve_cad", "inspect", "x.step"],
                          capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "shadows nerve-cad's" in lines[0] and str(fake) in lines[0]
    # nerve-cad's own package passes the check
    assert cli.check_converters() is None


_ENTRY = """
import atexit, sys
atexit.register(lambda: print("atexit ran", flush=True))
sys.argv = ["nerve-cad", *sys.argv[1:]]
from nerve_cad.cli import entry
entry()
"""


def test_console_script_skips_teardown_after_extract_only(tmp_path):
    """``entry`` (the ``nerve-cad`` script) ends an extract with os._exit: no atexit work
    runs, yet its report is complete on a pipe and its file is in place; another command
    (here a bad inspect, exit 2) exits as Python does, atexit handlers included."""
    import json

    out = tmp_path / "edges.step"
    run = [sys.executable, "-c", _ENTRY]
    res = subprocess.run([*run, "extract", f"{REPO}/examples/scan.ply", "-o", out, "--json"],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "atexit ran" not in res.stdout
    assert json.loads(res.stdout)["curves"] and out.stat().st_size > 1000
    res = subprocess.run([*run, "extract", tmp_path / "none.ply", "-o", tmp_path / "x.step"],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "atexit ran" not in res.stdout
    res = subprocess.run([*run, "inspect", tmp_path / "none.step"], capture_output=True,
                         text=True, timeout=300, cwd=tmp_path)
    assert res.returncode == 2 and res.stdout.strip() == "atexit ran"


@pytest.mark.parametrize("name", ["inspect", "roundtrip", "build-dataset"])
def test_timeout_zero_is_no_limit(name):
    """--timeout 0 reaches the command as None (no limit); a number as itself."""
    parser = cli.build_parser()
    inputs = {"inspect": ["f.step"], "roundtrip": ["a.step", "b.step"],
              "build-dataset": ["parts", "-o", "out"]}[name]
    assert parser.parse_args([name, *inputs, "--timeout", "0"]).timeout is None
    assert parser.parse_args([name, *inputs, "--timeout", "2.5"]).timeout == 2.5
