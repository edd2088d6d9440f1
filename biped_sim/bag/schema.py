"""Message definitions as rosbag2 stores them: ``ros2msg`` schema text with every dependency.

:func:`schema_text` follows rosbag2_cpp's ``LocalMessageDefinitionSource::get_full_text``: the
root ``.msg``, then for each dependency (depth-first, no repeats) a line of 80 ``=``, a line
``MSG: pkg/Type`` and its text. The ``.msg`` files are the ones the wheels install under
``$AMENT_PREFIX_PATH/share`` (and ``sys.prefix/share``); no rclpy.
"""
from __future__ import annotations

import os
import re
import sys
from typing import Optional

from biped_sim.bag.format import BagError

# -- message definitions ---------------------------------------------------------------------

# rosbag2_cpp local_message_definition_source.cpp: field types in a .msg ("foo_msgs/Bar" in
# "foo_msgs/Bar[] bar"); primitive types are not dependencies. ``wstring`` is added here: rosbag2
# would look for a package-relative type "pkg/wstring" and fall back to IDL.
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                         "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"})
_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_RE = re.compile(rf"^({_NAME})/(?:({_NAME})/)?({_NAME})$")


def _share_dirs() -> list[str]:
    dirs = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) + [sys.prefix]:
        if prefix:
            d = os.path.join(prefix, "share")
            if d not in dirs:
                dirs.append(d)
    return dirs


def split_type(type_name: str) -> tuple[str, str, str]:
    m = _TYPE_RE.match(type_name)
    if m is None:
        raise BagError(f"message type {type_name!r} is not understood; accepted: 'pkg/msg/Type' "
                       "or 'pkg/Type', e.g. 'sensor_msgs/msg/JointState'")
    return m.group(1), m.group(2) or "msg", m.group(3)


def find_msg_file(type_name: str) -> Optional[str]:
    """Path of the installed ``.msg`` file of ``type_name`` ('pkg/msg/Type' or 'pkg/Type')."""
    try:
        pkg, ns, name = split_type(type_name)
    except BagError:
        return None
    for share in _share_dirs():
        path = os.path.join(share, pkg, ns, name + ".msg")
        if os.path.isfile(path):
            return path
    return None


_MSG_TEXT_CACHE: dict[str, tuple[str, list[str]]] = {}


def _load_msg(type_name: str, root: str) -> tuple[str, list[str]]:
    """(text, sorted dependencies) of one .msg, as rosbag2's ``MessageSpec``."""
    key = "/".join(split_type(type_name))
    hit = _MSG_TEXT_CACHE.get(key)
    if hit is not None:
        return hit
    path = find_msg_file(type_name)
    if path is None:
        where = ", ".join(_share_dirs())
        detail = "" if type_name == root else f" (needed by {root})"
        raise BagError(f"unknown message type {type_name!r}{detail}: no .msg definition under "
                       f"{where}; accepted: types of the installed message packages, e.g. "
                       "sensor_msgs/msg/JointState")
    with open(path, encoding="utf-8") as f:
        text = f.read()
    pkg = split_type(type_name)[0]
    deps = set()
    for m in _MSG_FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{pkg}/{t}")
    out = (text, sorted(deps))       # std::set<std::string>: lexicographic order
    _MSG_TEXT_CACHE[key] = out
    return out


def schema_text(type_name: str) -> str:
    """The complete ``ros2msg`` definition of ``type_name`` as rosbag2 writes it.

    The root ``.msg`` text, then for every dependency (depth first, each message's dependencies in
    sorted order, no repeats) ``"\\n"``, a line of 80 ``=``, a line ``MSG: pkg/Type`` (the type as
    it is spelled in the referring .msg, e.g. ``MSG: builtin_interfaces/Time``), and its text.
    """
    seen: set[str] = set()

    def append(t: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"message type {type_name!r}: definitions nest too deep")
        text, deps = _load_msg(t, type_name)
        parts = [text]
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                parts.append("\n" + "=" * 80 + "\nMSG: " + dep + "\n")
                parts.append(append(dep, depth - 1))
        return "".join(parts)

    return append(type_name, 50)


