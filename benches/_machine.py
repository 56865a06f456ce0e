"""The machine to one bench alone while it times: ``with exclusive(): ...``.

Benches run side by side (:mod:`benches._runner`), mostly compiling. A bench's timings must
not share the cores with another bench's compiles, but its own compiles may. So a bench
compiles beside the others and wraps only its timing in :func:`exclusive`: the runner then
pauses every other bench (their process groups stopped, and continued after) and starts
none. Outside the runner's worker processes (a bench run by hand, ``--jobs 1``) nothing else
runs, so there is nothing to pause.
"""

import contextlib

_link = None  # a worker's connection to the runner (set in the worker; one thread uses it)


def connect(conn):
    """Called by the runner in each worker, before the bench starts."""
    global _link
    _link = conn


@contextlib.contextmanager
def exclusive():
    """While the block runs, no other bench of this run uses the machine."""
    if _link is None:
        yield
        return
    _link.send(("exclusive", None))
    granted = _link.recv()
    if granted != "granted":
        raise RuntimeError(f"the bench runner answered {granted!r} to a request for the machine")
    try:
        yield
    finally:
        _link.send(("shared", None))
