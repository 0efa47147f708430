"""A stop the training loop reads between chunks: the first SIGTERM (a scheduler's preemption,
`kill`) or Ctrl-C asks for it, the second raises KeyboardInterrupt as Python's default does.

Why not raise at the first signal: the handler runs between any two bytecodes, also between a
compiled chunk's return (which has donated the state's buffers) and the binding of its result,
and the name then holds deleted arrays the checkpoint cannot read (CI of 2026-12-21:
"RuntimeError: Array has been deleted" from orbax after a SIGTERM). A request read at the
loop's own points cannot land there.
"""

from __future__ import annotations

import signal
import sys


class StopRequest:
    """`with StopRequest() as stop: ... if stop: break`. Installs its handler only where the
    signal has the default one (SIGINT: Python's KeyboardInterrupt), so a run started in the
    background with SIGINT ignored keeps ignoring it."""

    def __init__(self, signals=(signal.SIGTERM, signal.SIGINT), quiet: bool = False):
        self.signals = signals
        self.quiet = quiet
        self.requested: str | None = None  # the signal's name once asked
        self._old = {}

    def _handle(self, signum, frame):
        if self.requested is not None:
            raise KeyboardInterrupt
        self.requested = signal.Signals(signum).name
        if not self.quiet:
            print(f"\n{self.requested}: stopping after the chunk in flight (checkpoint and "
                  f"summary follow); send it again to stop at once", file=sys.stderr, flush=True)

    def __enter__(self):
        for s in self.signals:
            old = signal.getsignal(s)
            if old in (signal.SIG_DFL, signal.default_int_handler):
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc):
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old = {}
        return False

    def __bool__(self):
        return self.requested is not None


def alive(tree) -> bool:
    """Whether no array of the tree was deleted (donated to a call whose result was lost)."""
    import jax  # here: `sweep --help` stays free of jax

    return not any(isinstance(x, jax.Array) and x.is_deleted() for x in jax.tree.leaves(tree))
