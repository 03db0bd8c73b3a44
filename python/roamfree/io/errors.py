"""The one error type of :mod:`roamfree.io`.

Every reader, converter and trajectory parser raises :class:`ReadError` for input it cannot
use, with a one-line message that names the file, the topic or column, and what was there
instead (the columns of the file, the topics of the bag with their types), so that the
command line can print it as it is, without a traceback.
"""

from __future__ import annotations


class ReadError(ValueError):
    """Input that a reader cannot turn into readings as configured (one-line message)."""
