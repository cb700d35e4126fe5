"""The error type every bad-input check of dualstage raises."""


class InputError(ValueError):
    """Bad input: the message names the file or field and says what is wrong with it.

    It is a ``ValueError`` so that callers who only know the standard library can still catch it;
    the command line turns it into one line on stderr and a non-zero exit.
    """
