"""The two ways a command fails, as the CLI maps them to exit statuses."""


class BadInput(Exception):
    """Bad input from the user (exit status 2); the message names what is wrong."""


class RunFailed(Exception):
    """The run itself failed (exit status 1); the message says why and what was written."""
