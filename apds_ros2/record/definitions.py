"""Message definitions and type hashes of the recorded types, from the installed packages.

A bag carries, per connection, the type's complete definition in rosbag2's ``ros2msg`` form
(the type's own .msg text as installed, then each type it uses once, depth first, in sorted
order, after an 80-``=`` line and ``MSG: <name as written>``: what rosbag2's
LocalMessageDefinitionSource writes, docs/recording.md) and its RIHS01 type hash. The texts
come from each package's share/<pkg>/msg/ folder through the ament index (apds_interfaces from
our install); the hashes from a rosbags Typestore (base ROS 2 Jazzy) in which those texts are
registered, and test/record checks them against rclpy's own. ROS-free but for the ament
index lookup.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

DELIMITER = '=' * 80 + '\n'
# A field's type at the start of a line ("pkg/Type" in "pkg/Type[] name"): rosbag2's rule.
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                        'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'})


class DefinitionError(LookupError):
    """A type whose .msg file is not installed (or whose name is not pkg/msg/Type)."""


@dataclass(frozen=True)
class Definition:
    """One type as a bag's connection needs it."""

    msgtype: str        # 'pkg/msg/Type'
    msgdef: str         # the ros2msg concatenated text
    rihs01: str         # 'RIHS01_<64 hex>'


def _split(name: str) -> tuple[str, str, str]:
    parts = name.split('/')
    if len(parts) == 2:
        return parts[0], 'msg', parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise DefinitionError(f'type name {name!r} is not pkg/msg/Type')


def msg_file(name: str) -> Path:
    """The installed .msg file of ``name`` ('pkg/msg/Type' or 'pkg/Type')."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    package, folder, type_name = _split(name)
    try:
        share = Path(get_package_share_directory(package))
    except PackageNotFoundError as exc:
        raise DefinitionError(f'package {package!r} of {name} is not installed') from exc
    path = share / folder / f'{type_name}.msg'
    if not path.is_file():
        raise DefinitionError(f'no {path.name} in {share / folder} for {name}')
    return path


def dependencies(text: str, package: str) -> list[str]:
    """The types a .msg text uses, as rosbag2 names them (sorted, package added if bare)."""
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        name = match.group(1)
        if name in PRIMITIVES:
            continue
        found.add(name if '/' in name else f'{package}/{name}')
    return sorted(found)


def full_text(msgtype: str, texts: dict[str, str] | None = None) -> tuple[str, dict[str, str]]:
    """``msgtype``'s concatenated definition, and every (normalised name -> .msg text) read."""
    texts = {} if texts is None else texts
    seen: set[str] = set()

    def text_of(name: str) -> str:
        package, folder, type_name = _split(name)
        key = f'{package}/{folder}/{type_name}'
        if key not in texts:
            texts[key] = msg_file(name).read_text()
        return texts[key]

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise DefinitionError(f'definition of {msgtype} nests too deep')
        own = text_of(name)
        out = own
        for dep in dependencies(own, _split(name)[0]):
            if dep not in seen:
                seen.add(dep)
                out += '\n' + DELIMITER + f'MSG: {dep}\n' + append(dep, depth - 1)
        return out
    return append(msgtype, 50), texts


class Definitions:
    """Every recorded type's definition, read once and kept: a Typestore (base Jazzy) holding
    the installed texts, for the hashes and for any reader in this process."""

    def __init__(self) -> None:
        self.typestore: Typestore = get_typestore(Stores.ROS2_JAZZY)
        self._texts: dict[str, str] = {}
        self._known: dict[str, Definition] = {}
        self._registered: set[str] = set()

    def get(self, msgtype: str) -> Definition:
        """The definition of ``msgtype`` ('pkg/msg/Type'); DefinitionError if not installed."""
        known = self._known.get(msgtype)
        if known is not None:
            return known
        msgdef, texts = full_text(msgtype, self._texts)
        types = {}
        for name, text in texts.items():
            if name not in self._registered:      # each text parsed once (a slow parser)
                self._registered.add(name)
                types.update(get_types_from_msg(text, name))
        if types:
            self.typestore.register(types)
        known = self._known[msgtype] = Definition(
            msgtype, msgdef, self.typestore.hash_rihs01(msgtype))
        return known
