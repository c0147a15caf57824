"""The one error of sweep files (both the Note's groups and physical inputs)."""


class SweepFileError(ValueError):
    """A sweep file that cannot be run; the message names the file and the key."""
