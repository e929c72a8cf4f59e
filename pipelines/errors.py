"""The error base of failures that a `popout` command reports as one line (exit 2) rather than
a traceback, so the command line can catch them without importing the modules that raise
them."""

from __future__ import annotations


class CommandError(RuntimeError):
    """A failure with a message meant for the user: a solve that did not converge, a shape the
    engine lost."""
