"""A local pool worker: reads tasks as JSON lines on stdin, runs them, writes results as JSON lines.

Started by :class:`demxval.backends.PoolBackend` as ``python -m demxval.worker``. It imports no
``__main__`` of the harness (unlike multiprocessing's spawn) and forks nothing of it (unlike
fork). When its stdin closes (the harness finished, or was killed, even by kill -9) it kills the
engines it started and exits, so no engine runs on unseen.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import sys
import threading

from .backends import RESULT  # stdlib-only module: the worker stays light until its first task


def _reader(tasks: queue.Queue) -> None:
    for line in sys.stdin:
        if line.strip():
            tasks.put(json.loads(line))
    from .backends import _kill_descendants

    _kill_descendants()  # stdin closed: nobody will read our results
    os._exit(0)


def main() -> int:
    """Serve tasks until stdin closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the harness's: it closes our stdin
    out = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # stray prints of libraries go to the log, not into the result channel
    from .backends import run_task, unpack_prepared
    from . import runner  # noqa: F401 - import the harness (pandas, pydantic...) before the first task

    tasks: queue.Queue = queue.Queue()
    threading.Thread(target=_reader, args=(tasks,), name="demxval-worker-stdin", daemon=True).start()
    out.write(RESULT + json.dumps({"ready": os.getpid()}) + "\n")
    while True:
        msg = tasks.get()
        kwargs = msg["kwargs"]
        if kwargs.get("prepared") is not None:
            kwargs["prepared"] = unpack_prepared(kwargs["prepared"])
        res = run_task(**kwargs)
        out.write(RESULT + json.dumps({"id": msg["id"], "result": res}) + "\n")


if __name__ == "__main__":
    sys.exit(main())

