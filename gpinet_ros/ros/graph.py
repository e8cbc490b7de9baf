"""What the ROS graph says about the node's inputs: a topic that carries another message type.

DDS matches a subscription only with publishers of its own type, so a `std_msgs/String` on
``points`` is never delivered and the node would just be "waiting for input". The node polls
the graph (``Node.get_topic_names_and_types``) and names the foreign type instead.
"""

from __future__ import annotations

from typing import Iterable, Mapping


def foreign_types(graph: Iterable[tuple[str, list[str]]], expected: Mapping[str, str]
                  ) -> dict[str, tuple[str, ...]]:
    """{topic: its other types} for each expected topic (resolved name -> type) on the graph
    that carries a type besides the expected one (a topic may carry several)."""
    found = {}
    for name, types in graph:
        want = expected.get(name)
        other = tuple(sorted(t for t in types if t != want)) if want else ()
        if other:
            found[name] = other
    return found


def foreign_types_text(found: Mapping[str, tuple[str, ...]], expected: Mapping[str, str]) -> str:
    """One line for the log and /diagnostics ('' when nothing is foreign)."""
    return '; '.join(
        f'input {name} carries {", ".join(types)}, not {expected[name]}: those messages never '
        'reach this node (fix the publisher or the remapping)'
        for name, types in sorted(found.items()))
