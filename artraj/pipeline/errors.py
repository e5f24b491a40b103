"""The one exception type for bad user input.

Stages raise :class:`InputError` with a message naming the file, the field and
the frame; the CLI prints it and exits with status 2. Anything else is a bug.
"""


class InputError(ValueError):
    """Bad input: the message says which file, field or frame, and what was expected."""
