"""The project's error classes: what a user did wrong, as opposed to a bug.

Only ``TreeGrowthError`` is caught and shown as a one-line message (the UI's report, the CLI's
exit status 2); anything else is a bug and is reported as one, with its traceback.
"""


class TreeGrowthError(ValueError):
    """Bad input: a setting out of range, a file that is not a tree, a crown with no inside.

    A ValueError subclass so callers that already catch ValueError keep working.
    """


class GrowCancelled(Exception):
    """The user cancelled a long grow (Esc in Blender, Ctrl-C in the CLI); nothing was changed."""
