"""ros2msg schema text for a message type, from the installed .msg files."""
from __future__ import annotations

import os
import re
import sys
from pathlib import Path

from piezo_ros.core.bag.errors import BagError

PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'})
SEPARATOR = '=' * 80


def prefixes() -> list[Path]:
    """Install prefixes to search: AMENT_PREFIX_PATH, then this interpreter's prefix."""
    paths = [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    return paths + [Path(sys.prefix)]


def find_msg_file(msgtype: str) -> Path:
    """Path of the .msg file of 'pkg/msg/Type' (or 'pkg/Type', as a field spells it).

    Raises:
        BagError: If no prefix has it.
    """
    pkg, kind, name = _split(msgtype)
    for prefix in prefixes():
        candidate = prefix / 'share' / pkg / kind / f'{name}.{kind}'
        if candidate.is_file():
            return candidate
    raise BagError(f'no definition of {msgtype} under {", ".join(map(str, prefixes()))}')


def message_definition(msgtype: str) -> str:
    """The ros2msg schema of msgtype, as rosbag2 writes it.

    The type's .msg text, then each nested type once, depth first, each after a line of 80
    '=' and 'MSG: ' with its name as the referring field spells it ('std_msgs/Header', not
    'std_msgs/msg/Header'; a bare 'Type' is the referring package's). Readers such as
    Foxglove's look a field's type up under exactly that name.
    """
    seen: set[str] = set()

    def text_with_dependencies(name: str) -> str:
        text = find_msg_file(name).read_text()
        out = [text]
        for dep in _dependencies(name, text):
            if dep not in seen:
                seen.add(dep)
                out.append(f'\n{SEPARATOR}\nMSG: {dep}\n{text_with_dependencies(dep)}')
        return ''.join(out)
    return text_with_dependencies(msgtype)


def _split(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split('/')
    if len(parts) == 2 and all(parts):
        return parts[0], 'msg', parts[1]
    if len(parts) != 3 or not all(parts):
        raise BagError(f'message type must look like pkg/msg/Type, got {msgtype!r}')
    return parts[0], parts[1], parts[2]


def _dependencies(msgtype: str, text: str) -> list[str]:
    """The complex field types of a .msg text, each once, sorted (as rosbag2's std::set)."""
    pkg = msgtype.split('/')[0]
    deps = set()
    for raw in text.splitlines():
        line = raw.split('#', 1)[0].strip()
        if not line:
            continue
        fieldtype, _, rest = line.partition(' ')
        if re.match(r'\s*\w+\s*=', rest):
            continue  # a constant: TYPE NAME=VALUE
        base = re.sub(r'\[.*\]$', '', fieldtype).split('<=')[0]
        if base in PRIMITIVES:
            continue
        deps.add(base if '/' in base else f'{pkg}/{base}')
    return sorted(deps)
