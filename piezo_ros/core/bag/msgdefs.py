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
    """Path of the .msg file of 'pkg/msg/Type'.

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
    """The ros2msg schema: the type's .msg text, then each nested type after a separator.

    Nested definitions follow as '=' * 80, 'MSG: pkg/msg/Type' and the text, each type once,
    in the order first used, as rosbag2 writes them.
    """
    main = find_msg_file(msgtype).read_text()
    parts, seen, queue = [main.rstrip('\n')], {msgtype}, _dependencies(msgtype, main)
    while queue:
        dep = queue.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        text = find_msg_file(dep).read_text()
        parts.append(f'{SEPARATOR}\nMSG: {dep}\n{text.rstrip(chr(10))}')
        queue.extend(_dependencies(dep, text))
    return '\n'.join(parts) + '\n'


def _split(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split('/')
    if len(parts) != 3 or not all(parts):
        raise BagError(f'message type must look like pkg/msg/Type, got {msgtype!r}')
    return parts[0], parts[1], parts[2]


def _dependencies(msgtype: str, text: str) -> list[str]:
    pkg = msgtype.split('/')[0]
    deps = []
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
        if '/' in base:
            dep_pkg, dep_name = base.split('/')[0], base.split('/')[-1]
        elif base == 'Header':
            dep_pkg, dep_name = 'std_msgs', 'Header'
        else:
            dep_pkg, dep_name = pkg, base
        deps.append(f'{dep_pkg}/msg/{dep_name}')
    return deps
