"""Imported by the workers' server only (:data:`underhand_cli.workers.WORKER_MODULES`): the
server exits, when the batch's process does, without tearing its interpreter down.

The teardown of numpy, scipy and numba takes 0.35-0.4 s on this machine, and the server
holds the batch's stdout and stderr open until it ends, so a reader of the batch's output
(``underhand batch ... --json | jq``, a CI step) waited for it. The workers forked from the
server inherit this handler but never run it: a forked process ends with ``os._exit``.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import sys


def _exit_now() -> None:
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError, AttributeError):  # closed or gone
            stream.flush()
    os._exit(0)


atexit.register(_exit_now)
