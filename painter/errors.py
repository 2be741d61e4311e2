"""One exception for bad user input, so every stage fails the same way and the CLI can say it in one line."""


class InputError(ValueError):
    """Input that cannot be used (a garbled file, an option out of range, a plan outside the geofence).

    The message names the input and what is wrong with it; the CLI prints it as one line and exits 2.
    """
