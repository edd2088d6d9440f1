"""QoS as a bag holds it: the ``offered_qos_profiles`` YAML of rosbag2 and its parsing.

Writing (:func:`qos_profiles_yaml`) follows rosbag2_storage ``qos.cpp`` for metadata version 9
(policy names as strings, durations as ``{sec, nsec}``); reading (:func:`parse_offered_qos`)
takes every form rosbag2 versions 4 to 9 wrote; :func:`playback_qos` is rosbag2 play's rule for
what to offer. No rclpy.
"""
from __future__ import annotations

import json
import re

import yaml
from typing import Any, Optional

from biped_sim.bag import contract
from biped_sim.bag.format import INFINITE_NS, RMW_DURATION_INFINITE, BagError
from biped_sim.model.units import NS_PER_S

# -- YAML in rosbag2's (yaml-cpp's) block style ----------------------------------------------

_PLAIN = re.compile(r"^[A-Za-z_/][A-Za-z0-9_./\-]*$")
_NOT_PLAIN = {"true", "false", "yes", "no", "on", "off", "null", "y", "n", "~"}


def _scalar(v) -> str:
    if v is None:
        return "~"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    s = str(v)
    if _PLAIN.match(s) and s.lower() not in _NOT_PLAIN:
        return s
    return json.dumps(s, ensure_ascii=False)   # a YAML double-quoted scalar


def block_yaml(node, indent: int = 0) -> list[str]:
    """Block-style lines of a dict/list tree (insertion order), like ``YAML::Dump``."""
    pad = " " * indent
    lines: list[str] = []
    if isinstance(node, dict):
        for k, v in node.items():
            if isinstance(v, dict) and v:
                lines.append(f"{pad}{k}:")
                lines.extend(block_yaml(v, indent + 2))
            elif isinstance(v, list):
                lines.append(f"{pad}{k}:")
                lines.extend(block_yaml(v, indent + 2) if v else [f"{pad}  []"])
            else:
                lines.append(f"{pad}{k}: {_scalar(None if v == {} else v)}")
        return lines
    for item in node:
        if isinstance(item, (dict, list)) and item:
            sub = block_yaml(item, indent + 2)
            lines.append(f"{pad}- {sub[0].lstrip()}")
            lines.extend(sub[1:])
        else:
            lines.append(f"{pad}- {_scalar(item)}")
    return lines


def _duration(ns: Optional[int]) -> dict:
    if ns is None:
        sec, nsec = RMW_DURATION_INFINITE
    else:
        if ns < 0:
            raise BagError(f"QoS duration {ns} ns is negative; accepted: >= 0 or None (infinite)")
        sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


_HISTORY = {"system_default", "keep_last", "keep_all", "unknown"}
_RELIABILITY = {"system_default", "reliable", "best_effort", "unknown", "best_available"}
_DURABILITY = {"system_default", "transient_local", "volatile", "unknown", "best_available"}
_LIVELINESS = {"system_default", "automatic", "manual_by_topic", "unknown", "best_available"}


def qos_profiles_yaml(profiles: list[dict]) -> str:
    """``offered_qos_profiles`` as rosbag2 Jazzy writes it (``YAML::Dump`` of a sequence).

    Each input dict: ``history, depth, reliability, durability, deadline_ns, lifespan_ns,
    liveliness, liveliness_lease_duration_ns, avoid_ros_namespace_conventions``; policies as
    rmw's short names ('keep_last', 'reliable', 'transient_local', 'automatic', ...), a duration
    of None = infinite (``{sec: 9223372036, nsec: 854775807}``), 0 = unspecified (``{0, 0}``).
    Missing keys take rmw's defaults (system_default, depth 0, unspecified durations).
    """
    seq = []
    for p in profiles:
        def policy(key: str, allowed: set[str]) -> str:
            v = str(p.get(key, "system_default")).lower()
            if v not in allowed:
                raise BagError(f"QoS {key}={v!r} is not accepted; accepted: {sorted(allowed)}")
            return v
        seq.append({
            "history": policy("history", _HISTORY),
            "depth": int(p.get("depth", 0)),
            "reliability": policy("reliability", _RELIABILITY),
            "durability": policy("durability", _DURABILITY),
            "deadline": _duration(p.get("deadline_ns", 0)),
            "lifespan": _duration(p.get("lifespan_ns", 0)),
            "liveliness": policy("liveliness", _LIVELINESS),
            "liveliness_lease_duration": _duration(p.get("liveliness_lease_duration_ns", 0)),
            "avoid_ros_namespace_conventions": bool(p.get("avoid_ros_namespace_conventions",
                                                          False)),
        })
    return "\n".join(block_yaml(seq)) if seq else "[]"




# -- QoS from the bag (no rclpy) -------------------------------------------------------------
_HIST_INT = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_REL_INT = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
            4: "best_available"}
_DUR_INT = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
            4: "best_available"}
_LIV_INT = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown",
            5: "best_available"}
ROSBAG2_DEFAULT_DEPTH = 10       # Rosbag2QoS::default_history
_INFINITE_NS = RMW_DURATION_INFINITE[0] * NS_PER_S + RMW_DURATION_INFINITE[1]


def _policy(value, by_int: dict) -> str:
    if isinstance(value, int) and not isinstance(value, bool):
        return by_int.get(value, "unknown")
    return str(value).lower() if value is not None else "system_default"


def _dur_ns(node) -> Optional[int]:
    """A ``{sec, nsec}`` duration as ns; None for unspecified (0) or infinite."""
    if not isinstance(node, dict):
        return None
    ns = int(node.get("sec", 0)) * NS_PER_S + int(node.get("nsec", 0))
    return None if ns <= 0 or ns >= _INFINITE_NS else ns


def parse_offered_qos(text: str, topic: str) -> list[dict[str, Any]]:
    """The ``offered_qos_profiles`` YAML of a channel as policy dicts (rosbag2 v4-v9 forms).

    Keys: history, depth, reliability, durability (rmw short names), deadline_ns, lifespan_ns,
    liveliness, liveliness_lease_duration_ns (None = unspecified or infinite).
    """
    if not text or not text.strip():
        return []
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise BagError(f"topic {topic}: offered_qos_profiles is not YAML "
                       f"({str(exc).splitlines()[0]})") from None
    if doc is None:
        return []
    if not isinstance(doc, list) or not all(isinstance(p, dict) for p in doc):
        raise BagError(f"topic {topic}: offered_qos_profiles is not a list of QoS mappings")
    out = []
    for p in doc:
        try:
            depth = int(p.get("depth", 0) or 0)
        except (TypeError, ValueError):
            raise BagError(f"topic {topic}: offered_qos_profiles depth {p.get('depth')!r} is "
                           "not a whole number") from None
        out.append(dict(history=_policy(p.get("history"), _HIST_INT), depth=depth,
                        reliability=_policy(p.get("reliability"), _REL_INT),
                        durability=_policy(p.get("durability"), _DUR_INT),
                        deadline_ns=_dur_ns(p.get("deadline")),
                        lifespan_ns=_dur_ns(p.get("lifespan")),
                        liveliness=_policy(p.get("liveliness"), _LIV_INT),
                        liveliness_lease_duration_ns=_dur_ns(p.get("liveliness_lease_duration"))))
    return out


def playback_qos(topic: str, qos_yaml: str) -> tuple[dict[str, Any], Optional[str]]:
    """The policy dict to offer when playing ``topic``, and a note when it was adapted.

    rosbag2's rule (see the module docstring), keeping the recorded history/depth when known.
    """
    default = dict(history="keep_last", depth=ROSBAG2_DEFAULT_DEPTH, reliability="reliable",
                   durability="volatile", deadline_ns=None, lifespan_ns=None,
                   liveliness="system_default", liveliness_lease_duration_ns=None)
    profiles = parse_offered_qos(qos_yaml, topic)
    if not profiles:
        chosen, note = dict(default), "no recorded QoS: rosbag2's default offer"
    else:
        keys = ("reliability", "durability", "deadline_ns", "liveliness",
                "liveliness_lease_duration_ns")
        if all(all(p[k] == profiles[0][k] for k in keys) for p in profiles[1:]):
            chosen, note = dict(profiles[0]), None
        else:
            chosen, note = dict(default), ("recorded publishers offered different QoS: "
                                           "rosbag2's default offer")
    for k in ("reliability", "durability"):
        if chosen[k] not in ("reliable", "best_effort", "volatile", "transient_local"):
            chosen[k] = default[k]
    if chosen["history"] not in ("keep_last", "keep_all") or (
            chosen["history"] == "keep_last" and chosen["depth"] <= 0):
        try:
            t = contract.topic(topic.lstrip("/") if topic != contract.CLOCK else topic)
            history, depth = t.history, t.depth
        except KeyError:
            history, depth = "keep_last", ROSBAG2_DEFAULT_DEPTH
        chosen["history"], chosen["depth"] = history, depth
    return chosen, note
