"""The one base class of every "your input is wrong" error in the project.

Subclasses (SceneFormatError, LibraryError, CheckpointError, ...) carry a message that is one line
naming the file and the field. The CLI prints it and exits with code 2, never with a traceback;
anything that is not an InputError is a bug and keeps its traceback.
"""


class InputError(ValueError):
    """A user's file, argument or upload is malformed; ``str(err)`` is one line naming file and field."""
