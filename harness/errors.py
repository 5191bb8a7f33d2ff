"""One error type for everything a user can get wrong; the CLI prints it and exits 2."""


class HarnessError(Exception):
    """Bad input (scene, resolution, method, file) or a failed run, with a message that names the problem."""
