"""The path rule is wired into every command (issue 24, "Rules to build"): the callback of every
command with a file or folder option calls :func:`aimmcal.io.paths.check_paths`, and that call names
every one of its file and folder parameters. A command added without the call, or with a new
``--out``/``--json``/input option left out of it, fails here (docs/safety.md, wiring)."""

import ast
import inspect
import textwrap

import click
import pytest

from aimmcal.cli import _load_commands
from aimmcal.cli._app import cli

#: Parameters that name files but are not plain paths the rule checks (with the reason).
NOT_PATHS = {
    ("run", "errors"): "a preset name or a YAML file: checked as an input through errors_file",
}
#: Non-Path-typed parameters that name files (robot and workshop files may be preset names).
FILE_NAMES = {"robot", "truth", "workshop", "devices", "study_file", "checks_path", "errors_file"}


def _commands():
    _load_commands()

    def walk(group, prefix):
        for name, c in group.commands.items():
            if isinstance(c, click.Group):
                yield from walk(c, [*prefix, name])
            else:
                yield " ".join([*prefix, name]), c

    return list(walk(cli, []))


def _file_params(name, cmd):
    return [
        p.name for p in cmd.params if (isinstance(p.type, click.Path) or p.name in FILE_NAMES) and (name, p.name) not in NOT_PATHS
    ]


def _check_paths_names(fn) -> set[str] | None:
    tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", None) == "check_paths"]
    if not calls:
        return None
    return {n.id for c in calls for n in ast.walk(c) if isinstance(n, ast.Name)}


@pytest.mark.parametrize("name, cmd", _commands(), ids=[n for n, _ in _commands()])
def test_every_file_parameter_goes_through_check_paths(name, cmd):
    params = _file_params(name, cmd)
    if not params:
        return
    names = _check_paths_names(cmd.callback)
    assert names is not None, f"{name}: its callback does not call check_paths"
    missing = [p for p in params if p not in names]
    assert missing == [], f"{name}: check_paths does not name {missing}"


def test_the_checker_fails_a_command_that_leaves_an_output_out():
    def wired(robot, json_path):
        check_paths(inputs=[robot], outputs=[json_path])  # noqa: F821 - parsed, never run

    def forgot(robot, json_path):
        check_paths(inputs=[robot])  # noqa: F821

    def none(robot, json_path):
        pass

    assert {"robot", "json_path"} <= _check_paths_names(wired)
    assert "json_path" not in _check_paths_names(forgot)
    assert _check_paths_names(none) is None
