"""One exception for bad user input, so every stage fails the same way and the CLI can say it in one line."""


class InputError(ValueError):
    """Input that cannot be used (a garbled file, an option out of range, a plan outside the geofence).

    The message names the input and what is wrong with it; the CLI prints it as one line and exits 2.
    Line breaks and other control characters that a bad file smuggles into the message are escaped, so the
    message stays one line whatever the input held.
    """

    def __str__(self) -> str:
        text = super().__str__()
        return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
