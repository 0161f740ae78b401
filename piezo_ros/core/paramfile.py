"""ROS parameter files (`--params-file`): what one node reads of one."""
from __future__ import annotations

from typing import Any

# the sections a node named `node` (no namespace) takes, later ones winning, as rcl merges
# them: the wildcard that reusable files use, then the node's own
WILDCARD = '/**'


def node_parameters(document: Any, node: str) -> dict[str, Any]:
    """The parameters the node named `node` reads from a parsed parameter file.

    Raises:
        TypeError: If the document is not a mapping of sections with `ros__parameters`.
    """
    if not isinstance(document, dict):
        raise TypeError(f'a parameter file is a mapping of node names, got {type(document)}')
    values: dict[str, Any] = {}
    for key in (WILDCARD, node, f'/{node}'):
        section = document.get(key, {})
        if not isinstance(section, dict) or not isinstance(
                section.get('ros__parameters', {}), dict):
            raise TypeError(f'section {key!r} has no ros__parameters mapping')
        values.update(section.get('ros__parameters', {}))
    return values
