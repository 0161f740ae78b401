"""Independent bag readers for the tests: rosbags and mcap + mcap-ros2-support."""
from __future__ import annotations

from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader


def rosbags_messages(bag: Path) -> dict[str, list]:
    """Every message, decoded with the definitions stored in the bag itself."""
    out: dict[str, list] = {}
    with AnyReader([Path(bag)]) as reader:
        for connection, timestamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                (timestamp, reader.deserialize(raw, connection.msgtype)))
    return out


def mcap_messages(path: Path) -> dict[str, list]:
    """Every message of one MCAP file, decoded by mcap-ros2-support from its schema text."""
    out: dict[str, list] = {}
    with open(path, 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                        'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'})


def foxglove_unresolved(schema: str) -> list[str]:
    """The field types of a ros2msg schema that Foxglove's parser (@foxglove/rosmsg 5,
    `findTypeByName`) cannot resolve to exactly one definition in it: a name with a '/' must
    be a section's exact 'MSG:' name; a bare one is looked up in the referring section's
    package ('Header' in std_msgs), or by suffix in the first section."""
    sections, current = [], [None, []]
    for line in (raw.strip() for raw in schema.split('\n')):
        if not line or line.startswith('#'):
            continue
        if line.startswith('=='):
            sections.append(current)
            current = [None, []]
        elif line.startswith('MSG:'):
            current[0] = line.split()[1]
        else:
            current[1].append(line.split('#', 1)[0].split())
    sections.append(current)
    names = [name or '' for name, _ in sections]
    unresolved = []
    for name, fields in sections:
        namespace = name.rsplit('/', 1)[0] if name and '/' in name else None
        for words in fields:
            if len(words) < 2 or '=' in words[1] or (len(words) > 2 and words[2] == '='):
                continue  # a constant
            base = words[0].split('[')[0].split('<=')[0]
            if base in PRIMITIVES:
                continue
            if '/' in base:
                matches = [n for n in names if n == base]
            elif base == 'Header':
                matches = [n for n in names if n == 'std_msgs/Header']
            elif namespace:
                matches = [n for n in names if n == f'{namespace}/{base}']
            else:
                matches = [n for n in names if n.endswith(f'/{base}')]
            if len(matches) != 1:
                unresolved.append(f'{base} (in {name or "the top level"}): {len(matches)} found')
    return unresolved
