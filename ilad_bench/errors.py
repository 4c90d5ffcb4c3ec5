"""User-facing errors. The CLI prints them without a traceback and exits with status 2."""

import math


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


def check_number(name: str, value: object, *, integer: bool = False, ge: float | None = None, gt: float | None = None,
                 le: float | None = None, lt: float | None = None) -> None:
    """Raise IladBenchError `name=value: must be an integer >= 1` (or "a number > 0", ...) unless
    `value` is an int (`integer`; bools are not) or a finite int/float within the given bounds."""
    bounds = [f"{op} {b:g}" for op, b in ((">=", ge), (">", gt), ("<=", le), ("<", lt)) if b is not None]
    allowed = f"must be {'an integer' if integer else 'a number'}" + (f" {' and '.join(bounds)}" if bounds else "")
    kinds = (int,) if integer else (int, float)
    ok = isinstance(value, kinds) and not isinstance(value, bool)
    if ok and not integer:
        ok = math.isfinite(value)  # type: ignore[arg-type]
    if ok:
        v = float(value)  # type: ignore[arg-type]
        ok = (ge is None or v >= ge) and (gt is None or v > gt) and (le is None or v <= le) and (lt is None or v < lt)
    if not ok:
        raise IladBenchError(f"{name}={value!r}: {allowed}")


def check_choice(name: str, value: object, allowed: "list[str] | tuple[str, ...]") -> None:
    """Raise IladBenchError `name=value: must be one of a, b` unless `value` is in `allowed`."""
    if value not in allowed:
        raise IladBenchError(f"{name}={value!r}: must be one of {', '.join(allowed)}")
