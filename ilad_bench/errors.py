"""User-facing errors. The CLI prints them without a traceback and exits with status 2."""


class IladBenchError(Exception):
    """An error caused by input or setup, whose message names the problem and the fix."""


def unknown_choice(kind: str, value: str, known: "list[str] | tuple[str, ...]") -> IladBenchError:
    """Build the error for an unknown name, listing what exists."""
    listing = ", ".join(sorted(known)) if known else "(none)"
    return IladBenchError(f"unknown {kind} {value!r}; known {kind}s: {listing}")
