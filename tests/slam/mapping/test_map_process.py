"""How the mapping process's server starts and ends (``nidtools.slam.mapping.map_process``)."""

import subprocess
import sys

from nidtools.slam.mapping import map_process

_PRELOAD_AT_EXIT = (
    "import atexit, gc, signal\n"
    # Registered first, so it runs last, after what the preload registered.
    "atexit.register(lambda: print('frozen at exit:', gc.get_freeze_count() > 0))\n"
    "import nidtools.slam.mapping._map_preload\n"
    "print('SIGTERM ignored:', signal.getsignal(signal.SIGTERM) is signal.SIG_IGN)\n"
)


def test_the_server_preload_ignores_sigterm_and_skips_the_last_garbage_collection():
    """The server shares ``nid slam``'s stdout and stderr, so a caller reading them through
    a pipe waits for its exit too: that exit skips the last collection, as ``nid``'s own."""
    assert map_process.PRELOAD == ("nidtools.slam.mapping._map_preload",)
    res = subprocess.run(
        [sys.executable, "-c", _PRELOAD_AT_EXIT], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.split("\n")[:2] == ["SIGTERM ignored: True", "frozen at exit: True"]


_FROM_A_FOREIGN_FOLDER = (
    "import os, sys, time\n"
    "from nidtools.slam.mapping import map_process\n"
    "os.chdir(sys.argv[1])  # the server starts here, beside another nidtools\n"
    "ctx = map_process.context()\n"
    "print('caller environment put back:', 'PYTHONSAFEPATH' not in os.environ)\n"
    "p = ctx.Process(target=time.sleep, args=(0,))\n"
    "p.start()\n"
    "p.join(60)\n"
    "print('exit code', p.exitcode)\n"
)


def test_the_server_runs_this_nidtools_whatever_the_working_folder_holds(tmp_path):
    """Started from a folder holding another ``nidtools`` (a checkout of another version),
    the server still imports this process's: that one's preload never runs."""
    foreign = tmp_path / "nidtools" / "slam"
    foreign.mkdir(parents=True)
    (tmp_path / "nidtools" / "__init__.py").write_text("")
    (foreign / "__init__.py").write_text("")
    marker = tmp_path / "foreign-preload-ran"
    (foreign / "_map_preload.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    res = subprocess.run(
        [sys.executable, "-c", _FROM_A_FOREIGN_FOLDER, str(tmp_path)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert res.returncode == 0 and "exit code 0" in res.stdout, res.stderr
    assert not marker.exists()
    assert "caller environment put back: True" in res.stdout
