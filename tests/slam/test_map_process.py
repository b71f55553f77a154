"""How the mapping process's server starts and ends (``nidtools.slam.map_process``)."""

import subprocess
import sys

from nidtools.slam import map_process

_PRELOAD_AT_EXIT = (
    "import atexit, gc, signal\n"
    # Registered first, so it runs last, after what the preload registered.
    "atexit.register(lambda: print('frozen at exit:', gc.get_freeze_count() > 0))\n"
    "import nidtools.slam._map_preload\n"
    "print('SIGTERM ignored:', signal.getsignal(signal.SIGTERM) is signal.SIG_IGN)\n"
)


def test_the_server_preload_ignores_sigterm_and_skips_the_last_garbage_collection():
    """The server shares ``nid slam``'s stdout and stderr, so a caller reading them through
    a pipe waits for its exit too: that exit skips the last collection, as ``nid``'s own."""
    assert map_process.PRELOAD == ("nidtools.slam._map_preload",)
    res = subprocess.run(
        [sys.executable, "-c", _PRELOAD_AT_EXIT], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.split("\n")[:2] == ["SIGTERM ignored: True", "frozen at exit: True"]
