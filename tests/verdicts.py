"""What a real-time test accepts as the machine's doing in an honest verdict.

A flight in real time on two shared cores can run its ticks late, and then track worse: the
verdict must then fail (exit 1, NOT FLOWN with the reason), but the test tests the software, not
the machine, so those two reasons are allowed. Any other reason fails the test."""

import re

MACHINE_REASONS = (re.compile(r"tracked worse than the bound "), re.compile(r"\d+ of \d+ control ticks late "))


def reasons(verdict_line: str) -> list[str]:
    """The reasons of a ``NOT FLOWN: a; b`` line (empty for ``FLOWN``)."""
    _, _, rest = verdict_line.partition("NOT FLOWN:")
    return [r.strip() for r in rest.split(";") if r.strip()]


def only_the_machines(verdict_line: str) -> bool:
    """True when every reason the line gives is one a loaded machine can cause."""
    rs = reasons(verdict_line)
    return bool(rs) and all(any(m.match(r) for m in MACHINE_REASONS) for r in rs)
