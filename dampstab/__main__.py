"""``python -m dampstab`` runs the command-line interface."""

# The interpreter's own C module, loaded at start-up: importing it runs no Python code, where
# ``import signal`` builds its enums (0.5-1.4 ms in which an interrupt was a traceback)
try:
    import _signal as signal
except ImportError:  # pragma: no cover - an interpreter without it
    import signal

#: SIGINT/SIGTERM received before :mod:`dampstab.cli` installed its own early handler
_early: list[int] = []


def _record(signum: int, frame: object) -> None:
    _early.append(signum)


# Before anything else is imported: an interrupt during the imports below is recorded, and
# cli.main() exits with one line and status 130 instead of a KeyboardInterrupt traceback.
# (The window before this line -- the interpreter's start-up and dampstab/__init__.py --
# is not covered.)
try:
    for _signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(_signum, _record)
except ValueError:  # not in the main thread
    pass

from dampstab import cli  # noqa: E402

cli._EARLY_SIGNALS.extend(_early)
raise SystemExit(cli.main())
