"""Stopping a run cleanly on SIGINT / SIGTERM (Ctrl-C, a scheduler's stop)."""

import os
import signal
import sys


class StopRequest:
    """SIGINT / SIGTERM ask the run to stop after the current batch (it then writes
    ``last.pt`` and exits 130 / 143); a second one stops at once, leaving the checkpoints
    already written (atomic) as they are. :meth:`restore` puts the previous handlers back."""

    EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}

    def __init__(self) -> None:
        self.signal: int | None = None
        self._previous = {sig: signal.signal(sig, self._handle) for sig in self.EXIT_CODES}

    def _handle(self, signum: int, frame: object) -> None:
        if self.signal is not None:
            print("\nsecond stop request: exiting now, without a new checkpoint", file=sys.stderr)
            os._exit(self.EXIT_CODES[signum])
        self.signal = signum
        print(
            f"\n{signal.Signals(signum).name}: stopping after this batch and writing last.pt "
            f"(again to stop now)",
            file=sys.stderr,
        )

    @property
    def exit_code(self) -> int:
        """The exit status of the signal received: 128 + its number."""
        return self.EXIT_CODES[self.signal]

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
