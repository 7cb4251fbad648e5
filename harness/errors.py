"""One base for the errors a user can cause: ``HarnessError``.

Every error that bad input, a bad file or a missing optional package raises derives from
it, so a caller (the CLI, a script, a notebook) catches one class and prints one line. The
subclasses stay where their concept lives (``InputError`` in ``harness.contract``,
``DatasetError`` in ``harness.arm.dataset``, ...), and each keeps the builtin base it had
(``ValueError``, ``RuntimeError``), so older ``except`` clauses still match.
"""

from __future__ import annotations


class HarnessError(Exception):
    """Base of every error the harness raises on purpose."""


def one_line(e: BaseException) -> str:
    """The message of ``e`` on one line, whatever it held."""
    return " ".join(str(e).split())
