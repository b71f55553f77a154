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
    assert code == 1 and err.startswith("error: no such command 'frobnicate'")
    assert len(err.strip().splitlines()) == 1 and "nid --help" in err


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (("preprocess",), "error: missing argument 'DATASET_DIR' (see `nid preprocess --help`)"),
        (("slam", "--frobnicate"), "error: no such option '--frobnicate'"),
        (("evaluate", "--gt"), "error: option '--gt' requires an argument"),
        (("info",), "error: give an artifact to describe, or --models"),
    ],
)
def test_usage_errors_are_one_error_line_and_exit_1(capsys, args, says):
    """A usage error speaks as every other bad input does (the README's promise)."""
    code, out, err = run_nid(capsys, *args)
    assert code == 1 and err.startswith(says) and len(err.strip().splitlines()) == 1
    assert out == ""


def test_nid_alone_shows_its_help(capsys):
    code, out, _ = run_nid(capsys)
    assert code == 0 and "Usage: nid" in out and "preprocess" in out
