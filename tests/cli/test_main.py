import pytest

from nidtools import __version__
from nidtools.cli.main import nid
from tests.helpers.cli import run_nid


def test_version(capsys):
    code, out, _ = run_nid(capsys, "--version")
    assert code == 0 and out.strip() == f"nid, version {__version__}"


@pytest.mark.parametrize("command", sorted(nid.commands))
def test_every_command_has_help(capsys, command):
    code, out, _ = run_nid(capsys, command, "--help")
    assert code == 0 and "Usage: nid" in out and len(out.splitlines()) > 3


def test_unknown_command_is_a_usage_error(capsys):
    code, _, err = run_nid(capsys, "frobnicate")
    assert code == 2 and "No such command" in err
