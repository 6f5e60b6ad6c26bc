"""The one exception type for bad user input (config, scenario, mission, log files).

The command line turns it into a one-line message and exit code 2; nothing else in the
product catches it.
"""


class InputError(Exception):
    """Bad input from a file or the command line; the message is one line naming the culprit."""
