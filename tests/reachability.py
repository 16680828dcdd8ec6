"""The object graph a value reaches, for the truth/belief separation tests (test_belief, test_sim, test_gym)."""

from __future__ import annotations

import gc


def reachable(root: object) -> dict[int, object]:
    """Every object reachable from ``root`` through references (Python's own view of the graph), by id.

    Classes are not followed: every object reaches its type, and a type reaches its whole module."""
    seen: dict[int, object] = {}
    stack = [root]
    while stack:
        o = stack.pop()
        if id(o) in seen or isinstance(o, type):
            continue
        seen[id(o)] = o
        stack.extend(gc.get_referents(o))
    return seen
