"""User-facing errors. The CLI prints them without a traceback and exits with status 2."""


class IladBenchError(Exception):
    """An error caused by input or setup, whose message names the problem and the fix."""


def plural(word: str) -> str:
    """English plural of a simple noun ("category" -> "categories", "method" -> "methods")."""
    if word.endswith("y") and word[-2:-1] not in "aeiou":
        return word[:-1] + "ies"
    return word + ("es" if word.endswith(("s", "x", "ch", "sh")) else "s")


def unknown_choice(kind: str, value: str, known: "list[str] | tuple[str, ...]") -> IladBenchError:
    """Build the error for an unknown name, listing what exists."""
    listing = ", ".join(sorted(known)) if known else "(none)"
    return IladBenchError(f"unknown {kind} {value!r}; known {plural(kind)}: {listing}")
