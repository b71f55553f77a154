import gc
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from nidtools import __version__
from nidtools.cli.main import nid
from tests.helpers.cli import run_nid

REPO = Path(__file__).resolve().parents[2]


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


_FROZEN_AT_EXIT = (
    "import atexit, gc, sys\n"
    # Registered first, so it runs last: after the entry point has returned or raised.
    "atexit.register(lambda: print('frozen at exit:', gc.get_freeze_count() > 0))\n"
    "from nidtools.cli.main import console\n"
    "sys.argv = ['nid', *sys.argv[1:]]\n"
    "console()\n"
)


@pytest.mark.parametrize(("args", "code"), [(("--version",), 0), (("info",), 1)])
def test_the_executable_skips_the_last_garbage_collection_and_keeps_its_exit_code(args, code):
    """``nid`` (``console``) ends with the collector frozen, whatever the exit code, so the
    interpreter does not walk every loaded object once more only to free it."""
    res = subprocess.run(
        [sys.executable, "-c", _FROZEN_AT_EXIT, *args], capture_output=True, text=True
    )
    assert res.returncode == code, res.stderr
    assert res.stdout.strip().splitlines()[-1] == "frozen at exit: True"
    if code == 0:
        assert res.stdout.startswith(f"nid, version {__version__}")
    else:
        assert res.stderr.startswith("error: ")


def test_the_nid_executable_is_the_console_entry_point():
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {"nid": "nidtools.cli.main:console"}


def test_main_itself_leaves_the_collector_alone(capsys):
    """Tests (and any caller in its own process) call ``main``: it must not freeze their
    objects for good."""
    before = gc.get_freeze_count()
    run_nid(capsys, "--version")
    assert gc.get_freeze_count() == before
